"""Standard runs of the bare simulator that tests and the benchmark measure accuracy by.

- :func:`drop_test`: straight, splayed legs dropped from 3 cm onto the default ground with the
  knees held rigid by the limiter and the hips by a PD about their initial angles; after
  3 s the summed tip penetration equals the total weight / ky.
- :func:`free_flight`: the robot high above the ground with wide knee limits and zero
  moments: no penalty force acts, so the mechanical energy is conserved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biped_env.physics import dynamics
from biped_env.physics.params import make_params
from biped_env.physics.simulator import SimState, Simulator

#: The drop test's hip PD (N m/rad, N m s/rad), computed once per st.
DROP_KP, DROP_KD = 60.0, 2.0
DROP_BETA = 0.2
DROP_HEIGHT = 0.03


@dataclass
class DropResult:
    coordinates: np.ndarray   # (T, 7), one row per st
    penetration: float        # summed tip penetration at the end (m)
    static_penetration: float # total weight / ky (m)

    @property
    def statics_error(self) -> float:
        """Relative error of the final penetration against statics."""
        return self.penetration / self.static_penetration - 1.0


def drop_params(sim_dt: float | None = None):
    robot = make_params().robot
    l, r = robot.l, robot.r
    y0 = DROP_HEIGHT + r[0] + (l[1] + l[2]) * np.cos(DROP_BETA)
    q = np.array([0.0, y0, 0.0, -DROP_BETA, DROP_BETA, 0.0, 0.0])
    return make_params(knees=dict(min=0.0, max=0.001), sim_dt=sim_dt,
                       initstate=dict(coordinates=q, speeds=np.zeros(7)))


def drop_test(sim_dt: float | None = None, seconds: float = 3.0,
              backend: str = "reference") -> DropResult:
    """Run the drop test; ``sim_dt`` None takes the default."""
    p = drop_params(sim_dt)
    sim = Simulator(p, backend)
    init = p.initstate
    s = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy())
    beta0 = init.coordinates[3:5]
    rows = []
    for _ in range(int(round(seconds / p.st))):
        q, qd = s.coordinates, s.speeds
        hips = -DROP_KP * (q[3:5] - beta0) - DROP_KD * qd[3:5]
        s = sim.step(s, np.array([hips[0], hips[1], 0.0, 0.0]))
        rows.append(s.coordinates.copy())
    tips = dynamics.tip_positions(s.coordinates, p.robot)
    return DropResult(np.array(rows), float(-(tips[1] + tips[3])),
                      p.robot.total_mass * p.g / p.groundp.ky)


def flight_params(sim_dt: float | None = None):
    """High above the ground, the report's initial posture, lively speeds, knees free."""
    init = make_params().initstate
    q = init.coordinates.copy()
    q[1] = 5.0
    qd = init.speeds * np.array([1.0, 0.0, 1.0, 3.0, 3.0, 3.0, 1.0]) + np.array([0, 3.0, 0, 0, 0, 0, 0])
    return make_params(knees=dict(min=-10.0, max=10.0), sim_dt=sim_dt,
                       initstate=dict(coordinates=q, speeds=qd))


def free_flight(sim_dt: float | None = None, seconds: float = 1.0,
                backend: str = "reference") -> tuple[float, float]:
    """Energy at the start and after ``seconds`` of free flight (J)."""
    p = flight_params(sim_dt)
    sim = Simulator(p, backend)
    init = p.initstate
    s = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy())
    e0 = dynamics.energy(s.coordinates, s.speeds, p.robot, p.g)
    for _ in range(int(round(seconds / p.st))):
        s = sim.step(s, np.zeros(4))
    return e0, dynamics.energy(s.coordinates, s.speeds, p.robot, p.g)
