"""Oracle tests of the equations of motion A(q) qdd = b(q, qd, M, F) (report ch. 2, App. A).

- A(q) against the report's Appendix A, transcribed by hand in ``tests/physics/appendix_a.py``;
- b(q, qd, M, F) against an independent Lagrangian built here with sympy's own mechanics
  (``sympy.physics.mechanics.LagrangesMethod``) from the point-mass positions of docs/MODEL.md,
  and against the terms of the report's b that survived text extraction;
- A symmetric positive definite; leg-tip kinematics against docs/MODEL.md's formulas and finite
  differences; the report's initial-state facts (docs/MODEL.md).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from sympy.physics import mechanics as me

from appendix_a import appendix_a
from biped_env import dynamics
from biped_env.physics.params import make_params
from conftest import random_q, random_robot

DEFAULT = make_params()
N_SAMPLES = 100


def _robots(rng: np.random.Generator, n: int) -> list[dict]:
    """The default robot first, then random ones."""
    d = DEFAULT.robot
    return [{"l": d.l, "r": d.r, "m": d.m}] + [random_robot(rng) for _ in range(n - 1)]


# --------------------------------------------------------------------------------------
# A(q) against Appendix A


def test_inertia_matrix_matches_appendix_a(rng):
    worst = 0.0
    for robot in _robots(rng, 4):
        for _ in range(N_SAMPLES):
            q = random_q(rng)
            want = appendix_a(q, robot["l"], robot["r"], robot["m"])
            got = dynamics.inertia_matrix(q, robot)
            worst = max(worst, float(np.max(np.abs(got - want))))
    print(f"worst |A - Appendix A| = {worst:.3e}")
    assert worst <= 1e-12


def test_appendix_a_transcription_is_not_trivially_satisfied(rng):
    # The comparison must notice a wrong constant: moving r0 of the transcription changes A.
    robot = _robots(rng, 1)[0]
    q = random_q(rng)
    r = np.array(robot["r"], float)
    r[0] += 1e-6
    assert np.max(np.abs(appendix_a(q, robot["l"], r, robot["m"])
                         - dynamics.inertia_matrix(q, robot))) > 1e-8


def test_inertia_matrix_symmetric_positive_definite(rng):
    smallest = np.inf
    for robot in _robots(rng, 10):
        for _ in range(20):
            A = dynamics.inertia_matrix(random_q(rng), robot)
            assert np.array_equal(A, A.T)
            smallest = min(smallest, float(np.linalg.eigvalsh(A)[0]))
            np.linalg.cholesky(A)  # raises if not positive definite
    assert smallest > 0.0


def test_inertia_matrix_smallest_eigenvalue_at_initial_state():
    # docs/MODEL.md: the knee mode makes A nearly singular, 1.1e-3 kg m^2 at the seed's state
    lam = np.linalg.eigvalsh(dynamics.inertia_matrix(DEFAULT.initstate.coordinates, DEFAULT.robot))
    assert lam[0] == pytest.approx(1.1e-3, rel=0.05)


# --------------------------------------------------------------------------------------
# b(q, qd, M, F) against an independent Lagrangian


def _lagrange_oracle():
    """Lambdified (A, b) from sympy.physics.mechanics, written from docs/MODEL.md's kinematics."""
    q = me.dynamicsymbols("x0 y0 alpha betaL betaR gammaL gammaR")
    x0, y0, a, bL, bR, cL, cR = q
    l0, l1, l2, r0, r1, r2, m0, m1, m2, g = sp.symbols("l0 l1 l2 r0 r1 r2 m0 m1 m2 g",
                                                       positive=True)
    moments = sp.symbols("ML1 MR1 ML2 MR2")
    forces = sp.symbols("FLx FLy FRx FRy")
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)

    def point(name, x, y):
        P = O.locatenew(name, x * N.x + y * N.y)
        P.set_vel(N, P.pos_from(O).dt(N))
        return P

    hip_x, hip_y = x0 - r0 * sp.sin(a), y0 - r0 * sp.cos(a)
    particles = [me.Particle("torso", point("torso", x0, y0), m0)]
    tips, frames = {}, {}
    # Link frames, rotated about N.z (counter-clockwise positive); the thigh points down
    # along phi = alpha - beta (clockwise), the shank along psi = phi + gamma.
    frames["T"] = N.orientnew("T", "Axis", (-a, N.z))
    for side, b, c in (("L", bL, cL), ("R", bR, cR)):
        phi, psi = a - b, a - b + c
        knee_x, knee_y = hip_x - l1 * sp.sin(phi), hip_y - l1 * sp.cos(phi)
        particles.append(me.Particle("thigh" + side, point(
            "thigh" + side, hip_x - r1 * sp.sin(phi), hip_y - r1 * sp.cos(phi)), m1))
        particles.append(me.Particle("shank" + side, point(
            "shank" + side, knee_x - r2 * sp.sin(psi), knee_y - r2 * sp.cos(psi)), m2))
        tips[side] = point("tip" + side, knee_x - l2 * sp.sin(psi), knee_y - l2 * sp.cos(psi))
        frames["th" + side] = N.orientnew("th" + side, "Axis", (-phi, N.z))
        frames["sh" + side] = N.orientnew("sh" + side, "Axis", (-psi, N.z))
    for p in particles:
        p.potential_energy = p.mass * g * p.point.pos_from(O).dot(N.y)
    lagrangian = me.Lagrangian(N, *particles)

    ML1, MR1, ML2, MR2 = moments
    FLx, FLy, FRx, FRy = forces
    # Each joint moment acts between its two links, positive on its own relative angle:
    # the thigh turns by +beta relative to the torso about N.z, the shank by -gamma
    # relative to the thigh about N.z.
    loads = [(tips["L"], FLx * N.x + FLy * N.y), (tips["R"], FRx * N.x + FRy * N.y),
             (frames["thL"], ML1 * N.z), (frames["T"], -ML1 * N.z),
             (frames["thR"], MR1 * N.z), (frames["T"], -MR1 * N.z),
             (frames["shL"], -ML2 * N.z), (frames["thL"], ML2 * N.z),
             (frames["shR"], -MR2 * N.z), (frames["thR"], MR2 * N.z)]
    lm = me.LagrangesMethod(lagrangian, q, forcelist=loads, frame=N)
    lm.form_lagranges_equations()

    qs, vs = sp.symbols("q0:7"), sp.symbols("v0:7")
    sub = {qi.diff(me.dynamicsymbols._t): vi for qi, vi in zip(q, vs)}
    sub.update(zip(q, qs))
    consts = (l0, l1, l2, r0, r1, r2, m0, m1, m2, g)
    A = sp.lambdify([qs, consts], lm.mass_matrix.subs(sub), "numpy")
    b = sp.lambdify([qs, vs, moments, forces, consts], lm.forcing.subs(sub), "numpy")
    return A, b


