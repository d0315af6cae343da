"""Accuracy of the integrator at the defaults: free flight, the drop test, stiffness."""

from __future__ import annotations

import numpy as np
import pytest

from biped_env.physics import integrator
from biped_env.physics import scenarios
from biped_env.physics import stepping
from biped_env.physics.params import make_params
from biped_env.physics.simulator import SimState, Simulator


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


@pytest.mark.slow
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
        def f(qq, vv):
            return vv, integrator.acceleration(model, qq, vv, moments, gc)
        k1 = f(q, qd)
        k2 = f(q + h / 2 * k1[0], qd + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], qd + h / 2 * k2[1])
        k4 = f(q + h * k3[0], qd + h * k3[1])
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


@pytest.mark.slow
def test_refinement_resolves_touchdown():
    """Halving across branch switches: the drop test at 2 ms stays near the 1 ms run."""
    a = scenarios.drop_test(sim_dt=0.002, seconds=0.3)
    b = scenarios.drop_test(sim_dt=0.001, seconds=0.3)
    assert np.abs(a.coordinates[:, 2:] - b.coordinates[:, 2:]).max() < 5e-4


@pytest.mark.slow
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


# -- the error control under the actions that learning explores ----------------------------
ENV_ID = "biped_env/FiveLinkBiped-v0"


def _explored_states(kind: str, n: int, seed: int) -> list:
    """(state x (18,), action) pairs from ``n`` env steps of uniform random or bang-bang
    actions, episodes reset when they end."""
    import gymnasium as gym

    env = gym.make(ENV_ID).unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    out = []
    for _ in range(n):
        a = rng.uniform(-1.0, 1.0, 4)
        if kind == "bang_bang":
            a = np.sign(a)
        out.append((env._x.copy(), a))
        _, _, terminated, _, _ = env.step(a)
        if terminated:
            env.reset(seed=int(rng.integers(2 ** 31)))
    return out


def _energy_after(sim: Simulator, x: np.ndarray, moments: np.ndarray) -> float:
    from biped_env import dynamics

    s = sim.step(SimState(x[0:7], x[7:14], x[14:18]), moments)
    return dynamics.energy(s.coordinates, s.speeds, sim.params.robot)


@pytest.mark.slow
def test_error_control_keeps_explored_steps_near_a_fine_step():
    """From states and actions of bang-bang exploration, the default step's energy stays
    within 1 J of a 0.1 ms step's in all but a few steps; with the error control switched
    off (a tolerance no piece exceeds) many more steps are off by over 1 J, and some by
    over 5 J."""
    fine = Simulator(make_params(sim_dt=1e-4), "compiled")
    default = Simulator(make_params(), "compiled")
    off = Simulator(make_params(), "compiled")
    from biped_env.physics.compiled import layout as _kernel

    off._cfg[_kernel.CFG_ENERGY_TOL] = 1e300
    errors = {"default": [], "off": []}
    for x, a in _explored_states("bang_bang", 1500, seed=3):
        m = 50.0 * a
        e = _energy_after(fine, x, m)
        errors["default"].append(abs(_energy_after(default, x, m) - e))
        errors["off"].append(abs(_energy_after(off, x, m) - e))
    d, o = np.array(errors["default"]), np.array(errors["off"])
    assert np.mean(d > 1.0) <= 0.01 and d.max() < 30.0
    assert np.mean(o > 1.0) >= 5 * max(np.mean(d > 1.0), 1e-3) and o.max() > 5.0


def test_reported_hard_step_is_accurate():
    """Two uniform random steps from ``reset(seed=1591)`` once gained 270 J at the default
    substep (375 J against 105 J at 0.25 ms); now within a few joules of a 0.25 ms run."""
    import gymnasium as gym

    out = {}
    for dt in (None, 2.5e-4):
        env = gym.make(ENV_ID, **({} if dt is None else {"sim_dt": dt})).unwrapped
        env.reset(seed=1591)
        rng = np.random.default_rng(1591)
        for _ in range(2):
            _, _, _, _, info = env.step(rng.uniform(-1, 1, 4))
        out[dt] = info["energy"]
    assert abs(out[None] - out[2.5e-4]) < 3.0


def test_reported_diverging_actions_stay_finite():
    """``reset(seed=1)`` and three bang-bang actions once diverged at the defaults."""
    import gymnasium as gym

    env = gym.make(ENV_ID)
    env.reset(seed=1)
    for a in ([1, 1, -1, -1], [-1, -1, 1, 1], [-1, -1, -1, -1]):
        obs, _, terminated, _, info = env.step(np.array(a, np.float32))
        assert not info["diverged"] and np.all(np.isfinite(obs))
        if terminated:
            break


