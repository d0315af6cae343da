"""Evaluations of the model in the kernel: the generated A(q), b(q, qd, M, F) and tip
kinematics compiled, the generated code's sines and cosines shared where one evaluation
computes several of them (:mod:`biped_env.physics.compiled.trig`), and one evaluation of A
and b with the penalty branches frozen (:func:`evaluate`)."""

from __future__ import annotations

from biped_env.physics import generated as gen
from biped_env.physics.compiled.jit import as_tuple7, njit, row_tuple7
from biped_env.physics.compiled.layout import (CFG_BK, CFG_BX, CFG_BY, CFG_KK, CFG_KMAX, CFG_KMIN,
                                               CFG_KX, CFG_KY, CFG_MUK, CFG_MUS, CFG_PUSH_X, CFG_PUSH_Y)
from biped_env.physics.compiled.trig import share_trig
from biped_env.physics.penalties import contact_law, knee_law

# -- generated functions, compiled; inlined where an evaluation shares their trig ----------
mass_matrix = njit(inline="always")(share_trig(gen.mass_matrix))
rhs = njit(inline="always")(share_trig(gen.rhs))
tip_positions = njit(inline="always")(gen.tip_positions)
tip_jacobian = njit(inline="always")(gen.tip_jacobian)
tip_bias = njit(inline="always")(gen.tip_bias)
link_points = njit(gen.link_points)
energy_terms = njit(gen.energy)


# -- evaluations -------------------------------------------------------------------------
@njit(inline="always")
def tips(q, qd, pt, J, tv):
    """Tip positions and velocities ``tv`` (8,) = [xL, yL, xR, yR, vxL, vyL, vxR, vyR] and
    the tip Jacobian ``J`` (4, 7) at (q, qd)."""
    tips_of(as_tuple7(q), qd, pt, J, tv)


@njit(inline="always")
def tips_of(qt, qd, pt, J, tv):
    """:func:`tips` at the coordinates ``qt`` (a 7-tuple) and speeds ``qd`` (7 numbers)."""
    tip_positions(qt, pt, tv)
    tip_jacobian(qt, pt, J)
    for r in range(4):
        s = 0.0
        for c in range(7):
            s += J[r, c] * qd[c]
        tv[4 + r] = s



@njit(inline="always")
def evaluate(V, iq, iqd, moments, modes, known, fk, gc, ground, cfg, pt, A, b, J, tv, f,
              hints):
    """A(q) and b(q, qd, M, F) with the penalty branches ``modes`` frozen (the knee moments
    added to M, the tip forces F), as ``integrator.acceleration`` before its solve; q, qd
    are the rows ``iq``, ``iqd`` of ``V``.

    ``known``: the penalty forces are already known, ``fk`` (6,) = [F (4), knee moments
    (2)] (at the substep's start, where the branches were just decided from them).
    The one place where the generated functions are inlined: their sines and cosines of the
    same angles are computed once, the tips' included. ``J``, ``tv``, ``f`` (4,) are work
    arrays.
    """
    qt = row_tuple7(V, iq)
    qdt = row_tuple7(V, iqd)
    if known:
        for i in range(4):
            f[i] = fk[i]
        knee_l, knee_r = fk[4], fk[5]
    else:
        tips_of(qt, qdt, pt, J, tv)
        kk, bk, kmin, kmax = cfg[CFG_KK], cfg[CFG_BK], cfg[CFG_KMIN], cfg[CFG_KMAX]
        knee_l, side = knee_law(qt[5], qdt[5], kk, bk, kmin, kmax, False, modes[0])
        knee_r, side = knee_law(qt[6], qdt[6], kk, bk, kmin, kmax, False, modes[1])
        for leg in range(2):
            j = 2 + 3 * leg
            fx, fy = 0.0, 0.0
            if modes[j] != 0:
                fx, fy, _t, _n, _s, _a, _sl, k = contact_law(
                    ground, cfg[CFG_KY], cfg[CFG_BY], cfg[CFG_KX], cfg[CFG_BX], cfg[CFG_MUS],
                    cfg[CFG_MUK], tv[2 * leg], tv[2 * leg + 1], tv[4 + 2 * leg],
                    tv[5 + 2 * leg], gc[2 * leg], gc[2 * leg + 1], False, 1.0,
                    float(modes[j + 1]), float(modes[j + 2]), False, hints[leg])
                hints[leg] = k
            f[2 * leg] = fx
            f[2 * leg + 1] = fy
    mass_matrix(qt, pt, A)
    rhs(qt, qdt, (moments[0], moments[1], moments[2] + knee_l, moments[3] + knee_r),
         (f[0], f[1], f[2], f[3]), pt, b)
    # an external force on the torso's centre of mass: x0, y0 are its coordinates, so its
    # generalized force is the force itself on those two rows (integrator.acceleration)
    push_x, push_y = cfg[CFG_PUSH_X], cfg[CFG_PUSH_Y]
    if push_x != 0.0 or push_y != 0.0:
        b[0] += push_x
        b[1] += push_y


