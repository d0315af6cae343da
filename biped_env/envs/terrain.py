"""Terrain families with a difficulty knob, drawn anew for each episode.

A terrain goes through three forms:

1. a **spec**, what the user asks for: ``"rough"``, ``dict(family="slope",
   difficulty=0.5)`` or ``dict(family="slope", degrees=(-4, 4))``; :func:`parse_spec`
   checks it and resolves its ranges (:class:`TerrainSpec`);
2. a **record**, one world drawn from the spec (:func:`draw`: a seed from the env's
   ``np_random``): a plain dict ``{"family", "difficulty", "length", "seed"}`` and the
   ranges the spec gave explicitly (the others follow from the difficulty),
   the ``info["terrain"]`` of a reset, which ``reset(options={"terrain": record})``
   replays (:func:`check_record` checks one given by hand);
3. the **ground**, the ``groundp["ground"]`` (2, N) array the simulator reads, a pure
   function of the record (:func:`build`; compiled in :mod:`biped_env.envs.worldgen`, and
   :func:`build_reference`, the same in plain Python, is what it is tested against).

Geometry. Every terrain lies on a grid of :data:`DX` = 0.1 m from x = :data:`X_START`
(-5 m): level ground up to x = :data:`FLAT_UNTIL` (1 m: the start patch on which the
report's initial state stands, its tips near x = 0), then ``length`` metres of terrain,
then :data:`TAIL` (1 m) of level ground; the table is padded with level points to
:func:`point_count` (the same for every terrain of a length, so that the vector env keeps
its envs' grounds in one stack), and its last, level segment extends beyond. Within the
terrain:

- ``slope``: a constant slope of the drawn ``degrees`` (positive uphill);
- ``rough``: at each grid point a height uniform in +-``amplitude`` (drawn per episode);
- ``steps``: level treads of lengths drawn from ``tread``, each rise drawn from ``height``
  (either sign), a ramp of :data:`RAMP` (1 cm) at a grid point;
- ``stairs``: one ``riser`` and one ``tread`` drawn per episode; flights of ``flight``
  risers up, a landing of :data:`LANDING` (1 m), as many down, and so on;
- ``mixed``: segments of lengths drawn from ``segment``, each of a kind drawn from flat,
  slope, rough, steps and stairs with those kinds' ranges, each starting at the height
  where the one before ended.

Ranges at ``difficulty`` d in [0, 1] (an explicit range ``(lo, hi)`` replaces the knob's; a
number is the range of one value):

| key | families | range at difficulty d |
|---|---|---|
| ``degrees`` | slope, mixed | (-10 d, 10 d) deg |
| ``amplitude`` | rough, mixed | (0, 0.03 d) m |
| ``height`` | steps, mixed | (-0.05 d, 0.05 d) m |
| ``tread`` | steps, mixed | (0.5, 1.0) m |
| ``riser`` | stairs, mixed | (0, 0.05 d) m (negative: down first) |
| ``tread`` (stairs), ``stair_tread`` (mixed) | stairs, mixed | (0.4, 0.8) m |
| ``flight`` | stairs, mixed | 4 risers |
| ``segment`` | mixed | (2, 5) m |

Every spec also takes ``difficulty`` (default 1) and ``length`` (default 40 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.util.checks import finite_number, number_range

#: Grid spacing of every terrain (m).
DX = 0.1
#: First ground point (m).
X_START = -5.0
#: The start patch: level ground up to this x (m); the terrain begins here.
FLAT_UNTIL = 1.0
#: Level ground after the terrain before the table ends (m).
TAIL = 1.0
#: Length of a rise of a step (m), less than DX.
RAMP = 0.01
#: The shortest tread (m): bounds the rises a terrain may have.
MIN_TREAD = 0.3
#: Defaults of a spec: the one place of them.
DEFAULT_DIFFICULTY = 1.0
DEFAULT_LENGTH = 40.0
#: Longest terrain (m).
MAX_LENGTH = 1000.0
#: Bounds on the values of a spec or record (magnitudes): degrees, heights (m), amplitude (m).
MAX_DEGREES = 45.0
MAX_HEIGHT = 0.5
#: Landing between two flights of stairs (m).
LANDING = 1.0

FAMILIES = ("flat", "slope", "rough", "steps", "stairs", "mixed")
#: The families a mixed terrain draws its segments from, in this order.
MIXED_KINDS = ("flat", "slope", "rough", "steps", "stairs")
#: The ranges each family takes (besides difficulty and length), and ``flight``.
FAMILY_KEYS = {
    "flat": (),
    "slope": ("degrees",),
    "rough": ("amplitude",),
    "steps": ("height", "tread"),
    "stairs": ("riser", "tread", "flight"),
    "mixed": ("segment", "degrees", "amplitude", "height", "tread", "riser", "stair_tread",
              "flight"),
}
#: Bounds of each range's values (lo, hi).
_BOUNDS = {"degrees": (-MAX_DEGREES, MAX_DEGREES), "amplitude": (0.0, MAX_HEIGHT),
           "height": (-MAX_HEIGHT, MAX_HEIGHT), "riser": (-MAX_HEIGHT, MAX_HEIGHT),
           "tread": (MIN_TREAD, MAX_LENGTH), "stair_tread": (MIN_TREAD, MAX_LENGTH),
           "segment": (0.5, MAX_LENGTH)}
#: Largest ``flight``.
MAX_FLIGHT = 1000

_START_CELLS = int(round((FLAT_UNTIL - X_START) / DX))
_TAIL_CELLS = int(round(TAIL / DX))
_MIN_TREAD_CELLS = int(round(MIN_TREAD / DX))
_LANDING_CELLS = int(round(LANDING / DX))


def _cells(length: float) -> int:
    return int(math.floor(length / DX + 0.5))


def grid_points(length: float) -> int:
    """Grid points of a terrain of ``length`` m (start patch, terrain and tail)."""
    return _START_CELLS + _cells(length) + _TAIL_CELLS + 1


def max_rises(length: float) -> int:
    """The most rises a terrain of ``length`` m may have (treads of at least MIN_TREAD)."""
    return _cells(length) // _MIN_TREAD_CELLS + 1


def point_count(length: float) -> int:
    """Points of the ground of every terrain of ``length`` m (padded to this)."""
    return grid_points(length) + max_rises(length)


def knob_ranges(difficulty: float) -> dict[str, tuple[float, float]]:
    """The ranges of every key at ``difficulty`` (the table of the module docstring)."""
    d = difficulty
    return {"degrees": (-10.0 * d, 10.0 * d), "amplitude": (0.0, 0.03 * d),
            "height": (-0.05 * d, 0.05 * d), "tread": (0.5, 1.0), "riser": (0.0, 0.05 * d),
            "stair_tread": (0.4, 0.8), "segment": (2.0, 5.0)}


# -- specs -------------------------------------------------------------------------------
@dataclass(frozen=True)
class TerrainSpec:
    """A checked spec: the family, its difficulty, its length (m), the ranges it draws from
    (``ranges[key] = (lo, hi)``, every key of its family), ``flight`` and the keys given
    explicitly (which a new difficulty leaves as they are)."""
    family: str
    difficulty: float
    length: float
    ranges: dict
    flight: int
    explicit: dict

    def with_difficulty(self, difficulty: float) -> TerrainSpec:
        """The same spec at another difficulty (explicit ranges stay)."""
        return parse_spec({"family": self.family, "length": self.length, **self.explicit},
                          difficulty=difficulty)

    @cached_property
    def code(self) -> int:
        """The family's code in the compiled builder."""
        return FAMILIES.index(self.family)

    @cached_property
    def cells(self) -> int:
        """Grid cells of the terrain."""
        return _cells(self.length)

    @cached_property
    def points(self) -> int:
        """Points of its ground (:func:`point_count`)."""
        return point_count(self.length)

    @cached_property
    def prm(self) -> np.ndarray:
        """The parameter vector of the compiled builder (:mod:`biped_env.envs.worldgen`)."""
        from biped_env.envs import worldgen as W
        v = np.zeros(W.NPRM)
        r = {**knob_ranges(0.0), **self.ranges}
        if self.family == "stairs":
            r["stair_tread"] = self.ranges["tread"]
        for key, at in (("degrees", W.P_DEG), ("amplitude", W.P_AMP), ("height", W.P_HEIGHT),
                        ("tread", W.P_TREAD), ("riser", W.P_RISER),
                        ("stair_tread", W.P_STAIR_TREAD), ("segment", W.P_SEGMENT)):
            v[at:at + 2] = r[key]
        v[W.P_FLIGHT] = self.flight
        return v


