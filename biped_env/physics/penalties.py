"""The penalty laws of the model, written once: the ground contact (report 2.2, B.1 Ground
contact) and the knee-angle limiter (report 2.3, B.1 Knee stopper), per tip and per knee,
with the branch each one is on and the derivatives of the active branch.

Knee limiter: below ``min`` a spring-damper moment ``kk (min - gamma) - bk gammadot`` while
it is positive, above ``max`` the moment ``kk (max - gamma) - bk gammadot`` while it is
negative, zero inside the range.

Ground contact, in the frame of the ground segment under the tip (x' along it, y' along its
upward normal): the normal force ``Fn = -ky y' - by y'dot`` while y' < 0, kept >= 0; the
tangential force while sticking ``Ft = -kx d - bx x'dot``, d the tip's distance along the
ground from its anchor; where ``|Ft| > mus Fn`` the tip slides with ``|Ft| = muk Fn``
opposing its motion (at rest: in the sticking force's direction), and the anchor follows the
tip. The touch sensor is 1 while y' < 0. The contact memory per leg is (anchor, sliding)
(see :mod:`biped_env.physics.contact`).

An integrator decides each branch at the start of a substep and freezes it over the
substep, so that the forces are smooth within it: every law takes ``decide`` (decide the
branch here) or the frozen branch.

The functions are written in the subset numba compiles (:data:`JITABLE`): the reference
integrator calls them through :mod:`biped_env.physics.contact` and
:mod:`biped_env.physics.knees`, and the kernel compiles them, so that both backends run the
same law, operation for operation.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics.groundtable import arc_length_at, tip_frame, x_at_arc_length


def knee_law(gamma: float, gammadot: float, kk: float, bk: float, kmin: float, kmax: float,
             decide: bool, m_side: int) -> tuple[float, int]:
    """One knee's limiter moment (N m) at angle ``gamma`` (rad) and rate ``gammadot`` (rad/s),
    and its branch ``side`` (-1 below ``kmin``, 0 off, +1 above ``kmax``): decided here
    where ``decide``, else ``m_side``. Its derivatives: :func:`knee_derivatives`."""
    if decide:
        side = 0
        if gamma < kmin:
            if kk * (kmin - gamma) - bk * gammadot > 0.0:
                side = -1
        elif gamma > kmax:
            if kk * (kmax - gamma) - bk * gammadot < 0.0:
                side = 1
    else:
        side = m_side
    if side == 0:
        return 0.0, 0
    limit = kmin if side < 0 else kmax
    return kk * (limit - gamma) - bk * gammadot, side


def knee_derivatives(kk: float, bk: float, side: int) -> tuple[float, float]:
    """The derivatives of a knee's limiter moment by gamma and by gammadot on the branch
    ``side`` (:func:`knee_law`): ``(-kk, -bk)`` where the limiter is on, zeros where off."""
    if side == 0:
        return 0.0, 0.0
    return -kk, -bk


def contact_law(ground: np.ndarray, ky: float, by: float, kx: float, bx: float, mus: float,
                muk: float, px: float, py: float, vx: float, vy: float, anchor: float,
                sliding: float, decide: bool, m_touch: float, m_normal: float, m_sign: float,
                memory: bool, hint: int):
    """One tip's force at position (px, py) and velocity (vx, vy) (world, m and m/s) on the
    ground table ``ground``, with that leg's contact memory ``anchor`` (world x of the anchor
    point, m) and ``sliding`` (1 while sliding or off the ground: the anchor is set anew).

    ``decide``: decide the branch here, else use ``(m_touch, m_normal, m_sign)`` (touching,
    normal force on, slide sign -1/0/+1); ``memory``: also compute the contact memory the tip
    carries on from this state (else ``anchor`` is returned); ``hint``: a guess of the ground
    segment (-1 for none).

    Returns ``(fx, fy, touch, normal_on, sign, new_anchor, new_sliding, k)``: the world force
    (N), the branch, the memory carried on, and the ground segment under the tip.
    """
    k, tx, ty, s_tip, yp, xpd, ypd = tip_frame(ground, px, py, vx, vy, hint)
    if decide:
        touch = 1.0 if yp < 0.0 else 0.0
    else:
        touch = m_touch
    if touch == 0.0:
        new_anchor = x_at_arc_length(ground, s_tip, k) if memory else anchor
        return 0.0, 0.0, 0.0, 0.0, 0.0, new_anchor, 1.0, k
    fn = -ky * yp - by * ypd
    if decide:
        normal_on = 1.0 if fn > 0.0 else 0.0
    else:
        normal_on = m_normal
    if normal_on == 0.0:
        fn = 0.0
    reset = sliding != 0.0
    d = 0.0 if reset else s_tip - arc_length_at(ground, anchor, k)
    ft = -kx * d - bx * xpd
    if decide:
        if abs(ft) > mus * fn:
            # kinetic friction opposes the tip's motion (the sticking force's sign at rest)
            if xpd != 0.0:
                sign = -1.0 if xpd > 0 else 1.0
            else:
                sign = 1.0 if ft > 0 else -1.0
        else:
            sign = 0.0
    else:
        sign = m_sign
    new_anchor = anchor
    if sign != 0.0:
        ft = sign * muk * fn
        if memory:
            new_anchor = x_at_arc_length(ground, s_tip, k)
        new_sliding = 1.0
    else:
        if memory and reset:
            new_anchor = x_at_arc_length(ground, s_tip, k)
        new_sliding = 0.0
    fx = ft * tx + fn * -ty
    fy = ft * ty + fn * tx
    return fx, fy, 1.0, normal_on, sign, new_anchor, new_sliding, k


def contact_derivatives(tx: float, ty: float, normal_on: float, sign: float, reset: bool,
                        ky: float, by: float, kx: float, bx: float, muk: float):
    """The derivatives of a touching tip's world force (:func:`contact_law`) on the branch
    ``(normal_on, sign)``, by the tip's position and velocity, on a segment of unit tangent
    (tx, ty); ``reset``: the anchor is being set (the sliding flag is 1), so that the
    sticking force has no spring term yet.

    Returns ``(dp00, dp01, dp10, dp11, dv00, dv01, dv10, dv11)``: ``dp[a][c]`` = d(force
    component a) / d(position component c), ``dv`` the same by velocity.
    """
    nx, ny = -ty, tx
    if normal_on != 0.0:
        dfn_p0, dfn_p1 = -ky * nx, -ky * ny
        dfn_v0, dfn_v1 = -by * nx, -by * ny
    else:
        dfn_p0 = dfn_p1 = dfn_v0 = dfn_v1 = 0.0
    if sign != 0.0:
        c = sign * muk
        dft_p0, dft_p1 = c * dfn_p0, c * dfn_p1
        dft_v0, dft_v1 = c * dfn_v0, c * dfn_v1
    else:
        if reset:
            dft_p0 = dft_p1 = 0.0
        else:
            dft_p0, dft_p1 = -kx * tx, -kx * ty
        dft_v0, dft_v1 = -bx * tx, -bx * ty
    return (tx * dft_p0 + nx * dfn_p0, tx * dft_p1 + nx * dfn_p1,
            ty * dft_p0 + ny * dfn_p0, ty * dft_p1 + ny * dfn_p1,
            tx * dft_v0 + nx * dfn_v0, tx * dft_v1 + nx * dfn_v1,
            ty * dft_v0 + ny * dfn_v0, ty * dft_v1 + ny * dfn_v1)


#: The functions compiled code may call (registered by :mod:`biped_env.physics.compiled`).
JITABLE = (knee_law, knee_derivatives, contact_law, contact_derivatives)
