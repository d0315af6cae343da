"""The penalty forces of a state in the kernel: the laws of :mod:`biped_env.physics.penalties`
for both knees and both tips (:func:`penalties`), with the branches they are on, and the
derivatives of the generalized penalty forces by q and qd on given branches
(:func:`penalty_jacobians`)."""

from __future__ import annotations

from biped_env.physics.compiled.jit import njit
from biped_env.physics.compiled.layout import (CFG_BK, CFG_BX, CFG_BY, CFG_KK, CFG_KMAX, CFG_KMIN,
                                               CFG_KX, CFG_KY, CFG_MUK, CFG_MUS)
from biped_env.physics.penalties import contact_derivatives, contact_law, knee_derivatives, knee_law


@njit(inline="always")
def penalties(q, qd, tv, gc, ground, cfg, decide, modes, force, knee, newgc, segt, hints):
    """Knee moments (2,) and tip forces (4,) at a state whose tip positions and velocities are
    ``tv`` (8,) = [xL, yL, xR, yR, vxL, vyL, vxR, vyR]; decide the branches into ``modes``
    or use them; with ``newgc`` (not None) also the contact memory carried on; ``segt`` (4,)
    receives each tip's segment tangent."""
    kk, bk, kmin, kmax = cfg[CFG_KK], cfg[CFG_BK], cfg[CFG_KMIN], cfg[CFG_KMAX]
    for i in range(2):
        m, side = knee_law(q[5 + i], qd[5 + i], kk, bk, kmin, kmax, decide, modes[i])
        knee[i] = m
        modes[i] = side
    for leg in range(2):
        j = 2 + 3 * leg
        fx, fy, touch, normal_on, sign, anchor, sliding, k = contact_law(
            ground, cfg[CFG_KY], cfg[CFG_BY], cfg[CFG_KX], cfg[CFG_BX], cfg[CFG_MUS], cfg[CFG_MUK],
            tv[2 * leg], tv[2 * leg + 1], tv[4 + 2 * leg], tv[5 + 2 * leg],
            gc[2 * leg], gc[2 * leg + 1], decide, float(modes[j]), float(modes[j + 1]),
            float(modes[j + 2]), newgc is not None, hints[leg])
        hints[leg] = k
        force[2 * leg] = fx
        force[2 * leg + 1] = fy
        modes[j], modes[j + 1], modes[j + 2] = int(touch), int(normal_on), int(sign)
        segt[2 * leg] = ground[3, k]
        segt[2 * leg + 1] = ground[4, k]
        if newgc is not None:
            newgc[2 * leg] = anchor
            newgc[2 * leg + 1] = sliding


@njit(inline="always")
def _leg_column(n, leg):
    """The n-th (0 .. 4) of the coordinates a leg's tip depends on: x0, y0, alpha, then the
    leg's beta and gamma."""
    if n < 3:
        return n
    return 3 + leg if n == 3 else 5 + leg


@njit(inline="always")
def penalty_jacobians(modes, J, segt, gc, cfg, K, D):
    """K = d(penalty forces)/dq, D = d/dqd (7, 7) of the branches ``modes`` (the active
    branches' derivatives, without the change of the tip Jacobian, as the reference)."""
    for i in range(7):
        for j in range(7):
            K[i, j] = 0.0
            D[i, j] = 0.0
    for i in range(2):
        K[5 + i, 5 + i], D[5 + i, 5 + i] = knee_derivatives(cfg[CFG_KK], cfg[CFG_BK], modes[i])
    for leg in range(2):
        j = 2 + 3 * leg
        if modes[j] == 0:
            continue
        # d(force)/d(tip position, velocity) (2, 2): row a = force component
        dp00, dp01, dp10, dp11, dv00, dv01, dv10, dv11 = contact_derivatives(
            segt[2 * leg], segt[2 * leg + 1], float(modes[j + 1]), float(modes[j + 2]),
            gc[2 * leg + 1] != 0.0, cfg[CFG_KY], cfg[CFG_BY], cfg[CFG_KX], cfg[CFG_BX],
            cfg[CFG_MUK])
        r = 2 * leg
        # K += Jl^T dp Jl, Jl = J[r:r+2] (2, 7), over the five columns where Jl is not zero
        # (x0, y0, alpha and the leg's own beta and gamma: the rest add exact zeros)
        for cc in range(5):
            c = _leg_column(cc, leg)
            g0 = dp00 * J[r, c] + dp01 * J[r + 1, c]
            g1 = dp10 * J[r, c] + dp11 * J[r + 1, c]
            h0 = dv00 * J[r, c] + dv01 * J[r + 1, c]
            h1 = dv10 * J[r, c] + dv11 * J[r + 1, c]
            for ii in range(5):
                i = _leg_column(ii, leg)
                K[i, c] += J[r, i] * g0 + J[r + 1, i] * g1
                D[i, c] += J[r, i] * h0 + J[r + 1, i] * h1