def _flight(field: str, v: Any) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) \
            or not 1 <= v <= MAX_FLIGHT:
        raise ValueError(f"{field} must be a whole number of risers from 1 to {MAX_FLIGHT}, "
                         f"got {v!r}")
    return int(v)


def _difficulty(field: str, d: Any) -> float:
    if isinstance(d, (bool, np.bool_)):
        raise ValueError(f"{field} must be a number in [0, 1], got {d!r}")
    d = finite_number(field, d)
    if not 0.0 <= d <= 1.0:
        raise ValueError(f"{field} must lie in [0, 1], got {d}")
    return d


def _length(field: str, v: Any) -> float:
    v = finite_number(field, v)
    if not 1.0 <= v <= MAX_LENGTH:
        raise ValueError(f"{field} must lie in [1, {MAX_LENGTH:g}] m, got {v}")
    return v


def parse_spec(spec: Any, difficulty: float | None = None) -> TerrainSpec:
    """Check a terrain spec (a family name or a dict) and resolve its ranges; ``difficulty``
    (when given) replaces the spec's. ``ValueError`` naming the field for an unknown
    family or key, a difficulty outside [0, 1], a range with lo > hi or outside its bounds,
    or a value that is not a finite number."""
    if isinstance(spec, str):
        spec = {"family": spec}
    if not isinstance(spec, Mapping):
        raise ValueError(f"terrain must be a family name, a dict or None, got {type(spec).__name__}")
    spec = dict(spec)
    family = spec.pop("family", None)
    if not isinstance(family, str) or family not in FAMILIES:
        raise ValueError(f"terrain.family: unknown family {family!r}; choose one of {list(FAMILIES)}")
    allowed = set(FAMILY_KEYS[family]) | {"difficulty", "length"}
    unknown = set(spec) - allowed
    if unknown:
        raise ValueError(f"terrain: unknown key(s) {sorted(map(str, unknown))} for family "
                         f"{family!r}; it takes {sorted(allowed)}")
    d = _difficulty("terrain.difficulty",
                    spec.pop("difficulty", DEFAULT_DIFFICULTY) if difficulty is None else difficulty)
    spec.pop("difficulty", None)
    length = _length("terrain.length", spec.pop("length", DEFAULT_LENGTH))
    knob = knob_ranges(d)
    if family == "stairs":
        knob["tread"] = knob["stair_tread"]
    ranges, explicit = {}, {}
    flight = 4
    for key in FAMILY_KEYS[family]:
        if key == "flight":
            if key in spec:
                flight = explicit[key] = _flight("terrain.flight", spec[key])
            continue
        if key in spec:
            ranges[key] = explicit[key] = number_range(f"terrain.{key}", spec[key], *_BOUNDS[key])
        else:
            ranges[key] = knob[key]
    return TerrainSpec(family, d, length, ranges, flight, explicit)


