"""The report's simulation data (ch. 4): the record of a run, its files and its replay.

:class:`SimulationData` holds, per sample time ``st``, the *Biped model* block's output and
input as the report's ``data`` structure does; :meth:`SimulationData.save` writes it as
``.npz`` (numpy) or ``.mat`` (Matlab, the report's field names) and :func:`load` reads either.
:func:`open_loop` (and :meth:`SimulationData.replay`) applies recorded controls again.
:func:`simulate`, which runs a policy and records it, lives in :mod:`biped_env.tool.rollout`
with the loop every tool runs (it is importable from here too).

Alignment of the rows (T samples, k = 0 .. T-1):

- ``t[k] = t[0] + k st``; row 0 is the initial state (``t[0]`` is 0, or the time of the
  state a run was resumed from);
- ``state[k] = [q, qd, s_L, s_R]`` at ``t[k]``, the block output (3.1);
- ``controls[k]`` = the moments [ML1, MR1, ML2, MR2] (N m) the controller gave at ``t[k]``
  from ``state[k]``, held over ``[t[k], t[k] + st)`` (zero-order hold): the block input at
  that sample. So ``state[k + 1]`` follows from ``state[k]``, ``gcstate[k]`` and
  ``controls[k]``; the last row's control was computed but never applied;
- ``gcstate[k]`` and ``tip_forces[k]`` (FLx, FLy, FRx, FRy, N) at ``t[k]``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping

import numpy as np

from biped_env.util.atomic import atomic_write
from biped_env.util.checks import finite_array, finite_number
from biped_env.util.npz import check_mat, read_npz
from biped_env.physics.params import BipedParams, load_toml, make_params
from biped_env.physics.simulator import SimState, Simulator, is_diverged

#: Version of the file layout written by :meth:`SimulationData.save`.
FORMAT_VERSION = 1

_ROBOT = ("l", "r", "m")
_GROUND_SCALARS = ("ky", "by", "kx", "bx", "mus", "muk")
_KNEES = ("kk", "bk", "min", "max")
_PARAM_KWARGS = ("robot", "knees", "groundp", "g", "st", "sim_dt", "params_file")


def _as_float(name: str, value: Any) -> float:
    """One number (a scalar, or an array of one value as the data files store it), finite."""
    a = np.asarray(value)
    if a.size != 1 or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be one number, got {value!r}")
    return finite_number(name, a.reshape(-1)[0])


@dataclass(frozen=True, eq=False)
class SimulationData:
    """A simulated run, the report's ``data`` structure (ch. 4) with the contact memory.

    Fields (T samples; see the module docstring for how the rows align):

    - ``state`` (T, 16): [q (7), qd (7), s_L, s_R] per sample (m, rad, m/s, rad/s, 0/1);
    - ``controls`` (T, 4): moments [ML1, MR1, ML2, MR2] (N m) given at each sample;
    - ``gcstate`` (T, 4): [x0'L, slidingL, x0'R, slidingR] per sample (world x in m; flags);
    - ``t`` (T,): sample times (s);
    - ``st``: sample time (s);
    - ``robot``: dict(l, r, m), each (3,) (m, m, kg), Table 3.1;
    - ``groundp``: dict(ground (2, N) (m), ky, by, kx, bx, mus, muk), Table 3.1;
    - ``knees``: dict(kk, bk, min, max); ``g`` (m/s^2); ``sim_dt`` (s): the rest of the
      parameters, so that a run can be repeated or resumed exactly;
    - ``tip_forces`` (T, 4): ground forces [FLx, FLy, FRx, FRy] on the tips (N);
    - ``meta``: JSON-able facts about the run (controller, max_torque, terminated, ...).

    The constructor checks every shape and value and raises ``ValueError`` naming what is
    wrong: ``state``, ``controls`` and ``t`` finite; ``gcstate`` and ``tip_forces`` finite
    or NaN (unknown, as in data imported without them), never infinite; the sliding flags
    ``gcstate[:, 1]`` and ``gcstate[:, 3]`` 0 or 1 where known.
    """

    state: np.ndarray
    controls: np.ndarray
    gcstate: np.ndarray
    t: np.ndarray
    st: float
    robot: dict
    groundp: dict
    knees: dict
    g: float
    sim_dt: float
    tip_forces: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        state = finite_array("state", self.state, (-1, 16), finite=False)
        T = state.shape[0]
        if T < 1:
            raise ValueError("state must have at least one row")
        set_("state", state)
        for name, cols in (("controls", 4), ("gcstate", 4), ("tip_forces", 4)):
            a = finite_array(name, getattr(self, name), (-1, cols), finite=False)
            if a.shape[0] != T:
                raise ValueError(f"{name} has {a.shape[0]} rows but state has {T}: every field "
                                 f"needs one row per sample")
            set_(name, a)
        t = finite_array("t", self.t, (-1,), finite=False)
        if t.shape[0] != T:
            raise ValueError(f"t has {t.shape[0]} values but state has {T} rows")
        set_("t", t)
        for name in ("state", "controls", "t"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be finite (no NaN or inf)")
        for name in ("gcstate", "tip_forces"):
            if np.any(np.isinf(getattr(self, name))):
                raise ValueError(f"{name} must be finite, or NaN where unknown (no inf)")
        flags = self.gcstate[:, [1, 3]]
        bad = ~(np.isnan(flags) | (flags == 0.0) | (flags == 1.0))
        if bad.any():
            k, j = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(f"gcstate[{k}, {2 * j + 1}] (a sliding flag) must be 0 or 1, "
                             f"got {flags[k, j]}")
        set_("st", _as_float("st", self.st))
        set_("g", _as_float("g", self.g))
        set_("sim_dt", _as_float("sim_dt", self.sim_dt))
        if self.st <= 0:
            raise ValueError(f"st must be positive, got {self.st}")
        if T > 1 and not np.allclose(np.diff(t), self.st, rtol=1e-6, atol=1e-9 * self.st):
            k = int(np.argmax(np.abs(np.diff(t) - self.st)))
            raise ValueError(f"t must advance by st = {self.st} per row; t[{k + 1}] - t[{k}] = "
                             f"{t[k + 1] - t[k]}")
        if not isinstance(self.robot, Mapping) or set(self.robot) != set(_ROBOT):
            raise ValueError(f"robot must be a dict with fields {list(_ROBOT)}")
        set_("robot", {k: finite_array(f"robot.{k}", np.ravel(self.robot[k]), (3,), finite=False) for k in _ROBOT})
        want = {"ground", *_GROUND_SCALARS}
        if not isinstance(self.groundp, Mapping) or set(self.groundp) != want:
            raise ValueError(f"groundp must be a dict with fields {sorted(want)}")
        gp = {"ground": finite_array("groundp.ground", self.groundp["ground"], (2, -1), finite=False)}
        gp.update({k: _as_float(f"groundp.{k}", self.groundp[k]) for k in _GROUND_SCALARS})
        set_("groundp", gp)
        if not isinstance(self.knees, Mapping) or set(self.knees) != set(_KNEES):
            raise ValueError(f"knees must be a dict with fields {list(_KNEES)}")
        set_("knees", {k: _as_float(f"knees.{k}", self.knees[k]) for k in _KNEES})
        if not isinstance(self.meta, Mapping):
            raise ValueError("meta must be a dict")
        set_("meta", dict(self.meta))

    @classmethod
    def of_run(cls, params: BipedParams, *, state: Any, controls: Any, gcstate: Any, t: Any,
               tip_forces: Any, meta: Mapping[str, Any]) -> SimulationData:
        """The record of a run with the model ``params`` (its robot, ground, knees, g, st,
        sim_dt) and the rows given (lists of rows or arrays)."""
        return cls(state=np.array(state), controls=np.array(controls), gcstate=np.array(gcstate),
                   t=np.asarray(t, dtype=np.float64), st=params.st,
                   robot={k: getattr(params.robot, k) for k in _ROBOT},
                   groundp={"ground": params.groundp.ground,
                            **{k: getattr(params.groundp, k) for k in _GROUND_SCALARS}},
                   knees={k: getattr(params.knees, k) for k in _KNEES}, g=params.g,
                   sim_dt=params.sim_dt, tip_forces=np.array(tip_forces), meta=dict(meta))

    # -- views ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.state.shape[0]

    @property
    def coordinates(self) -> np.ndarray:
        """q per sample, (T, 7) (m, rad)."""
        return self.state[:, :7]

    @property
    def speeds(self) -> np.ndarray:
        """qd per sample, (T, 7) (m/s, rad/s)."""
        return self.state[:, 7:14]

    @property
    def touch(self) -> np.ndarray:
        """Touch sensors [s_L, s_R] per sample, (T, 2)."""
        return self.state[:, 14:16]

    @property
    def duration(self) -> float:
        """t[-1] - t[0] (s)."""
        return float(self.t[-1] - self.t[0])

    def env_kwargs(self) -> dict[str, Any]:
        """The env kwargs that reproduce this run's model (robot, knees, groundp, g, st, sim_dt)."""
        return {"robot": {k: v.copy() for k, v in self.robot.items()},
                "knees": dict(self.knees),
                "groundp": {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.groundp.items()},
                "g": self.g, "st": self.st, "sim_dt": self.sim_dt}

    def params(self) -> BipedParams:
        """The run's parameters, checked (initstate = the first row)."""
        init = self.state_at(float(self.t[0]), check_resumable=False)
        init.pop("t")
        return make_params(initstate=init, **self.env_kwargs())

    def index_at(self, t: float) -> int:
        """Row of the sample nearest ``t`` (s); ``ValueError`` outside [t[0], t[-1]]."""
        t = _as_float("t", t)
        half = 0.5 * self.st
        if not self.t[0] - half <= t <= self.t[-1] + half:
            raise ValueError(f"t = {t} s is outside the data's time range "
                             f"[{self.t[0]:g}, {self.t[-1]:g}] s")
        return int(np.clip(round((t - self.t[0]) / self.st), 0, len(self) - 1))

    def state_at(self, t: float, check_resumable: bool = True) -> dict[str, Any]:
        """The report's Save state at the sample nearest ``t``: dict(coordinates, speeds, gcstate, t).

        Raises ``ValueError`` when the data has no contact memory (``gcstate`` unknown, as
        in data imported from a file without it): such a state cannot be resumed exactly.
        """
        k = self.index_at(t)
        gc = self.gcstate[k].copy()
        if check_resumable and not np.all(np.isfinite(gc)):
            raise ValueError("this data has no gcstate (contact memory) at that sample, so its state "
                             "cannot be resumed exactly")
        if not check_resumable:
            gc = np.where(np.isfinite(gc), gc, [0.0, 1.0, 0.0, 1.0])
        return {"coordinates": self.state[k, :7].copy(), "speeds": self.state[k, 7:14].copy(),
                "gcstate": gc, "t": float(self.t[k])}

    def as_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (arrays not copied)."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    # -- replay -------------------------------------------------------------------------
    def replay(self, start: float, stop: float, initstate: Mapping[str, Any] | None = None,
               backend: str | None = None) -> SimulationData:
        """Re-simulate from ``start`` to ``stop`` (s) with this run's recorded controls, open loop.

        Starts from ``initstate`` (e.g. a state file read back) or else from this data's state
        at ``start``, and applies ``controls`` of the rows from ``start`` to before ``stop``.
        The result's rows match this data's rows from ``start`` to ``stop``: the resume check.
        ``backend``: the simulator backend; default the one the run used (``meta["backend"]``).
        """
        world = self.meta.get("world") or {}
        rc = world.get("randomization") or {}
        open_loop_worlds = set()
        if "motor_strength" in rc and np.any(np.asarray(rc["motor_strength"]) != 1.0):
            open_loop_worlds.add("motor_strength")
        if rc.get("latency", 0):
            open_loop_worlds.add("latency")
        if "pushes" in world:
            open_loop_worlds.add("pushes")
        if open_loop_worlds:
            raise ValueError(f"replay: this run's world has {sorted(open_loop_worlds)}, which act "
                             f"between the recorded controls and the robot, so an open-loop "
                             f"replay of the controls would not match; re-simulate it with "
                             f"simulate(policy, seconds, seed=..., world=meta['world'])")
        if backend is None:
            backend = str(self.meta.get("backend", "reference"))
        i, j = self.index_at(start), self.index_at(stop)
        if j <= i:
            raise ValueError(f"stop ({stop} s) must come after start ({start} s) by at least st")
        init = dict(initstate) if initstate is not None else self.state_at(self.t[i])
        return open_loop(self.controls[i:j], initstate=init, backend=backend, **self.env_kwargs())

    # -- files ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path``: ``.npz`` (numpy) or ``.mat`` (Matlab, variable ``data`` with the
        report's field names). Atomic: a temporary file in the same folder is renamed over
        ``path`` once complete, so a failed write never leaves half a file or loses an
        existing one. Returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            arrays = _to_npz_arrays(self)
            atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
        elif suffix == ".mat":
            import scipy.io
            struct = _to_mat_struct(self)
            atomic_write(path, lambda f: scipy.io.savemat(f, {"data": struct}, do_compression=True,
                                                          oned_as="row"))
        else:
            raise ValueError(f"{path}: unknown data file type {path.suffix!r}; use .npz or .mat")
        return path


