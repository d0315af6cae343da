"""Accuracy of the integrator at the defaults: free flight, the drop test, stiffness."""

from __future__ import annotations

import numpy as np
import pytest

from biped_env import integrator, scenarios
from biped_env.params import make_params
from biped_env.simulator import SimState, Simulator


def test_free_flight_energy_drift():
    e0, e1 = scenarios.free_flight()
    assert abs(e1 - e0) / abs(e0) <= 1e-6


def test_free_flight_stays_airborne():
    p = scenarios.flight_params()
    sim = Simulator(p)
    init = p.initstate
    s = SimState(init.coordinates, init.speeds, init.gcstate)
    for _ in range(100):
        s = sim.step(s, np.zeros(4))
        touch, force = sim.sensors(s)
        assert not touch.any() and not force.any()


def test_drop_test_statics():
    res = scenarios.drop_test()
    assert abs(res.statics_error) <= 1e-3
    # it comes to rest: the last 0.5 s hardly move
    assert np.ptp(res.coordinates[-50:], axis=0).max() < 1e-4


def test_knee_limiter_stiffness_needs_implicit_treatment():
    """Explicit RK4 at the default substep blows up where the implicit method does not."""
    p = scenarios.drop_params()
    model = integrator.Model(p)
    init = p.initstate
    q, qd, gc = init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy()
    moments = np.zeros(4)
    # the explicit comparison: RK4 with the penalty forces evaluated at each stage
    def rk4(q, qd, gc, h):
        modes = integrator.penalty_forces(model, q, qd, gc)[6]
        f = lambda qq, vv: (vv, integrator.acceleration(model, qq, vv, moments, gc))
        k1 = f(q, qd); k2 = f(q + h / 2 * k1[0], qd + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], qd + h / 2 * k2[1]); k4 = f(q + h * k3[0], qd + h * k3[1])
        q2 = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v2 = qd + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return q2, v2, integrator.penalty_forces(model, q2, v2, gc)[5]
    qe, ve, ge = q.copy(), qd.copy(), gc.copy()
    blew = False
    with np.errstate(all="ignore"):
        for _ in range(300):
            qe, ve, ge = rk4(qe, ve, ge, p.sim_dt)
            if not np.all(np.isfinite(ve)) or np.abs(ve).max() > 1e6:
                blew = True
                break
    assert blew
    for _ in range(30):
        q, qd, gc = integrator.step(model, q, qd, gc, moments)
    assert np.all(np.isfinite(qd)) and np.abs(qd).max() < 10


def test_refinement_resolves_touchdown():
    """Halving across branch switches: the drop test at 2 ms stays near the 1 ms run."""
    a = scenarios.drop_test(sim_dt=0.002, seconds=0.3)
    b = scenarios.drop_test(sim_dt=0.001, seconds=0.3)
    assert np.abs(a.coordinates[:, 2:] - b.coordinates[:, 2:]).max() < 5e-4


def test_tableaus_agree_in_smooth_contact():
    """LIE (order 1) and ROS2 (order 2) converge to each other as sim_dt shrinks."""
    p = scenarios.drop_params(sim_dt=0.0005)
    model = integrator.Model(p)
    init = p.initstate
    out = {}
    for name, tab in integrator.TABLEAUS.items():
        q, qd, gc = init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy()
        for _ in range(20):
            q, qd, gc = integrator.step(model, q, qd, gc, np.zeros(4), tab)
        out[name] = q
    assert np.abs(out["lie"] - out["ros2"]).max() < 1e-3