@pytest.fixture(scope="module")
def oracle():
    return _lagrange_oracle()


def _consts(robot: dict, g: float) -> np.ndarray:
    return np.concatenate([robot["l"], robot["r"], robot["m"], [g]])


@pytest.mark.slow
def test_rhs_matches_lagrange_oracle(oracle, rng):
    _, b_oracle = oracle
    worst, worst_rel = 0.0, 0.0
    for robot in _robots(rng, 4):
        for i in range(N_SAMPLES):
            g = 9.81 if i % 2 == 0 else rng.uniform(0.0, 20.0)
            q = random_q(rng)
            qd = rng.uniform(-5.0, 5.0, 7)
            M = rng.uniform(-100.0, 100.0, 4)
            F = rng.uniform(-500.0, 500.0, 4)
            want = np.asarray(b_oracle(q, qd, M, F, _consts(robot, g)), float).ravel()
            got = dynamics.rhs(q, qd, M, F, robot, g)
            err = float(np.max(np.abs(got - want)))
            worst = max(worst, err)
            worst_rel = max(worst_rel, err / max(1.0, float(np.max(np.abs(want)))))
    print(f"worst |b - Lagrange oracle| = {worst:.3e} (relative {worst_rel:.3e})")
    assert worst <= 1e-10


def test_mass_matrix_matches_lagrange_oracle(oracle, rng):
    A_oracle, _ = oracle
    for robot in _robots(rng, 3):
        for _ in range(20):
            q = random_q(rng)
            want = np.asarray(A_oracle(q, _consts(robot, 9.81)), float)
            np.testing.assert_allclose(dynamics.inertia_matrix(q, robot), want, rtol=0, atol=1e-12)