# -- file layouts ---------------------------------------------------------------------------
def _meta_json(meta: Mapping[str, Any]) -> str:
    def plain(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not JSON-serializable")
    try:
        return json.dumps(dict(meta), default=plain)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"meta must hold JSON-serializable values: {exc}") from None


def _to_npz_arrays(d: SimulationData) -> dict[str, np.ndarray]:
    out = {"format_version": np.array(FORMAT_VERSION),
           "state": d.state, "controls": d.controls, "gcstate": d.gcstate, "t": d.t,
           "tip_forces": d.tip_forces, "st": np.array(d.st), "g": np.array(d.g),
           "sim_dt": np.array(d.sim_dt), "meta": np.array(_meta_json(d.meta))}
    for k in _ROBOT:
        out[f"robot.{k}"] = d.robot[k]
    out["groundp.ground"] = d.groundp["ground"]
    for k in _GROUND_SCALARS:
        out[f"groundp.{k}"] = np.array(d.groundp[k])
    for k in _KNEES:
        out[f"knees.{k}"] = np.array(d.knees[k])
    return out


def _to_mat_struct(d: SimulationData) -> dict[str, Any]:
    return {"state": d.state, "controls": d.controls, "st": d.st,
            "robot": {k: d.robot[k] for k in _ROBOT},
            "groundp": dict(d.groundp),
            "gcstate": d.gcstate, "t": d.t.reshape(-1, 1), "tip_forces": d.tip_forces,
            "knees": dict(d.knees), "g": d.g, "sim_dt": d.sim_dt,
            "meta": _meta_json(d.meta), "format_version": float(FORMAT_VERSION)}


