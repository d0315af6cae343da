"""The biped simulator: parameters, state and the step, apart from any env shell.

:class:`SimState` is the full state the robot needs to resume (the report's Save state with
the contact memory). :class:`Simulator` advances it by one sample time ``st`` with the
moments held, through a backend: ``"reference"`` (plain numpy, :mod:`biped_env.physics.integrator`)
or ``"compiled"`` (the same algorithm compiled with numba, :mod:`biped_env.physics.compiled.kernel`, equal to
the reference to rounding: 1e-12 per step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.physics import stepping
from biped_env.physics import integrator
from biped_env.physics.stepping import DIVERGED_POSITION, DIVERGED_SPEED  # noqa: F401  (one definition)
from biped_env.physics.params import BipedParams


@dataclass(frozen=True)
class SimState:
    """Full simulator state.

    coordinates: q (7,) = [x0, y0, alpha, betaL, betaR, gammaL, gammaR] (m, rad)
    speeds: qd (7,) (m/s, rad/s)
    gcstate: (4,) = [x0'L, slidingL, x0'R, slidingR]: world x of each tip's ground anchor (m)
        and its flag (1 while sliding or airborne)
    t: time (s)
    """
    coordinates: np.ndarray
    speeds: np.ndarray
    gcstate: np.ndarray
    t: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"coordinates": self.coordinates.copy(), "speeds": self.speeds.copy(),
                "gcstate": self.gcstate.copy(), "t": float(self.t)}

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> SimState:
        """The state of a dict(coordinates, speeds, gcstate[, t]), checked.

        Rules (``ValueError`` naming the field): a dict with those keys and no others;
        coordinates (7,), speeds (7,), gcstate (4,) of finite real numbers (no None, bools
        or strings); the sliding flags gcstate[1] and gcstate[3] 0 or 1; ``t`` (default 0)
        a finite number.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"state must be a dict(coordinates, speeds, gcstate[, t]), "
                             f"got {type(d).__name__}")
        missing = {"coordinates", "speeds", "gcstate"} - set(d)
        if missing:
            raise ValueError(f"state is missing field(s) {sorted(missing)}")
        unknown = set(d) - {"coordinates", "speeds", "gcstate", "t"}
        if unknown:
            raise ValueError(f"state has unknown field(s) {sorted(map(str, unknown))}; "
                             f"known: coordinates, speeds, gcstate, t")
        out = {}
        for name, n in (("coordinates", 7), ("speeds", 7), ("gcstate", 4)):
            value = d[name]
            try:
                a = np.array(value, dtype=np.float64)
                ok = np.asarray(value).dtype.kind in "iuf" or a.size == 0
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                raise ValueError(f"state.{name} must be {n} finite numbers, got {value!r}")
            if a.shape != (n,):
                raise ValueError(f"state.{name} must have shape ({n},), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"state.{name} must be finite, got {a.tolist()}")
            out[name] = a
        for i in (1, 3):
            if out["gcstate"][i] not in (0.0, 1.0):
                raise ValueError(f"state.gcstate[{i}] (a sliding flag) must be 0 or 1, "
                                 f"got {out['gcstate'][i]}")
        t = d.get("t", 0.0)
        if isinstance(t, (bool, np.bool_)) or not isinstance(t, (int, float, np.integer, np.floating)):
            raise ValueError(f"state.t must be a number (s), got {t!r}")
        try:
            t = float(t)
        except OverflowError:
            raise ValueError("state.t must be finite, got a number too large for a float") from None
        if not np.isfinite(t):
            raise ValueError(f"state.t must be finite, got {t}")
        return cls(out["coordinates"], out["speeds"], out["gcstate"], t)


def is_diverged(q: np.ndarray, qd: np.ndarray) -> bool:
    """True for a non-finite state, or one past the divergence bounds (q, qd of shape (7,))."""
    return stepping.is_diverged(np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64))


_KERNEL = None


def _compiled():
    """The compiled kernel module, imported on first use (it imports numba)."""
    global _KERNEL
    if _KERNEL is None:
        from biped_env.physics.compiled import kernel as _kernel
        _KERNEL = _kernel
    return _KERNEL