def test_forward_dynamics_solves_the_equations(rng):
    robot = random_robot(rng)
    q, qd = random_q(rng), rng.uniform(-3, 3, 7)
    M, F = rng.uniform(-20, 20, 4), rng.uniform(-100, 100, 4)
    qdd = dynamics.forward_dynamics(q, qd, M, F, robot)
    np.testing.assert_allclose(dynamics.inertia_matrix(q, robot) @ qdd,
                               dynamics.rhs(q, qd, M, F, robot), rtol=1e-10, atol=1e-10)


def test_moments_enter_their_own_coordinates(rng):
    # docs/MODEL.md: Q = [0, 0, 0, ML1, MR1, ML2, MR2]
    robot = random_robot(rng)
    q, qd = random_q(rng), rng.uniform(-3, 3, 7)
    M = np.array([1.5, -2.0, 3.25, -4.5])
    diff = dynamics.rhs(q, qd, M, np.zeros(4), robot) - dynamics.rhs(q, qd, np.zeros(4),
                                                                   np.zeros(4), robot)
    np.testing.assert_allclose(diff, [0, 0, 0, *M], rtol=0, atol=1e-12)


def test_tip_forces_enter_through_the_tip_jacobian(rng):
    robot = random_robot(rng)
    q, qd = random_q(rng), rng.uniform(-3, 3, 7)
    F = rng.uniform(-100, 100, 4)
    diff = dynamics.rhs(q, qd, np.zeros(4), F, robot) - dynamics.rhs(q, qd, np.zeros(4),
                                                                   np.zeros(4), robot)
    J = _tip_jacobian_fd(q, robot)
    np.testing.assert_allclose(diff, J.T @ F, rtol=0, atol=1e-6)


@pytest.mark.parametrize("bad", [dict(q=np.zeros(6)), dict(qd=np.zeros(8)),
                                 dict(moments=np.zeros(3)), dict(forces=np.zeros((2, 2)))])
def test_rhs_rejects_wrong_shapes(bad):
    args = dict(q=np.zeros(7), qd=np.zeros(7), moments=np.zeros(4), forces=np.zeros(4))
    args.update(bad)
    with pytest.raises(ValueError, match=next(iter(bad))):
        dynamics.rhs(args["q"], args["qd"], args["moments"], args["forces"], DEFAULT.robot)


# --------------------------------------------------------------------------------------
# The legible terms of the report's b (Appendix A). The report's b is garbled after b2
# and cut off in b4, with lines repeated or misread, so only whole coefficients that
# can be read are checked. b is quadratic in qd: with g = 0, M = 0, F = 0 the coefficient
# of qd_j^2 is b(q, e_j) and that of qd_j qd_k is b(e_j + e_k) - b(e_j) - b(e_k).

X0, Y0, AL, BL, BR, CL, CR = range(7)


def _velocity_coefficient(q, robot, j, k):
    def c(qd):
        return dynamics.rhs(q, qd, np.zeros(4), np.zeros(4), robot, g=0.0)
    ej, ek = np.eye(7)[j], np.eye(7)[k]
    if j == k:
        return c(ej)
    return c(ej + ek) - c(ej) - c(ek)


def _angles(q):
    a, bL, bR, cL, cR = q[2:]
    return dict(a=a, phiL=a - bL, phiR=a - bR, psiL=a - bL + cL, psiR=a - bR + cR,
                bL=bL, bR=bR, cL=cL, cR=cR)