def _bad(path: Path, what: str) -> ValueError:
    return ValueError(f"{path}: {what}")


def _from_fields(path: Path, get: Callable[[str], Any], has: Callable[[str], bool],
                 kind: str) -> SimulationData:
    """Build from a file's fields: state, controls, st, robot, groundp required (the report's
    data); t, gcstate, tip_forces, knees, g, sim_dt, meta optional."""
    missing = [k for k in ("state", "controls", "st", "robot.l", "robot.r", "robot.m", "groundp.ground",
                           *[f"groundp.{k}" for k in _GROUND_SCALARS]) if not has(k)]
    if missing:
        raise _bad(path, f"not a simulation data {kind} file: missing field(s) {', '.join(missing)}")
    try:
        state = np.asarray(get("state"), dtype=np.float64)
        T = state.shape[0] if state.ndim == 2 else (1 if state.shape == (16,) else -1)
        if T < 0:
            raise ValueError(f"state must have shape (T x 16), got {state.shape}")
        state = state.reshape(T, 16) if state.size == 16 * T else state

        def rows(name: str, cols: int) -> np.ndarray:
            a = np.asarray(get(name), dtype=np.float64)
            if a.shape == (T, cols) or (T == 1 and a.shape == (cols,)):
                return a.reshape(T, cols)
            raise ValueError(f"{name} must have shape ({T} x {cols}) to match state, got {a.shape}")

        controls = rows("controls", 4)
        st = _as_float("st", get("st"))
        if has("t"):
            t = np.asarray(get("t"), dtype=np.float64).reshape(-1)
        else:
            t = np.arange(T) * st
        gcstate = rows("gcstate", 4) if has("gcstate") else np.full((T, 4), np.nan)
        robot = {k: np.asarray(get(f"robot.{k}"), dtype=np.float64).reshape(-1) for k in _ROBOT}
        groundp = {"ground": np.asarray(get("groundp.ground"), dtype=np.float64)}
        groundp.update({k: get(f"groundp.{k}") for k in _GROUND_SCALARS})
        defaults = make_params()
        knees = {k: (get(f"knees.{k}") if has(f"knees.{k}") else getattr(defaults.knees, k)) for k in _KNEES}
        g = get("g") if has("g") else defaults.g
        sim_dt = get("sim_dt") if has("sim_dt") else defaults.sim_dt
        meta: dict = {}
        if has("meta"):
            text = get("meta")
            text = str(text.item() if isinstance(text, np.ndarray) and text.size == 1 else text)
            try:
                meta = json.loads(text) if text else {}
            except json.JSONDecodeError as exc:
                raise ValueError(f"meta is not valid JSON: {exc}") from None
            if not isinstance(meta, dict):
                raise ValueError("meta must hold a JSON object")
        if has("tip_forces"):
            tip_forces = rows("tip_forces", 4)
        else:
            tip_forces = np.full((T, 4), np.nan)
        data = SimulationData(state=state, controls=controls, gcstate=gcstate, t=t, st=st,
                              robot=robot, groundp=groundp, knees=knees, g=g, sim_dt=sim_dt,
                              tip_forces=tip_forces, meta=meta)
        params = data.params()  # checks every parameter, naming the field
    except ValueError as exc:
        raise _bad(path, f"bad simulation data: {exc}") from None
    if not has("tip_forces") and np.all(np.isfinite(gcstate)):
        object.__setattr__(data, "tip_forces", tip_forces_of(data.state, data.gcstate, params))
    return data