@pytest.mark.slow
def test_error_control_is_the_same_on_both_backends():
    """Hard explored steps (bang-bang), where the error control and the switches cut
    substeps into many pieces: the compiled step equals the reference step, and so do the
    counts of substep solves and rejections."""
    p = make_params()
    ref, fast = Simulator(p, "reference"), Simulator(p, "compiled")
    rejected = split = placed = 0
    for x, a in _explored_states("bang_bang", 120, seed=5)[::3]:
        s = SimState(x[0:7], x[7:14], x[14:18])
        c_ref, c_fast = {}, {}
        r = ref.step(s, 50.0 * a, c_ref)
        f = fast.step(s, 50.0 * a, c_fast)
        for u, v in ((r.coordinates, f.coordinates), (r.speeds, f.speeds),
                     (r.gcstate, f.gcstate)):
            np.testing.assert_allclose(v, u, rtol=0, atol=1e-9)
        assert (c_ref["solves"], c_ref["rejects"]) == (c_fast["solves"], c_fast["rejects"])
        # every solve keeps a piece, is split at a switch or is rejected; a substep keeps one
        # piece at least
        kept = c_ref["solves"] - c_ref["splits"] - c_ref["rejects"]
        assert kept >= p.substeps
        rejected += c_ref["rejects"]
        split += c_ref["splits"]
        placed += c_ref["placed"]
    # the error control, the switch splits and the probes placed from a bracket were exercised
    assert rejected > 0 and split > 0 and placed > 0


def test_work_per_step_is_bounded():
    """Each try either keeps a piece (at least one cell) or splits one in two, so a substep
    takes at most 2 * 2**REFINE_DEPTH - 1 solves; bang-bang steps stay far below it."""
    p = make_params()
    sim = Simulator(p, "compiled")
    bound = p.substeps * (2 * 2 ** stepping.REFINE_DEPTH - 1)
    for x, a in _explored_states("bang_bang", 200, seed=7):
        counts = {}
        sim.step(SimState(x[0:7], x[7:14], x[14:18]), 50.0 * a, counts)
        assert p.substeps <= counts["solves"] <= bound


def test_energy_info_balances_in_flight():
    """High above the ground, knees inside their range: no penalty force works, so the
    change of ``info["energy"]`` equals ``info["work_moments"]`` to the integrator's
    accuracy (RK3 pieces, each within the error control's tolerance); on both backends."""
    import gymnasium as gym

    init = scenarios.flight_params().initstate
    for backend in ("compiled", "reference"):
        env = gym.make(ENV_ID, backend=backend).unwrapped
        env.reset(options={"initstate": {"coordinates": init.coordinates,
                                         "speeds": init.speeds, "gcstate": init.gcstate}})
        from biped_env import dynamics

        e0 = dynamics.energy(env._x[0:7], env._x[7:14], env.params.robot)
        for a in ([0.2, -0.2, 0.1, 0.1], [-0.1, 0.3, 0.0, -0.05]):
            _, _, _, _, info = env.step(np.array(a, np.float32))
            assert info["s_L"] == 0 and info["s_R"] == 0
            assert abs(info["energy"] - e0 - info["work_moments"]) < 0.02
            assert abs(info["work_moments"]) > 0.5 and info["substeps"] >= env.params.substeps
            e0 = info["energy"]


def test_anchor_is_set_at_the_start_of_a_sticking_piece():
    """A tip in contact whose anchor is still to be set (sliding flag 1), at rest: it
    sticks, and the memory for the piece anchors it where it is now."""
    from biped_env import dynamics

    p = make_params()
    model = integrator.Model(p)
    q = p.initstate.coordinates.copy()
    qd = np.zeros(7)
    gc = np.array([0.0, 1.0, 0.0, 1.0])
    out = integrator.anchor_at_start(model, q, qd, gc)
    tips = dynamics.tip_positions(q, p.robot)
    assert gc[1] == 1.0 and gc[3] == 1.0   # the input is not changed
    assert out[1] == 0.0 and out[0] == pytest.approx(tips[0], abs=1e-12)


def test_energy_error_counts_a_pushs_work_through_the_error_of_x0_y0(rng):
    model = integrator.Model(make_params())
    q, qd = model.params.initstate.coordinates, model.params.initstate.speeds
    eq, ev = np.zeros(7), np.zeros(7)
    eq[0], eq[1] = 1e-3, -2e-3
    none = integrator.energy_error(model, q, qd, np.zeros(2), np.zeros(4), np.zeros(4), eq, ev)
    model.push[:] = [300.0, 50.0]
    pushed = integrator.energy_error(model, q, qd, np.zeros(2), np.zeros(4), np.zeros(4), eq, ev)
    assert none == 0.0
    assert pushed == pytest.approx(abs(300.0 * 1e-3 - 50.0 * 2e-3), rel=1e-12)


# --------------------------------------------------------------------------------------
# The rules of the piece loop (biped_env.physics.stepping)


def _flat(knees=(0, 0), left=(0, 0, 0), right=(0, 0, 0)) -> np.ndarray:
    return np.array([*knees, *left, *right], dtype=np.float64)


