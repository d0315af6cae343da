"""The biped simulator: parameters, state and the step, apart from any env shell.

:class:`SimState` is the full state the robot needs to resume (the report's Save state with
the contact memory). :class:`Simulator` advances it by one sample time ``st`` with the
moments held, through a backend: ``"reference"`` (plain numpy, :mod:`biped_env.integrator`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from . import integrator
from .params import BipedParams

#: Above these the state is called diverged (m/s or rad/s; m or rad): far past anything a
#: fall reaches, well before overflow.
DIVERGED_SPEED = 1.0e4
DIVERGED_POSITION = 1.0e4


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
    def from_mapping(cls, d: Mapping[str, Any]) -> "SimState":
        missing = {"coordinates", "speeds", "gcstate"} - set(d)
        if missing:
            raise ValueError(f"state is missing field(s) {sorted(missing)}")
        out = {}
        for name, n in (("coordinates", 7), ("speeds", 7), ("gcstate", 4)):
            a = np.array(d[name], dtype=np.float64)
            if a.shape != (n,):
                raise ValueError(f"state.{name} must have shape ({n},), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"state.{name} must be finite, got {a.tolist()}")
            out[name] = a
        t = float(d.get("t", 0.0))
        if not np.isfinite(t):
            raise ValueError(f"state.t must be finite, got {t}")
        return cls(out["coordinates"], out["speeds"], out["gcstate"], t)


def is_diverged(q: np.ndarray, qd: np.ndarray) -> bool:
    """True for a non-finite state, or one past the divergence bounds."""
    return not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
                and np.max(np.abs(qd)) < DIVERGED_SPEED and np.max(np.abs(q)) < DIVERGED_POSITION)


class Simulator:
    """Advance a :class:`SimState` by ``st`` with moments held, and read the sensors.

    ``backend``: ``"reference"``, the plain-numpy integrator.
    """

    BACKENDS = ("reference",)

    def __init__(self, params: BipedParams, backend: str = "reference"):
        if backend not in self.BACKENDS:
            raise ValueError(f"backend must be one of {self.BACKENDS}, got {backend!r}")
        self.params = params
        self.backend = backend
        self._model = integrator.Model(params)

    def step(self, state: SimState, moments: np.ndarray) -> SimState:
        """The state after ``st`` with ``moments`` (4,) (N m) held."""
        q, qd, gc = integrator.step(self._model, state.coordinates, state.speeds,
                                    state.gcstate, np.asarray(moments, dtype=np.float64))
        return SimState(q, qd, gc, state.t + self.params.st)

    def sensors(self, state: SimState) -> tuple[np.ndarray, np.ndarray]:
        """Touch sensors [s_L, s_R] and tip forces [FLx, FLy, FRx, FRy] (N) at ``state``."""
        return integrator.sensors(self._model, state.coordinates, state.speeds, state.gcstate)

    def ground_height(self, x: float) -> float:
        return self._model.geom.height_at(x)