def _check_version(path: Path, value: Any) -> None:
    """``format_version``, when a file has one, must be a whole number this version reads."""
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "iuf" or not np.isfinite(a).all() \
            or float(a.reshape(-1)[0]) != int(a.reshape(-1)[0]):
        raise _bad(path, f"format_version must be a whole number, got {value!r}")
    version = int(a.reshape(-1)[0])
    if version > FORMAT_VERSION:
        raise _bad(path, f"written by a newer version of the tool (format {version}); "
                         f"this one reads format {FORMAT_VERSION}")
    if version < 1:
        raise _bad(path, f"unknown format_version {version}; this version reads format "
                         f"{FORMAT_VERSION}")


def _load_npz(path: Path) -> SimulationData:
    try:
        # every size capped before it is read (biped_env.util.npz), every member CRC-checked
        fields = read_npz(path)
    except ValueError as exc:
        raise _bad(path, f"not a readable .npz file (truncated or corrupted?): {exc}") from None
    if "format_version" in fields:
        _check_version(path, fields["format_version"])
    return _from_fields(path, fields.__getitem__, fields.__contains__, ".npz")


def _load_mat(path: Path) -> SimulationData:
    import scipy.io
    try:
        check_mat(path)  # sizes capped before scipy inflates anything
    except ValueError as exc:
        raise _bad(path, f"not a readable .mat file (truncated or corrupted?): {exc}") from None
    try:
        contents = scipy.io.loadmat(path, simplify_cells=True)
    except NotImplementedError as exc:  # Matlab's -v7.3 files are HDF5
        raise _bad(path, f"cannot read this .mat format ({exc}); save it in Matlab with "
                         f"save(..., '-v7')") from None
    except Exception as exc:  # scipy raises many kinds on damaged files
        raise _bad(path, f"not a readable .mat file (truncated or corrupted?): "
                         f"{type(exc).__name__}: {exc}") from None
    data = contents.get("data")
    if not isinstance(data, dict):
        raise _bad(path, "no struct variable 'data' (the report's simulation data) in this .mat file")
    if "format_version" in data:
        _check_version(path, data["format_version"])

    def lookup(name: str) -> tuple[bool, Any]:
        obj: Any = data
        for part in name.split("."):
            if not isinstance(obj, dict) or part not in obj:
                return False, None
            obj = obj[part]
        return True, obj

    return _from_fields(path, lambda k: lookup(k)[1], lambda k: lookup(k)[0], ".mat")