def _report_b_coefficients(q, robot):
    """(row, j, k, value) for report terms ``b_row ∋ value * qd_j qd_k``."""
    l1 = robot["l"][1]
    r0, r1, r2 = robot["r"]
    m0, m1, m2 = robot["m"]
    s = _angles(q)
    sin, cos = np.sin, np.cos
    return [
        # b1: "-2 alphad^2 m1 r0 sin(alpha) ... - alphad^2 l1 m2 sin(alpha - betaL) ...": all
        # alphad^2 terms are legible except the m2 r0 one, read from b2's (2 m1 + 2 m2) r0.
        (X0, AL, AL, -(2 * m1 + 2 * m2) * r0 * sin(s["a"])
         - (l1 * m2 + m1 * r1) * (sin(s["phiL"]) + sin(s["phiR"]))
         - m2 * r2 * (sin(s["psiL"]) + sin(s["psiR"]))),
        (X0, BL, BL, -(l1 * m2 + m1 * r1) * sin(s["phiL"]) - m2 * r2 * sin(s["psiL"])),
        (X0, BR, BR, -(l1 * m2 + m1 * r1) * sin(s["phiR"]) - m2 * r2 * sin(s["psiR"])),
        (X0, CL, CL, -m2 * r2 * sin(s["psiL"])),
        (X0, CR, CR, -m2 * r2 * sin(s["psiR"])),
        (X0, AL, CL, -2 * m2 * r2 * sin(s["psiL"])),
        (X0, AL, CR, -2 * m2 * r2 * sin(s["psiR"])),
        (X0, BR, CR, 2 * m2 * r2 * sin(s["psiR"])),
        # b2: the last line "-(alphad betaLd (-2 l1 m2 - 2 m1 r1) + ...) cos(alpha - betaL)"
        # and the gammad cross terms; "2 betad betaRd m1 r1 cos(alpha - betaR)" and
        # "2 betad betaRd m2 r2 cos(alpha - betaR + gammaR)" read with alphad for betad.
        (Y0, AL, CL, -2 * m2 * r2 * cos(s["psiL"])),
        (Y0, AL, CR, -2 * m2 * r2 * cos(s["psiR"])),
        (Y0, BR, CR, 2 * m2 * r2 * cos(s["psiR"])),
        (Y0, AL, BR, 2 * (l1 * m2 + m1 * r1) * cos(s["phiR"]) + 2 * m2 * r2 * cos(s["psiR"])),
        # b4: "- alphad^2 m1 r0 r1 sin(betaL) - alpha^2 m2 r0 r2 sin(betaL - gammaL)"; its
        # "g l1 m2 r0 sin(betaL)" is read as the missing "- alphad^2 l1 m2 r0 sin(betaL)".
        (BL, AL, AL, -(m1 * r0 * r1 + l1 * m2 * r0) * sin(s["bL"])
         - m2 * r0 * r2 * sin(s["bL"] - s["cL"])),
    ]


def test_rhs_velocity_terms_match_report(rng):
    for robot in _robots(rng, 4):
        for _ in range(10):
            q = random_q(rng)
            for row, j, k, want in _report_b_coefficients(q, robot):
                got = _velocity_coefficient(q, robot, j, k)[row]
                assert got == pytest.approx(want, abs=1e-12), (row, j, k)