@pytest.mark.parametrize("anchor, sliding", [(0.30, 0.0), (0.33, 1.0)])
def test_a_tip_touching_without_force_is_the_same_as_one_in_the_air(anchor, sliding):
    """A tip below the surface but leaving it fast has no normal force, so no friction: on
    its own branch (touching, normal force off, sliding) and on the airborne one it gets the
    same force (zero), the same derivatives (zero) and the same contact memory (anchor at
    the tip, sliding flag 1). So a switch between the two needs no placing."""
    from biped_env.physics.contact import leg_contact
    from biped_env.physics.groundtable import GroundGeometry

    gp = make_params().groundp
    geom = GroundGeometry.from_ground(gp.ground)
    pos, vel = np.array([0.33, -0.001]), np.array([0.2, 1.0])
    decided = leg_contact(geom, gp, pos, vel, anchor, sliding, None)
    mode = decided[6]
    assert mode[0] == 1.0 and mode[1] == 0.0 and mode[2] != 0.0   # touching, no normal force
    airborne = leg_contact(geom, gp, pos, vel, anchor, sliding, (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(decided[0], airborne[0])
    np.testing.assert_array_equal(decided[0], [0.0, 0.0])
    assert decided[2:4] == airborne[2:4] and decided[3] == 1.0
    np.testing.assert_array_equal(decided[4], airborne[4])
    np.testing.assert_array_equal(decided[5], airborne[5])
    np.testing.assert_array_equal(decided[4], np.zeros((2, 2)))
    np.testing.assert_array_equal(decided[5], np.zeros((2, 2)))
    t0, off = _flat(left=mode), _flat()
    assert stepping.force_free_leg(t0, 2) and stepping.force_free_leg(off, 2)
    assert not stepping.branches_differ(t0, off) and stepping.penalty_free(t0)


@pytest.mark.parametrize("a, b", [
    (_flat(), _flat(knees=(-1, 0))),                       # a knee reaches its limiter
    (_flat(knees=(0, 1)), _flat(knees=(0, -1))),
    (_flat(), _flat(right=(1, 1, 0))),                     # a touchdown with force
    (_flat(left=(1, 1, 0)), _flat(left=(1, 1, 1))),        # a slip
    (_flat(left=(1, 1, 1)), _flat(left=(1, 1, -1))),       # a slide turns
    (_flat(left=(1, 1, 1)), _flat(left=(1, 0, 1))),        # the normal force ends
    (_flat(left=(1, 0, 0)), _flat()),                      # touching, sticking, no normal
])
def test_switches_that_change_a_force_differ(a, b):
    assert stepping.branches_differ(a, b) and stepping.branches_differ(b, a)


def test_only_force_free_branches_are_penalty_free():
    assert stepping.penalty_free(_flat())
    assert stepping.penalty_free(_flat(left=(1, 0, -1), right=(1, 0, 1)))
    assert not stepping.branches_differ(_flat(left=(1, 0, -1)), _flat(left=(1, 0, 1)))
    for m in (_flat(knees=(1, 0)), _flat(right=(1, 1, 0)), _flat(left=(1, 0, 0))):
        assert not stepping.penalty_free(m)


def test_a_piece_cut_short_does_not_lower_the_proposal():
    """The proposal after a kept piece: the step-size rule's, except that a piece shorter
    than the proposal (cut by a switch or the substep's end) does not lower it."""
    ncells = 512
    # a one-cell probe with a tiny error: the rule alone would propose 4 cells
    assert stepping.piece_after_acceptance(1, 1e-6, ncells) == 4
    assert stepping.piece_after_kept(1, 1e-6, ncells, 300) == 300
    # ... but a proposal the rule raises is taken
    assert stepping.piece_after_kept(200, 0.01, ncells, 300) == 512
    # a piece as long as the proposal: the rule, up or down
    assert stepping.piece_after_kept(300, 0.81, ncells, 300) == 300
    assert stepping.piece_after_kept(300, 0.9, ncells, 300) == stepping.piece_after_acceptance(
        300, 0.9, ncells) < 300


def test_probes_short_again_move_towards_the_bracket_end():
    """The Illinois modification on the side of probes kept short of their switch: the
    first such probe's successor is the plain estimate; from the second in a row on, the
    bracket's end counts half as much, then a quarter, so the probe moves towards it, and
    never out of the bracket."""
    cells = 1000
    for n in (0, 1):
        assert stepping.probe_after_undershoot(10, cells, n) == 10
    u = 10.5 / cells
    assert stepping.probe_after_undershoot(10, cells, 2) == int(2 * u / (1 + u) * cells) == 20
    u4 = 4 * u / (1 + 3 * u)
    assert stepping.probe_after_undershoot(10, cells, 3) == int(u4 * cells) > 20
    for n in range(2, 40):
        assert stepping.probe_after_undershoot(999, cells, n) == 999
        assert 500 <= stepping.probe_after_undershoot(500, cells, n) <= 999
        assert stepping.probe_after_undershoot(0, 2, n) in (0, 1)
