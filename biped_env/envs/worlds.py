"""Per-episode worlds besides the terrain: domain randomization, pushes and observation noise.

Each goes, as the terrain does (:mod:`biped_env.envs.terrain`), from a **spec** (the env's
``randomize=`` or ``pushes=``, checked once) to a **record** drawn at each reset from the
env's ``np_random`` (``info["randomization"]``, ``info["pushes"]``: plain dicts, which
``reset(options={"randomization": ..., "pushes": ...})`` replays bit for bit).

Randomization, ``randomize=dict(...)``, any subset of:

| key | spec | drawn per episode |
|---|---|---|
| ``mass`` | a spread s (factors in (1 - s, 1 + s)) or a factor range (lo, hi) | one factor per link: torso, thighs, shanks (``robot.m``) |
| ``friction`` | a scale range (lo, hi) or one scale | one factor on ``groundp.mus`` and ``muk`` |
| ``ground_stiffness`` | a scale range or one scale | one factor on ``ky``, ``kx`` and the dampers ``by``, ``bx`` |
| ``motor_strength`` | a scale range or one scale | one factor per moment [ML1, MR1, ML2, MR2] |
| ``latency`` | whole steps (lo, hi) or one number | the action reaches the motors that many steps late (zero moments before the first) |
| ``obs_noise`` | one std or one per observation component | (the std is given; the noise is drawn each step from the record's ``noise_seed``) |

Pushes, ``pushes=dict(interval=(3, 5), impulse=(0, 20), duration=0.1, direction="both")``:
a horizontal force on the torso's centre of mass (a generalized force on x0, y0) of
``impulse / duration`` for ``duration`` (a whole number of steps), push after push, their
starts ``interval`` seconds apart (drawn per push), each impulse (N s) drawn from
``impulse``, pointing forward (+x), backward or either (``direction``: "forward",
"backward", "both"). The record is the spec and a ``seed``; the pushes of an episode are
a pure function of it (:meth:`PushSchedule.push`). ``info["push"]`` is the force [Fx, Fy]
(N) during the step.

Numbers drawn inside an episode (each push, each step's noise) come from the
counter-based generator of :mod:`biped_env.envs.worldgen` under the record's seed, so that a
run replays from its records alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.util.checks import finite_number, known_fields, number_range
from biped_env.envs.terrain import u01

RANDOMIZE_KEYS = ("mass", "friction", "ground_stiffness", "motor_strength", "latency",
                  "obs_noise")
#: Bounds: a mass spread below 1, scales in (0, MAX_SCALE], latency up to MAX_LATENCY steps,
#: noise std up to MAX_NOISE.
MAX_SCALE = 100.0
MAX_LATENCY = 100
MAX_NOISE = 1e3
#: Uniform numbers one randomization draw takes from the env's generator (one call): mass
#: 3, friction 1, ground stiffness 1, motor strength 4, latency 1.
_NDRAW = 10
#: Defaults of a push spec: the one place of them.
PUSH_DEFAULTS = {"interval": (3.0, 5.0), "impulse": (0.0, 20.0), "duration": 0.1,
                 "direction": "both"}
PUSH_DIRECTIONS = ("forward", "backward", "both")
MAX_IMPULSE = 1e4
MAX_INTERVAL = 1e6


# -- domain randomization ------------------------------------------------------------------
@dataclass(frozen=True)
class RandomizeSpec:
    """A checked ``randomize=`` spec: the ranges of the keys given (None where not)."""
    mass: tuple | None
    friction: tuple | None
    ground_stiffness: tuple | None
    motor_strength: tuple | None
    latency: tuple | None
    obs_noise: tuple | None   # one std per observation component


def parse_randomize(spec: Any, obs_size: int) -> RandomizeSpec | None:
    """Check ``randomize=`` (None: no randomization); ValueError naming the field."""
    if spec is None:
        return None
    known_fields("randomize", spec, RANDOMIZE_KEYS, kind="a dict or None")
    out: dict[str, Any] = dict.fromkeys(RANDOMIZE_KEYS)
    if "mass" in spec:
        v = spec["mass"]
        if hasattr(v, "__len__") and not isinstance(v, (str, bytes)):
            out["mass"] = number_range("randomize.mass", v, 0.0, MAX_SCALE, lo_open=True)
        else:
            s = finite_number("randomize.mass", v)
            if not 0.0 <= s < 1.0:
                raise ValueError(f"randomize.mass (a spread) must lie in [0, 1), got {s}")
            out["mass"] = (1.0 - s, 1.0 + s)
    for key in ("friction", "ground_stiffness", "motor_strength"):
        if key in spec:
            out[key] = number_range(f"randomize.{key}", spec[key], 0.0, MAX_SCALE,
                             lo_open=key != "motor_strength")
    if "latency" in spec:
        v = spec["latency"]
        vals = list(v) if hasattr(v, "__len__") and not isinstance(v, (str, bytes, Mapping)) else [v, v]
        if len(vals) != 2 or any(isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer))
                                 for x in vals):
            raise ValueError(f"randomize.latency must be whole steps (lo, hi) or one number, got {v!r}")
        lo, hi = int(vals[0]), int(vals[1])
        if lo < 0 or hi < 0:
            raise ValueError(f"randomize.latency must not be negative, got ({lo}, {hi})")
        if lo > hi:
            raise ValueError(f"randomize.latency: a range (lo, hi) needs lo <= hi, got ({lo}, {hi})")
        if hi > MAX_LATENCY:
            raise ValueError(f"randomize.latency must be at most {MAX_LATENCY} steps, got {hi}")
        out["latency"] = (lo, hi)
    if "obs_noise" in spec:
        v = spec["obs_noise"]
        try:
            kind = np.asarray(v).dtype.kind
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            kind = ""
        if kind not in "iuf" or a.ndim > 1 or (a.ndim == 1 and a.shape != (obs_size,)):
            raise ValueError(f"randomize.obs_noise must be one std or {obs_size} of them (one per "
                             f"observation component), got {v!r}")
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > MAX_NOISE):
            raise ValueError(f"randomize.obs_noise must be finite, >= 0 and at most {MAX_NOISE:g}, "
                             f"got {a.tolist()}")
        out["obs_noise"] = tuple(float(x) for x in np.broadcast_to(a, (obs_size,)))
    return RandomizeSpec(**out)


def check_randomization(record: Any, obs_size: int) -> dict[str, Any]:
    """Check a randomization record (``info["randomization"]``); returns it normalized."""
    known_fields("randomization record", record, (*RANDOMIZE_KEYS, "noise_seed"))
    rec: dict[str, Any] = {}

    def factors(key, n, allow_zero):
        v = record[key]
        vals = list(v) if n > 1 and hasattr(v, "__len__") and not isinstance(v, (str, bytes)) else v
        if n > 1 and (not isinstance(vals, list) or len(vals) != n):
            raise ValueError(f"randomization record.{key} must be {n} numbers, got {v!r}")
        out = [finite_number(f"randomization record.{key}", x) for x in (vals if n > 1 else [vals])]
        for x in out:
            if (x < 0 if allow_zero else x <= 0) or x > MAX_SCALE:
                raise ValueError(f"randomization record.{key} must lie in "
                                 f"{'[' if allow_zero else '('}0, {MAX_SCALE:g}], got {x}")
        return np.array(out) if n > 1 else out[0]

    if "mass" in record:
        rec["mass"] = factors("mass", 3, False)
    if "friction" in record:
        rec["friction"] = factors("friction", 1, False)
    if "ground_stiffness" in record:
        rec["ground_stiffness"] = factors("ground_stiffness", 1, False)
    if "motor_strength" in record:
        rec["motor_strength"] = factors("motor_strength", 4, True)
    if "latency" in record:
        v = record["latency"]
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) \
                or not 0 <= v <= MAX_LATENCY:
            raise ValueError(f"randomization record.latency must be whole steps in [0, "
                             f"{MAX_LATENCY}], got {v!r}")
        rec["latency"] = int(v)
    if ("obs_noise" in record) != ("noise_seed" in record):
        raise ValueError("randomization record: obs_noise and noise_seed go together")
    if "obs_noise" in record:
        rec["obs_noise"] = np.array(parse_randomize({"obs_noise": record["obs_noise"]},
                                                    obs_size).obs_noise)
        seed = record["noise_seed"]
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
                or not 0 <= seed < 2**63:
            raise ValueError(f"randomization record.noise_seed must be a whole number in "
                             f"[0, 2**63), got {seed!r}")
        rec["noise_seed"] = int(seed)
    return rec


def randomized_params(params, record: Mapping[str, Any]):
    """``params`` (:class:`biped_env.physics.params.BipedParams`) with a randomization record's
    masses, friction and ground stiffness applied (the base values times the factors)."""
    from dataclasses import replace

    from biped_env.physics.params import _frozen
    if "mass" in record:
        params = replace(params, robot=replace(params.robot,
                                               m=_frozen(params.robot.m * np.array(record["mass"]))))
    gp = params.groundp
    if "friction" in record:
        f = record["friction"]
        gp = replace(gp, mus=gp.mus * f, muk=gp.muk * f)
    if "ground_stiffness" in record:
        k = record["ground_stiffness"]
        gp = replace(gp, ky=gp.ky * k, by=gp.by * k, kx=gp.kx * k, bx=gp.bx * k)
    if gp is not params.groundp:
        params = replace(params, groundp=gp)
    return params


# -- pushes -----------------------------------------------------------------------------------
def steps_of(field: str, seconds: float, st: float) -> int:
    """``seconds`` as a whole number (>= 1) of sample times ``st``; ValueError naming
    ``field`` where it is not one."""
    n = math.floor(seconds / st + 0.5)
    if n < 1 or abs(n * st - seconds) > 1e-9 * max(seconds, st):
        raise ValueError(f"{field} must be a whole number (>= 1) of sample times st = {st}, "
                         f"got {seconds}")
    return n


def parse_pushes(spec: Any, st: float, record: bool = False) -> dict[str, Any] | None:
    """Check ``pushes=`` (None: no pushes; a dict, missing keys from
    :data:`PUSH_DEFAULTS`); returns the full spec as a plain dict. ValueError naming the
    field. ``record``: a record (:func:`check_pushes`), which also holds the ``seed`` that
    each episode draws (a spec has none: it would be ignored)."""
    if spec is None:
        return None
    known_fields("pushes", spec, (*PUSH_DEFAULTS, *(("seed",) if record else ())), kind="a dict or None")
    s = {**PUSH_DEFAULTS, **spec}
    impulse = number_range("pushes.impulse", s["impulse"], -math.inf, MAX_IMPULSE)
    if impulse[0] < 0:
        raise ValueError(f"pushes.impulse must not be negative, got {impulse}")
    duration = finite_number("pushes.duration", s["duration"])
    if duration <= 0:
        raise ValueError(f"pushes.duration must be positive, got {duration}")
    steps_of("pushes.duration", duration, st)
    interval = number_range("pushes.interval", s["interval"], 0.0, MAX_INTERVAL, lo_open=True)
    if interval[0] < duration:
        raise ValueError(f"pushes.interval (the time between push starts) must be at least the "
                         f"duration {duration}, got {interval}")
    if s["direction"] not in PUSH_DIRECTIONS:
        raise ValueError(f"pushes.direction must be one of {list(PUSH_DIRECTIONS)}, got "
                         f"{s['direction']!r}")
    out = {"interval": np.array(interval), "impulse": np.array(impulse), "duration": duration,
           "direction": s["direction"]}
    if "seed" in spec:
        seed = spec["seed"]
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
                or not 0 <= seed < 2**63:
            raise ValueError(f"pushes.seed must be a whole number in [0, 2**63), got {seed!r}")
        out["seed"] = int(seed)
    return out


def check_pushes(record: Any, st: float) -> dict[str, Any]:
    """Check a push record (``info["pushes"]``); returns it normalized."""
    if not isinstance(record, Mapping) or "seed" not in record:
        raise ValueError("pushes record must be a dict with interval, impulse, duration, "
                         "direction and seed")
    missing = set(PUSH_DEFAULTS) - set(record)
    if missing:
        raise ValueError(f"pushes record: missing key(s) {sorted(missing)}")
    return parse_pushes(record, st, record=True)


class PushSchedule:
    """The pushes of one episode, a pure function of its record: push m starts at step
    ``start(m)`` and acts for ``steps`` steps with force ``force(m)`` (N, along x)."""

    def __init__(self, record: Mapping[str, Any], st: float):
        self.record = record
        self.st = st
        self.seed = record["seed"]
        self.steps = steps_of("pushes.duration", record["duration"], st)
        self.direction = record["direction"]
        self._m = -1
        self.begin = 0      # start step of the current push
        self.end = 0        # its end step (excluded)
        self.force = 0.0
        self.next()

    def push(self, m: int) -> tuple[int, float]:
        """The wait (steps from the previous start, or from the reset) and the force (N)
        of push m (numbers 3m, 3m + 1, 3m + 2 of the record's seed)."""
        lo, hi = self.record["interval"]
        wait = math.floor((lo + (hi - lo) * u01(self.seed, 3 * m)) / self.st + 0.5)
        lo, hi = self.record["impulse"]
        impulse = lo + (hi - lo) * u01(self.seed, 3 * m + 1)
        sign = 1.0
        if self.direction == "backward" or (self.direction == "both"
                                            and u01(self.seed, 3 * m + 2) < 0.5):
            sign = -1.0
        return max(wait, self.steps), sign * impulse / (self.steps * self.st)

    def next(self) -> None:
        """Move on to the next push."""
        self._m += 1
        wait, self.force = self.push(self._m)
        self.begin = (self.begin if self._m else 0) + wait
        self.end = self.begin + self.steps

    def at(self, k: int) -> float:
        """The force (N) during step ``k`` (0: the first step after the reset); steps are
        asked in order."""
        while k >= self.end:
            self.next()
        return self.force if k >= self.begin else 0.0


# -- drawing: one call of the env's generator per reset -------------------------------------
def world_draws(terrain_spec, randomize_spec, push_spec) -> int:
    """How many uniform numbers the world of an episode takes from the env's generator (in
    one call): 1 for the terrain's seed; :data:`_NDRAW` for the randomization and 1 for its
    noise seed with ``obs_noise``; 1 for the pushes' seed."""
    k = 0 if terrain_spec is None else 1
    if randomize_spec is not None:
        k += _NDRAW + (randomize_spec.obs_noise is not None)
    return k + (push_spec is not None)


def _seeds(u: np.ndarray) -> np.ndarray:
    """Seeds (int64) of uniform numbers in [0, 1): their 53 bits as whole numbers
    (:func:`biped_env.envs.terrain.seed_of`)."""
    return (u * 9007199254740992.0).astype(np.int64)


def world_columns(U: np.ndarray, terrain_specs: list, randomize_spec, push_spec
                  ) -> dict[str, dict[str, Any]]:
    """The worlds of M episodes from their uniform numbers ``U`` (M, :func:`world_draws`)
    as columns: ``{record key: {field: column}}``, a column an (M,) int64 or float64 array,
    an (M, k) float64 array, or a list of M strings. One computation for the single env
    (M = 1) and for the envs of the vector env that reset together, so that both draw
    alike; :func:`record_of` takes one episode's records out of them."""
    m = U.shape[0]
    cols: dict[str, dict[str, Any]] = {}
    j = 0
    if terrain_specs[0] is not None:
        t: dict[str, Any] = {"family": [s.family for s in terrain_specs],
                             "difficulty": np.array([s.difficulty for s in terrain_specs]),
                             "length": np.array([s.length for s in terrain_specs]),
                             "seed": _seeds(U[:, 0])}
        for key in terrain_specs[0].explicit:
            if key == "flight":
                t[key] = np.array([s.flight for s in terrain_specs], dtype=np.int64)
            else:
                t[key] = np.array([s.explicit[key] for s in terrain_specs], dtype=np.float64)
        cols["terrain"] = t
        j = 1
    r = randomize_spec
    if r is not None:
        V = U[:, j:j + _NDRAW]
        rc: dict[str, Any] = {}
        if r.mass is not None:
            rc["mass"] = r.mass[0] + (r.mass[1] - r.mass[0]) * V[:, 0:3]
        if r.friction is not None:
            rc["friction"] = r.friction[0] + (r.friction[1] - r.friction[0]) * V[:, 3]
        if r.ground_stiffness is not None:
            g = r.ground_stiffness
            rc["ground_stiffness"] = g[0] + (g[1] - g[0]) * V[:, 4]
        if r.motor_strength is not None:
            ms = r.motor_strength
            rc["motor_strength"] = ms[0] + (ms[1] - ms[0]) * V[:, 5:9]
        if r.latency is not None:
            lo, hi = r.latency
            rc["latency"] = lo + np.minimum((V[:, 9] * (hi - lo + 1)).astype(np.int64), hi - lo)
        j += _NDRAW
        if r.obs_noise is not None:
            rc["obs_noise"] = np.tile(np.array(r.obs_noise), (m, 1))
            rc["noise_seed"] = _seeds(U[:, j])
            j += 1
        cols["randomization"] = rc
    if push_spec is not None:
        p = push_spec
        cols["pushes"] = {"interval": np.tile(p["interval"], (m, 1)),
                          "impulse": np.tile(p["impulse"], (m, 1)),
                          "duration": np.full(m, p["duration"]),
                          "direction": [p["direction"]] * m, "seed": _seeds(U[:, j])}
    return cols


def record_of(cols: Mapping[str, Mapping[str, Any]], j: int) -> dict[str, Any]:
    """Episode ``j``'s records of :func:`world_columns`: Python ints, floats and strings,
    and (k,) arrays."""
    out = {}
    for key, fields in cols.items():
        rec = {}
        for name, col in fields.items():
            if isinstance(col, list):
                rec[name] = col[j]
            elif col.ndim == 2:
                rec[name] = col[j].copy()
            elif col.dtype == np.int64:
                rec[name] = int(col[j])
            else:
                rec[name] = float(col[j])
        out[key] = rec
    return out


def add_columns(infos: dict[str, Any], cols: Mapping[str, Mapping[str, Any]], idx: np.ndarray,
                n: int) -> None:
    """Put the columns of the envs ``idx`` into a vector env's ``infos`` as Gymnasium's
    vector envs add each env's dict records (``VectorEnv._add_info``: int and float fields
    as int64 and float64 arrays, arrays as (N, k) arrays, strings in object arrays, each
    with its ``_field`` mask, and a ``_key`` mask per record)."""
    for key, fields in cols.items():
        block = infos.get(key, {})
        for name, col in fields.items():
            arr = block.get(name)
            if arr is None:
                if isinstance(col, list):
                    arr = np.full(n, fill_value=None, dtype=object)
                elif col.ndim == 2:
                    arr = np.zeros((n, col.shape[1]), dtype=col.dtype)
                else:
                    arr = np.zeros(n, dtype=col.dtype)
            if isinstance(col, list):
                for j, i in enumerate(idx.tolist()):
                    arr[i] = col[j]
            else:
                arr[idx] = col
            mask = block.get(f"_{name}")
            if mask is None:
                mask = np.zeros(n, dtype=np.bool_)
            mask[idx] = True
            block[name], block[f"_{name}"] = arr, mask
        mask = infos.get(f"_{key}")
        if mask is None:
            mask = np.zeros(n, dtype=np.bool_)
        mask[idx] = True
        infos[key], infos[f"_{key}"] = block, mask


def normal_reference(seed: int, counter: int, j: int, ncol: int) -> float:
    """The standard normal number of component ``j`` of the noise of observation
    ``counter`` (:func:`biped_env.envs.worldgen.add_noise`), in plain Python."""
    p = j // 2
    m = (counter * ((ncol + 1) // 2) + p) * 2
    u1, u2 = u01(seed, m), u01(seed, m + 1)
    rad = math.sqrt(-2.0 * math.log(1.0 - u1))
    ang = 2.0 * math.pi * u2
    return rad * math.cos(ang) if j % 2 == 0 else rad * math.sin(ang)


def u01_array(seeds: np.ndarray, counter: int) -> np.ndarray:
    """:func:`biped_env.envs.terrain.u01` of many seeds (uint64) at one counter, with numpy."""
    z = seeds.astype(np.uint64)
    z = z + np.full(z.shape, counter + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def first_pushes(cols: Mapping[str, Any], st: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first push of each episode of push columns (:func:`world_columns`): its start
    and end steps and its force, as :class:`PushSchedule` has them after its construction,
    computed for all at once."""
    seeds = cols["seed"]
    steps = np.floor(cols["duration"] / st + 0.5).astype(np.int64)
    lo, hi = cols["interval"][:, 0], cols["interval"][:, 1]
    wait = np.floor((lo + (hi - lo) * u01_array(seeds, 0)) / st + 0.5).astype(np.int64)
    lo, hi = cols["impulse"][:, 0], cols["impulse"][:, 1]
    impulse = lo + (hi - lo) * u01_array(seeds, 1)
    back = np.array([d == "backward" for d in cols["direction"]])
    both = np.array([d == "both" for d in cols["direction"]])
    sign = np.where(back | (both & (u01_array(seeds, 2) < 0.5)), -1.0, 1.0)
    begin = np.maximum(wait, steps)
    return begin, begin + steps, sign * impulse / (steps * st)


def vector_records(info: Mapping[str, Any], key: str, n: int) -> list:
    """The per-env records under ``key`` ("terrain", "randomization", "pushes") of a vector
    env's reset info, as a list of N dicts (None where an env has none): what
    ``reset(options={key: [...]})`` of the vector env takes back."""
    block = info.get(key)
    if block is None:
        return [None] * n
    mask = info[f"_{key}"]

    def one(b, i):
        out = {}
        for k, v in b.items():
            if k.startswith("_"):
                continue
            if not b[f"_{k}"][i]:
                continue
            out[k] = one(v, i) if isinstance(v, dict) else (v[i].item() if isinstance(v[i], np.generic) else v[i])
        return out

    return [one(block, i) if mask[i] else None for i in range(n)]


__all__ = ["RandomizeSpec", "parse_randomize", "check_randomization", "world_draws",
           "world_columns", "record_of", "add_columns",
           "randomized_params", "parse_pushes", "check_pushes", "PushSchedule", "steps_of",
           "normal_reference", "vector_records", "PUSH_DEFAULTS", "RANDOMIZE_KEYS"]