def test_rhs_gravity_and_force_terms_match_report(rng):
    for robot in _robots(rng, 4):
        l1, l2 = robot["l"][1:]
        r0, r1, r2 = robot["r"]
        m0, m1, m2 = robot["m"]
        for _ in range(10):
            q = random_q(rng)
            g = rng.uniform(1.0, 20.0)
            F = rng.uniform(-100, 100, 4)
            FLx, FLy, FRx, FRy = F
            ML1 = rng.uniform(-10, 10)
            M = np.array([ML1, 0.0, 0.0, 0.0])
            zero = np.zeros(7)
            grav = dynamics.rhs(q, zero, np.zeros(4), np.zeros(4), robot, g)
            load = dynamics.rhs(q, zero, M, F, robot, g=0.0)
            s = _angles(q)
            sin, cos = np.sin, np.cos
            # b1 "+ F_Rx ... + F_Lx": complete
            assert load[X0] == pytest.approx(FLx + FRx, abs=1e-12)
            # b2 "+ F_Ly ... - 2 g m1 ... - g m0": the F_Ry and -2 g m2 terms are lost (A22 has
            # m0 + 2 m1 + 2 m2, b1 has both tips' forces)
            assert grav[Y0] == pytest.approx(-g * (m0 + 2 * m1 + 2 * m2), abs=1e-12)
            assert load[Y0] == pytest.approx(FLy + FRy, abs=1e-12)
            # b4 "M_L1 + F_Lx l1 cos(alpha - betaL) + F_Lx l2 cos(alpha - betaL + gammaL)
            # - F_Ly l1 sin(alpha - betaL)": the line is cut off before "- F_Ly l2 sin(psiL)"
            # (docs/MODEL.md), and no right-leg force acts on betaL.
            want4 = (ML1 + FLx * l1 * cos(s["phiL"]) + FLx * l2 * cos(s["psiL"])
                     - FLy * l1 * sin(s["phiL"]) - FLy * l2 * sin(s["psiL"]))
            assert load[BL] == pytest.approx(want4, abs=1e-12)

            # b3: its force and gravity terms are legible except those with r0 sin(alpha)
            # (lost in the garbled lines); they vanish at alpha = 0, where the legible terms
            # are the whole of them.
            q0 = q.copy()
            q0[AL] = 0.0
            s = _angles(q0)
            load3 = dynamics.rhs(q0, zero, np.zeros(4), F, robot, g=0.0)[AL]
            want3 = (FRy * l2 * sin(s["psiR"]) - FLx * l1 * cos(s["phiL"])
                     - FRx * l1 * cos(s["phiR"]) - FLx * l2 * cos(s["psiL"])
                     + FLy * l1 * sin(s["phiL"]) + FLy * l2 * sin(s["psiL"])
                     + FRy * l1 * sin(s["phiR"]) - (FLx * r0 + FRx * r0) * cos(s["a"])
                     - FRx * l2 * cos(s["psiR"]))
            assert load3 == pytest.approx(want3, abs=1e-12)
            grav3 = dynamics.rhs(q0, zero, np.zeros(4), np.zeros(4), robot, g)[AL]
            # "- g m2 r2 sin(psiR)" appears twice (a repeated line); counted once
            want3 = (-g * m2 * r2 * sin(s["psiR"]) - g * m2 * r2 * sin(s["psiL"])
                     - g * l1 * m2 * sin(s["phiR"]) - g * m1 * r1 * sin(s["phiR"])
                     - g * l1 * m2 * sin(s["phiL"]) - g * m1 * r1 * sin(s["phiL"]))
            assert grav3 == pytest.approx(want3, abs=1e-12)


# --------------------------------------------------------------------------------------
# Leg-tip kinematics and energy


def _model_md_points(q, robot):
    """Torso, hip, knees, tips and link centres of mass from docs/MODEL.md's formulas."""
    x0, y0, a, bL, bR, cL, cR = q
    l0, l1, l2 = robot["l"]
    r0, r1, r2 = robot["r"]
    hip = np.array([x0 - r0 * np.sin(a), y0 - r0 * np.cos(a)])
    out = {"torso": np.array([x0, y0]), "hip": hip,
           "top": hip + l0 * np.array([np.sin(a), np.cos(a)])}
    for side, b, c in (("L", bL, cL), ("R", bR, cR)):
        phi, psi = a - b, a - b + c
        dphi, dpsi = np.array([np.sin(phi), np.cos(phi)]), np.array([np.sin(psi), np.cos(psi)])
        knee = hip - l1 * dphi
        out["knee" + side] = knee
        out["tip" + side] = knee - l2 * dpsi
        out["thigh" + side] = hip - r1 * dphi
        out["shank" + side] = knee - r2 * dpsi
    return out


