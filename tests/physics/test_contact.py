"""Ground contact (report 2.2, B.1): normal and friction forces, touch sensors, anchors.

Unit tests of :func:`biped_env.physics.contact.leg_contact` on hand-made grounds, then short
whole-simulator runs: a foot standing across a ground point of the default ground (a point
every 0.1 m) stays put, and a robot sticks on a gentle slope and slides down a steep one.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from biped_env import dynamics, grounds
from biped_env.physics.contact import leg_contact
from biped_env.physics.groundtable import GroundGeometry
from biped_env.physics.params import make_params
from biped_env.physics.simulator import Simulator, SimState

GP = make_params().groundp          # ky = kx = 1e4, by = bx = 500, mus = 1.2, muk = 0.6
FLAT = GroundGeometry.from_ground(make_params().groundp.ground)
STICKING, SLIDING = 0.0, 1.0


def _contact(pos, vel, anchor=0.0, sliding=SLIDING, geom=FLAT, gp=GP, mode=None):
    return leg_contact(geom, gp, np.asarray(pos, float), np.asarray(vel, float), anchor, sliding,
                       mode)


# --------------------------------------------------------------------------------------
# Normal force and touch sensor


def test_normal_spring_damper():
    # Fn = -ky y' - by y'dot; first contact (sliding flag 1) sets the anchor at the tip
    force, touch, anchor, sliding, *_ = _contact([0.33, -0.01], [0.0, 0.05])
    np.testing.assert_allclose(force, [0.0, 100.0 - 25.0], atol=1e-12)
    assert touch == 1.0
    assert anchor == pytest.approx(0.33, abs=1e-15) and sliding == STICKING
    force, *_ = _contact([0.33, -0.01], [0.0, -0.05])
    np.testing.assert_allclose(force, [0.0, 100.0 + 25.0], atol=1e-12)


def test_normal_force_is_never_pulling():
    # leaving the ground fast: -ky y' - by y'dot < 0 is clipped to 0, and so is friction
    for anchor, sliding in ((0.33, SLIDING), (0.3, STICKING)):
        force, touch, *_ = _contact([0.33, -0.001], [0.2, 1.0], anchor, sliding)
        np.testing.assert_array_equal(force, [0.0, 0.0])
        assert touch == 1.0   # still below the surface


@pytest.mark.parametrize("y, touch", [(-1e-9, 1.0), (-0.05, 1.0), (0.0, 0.0), (1e-9, 0.0),
                                      (0.3, 0.0)])
def test_touch_sensor(y, touch):
    force, s, anchor, sliding, *_ = _contact([0.42, y], [0.1, -0.2], 0.4, STICKING)
    assert s == touch
    if not touch:
        np.testing.assert_array_equal(force, [0.0, 0.0])
        assert sliding == SLIDING   # airborne: the anchor is set at the next touchdown


def test_normal_along_the_segment_normal_on_a_slope():
    # 45 degree ground: y' is the distance along the segment's normal
    geom = GroundGeometry.from_ground(np.array([[-1.0, 1.0], [-1.0, 1.0]]))
    depth = 0.01
    n = np.array([-1.0, 1.0]) / np.sqrt(2)
    pos = np.array([0.3, 0.3]) - depth * n
    force, touch, *_ = _contact(pos, [0.0, 0.0], geom=geom)
    assert touch == 1.0
    np.testing.assert_allclose(force, GP.ky * depth * n, atol=1e-9)
    # above that line, though below y = 0 in places: no contact
    force, touch, *_ = _contact([0.3, 0.31], [0.0, 0.0], geom=geom)
    assert touch == 0.0


def test_segment_is_the_one_left_of_the_tip():
    # kinked ground: flat up to x = 1, then 45 degrees up; y' is measured from the segment
    # whose origin is the nearest ground point on the -x side
    geom = GroundGeometry.from_ground(np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 1.0]]))
    assert geom.segment(0.999) == 0 and geom.segment(1.0) == 1 and geom.segment(1.5) == 1
    assert geom.segment(-3.0) == 0 and geom.segment(5.0) == 1   # the end segments extend
    # a tip at (1.5, 0.45) is 0.05 below the slope line y = x - 1, vertically
    force, touch, *_ = _contact([1.5, 0.45], [0.0, 0.0], geom=geom)
    n = np.array([-1.0, 1.0]) / np.sqrt(2)
    np.testing.assert_allclose(force, GP.ky * 0.05 / np.sqrt(2) * n, atol=1e-9)
    assert geom.height_at(1.5) == pytest.approx(0.5)
    assert geom.height_at(3.0) == pytest.approx(2.0)


# --------------------------------------------------------------------------------------
# Friction: sticking about the anchor, sliding with muk Fn


def test_sticking_spring_damper_about_the_anchor():
    # Ft = -kx (x' - x0') - bx x'dot = -20 - 5 with Fn = 100: |Ft| <= mus Fn, sticks
    force, touch, anchor, sliding, *_ = _contact([0.302, -0.01], [0.01, 0.0], 0.3, STICKING)
    np.testing.assert_allclose(force, [-25.0, 100.0], atol=1e-9)
    assert (touch, anchor, sliding) == (1.0, 0.3, STICKING)
    force, *_ = _contact([0.297, -0.01], [-0.01, 0.0], 0.3, STICKING)
    np.testing.assert_allclose(force, [30.0 + 5.0, 100.0], atol=1e-9)


def test_sticking_up_to_the_static_limit():
    # |Ft| = 119 < mus Fn = 120: still sticking
    force, _, anchor, sliding, *_ = _contact([0.3119, -0.01], [0.0, 0.0], 0.3, STICKING)
    np.testing.assert_allclose(force, [-119.0, 100.0], atol=1e-9)
    assert (anchor, sliding) == (0.3, STICKING)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_sliding_with_kinetic_friction(direction):
    # 2 cm from the anchor: |Ft| = 200 + 50 > mus Fn = 120, so |Ft| = muk Fn = 60 against
    # the motion, and the anchor moves to the tip
    tip = 0.3 + direction * 0.02
    force, touch, anchor, sliding, *_ = _contact([tip, -0.01], [direction * 0.1, 0.0], 0.3,
                                                 STICKING)
    np.testing.assert_allclose(force, [-direction * 0.6 * 100.0, 100.0], atol=1e-9)
    assert anchor == pytest.approx(tip, abs=1e-12) and sliding == SLIDING


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_sliding_continues_against_the_motion(direction):
    # while sliding (flag 1) the anchor is the tip itself: the sticking force would be
    # -bx x'dot = -500 v, over mus Fn, so it slides on with muk Fn opposing the velocity
    tip = 1.234
    force, touch, anchor, sliding, *_ = _contact([tip, -0.01], [direction * 1.0, 0.0], tip,
                                                 SLIDING)
    np.testing.assert_allclose(force, [-direction * 60.0, 100.0], atol=1e-9)
    assert anchor == pytest.approx(tip, abs=1e-12) and sliding == SLIDING


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_first_slip_friction_opposes_the_tip_velocity(direction):
    # Stretched 2 cm from its anchor but moving back toward it at 0.1 m/s: the sticking force
    # -kx d - bx x'dot = -200 + 50 exceeds mus Fn = 120, so the tip slips. Kinetic friction
    # opposes the sliding velocity (Coulomb; docs/MODEL.md "opposing the motion"): +60 N here,
    # not the -60 N of the sticking force's sign, which would push the tip along its motion.
    tip = 0.3 + direction * 0.02
    force, _, anchor, sliding, *_ = _contact([tip, -0.01], [-direction * 0.1, 0.0], 0.3,
                                             STICKING)
    assert sliding == SLIDING and anchor == pytest.approx(tip, abs=1e-12)
    np.testing.assert_allclose(force, [direction * 60.0, 100.0], atol=1e-9)


def test_sliding_stops_when_slow():
    # |bx x'dot| = 50 < mus Fn: the tip sticks where it is
    force, _, anchor, sliding, *_ = _contact([1.234, -0.01], [0.1, 0.0], 1.0, SLIDING)
    np.testing.assert_allclose(force, [-50.0, 100.0], atol=1e-9)
    assert anchor == pytest.approx(1.234, abs=1e-12) and sliding == STICKING


def test_friction_along_a_sloped_segment():
    # 30 degree ground: the tangential force lies along the segment, the normal along its normal
    th = np.radians(30.0)
    geom = GroundGeometry.from_ground(np.array([[-1.0, 2.0], [-np.tan(th), 2 * np.tan(th)]]))
    t = np.array([np.cos(th), np.sin(th)])
    n = np.array([-np.sin(th), np.cos(th)])
    anchor = 0.5 * t                                     # on the ground, 0.5 m from x = 0
    tip = anchor + 0.003 * t - 0.01 * n                  # 3 mm along, 1 cm deep
    force, *_ = _contact(tip, 0.02 * t, anchor[0], STICKING, geom)
    np.testing.assert_allclose(force, (-30.0 - 10.0) * t + 100.0 * n, atol=1e-9)


def test_derivatives_match_finite_differences(rng):
    geom = GroundGeometry.from_ground(grounds.rough(0.05, seed=3, x_start=-1, x_stop=2, dx=0.1,
                                                    x_from=-1))
    h = 1e-7
    cases = 0
    for _ in range(300):
        x = rng.uniform(-0.5, 1.5)
        pos = np.array([x, geom.height_at(x) + rng.uniform(-0.02, 0.005)])
        vel = rng.uniform(-0.5, 0.5, 2)
        anchor = x + rng.uniform(-0.02, 0.02)
        sliding = float(rng.integers(0, 2))
        force, touch, _, _, dFdp, dFdv, mode = _contact(pos, vel, anchor, sliding, geom)
        k = geom.segment(x)
        if not touch or geom.segment(x - 1e-6) != k or geom.segment(x + 1e-6) != k:
            continue
        cases += 1
        for j in range(2):
            e = np.zeros(2)
            e[j] = h
            fd_p = (_contact(pos + e, vel, anchor, sliding, geom, mode=mode)[0]
                    - _contact(pos - e, vel, anchor, sliding, geom, mode=mode)[0]) / (2 * h)
            fd_v = (_contact(pos, vel + e, anchor, sliding, geom, mode=mode)[0]
                    - _contact(pos, vel - e, anchor, sliding, geom, mode=mode)[0]) / (2 * h)
            np.testing.assert_allclose(dFdp[:, j], fd_p, atol=1e-3, rtol=1e-6)
            np.testing.assert_allclose(dFdv[:, j], fd_v, atol=1e-3, rtol=1e-6)
    assert cases > 100


# --------------------------------------------------------------------------------------
# Anchors in world x across ground points


def test_anchor_distance_across_a_ground_point():
    # default ground, a point at x = 0.1: anchor on the segment [0, 0.1], tip on [0.1, 0.2]
    across, *_ = _contact([0.1005, -0.01], [0.0, 0.0], 0.0995, STICKING)
    within, *_ = _contact([0.0505, -0.01], [0.0, 0.0], 0.0495, STICKING)
    np.testing.assert_allclose(across, [-10.0, 100.0], atol=1e-9)
    np.testing.assert_allclose(across, within, atol=1e-9)


def test_sticking_force_is_continuous_at_a_ground_point():
    before, _, a1, *_ = _contact([0.1 - 1e-9, -0.01], [0.0, 0.0], 0.098, STICKING)
    after, _, a2, *_ = _contact([0.1 + 1e-9, -0.01], [0.0, 0.0], 0.098, STICKING)
    np.testing.assert_allclose(before, after, atol=1e-4)
    assert a1 == a2 == 0.098


def test_anchor_distance_is_arc_length_across_a_kink():
    geom = GroundGeometry.from_ground(np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 1.0]]))
    # anchor 4 mm before the kink, tip on the slope 4 mm (in x) past it, 2 cm deep
    t = np.array([1.0, 1.0]) / np.sqrt(2)
    n = np.array([-1.0, 1.0]) / np.sqrt(2)
    tip = np.array([1.004, 0.004]) - 0.02 * n
    force, _, anchor, sliding, *_ = _contact(tip, [0.0, 0.0], 0.996, STICKING, geom)
    d = 0.004 + 0.004 * np.sqrt(2)
    np.testing.assert_allclose(force, -GP.kx * d * t + 200.0 * n, atol=1e-9)
    assert (anchor, sliding) == (0.996, STICKING)


def test_ground_geometry_arc_length_round_trip(rng):
    geom = GroundGeometry.from_ground(grounds.rough(0.05, seed=1, x_start=-5, x_stop=5))
    xs = rng.uniform(-6.0, 6.0, 200)
    back = np.array([geom.x_at_arc_length(geom.arc_length_at(x)) for x in xs])
    np.testing.assert_allclose(back, xs, atol=1e-12)
    s = np.array([geom.arc_length_at(x) for x in np.sort(xs)])
    assert np.all(np.diff(s) > 0)


# --------------------------------------------------------------------------------------
# Whole-simulator runs: a robot standing on two straight legs, hips held by a PD about
# their initial angles (60 N m/rad, 2 N m s/rad, once per st, as in issue 2's drop test),
# knees held straight by knees = dict(min=0, max=0.001).

KP, KD = 60.0, 2.0
RIGID_KNEES = dict(min=0.0, max=0.001)


def _com_x(q, robot) -> float:
    x0, _, a, bL, bR, cL, cR = q
    l1 = robot.l[1]
    r0, r1, r2 = robot.r
    m0, m1, m2 = robot.m
    hip = x0 - r0 * np.sin(a)
    x = m0 * x0
    for b, c in ((bL, cL), (bR, cR)):
        x += (m1 * (hip - r1 * np.sin(a - b))
              + m2 * (hip - l1 * np.sin(a - b) - r2 * np.sin(a - b + c)))
    return x / robot.total_mass


def _standing(groundp: dict, slope_deg: float, splay: float, left_tip_x: float) -> np.ndarray:
    """q standing at rest on a ground of constant slope: thighs at -slope -+ splay from
    vertical (symmetric about the ground's normal), the torso leaned so that the centre of
    mass is above the middle of the tips, and the tips pressed in to carry the weight."""
    p = make_params(groundp=groundp)
    th = np.radians(slope_deg)
    knee = 0.0005

    def coords(alpha):
        return np.array([0.0, 0.0, alpha, alpha + th - splay, alpha + th + splay, knee, knee])

    def com_off_middle(alpha):
        q = coords(alpha)
        tips = dynamics.tip_positions(q, p.robot)
        return _com_x(q, p.robot) - 0.5 * (tips[0] + tips[2])

    q = coords(brentq(com_off_middle, -1.2, 1.2))
    tips = dynamics.tip_positions(q, p.robot)
    q[0] += left_tip_x - tips[0]
    geom = GroundGeometry.from_ground(p.groundp.ground)
    depth = p.robot.total_mass * p.g / (2 * p.groundp.ky)   # per tip, along the normal
    tips = dynamics.tip_positions(q, p.robot)
    q[1] += geom.height_at(tips[0]) - tips[1] - depth / np.cos(th)
    return q


def _run(q0: np.ndarray, groundp: dict, seconds: float):
    """Simulate from rest; per st the coordinates, contact memory, touch sensors, tip forces,
    tip positions and tip velocities."""
    p = make_params(initstate=dict(coordinates=q0, speeds=np.zeros(7)), knees=RIGID_KNEES,
                    groundp=groundp)
    sim = Simulator(p)
    s = SimState(q0.copy(), np.zeros(7), p.initstate.gcstate.copy())
    hips = q0[3:5].copy()
    rows = []
    for _ in range(int(round(seconds / p.st))):
        M = np.zeros(4)
        M[:2] = -KP * (s.coordinates[3:5] - hips) - KD * s.speeds[3:5]
        s = sim.step(s, M)
        touch, force = sim.sensors(s)
        rows.append(dict(q=s.coordinates, gc=s.gcstate, touch=touch, force=force,
                         tips=dynamics.tip_positions(s.coordinates, p.robot),
                         tipvel=dynamics.tip_velocities(s.coordinates, s.speeds, p.robot)))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}, p


@pytest.mark.slow
def test_standing_foot_across_a_ground_point_stays_put():
    # The right tip stands 0.5 mm left of the ground point x = 0.1 and, loaded, creeps
    # across it. An anchor kept relative to the current segment would jump by 0.1 m there
    # and yank the foot. The same robot 5 cm to the left (mid-segment, no crossing) is the
    # reference: on flat ground the two runs must agree up to the shift.
    flat = dict()
    q = _standing(flat, 0.0, 0.2, 0.0)
    q[0] += 0.0995 - dynamics.tip_positions(q, make_params().robot)[2]
    run, _ = _run(q, flat, 1.0)
    shifted = q.copy()
    shifted[0] -= 0.05
    ref, _ = _run(shifted, flat, 1.0)

    xR = run["tips"][:, 2]
    assert xR.min() < 0.1 < xR.max(), "the test needs the tip to cross x = 0.1"
    ref_xR = ref["tips"][:, 2]
    assert np.all((ref_xR > 0.0) & (ref_xR < 0.1))

    assert np.all(run["touch"] == 1.0)
    np.testing.assert_array_equal(run["gc"][:, [1, 3]], 0.0)        # never slides
    # anchors are world x, set at the first contact and never moved
    assert np.ptp(run["gc"][:, 0]) == 0.0 and np.ptp(run["gc"][:, 2]) == 0.0
    assert abs(run["gc"][0, 2] - 0.0995) < 1e-4
    # the tip stays within a millimetre of its anchor
    assert np.max(np.abs(xR - run["gc"][:, 2])) < 1e-3
    # smooth forces: no jump when the tip crosses x = 0.1
    assert np.max(np.abs(np.diff(run["force"], axis=0))) < 2.0
    # the crossing run is the mid-segment run shifted by 5 cm
    shift = np.zeros(7)
    shift[0] = 0.05
    np.testing.assert_allclose(run["q"], ref["q"] + shift, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run["gc"], ref["gc"] + [0.05, 0, 0.05, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run["force"], ref["force"], rtol=0, atol=1e-6)


def test_robot_sticks_on_a_gentle_slope():
    deg = 5.0
    groundp = dict(ground=grounds.slope(deg, x_start=-5.0, x_stop=20.0, x_from=-5.0))
    assert np.tan(np.radians(deg)) < GP.mus
    q = _standing(groundp, deg, 0.1, 2.05)
    run, _ = _run(q, groundp, 1.0)
    assert np.all(run["touch"] == 1.0)
    np.testing.assert_array_equal(run["gc"][:, [1, 3]], 0.0)
    assert np.ptp(run["gc"][:, 0]) == 0.0 and np.ptp(run["gc"][:, 2]) == 0.0
    # the tips stay where they stood: within a millimetre of their anchors, and within two
    # of where they started (sinking in along the tilted normal moves them a little in x)
    assert np.max(np.abs(run["tips"][:, [0, 2]] - run["gc"][:, [0, 2]])) < 1e-3
    assert np.max(np.abs(run["tips"][:, 0] - run["tips"][0, 0])) < 2e-3
    assert np.max(np.abs(run["tips"][:, 2] - run["tips"][0, 2])) < 2e-3


def test_robot_slides_down_a_steep_slope():
    # 10 degrees with mus = 0.1 (tan 10 deg = 0.18 > mus): friction cannot hold the weight
    deg, mus, muk = 10.0, 0.1, 0.05
    assert np.tan(np.radians(deg)) > mus
    groundp = dict(ground=grounds.slope(deg, x_start=-5.0, x_stop=20.0, x_from=-5.0),
                   mus=mus, muk=muk)
    q = _standing(groundp, deg, 0.1, 2.05)
    run, p = _run(q, groundp, 1.0)
    # the robot and both feet go down the slope (-x)
    assert run["q"][-1, 0] < q[0] - 0.3
    start = dynamics.tip_positions(q, p.robot)
    assert run["tips"][-1, 0] < start[0] - 0.3 and run["tips"][-1, 2] < start[2] - 0.3
    # A tip that slides (flag 1) slides on while its sticking force, -bx x'dot with the anchor
    # at the tip, exceeds mus Fn: then the friction is muk Fn against the motion, and the
    # anchor follows the tip (it is the tip's foot point on the ground).
    th = np.radians(deg)
    t, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    checked = 0
    for leg in range(2):
        f = run["force"][:, 2 * leg:2 * leg + 2]
        vt = run["tipvel"][:, 2 * leg:2 * leg + 2] @ t
        fn = f @ n
        on = ((run["touch"][:, leg] == 1.0) & (run["gc"][:, 2 * leg + 1] == 1.0)
              & (fn > 1.0) & (GP.bx * np.abs(vt) > mus * fn))
        checked += int(on.sum())
        np.testing.assert_allclose(f[on] @ t, -np.sign(vt[on]) * muk * fn[on], rtol=1e-9)
        rel = run["tips"][on, 2 * leg:2 * leg + 2] - [-5.0, 0.0]   # the slope starts there
        foot = rel - np.outer(rel @ n, n) + [-5.0, 0.0]
        np.testing.assert_allclose(run["gc"][on, 2 * leg], foot[:, 0], atol=1e-9)
    assert checked > 20