# -- records -------------------------------------------------------------------------------
def record(spec: TerrainSpec, seed: int) -> dict[str, Any]:
    """The record of the terrain of ``spec`` with ``seed``: family, difficulty, length, seed
    and the ranges given explicitly (as (2,) arrays; the others follow from the
    difficulty, :func:`knob_ranges`)."""
    rec: dict[str, Any] = {"family": spec.family, "difficulty": spec.difficulty,
                           "length": spec.length, "seed": seed}
    for key, v in spec.explicit.items():
        rec[key] = v if key == "flight" else np.array(v)
    return rec


def seed_of(u: float) -> int:
    """A terrain (or push, or noise) seed from a uniform number in [0, 1) of the env's
    generator: its 53 bits as a whole number."""
    return int(u * 9007199254740992.0)


def draw(spec: TerrainSpec, rng: np.random.Generator) -> dict[str, Any]:
    """One terrain record drawn from ``spec``: its seed from one uniform number of ``rng``
    (the env's ``np_random``)."""
    return record(spec, seed_of(rng.random()))


def check_record(rec: Any) -> tuple[dict[str, Any], TerrainSpec, int]:
    """Check a terrain record (as :func:`record` makes them, e.g. from ``info["terrain"]``):
    returns it normalized, its spec and its seed; ``ValueError`` naming the field."""
    if not isinstance(rec, Mapping):
        raise ValueError(f"terrain record must be a dict, got {type(rec).__name__}")
    family = rec.get("family")
    if not isinstance(family, str) or family not in FAMILIES:
        raise ValueError(f"terrain record.family: unknown family {family!r}; choose one of "
                         f"{list(FAMILIES)}")
    base = {"family", "difficulty", "length", "seed"}
    missing = base - set(rec)
    unknown = set(rec) - base - set(FAMILY_KEYS[family])
    if unknown or missing:
        raise ValueError(f"terrain record: unknown key(s) {sorted(map(str, unknown))}, missing "
                         f"key(s) {sorted(missing)}")
    seed = rec["seed"]
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= seed < 2**63:
        raise ValueError(f"terrain record.seed must be a whole number in [0, 2**63), got {seed!r}")
    explicit = {k: rec[k] for k in FAMILY_KEYS[family] if k in rec}
    try:
        spec = parse_spec({"family": family, "length": rec["length"], **explicit},
                          difficulty=rec["difficulty"])
    except ValueError as exc:
        raise ValueError(str(exc).replace("terrain.", "terrain record.", 1)) from None
    return record(spec, int(seed)), spec, int(seed)