def _tip_jacobian_fd(q, robot, h=1e-6):
    J = np.empty((4, 7))
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        J[:, j] = (dynamics.tip_positions(q + e, robot)
                   - dynamics.tip_positions(q - e, robot)) / (2 * h)
    return J


def test_tip_positions_and_link_points_match_model_md(rng):
    for robot in _robots(rng, 4):
        for _ in range(25):
            q = random_q(rng)
            pts = _model_md_points(q, robot)
            np.testing.assert_allclose(dynamics.tip_positions(q, robot),
                                       np.concatenate([pts["tipL"], pts["tipR"]]), atol=1e-13)
            want = np.array([pts[k] for k in ("top", "torso", "hip", "kneeL", "tipL", "kneeR",
                                               "tipR")])
            np.testing.assert_allclose(dynamics.link_points(q, robot), want, atol=1e-13)


def test_tip_velocities_match_finite_differences(rng):
    h = 1e-6
    for robot in _robots(rng, 4):
        for _ in range(25):
            q, qd = random_q(rng), rng.uniform(-3, 3, 7)
            fd = (dynamics.tip_positions(q + h * qd, robot)
                  - dynamics.tip_positions(q - h * qd, robot)) / (2 * h)
            np.testing.assert_allclose(dynamics.tip_velocities(q, qd, robot), fd, atol=1e-7)
            np.testing.assert_allclose(dynamics.tip_jacobian(q, robot), _tip_jacobian_fd(q, robot),
                                       atol=1e-7)


def test_tip_accelerations_match_finite_differences(rng):
    # along the path q + t qd + t^2 qdd / 2 the tips' acceleration at t = 0 is J qdd + Jdot qd
    h = 1e-4
    for robot in _robots(rng, 4):
        for _ in range(25):
            q, qd, qdd = random_q(rng), rng.uniform(-3, 3, 7), rng.uniform(-30, 30, 7)
            pos = [dynamics.tip_positions(q + t * qd + 0.5 * t * t * qdd, robot)
                   for t in (-h, 0.0, h)]
            fd = (pos[0] - 2 * pos[1] + pos[2]) / (h * h)
            np.testing.assert_allclose(dynamics.tip_accelerations(q, qd, qdd, robot), fd,
                                       atol=1e-4)


def test_energy_matches_independent_sum(rng):
    # T from the transcribed Appendix A matrix, V from docs/MODEL.md's centres of mass
    for robot in _robots(rng, 4):
        for _ in range(25):
            q, qd = random_q(rng), rng.uniform(-3, 3, 7)
            g = rng.uniform(1.0, 20.0)
            pts = _model_md_points(q, robot)
            m0, m1, m2 = robot["m"]
            V = g * (m0 * pts["torso"][1] + m1 * (pts["thighL"][1] + pts["thighR"][1])
                     + m2 * (pts["shankL"][1] + pts["shankR"][1]))
            T = 0.5 * qd @ appendix_a(q, robot["l"], robot["r"], robot["m"]) @ qd
            np.testing.assert_allclose(dynamics.energy_terms(q, qd, robot, g), [T, V],
                                       rtol=1e-12, atol=1e-12)
            assert dynamics.energy(q, qd, robot, g) == pytest.approx(T + V, rel=1e-12, abs=1e-12)


def test_initial_state_facts_of_model_md():
    # docs/MODEL.md: left tip 1.00 cm below the ground, right 0.03 cm; x = -0.093 and 0.224;
    # energy 102.129 J (ground at y = 0)
    q, qd = DEFAULT.initstate.coordinates, DEFAULT.initstate.speeds
    xL, yL, xR, yR = dynamics.tip_positions(q, DEFAULT.robot)
    assert round(yL * 100, 2) == -1.00
    assert round(yR * 100, 2) == -0.03
    assert round(xL, 3) == -0.093
    assert round(xR, 3) == 0.224
    assert round(dynamics.energy(q, qd, DEFAULT.robot, DEFAULT.g), 3) == 102.129