class Simulator:
    """Advance a :class:`SimState` by ``st`` with moments held, and read the sensors.

    ``backend``: ``"reference"``, the plain-numpy integrator, or ``"compiled"``, the same
    algorithm as one numba call per step (compiled on first use and cached on disk).
    """

    BACKENDS = ("reference", "compiled")

    def __init__(self, params: BipedParams, backend: str = "reference"):
        if backend not in self.BACKENDS:
            raise ValueError(f"backend must be one of {self.BACKENDS}, got {backend!r}")
        self.params = params
        self.backend = backend
        self._model = integrator.Model(params)
        if backend == "compiled":
            _compiled()   # compile (or load) the kernel now, not at the first step
            self._p = np.array(params.constants(), dtype=np.float64)
            from biped_env.physics.compiled.layout import make_cfg
            self._cfg = make_cfg(params)
            self._ground = self._model.ground_table   # the table the kernel reads
            self._sensor_out = np.empty(6)

    @property
    def ground_table(self) -> np.ndarray:
        """The ground as the (5, N) table of :func:`biped_env.physics.groundtable.ground_table` (rows x, y,
        arc length, tangent x, tangent y), which the env's health rule reads."""
        return self._model.ground_table

    @property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p, cfg, ground)``, the parameter arrays of the compiled kernel
        (:mod:`biped_env.physics.compiled.kernel`); the compiled backend only."""
        if self.backend != "compiled":
            raise ValueError("kernel_args: only the 'compiled' backend has them")
        return self._p, self._cfg, self._ground

    def set_push(self, fx: float, fy: float) -> None:
        """The external force (N) on the torso's centre of mass over the next steps, a
        generalized force on x0, y0 that enters b exactly in either backend (0, 0: none)."""
        if self.backend == "compiled":
            from biped_env.physics.compiled.layout import CFG_PUSH_X, CFG_PUSH_Y
            self._cfg[CFG_PUSH_X], self._cfg[CFG_PUSH_Y] = fx, fy
        self._model.push[0], self._model.push[1] = fx, fy

    @staticmethod
    def _moments(moments: np.ndarray) -> np.ndarray:
        m = np.ascontiguousarray(moments, dtype=np.float64)
        if m.shape != (4,):
            raise ValueError(f"moments must have shape (4,), got {m.shape}")
        return m

    def step(self, state: SimState, moments: np.ndarray, counts: dict | None = None) -> SimState:
        """The state after ``st`` with ``moments`` (4,) = [ML1, MR1, ML2, MR2] (N m) held.

        ``counts``: a dict that receives the step's numbers of substep solves and of
        rejected pieces (``"solves"``, ``"rejects"``), the work the error control did; the
        reference backend also counts the tries split at a branch switch (``"splits"``) and
        the probes placed from a bracket without a try (``"placed"``)."""
        m = self._moments(moments)
        if self.backend == "compiled":
            x = np.concatenate((state.coordinates, state.speeds, state.gcstate))
            solves, rejects = _compiled().step(x, m, self._p, self._cfg, self._ground)
            if counts is not None:
                counts["solves"], counts["rejects"] = int(solves), int(rejects)
            return SimState(x[0:7], x[7:14], x[14:18], state.t + self.params.st)
        q, qd, gc = integrator.step(self._model, state.coordinates, state.speeds,
                                    state.gcstate, m, counts=counts)
        return SimState(q, qd, gc, state.t + self.params.st)

    def sensors(self, state: SimState) -> tuple[np.ndarray, np.ndarray]:
        """Touch sensors [s_L, s_R] and tip forces [FLx, FLy, FRx, FRy] (N) at ``state``."""
        if self.backend == "compiled":
            x = np.concatenate((state.coordinates, state.speeds, state.gcstate))
            out = self._sensor_out
            _compiled().sensors(x, self._p, self._cfg, self._ground, out)
            return out[0:2].copy(), out[2:6].copy()
        return integrator.sensors(self._model, state.coordinates, state.speeds, state.gcstate)

    def ground_height(self, x: float) -> float:
        """Height of the ground (m) at world x (m)."""
        return self._model.geom.height_at(x)
