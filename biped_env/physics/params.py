"""Model parameters with the report's names (Table 3.1), their defaults and their checks.

The defaults are read from ``bipedparams.toml`` beside this file, the counterpart of the
report's bipedparams.m, and nowhere else. Parameters are kept apart from the state: a
:class:`BipedParams` is frozen and holds numpy arrays marked read-only.

The work of one env step is bounded, so that no parameter set makes a step run for long
inside compiled code (where Ctrl-C cannot stop it):

- ``st / sim_dt``, the substeps of one step, is at most :data:`MAX_SUBSTEPS` (100,000), and
  ``sim_dt`` at least :data:`MIN_SIM_DT` (1e-9 s);
- the ground has at most :data:`MAX_GROUND_POINTS` (1,000,000) points, its x and y within
  +-:data:`MAX_GROUND_COORD` (1e6 m) (the ground builders check the same before they build).

Every check raises ``ValueError`` naming the field and the bound, also where a value would
overflow (a float too large, a ratio that is not finite).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.physics import grounds
from biped_env.util.checks import finite_array, finite_number, known_fields
from biped_env.util.tomlfile import read_toml

DEFAULTS_FILE = Path(__file__).with_name("bipedparams.toml")

#: Most substeps one step may take (``st / sim_dt``).
MAX_SUBSTEPS = 100_000
#: Smallest integrator substep (s).
MIN_SIM_DT = 1e-9
#: Most points a ground may have (the same as :data:`biped_env.physics.grounds.MAX_POINTS`).
MAX_GROUND_POINTS = grounds.MAX_POINTS
#: Largest magnitude of a ground point's x or y (m).
MAX_GROUND_COORD = grounds.MAX_COORD
#: Largest parameter file read (bytes).
MAX_PARAMS_FILE_BYTES = 64 * 2**20


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Robot:
    """Link lengths ``l`` = [l0, l1, l2] (m), centre-of-mass distances ``r`` = [r0, r1, r2] (m)
    (r0 and r1 from the hip, r2 from the knee) and masses ``m`` = [m0, m1, m2] (kg) of the
    torso, thighs and shanks."""
    l: np.ndarray
    r: np.ndarray
    m: np.ndarray

    @property
    def total_mass(self) -> float:
        return float(self.m[0] + 2 * self.m[1] + 2 * self.m[2])


@dataclass(frozen=True)
class InitState:
    """``coordinates`` q (7,), ``speeds`` qd (7,) and ``gcstate`` (4,) =
    [x0'L, slidingL, x0'R, slidingR]; see :mod:`biped_env.physics.contact` for the anchors."""
    coordinates: np.ndarray
    speeds: np.ndarray
    gcstate: np.ndarray


@dataclass(frozen=True)
class Knees:
    """Knee limiter: stiffness ``kk`` (N m/rad), damping ``bk`` (N m s/rad), range [min, max] (rad)."""
    kk: float
    bk: float
    min: float
    max: float


@dataclass(frozen=True)
class GroundParams:
    """Ground points ``ground`` (2, N), normal and tangential spring-dampers (ky, by, kx, bx)
    and friction coefficients (mus static, muk kinetic)."""
    ground: np.ndarray
    ky: float
    by: float
    kx: float
    bx: float
    mus: float
    muk: float


@dataclass(frozen=True)
class BipedParams:
    """Everything the simulator needs besides the state and the moments."""
    robot: Robot
    initstate: InitState
    knees: Knees
    groundp: GroundParams
    g: float
    st: float
    sim_dt: float
    substeps: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "substeps", int(round(self.st / self.sim_dt)))

    def constants(self) -> np.ndarray:
        """The generated code's constant vector p = [l0, l1, l2, r0, r1, r2, m0, m1, m2, g]."""
        r = self.robot
        return np.concatenate([r.l, r.r, r.m, [self.g]]).astype(np.float64)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a parameter file; raise ``ValueError`` with the file name if it is not valid TOML."""
    return read_toml(path, MAX_PARAMS_FILE_BYTES, "parameter file")


_SECTIONS = ("robot", "initstate", "knees", "groundp")
_SCALARS = ("g", "st", "sim_dt")


def defaults_dict() -> dict[str, Any]:
    """The defaults as plain dicts (a fresh copy each call)."""
    return load_toml(DEFAULTS_FILE)


def _vector(name: str, value: Any, n: int) -> np.ndarray:
    return finite_array(name, value, (n,))


def _scalar(name: str, value: Any) -> float:
    return finite_number(name, value)


def _nonneg(name: str, value: Any) -> float:
    v = _scalar(name, value)
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def _merge(section: str, base: Mapping[str, Any], override: Mapping[str, Any] | None) -> dict:
    out = dict(base)
    if override is None:
        return out
    out.update(known_fields(section, override, sorted(base), noun="field", kind="a dict of fields"))
    return out


def ground_array(value: Any) -> np.ndarray:
    """Check a ground given as a (2, N) array, or build it from a builder table.

    2 to :data:`MAX_GROUND_POINTS` points, finite, x strictly ascending, every x and y
    within +-:data:`MAX_GROUND_COORD` m; ``ValueError`` otherwise."""
    if isinstance(value, Mapping):
        value = grounds.build(value)
    try:
        raw = np.asarray(value)
        a = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError, OverflowError):
        raw = None
    if raw is None or raw.dtype.kind not in ("i", "u", "f"):  # numbers only: no bools or None
        raise ValueError("groundp.ground must be a (2, N) array of finite numbers")
    if a.ndim != 2 or a.shape[0] != 2:
        raise ValueError(f"groundp.ground must have shape (2, N), got shape {a.shape}")
    if a.shape[1] < 2:
        raise ValueError(f"groundp.ground needs at least 2 points, got {a.shape[1]}")
    if a.shape[1] > MAX_GROUND_POINTS:
        raise ValueError(f"groundp.ground has {a.shape[1]} points; at most {MAX_GROUND_POINTS} "
                         f"are allowed (bound on the work of a step)")
    if not np.all(np.isfinite(a)):
        raise ValueError("groundp.ground must be finite (no NaN or inf)")
    big = float(np.max(np.abs(a)))
    if big > MAX_GROUND_COORD:
        raise ValueError(f"groundp.ground: every x and y must lie within +-{MAX_GROUND_COORD:g} m, "
                         f"got a value of magnitude {big:g}")
    bad = np.nonzero(np.diff(a[0]) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"groundp.ground x must be strictly ascending; x[{i}] = {a[0, i]} "
                         f"is followed by x[{i + 1}] = {a[0, i + 1]}")
    return a


def make_params(robot: Mapping | None = None, initstate: Mapping | None = None,
                knees: Mapping | None = None, groundp: Mapping | None = None,
                g: float | None = None, st: float | None = None, sim_dt: float | None = None,
                base: Mapping[str, Any] | None = None) -> BipedParams:
    """Defaults (or ``base``, a dict laid out as bipedparams.toml) overridden field by field.

    A partial dict overrides only the fields it names. Raises ``ValueError`` naming the field
    and what is wrong, including the bounds of the module docstring: ``st / sim_dt`` a whole
    number from 1 to :data:`MAX_SUBSTEPS`, ``sim_dt >= MIN_SIM_DT``, and the ground's
    (:func:`ground_array`).
    """
    d = defaults_dict()
    if base is not None:
        if not isinstance(base, Mapping):
            raise ValueError(f"parameter file: must be a table of sections, got {type(base).__name__}")
        unknown = set(base) - set(_SECTIONS) - set(_SCALARS)
        if unknown:
            raise ValueError(f"parameter file: unknown entries {sorted(unknown)}")
        for s in _SECTIONS:
            d[s] = _merge(s, d[s], base.get(s))
        for s in _SCALARS:
            if s in base:
                d[s] = base[s]
    rb = _merge("robot", d["robot"], robot)
    ini = _merge("initstate", d["initstate"], initstate)
    kn = _merge("knees", d["knees"], knees)
    gp = _merge("groundp", d["groundp"], groundp)

    l = _vector("robot.l", rb["l"], 3)
    r = _vector("robot.r", rb["r"], 3)
    m = _vector("robot.m", rb["m"], 3)
    for name, a in (("robot.l", l), ("robot.m", m)):
        for i, v in enumerate(a):
            if v <= 0:
                raise ValueError(f"{name}[{i}] must be positive, got {v}")
    for i in range(3):
        if not 0 < r[i] <= l[i]:
            raise ValueError(f"robot.r[{i}] must lie in (0, l[{i}]] = (0, {l[i]}], got {r[i]}")

    coords = _vector("initstate.coordinates", ini["coordinates"], 7)
    speeds = _vector("initstate.speeds", ini["speeds"], 7)
    gcs = _vector("initstate.gcstate", ini["gcstate"], 4)
    for i in (1, 3):
        if gcs[i] not in (0.0, 1.0):
            raise ValueError(f"initstate.gcstate[{i}] (a sliding flag) must be 0 or 1, got {gcs[i]}")

    kk = _nonneg("knees.kk", kn["kk"])
    bk = _nonneg("knees.bk", kn["bk"])
    kmin = _scalar("knees.min", kn["min"])
    kmax = _scalar("knees.max", kn["max"])
    if not kmin < kmax:
        raise ValueError(f"knees.min ({kmin}) must be less than knees.max ({kmax})")

    ground = ground_array(gp["ground"])
    gvals = {k: _nonneg(f"groundp.{k}", gp[k]) for k in ("ky", "by", "kx", "bx", "mus", "muk")}
    if gvals["mus"] < gvals["muk"]:
        raise ValueError(f"groundp.mus ({gvals['mus']}) must be >= groundp.muk ({gvals['muk']})")

    gval = _scalar("g", g if g is not None else d["g"])
    stv = _scalar("st", st if st is not None else d["st"])
    dt = _scalar("sim_dt", sim_dt if sim_dt is not None else d["sim_dt"])
    if stv <= 0:
        raise ValueError(f"st must be positive, got {stv}")
    if dt <= 0:
        raise ValueError(f"sim_dt must be positive, got {dt}")
    if dt < MIN_SIM_DT:
        raise ValueError(f"sim_dt must be at least {MIN_SIM_DT:g} s, got {dt}")
    ratio = stv / dt
    if not ratio <= MAX_SUBSTEPS + 0.5:
        raise ValueError(f"st / sim_dt (the substeps of one step) must be at most {MAX_SUBSTEPS}, "
                         f"got st = {stv}, sim_dt = {dt} ({ratio:.6g} substeps)")
    n = round(ratio)
    if n < 1 or abs(n * dt - stv) > 1e-9 * stv:
        raise ValueError(f"st ({stv}) must be a whole multiple of sim_dt ({dt})")

    return BipedParams(
        robot=Robot(_frozen(l), _frozen(r), _frozen(m)),
        initstate=InitState(_frozen(coords), _frozen(speeds), _frozen(gcs)),
        knees=Knees(kk, bk, kmin, kmax),
        groundp=GroundParams(_frozen(ground), **gvals),
        g=gval, st=stv, sim_dt=dt)


def to_dict(params: BipedParams) -> dict[str, Any]:
    """Plain-dict view (lists and floats) in the layout of bipedparams.toml."""
    def conv(obj):
        return {f.name: (getattr(obj, f.name).tolist() if isinstance(getattr(obj, f.name), np.ndarray)
                         else getattr(obj, f.name)) for f in fields(obj)}
    return {"robot": conv(params.robot), "initstate": conv(params.initstate),
            "knees": conv(params.knees), "groundp": conv(params.groundp),
            "g": params.g, "st": params.st, "sim_dt": params.sim_dt}


__all__ = ["Robot", "InitState", "Knees", "GroundParams", "BipedParams", "make_params",
           "load_toml", "defaults_dict", "to_dict", "ground_array", "MAX_SUBSTEPS", "MIN_SIM_DT",
           "MAX_GROUND_POINTS", "MAX_GROUND_COORD"]