def load(path: str | os.PathLike) -> SimulationData:
    """Read simulation data from ``.npz`` or ``.mat`` (as :meth:`SimulationData.save` writes;
    a .mat with the report's fields state, controls, st, robot, groundp also loads).

    Raises ``ValueError`` naming the file and what is wrong: unknown type, truncated or
    corrupted, larger than the reader's caps (``.npz``: sizes checked before reading,
    :mod:`biped_env.util.npz`), a ``format_version`` other than a whole number from 1 to
    :data:`FORMAT_VERSION`, a missing field, a field of the wrong shape, a value the
    :class:`SimulationData` constructor rejects, or a bad parameter.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such data file")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return _load_npz(path)
    if suffix == ".mat":
        return _load_mat(path)
    raise ValueError(f"{path}: unknown data file type {path.suffix!r}; use .npz or .mat")


# -- simulation -----------------------------------------------------------------------------
def tip_forces_of(state: np.ndarray, gcstate: np.ndarray, params: BipedParams) -> np.ndarray:
    """Tip forces [FLx, FLy, FRx, FRy] (N) at each row of ``state`` (T, 16) and ``gcstate`` (T, 4)."""
    sim = Simulator(params)
    out = np.empty((len(state), 4))
    for k in range(len(state)):
        out[k] = sim.sensors(SimState(state[k, :7], state[k, 7:14], gcstate[k]))[1]
    return out


def _split_initstate(initstate: Mapping[str, Any] | None) -> tuple[dict | None, float]:
    if initstate is None:
        return None, 0.0
    ini = dict(initstate)
    t0 = ini.pop("t", 0.0)
    return ini, _as_float("initstate.t", t0)


def open_loop(controls: np.ndarray, *, initstate: Mapping[str, Any] | None = None,
              backend: str = "reference", **param_kwargs: Any) -> SimulationData:
    """Apply recorded ``controls`` (N, 4) (N m), one row per ``st``, open loop.

    ``initstate``: dict(coordinates, speeds, gcstate[, t]) (default: the parameters'
    initial state, t = 0). ``param_kwargs``: robot, knees, groundp, g, st, sim_dt,
    params_file, as the env takes them. The moments go to the simulator exactly as given
    (no clipping, no health check); it stops early only if the state diverges.
    Returns N + 1 rows; the last row's control repeats the last given one (the hold goes on).
    """
    unknown = set(param_kwargs) - set(_PARAM_KWARGS)
    if unknown:
        raise ValueError(f"open_loop: unknown argument(s) {sorted(unknown)}; parameters are "
                         f"{', '.join(_PARAM_KWARGS)}")
    c = finite_array("controls", controls, (-1, 4), finite=False)
    if c.shape[0] < 1 or not np.all(np.isfinite(c)):
        raise ValueError("controls must have at least one row and be finite")
    params_file = param_kwargs.pop("params_file", None)
    base = load_toml(params_file) if params_file is not None else None
    ini, t0 = _split_initstate(initstate)
    params = make_params(initstate=ini, base=base, **param_kwargs)
    sim = Simulator(params, backend)
    init = params.initstate
    s = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy(), t0)
    states, gcs, forces, used = [], [], [], []

    def record(s: SimState) -> None:
        touch, f = sim.sensors(s)
        states.append(np.concatenate([s.coordinates, s.speeds, touch]))
        gcs.append(s.gcstate.copy())
        forces.append(f)

    record(s)
    diverged = False
    for m in c:
        new = sim.step(s, m)
        used.append(m)
        if is_diverged(new.coordinates, new.speeds):
            diverged = True
            break
        s = new
        record(s)
    used = used[:len(states)]
    while len(used) < len(states):
        used.append(used[-1])
    return SimulationData.of_run(
        params, state=states, controls=used, gcstate=gcs, t=t0 + params.st * np.arange(len(states)),
        tip_forces=forces, meta={"controller": "open loop (recorded controls)", "diverged": diverged,
                                 "backend": backend})


def __getattr__(name: str) -> Any:
    # simulate lives with the loop (biped_env.tool.rollout), which imports this module
    if name == "simulate":
        from biped_env.tool.rollout import simulate
        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["SimulationData", "open_loop", "load", "tip_forces_of", "FORMAT_VERSION"]