_BUILD_ARGS = (_START_CELLS, _TAIL_CELLS, _MIN_TREAD_CELLS, _LANDING_CELLS, X_START, DX, RAMP)


def build_tables(tables: np.ndarray, rows: np.ndarray, specs: list, seeds: list) -> None:
    """Build the terrains (``specs[j]``, ``seeds[j]``) into the ground tables
    ``tables[rows[j]]`` ((G, 5, L), L = :func:`point_count` of their length): the compiled
    builder, for many at once."""
    from biped_env.envs import worldgen as W
    for s in specs:
        if s.points != tables.shape[2]:
            raise ValueError(f"terrain.length: a table of {tables.shape[2]} points holds a "
                             f"terrain of {s.length} m, which has {s.points}")
    fam = np.array([s.code for s in specs], dtype=np.int64)
    cells = np.array([s.cells for s in specs], dtype=np.int64)
    prms = np.array([s.prm for s in specs])
    W.build_tables(tables, np.asarray(rows, dtype=np.int64), fam, cells,
                   np.array(seeds, dtype=np.uint64), prms, *_BUILD_ARGS)


def build_table(spec: TerrainSpec, seed: int) -> np.ndarray:
    """The ground table (5, :func:`point_count`) of one terrain (compiled)."""
    t = np.empty((1, 5, point_count(spec.length)))
    build_tables(t, np.zeros(1, dtype=np.int64), [spec], [seed])
    return t[0]


def build(record: Mapping[str, Any]) -> np.ndarray:
    """The ground (2, :func:`point_count`) of a terrain record: a pure function of it."""
    _, spec, seed = check_record(record)
    return build_table(spec, seed)[0:2].copy()


# -- the plain-Python builder the compiled one is tested against ---------------------------
_M64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15


def u01(seed: int, counter: int) -> float:
    """The counter-based uniform number of :func:`biped_env.envs.worldgen.u01`, in Python ints."""
    z = (seed + (counter + 1) * _GOLDEN) & _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    z ^= z >> 31
    return float(z >> 11) * (1.0 / 9007199254740992.0)


def build_reference(record: Mapping[str, Any]) -> np.ndarray:
    """:func:`build` in plain Python, point by point (the slow, obvious version)."""
    _, spec, seed = check_record(record)
    r = {**knob_ranges(0.0), **spec.ranges}
    if spec.family == "stairs":
        r["stair_tread"] = spec.ranges["tread"]
    counter = 0

    def u(key):
        nonlocal counter
        lo, hi = r[key]
        v = lo + (hi - lo) * u01(seed, counter)
        counter += 1
        return v

    def cells_of(v):
        return int(math.floor(v / DX + 0.5))

    xs, ys = [], []
    for i in range(_START_CELLS + 1):
        xs.append(X_START + DX * i)
        ys.append(0.0)
    level = 0.0
    k = _START_CELLS
    left = _cells(spec.length)
    while left > 0:
        if spec.family == "mixed":
            n = max(1, min(left, cells_of(u("segment"))))
            kind = MIXED_KINDS[min(int(u01(seed, counter) * 5.0), 4)]
            counter += 1
        else:
            n, kind = left, spec.family
        if kind == "flat":
            for j in range(1, n + 1):
                xs.append(X_START + DX * (k + j))
                ys.append(level)
        elif kind == "slope":
            t = math.tan(math.radians(u("degrees")))
            for j in range(1, n + 1):
                xs.append(X_START + DX * (k + j))
                ys.append(level + t * (j * DX))
            level = level + t * (n * DX)
        elif kind == "rough":
            a = u("amplitude")
            for j in range(1, n):
                xs.append(X_START + DX * (k + j))
                ys.append(level + a * (2.0 * u01(seed, counter) - 1.0))
                counter += 1
            xs.append(X_START + DX * (k + n))
            ys.append(level)
        else:
            stairs = kind == "stairs"
            if stairs:
                riser = u("riser")
                tread = max(cells_of(u("stair_tread")), _MIN_TREAD_CELLS)
                land = max(_LANDING_CELLS, tread)
            else:
                tread = max(cells_of(u("tread")), _MIN_TREAD_CELLS)
            nxt, count, sign = k + tread, 0, 1.0
            for j in range(1, n + 1):
                i = k + j
                xi = X_START + DX * i
                xs.append(xi)
                ys.append(level)
                if i == nxt and j <= n - 1:
                    if stairs:
                        level = level + sign * riser
                        count += 1
                        if count == spec.flight:
                            count, sign, nxt = 0, -sign, i + land
                        else:
                            nxt = i + tread
                    else:
                        level = level + u("height")
                        nxt = i + max(cells_of(u("tread")), _MIN_TREAD_CELLS)
                    xs.append(xi + RAMP)
                    ys.append(level)
        left -= n
        k += n
    for i in range(k + 1, k + _TAIL_CELLS + 1):
        xs.append(X_START + DX * i)
        ys.append(level)
    while len(xs) < point_count(spec.length):
        xs.append(xs[-1] + DX)
        ys.append(level)
    return np.array([xs, ys], dtype=np.float64)


__all__ = ["FAMILIES", "TerrainSpec", "parse_spec", "draw", "record", "check_record", "build",
           "build_reference", "build_table", "build_tables", "point_count", "knob_ranges",
           "DX", "X_START", "FLAT_UNTIL"]
