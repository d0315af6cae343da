"""Per-env rules of the biped env as pure functions: ground lookup, health, reward, observation.

Both envs compute these the same way, operation for operation: the single env
(:class:`biped_env.envs.env.FiveLinkBipedEnv`) calls them as plain Python, and the vector env
(:class:`biped_env.envs.vector.FiveLinkBipedVectorEnv`) has them compiled into its numba kernel
(:mod:`biped_env.physics.compiled.kernel`). They are ordinary Python functions, written in the subset numba
compiles; the kernel registers each one in :data:`JITABLE` with
``numba.extending.register_jitable``, so that this module does not import numba.

The ground is passed as a ``ground_table`` (5, N) float64 array, rows
``[x, y, s, tx, ty]``: the ground points (m), each point's arc length from the first (m), and
the unit tangent of the segment that starts at the point (the last column repeats the last
segment's); :func:`ground_table` builds it. Arrays are numpy float64 arrays throughout.
"""

from __future__ import annotations

import math

import numpy as np

#: Above these the state is called diverged (m/s or rad/s; m or rad): far past anything a
#: fall reaches, well before overflow.
DIVERGED_SPEED = 1.0e4
DIVERGED_POSITION = 1.0e4

#: Rows of :func:`link_points`'s output that must stay above the ground: hip, left knee,
#: right knee.
JOINTS_ABOVE_GROUND = (2, 3, 5)


def ground_table(x: np.ndarray, y: np.ndarray, s: np.ndarray, tx: np.ndarray,
                 ty: np.ndarray) -> np.ndarray:
    """Pack a ground polyline (points ``x``, ``y`` and arc lengths ``s``, shape (N,); segment
    tangents ``tx``, ``ty``, shape (N-1,)) into the (5, N) table the functions here read."""
    n = x.shape[0]
    table = np.empty((5, n))
    table[0], table[1], table[2] = x, y, s
    table[3, :n - 1], table[4, :n - 1] = tx, ty
    table[3, n - 1], table[4, n - 1] = tx[n - 2], ty[n - 2]
    return table


def ground_segment(table: np.ndarray, row: int, v: float, hint: int) -> int:
    """Index k of the last column with ``table[row, k] <= v``, kept in [0, N-2]; NaN gives N-2.

    ``table[row]`` (N,) is ascending (row 0, ground x, or row 2, arc length). The same index
    as ``numpy.searchsorted(table[row], v, side="right") - 1`` clipped to [0, N-2]. ``hint``
    (-1 for none) is a guess, tried with its right and left neighbours before a bisection.
    """
    n = table.shape[1]
    last = n - 2
    if 0 <= hint <= last:
        k = hint
        if (k == 0 or table[row, k] <= v) and (k == last or v < table[row, k + 1]):
            return k
        k = hint + 1
        if k <= last and table[row, k] <= v and (k == last or v < table[row, k + 1]):
            return k
        k = hint - 1
        if k >= 0 and (k == 0 or table[row, k] <= v) and v < table[row, k + 1]:
            return k
    if v != v:
        return last
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if table[row, mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), last)


def ground_height(table: np.ndarray, xw: float) -> float:
    """Height (m) of the ground at world x ``xw`` (m); the end segments extend beyond."""
    k = ground_segment(table, 0, xw, -1)
    return table[1, k] + (xw - table[0, k]) * table[4, k] / table[3, k]


def joint_below_ground(points: np.ndarray, table: np.ndarray) -> bool:
    """True if the hip or a knee is at or below the ground; ``points`` (7, 2) as
    :func:`biped_env.physics.dynamics.link_points` returns them (m)."""
    for idx in JOINTS_ABOVE_GROUND:
        if points[idx, 1] <= ground_height(table, points[idx, 0]):
            return True
    return False


def is_healthy(q: np.ndarray, points: np.ndarray, table: np.ndarray, z_low: float,
               z_high: float, angle_low: float, angle_high: float) -> bool:
    """The env's health rule: the torso's height above the ground under it,
    y0 - ground(x0) with (x0, y0) = q[0:2], in (z_low, z_high) (m); the torso angle
    alpha = q[2] in (angle_low, angle_high) (rad); hip and knees above the ground. (On the
    default flat ground at height 0 the height is y0 itself, as Walker2d-v5's.)"""
    z = q[1] - ground_height(table, q[0])
    return (z_low < z < z_high and angle_low < q[2] < angle_high
            and not joint_below_ground(points, table))


def is_diverged(q: np.ndarray, qd: np.ndarray) -> bool:
    """True for a non-finite state, or one past the divergence bounds; q, qd (7,)."""
    for i in range(q.shape[0]):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i])):
            return True
    for i in range(q.shape[0]):
        if not (abs(qd[i]) < DIVERGED_SPEED and abs(q[i]) < DIVERGED_POSITION):
            return True
    return False


def reward_terms(x_velocity: float, action: np.ndarray, healthy: bool,
                 forward_reward_weight: float, ctrl_cost_weight: float,
                 healthy_reward: float) -> tuple[float, float, float, float]:
    """``(reward, reward_forward, reward_ctrl, reward_survive)`` as Walker2d-v5: the forward
    speed (m/s) weighted, the squared clipped action (4,) weighted, the survive bonus while
    healthy; the reward is their sum."""
    squares = 0.0
    for i in range(action.shape[0]):
        squares += action[i] * action[i]
    reward_forward = forward_reward_weight * x_velocity
    reward_ctrl = -ctrl_cost_weight * squares
    reward_survive = healthy_reward if healthy else 0.0
    reward = reward_forward + reward_ctrl + reward_survive
    return reward, reward_forward, reward_ctrl, reward_survive


def observation(q: np.ndarray, qd: np.ndarray, touch: np.ndarray, exclude_x0: bool,
                out: np.ndarray) -> None:
    """The observation [q, qd, s_L, s_R] (16,), or without x0 (15,), into ``out``."""
    start = 1 if exclude_x0 else 0
    j = 0
    for i in range(start, 7):
        out[j] = q[i]
        j += 1
    for i in range(7):
        out[j] = qd[i]
        j += 1
    out[j] = touch[0]
    out[j + 1] = touch[1]


def tip_frame(table: np.ndarray, x: float, y: float, vx: float, vy: float, hint: int):
    """A tip at (x, y) moving at (vx, vy) in the frame of the ground segment under it:
    ``(k, tx, ty, s_tip, yp, xpd, ypd)``, the segment's index (``hint`` as for
    :func:`ground_segment`) and unit tangent, the arc length of the tip's foot point, its
    distance above the segment and its rates along and away from it (m, m/s)."""
    k = ground_segment(table, 0, x, hint)
    tx = table[3, k]
    ty = table[4, k]
    relx = x - table[0, k]
    rely = y - table[1, k]
    xp = tx * relx + ty * rely
    yp = -ty * relx + tx * rely
    xpd = tx * vx + ty * vy
    ypd = -ty * vx + tx * vy
    return k, tx, ty, table[2, k] + xp, yp, xpd, ypd


def arc_length_at(table: np.ndarray, xw: float, hint: int) -> float:
    """Arc length (m) of the ground point at world x ``xw`` (``hint`` as for
    :func:`ground_segment`)."""
    k = ground_segment(table, 0, xw, hint)
    return table[2, k] + (xw - table[0, k]) / table[3, k]


def _crossing(g0: float, g1: float, best: float) -> float:
    """The smaller of ``best`` and the zero (as a fraction) of the line from g0 to g1."""
    if g0 != g1:
        u = g0 / (g0 - g1)
        if 0.0 <= u < best:
            return u
    return best


def switch_fraction(q0: np.ndarray, qd0: np.ndarray, qdd0: np.ndarray, tv0: np.ndarray,
                    ta0: np.ndarray, q1: np.ndarray, qd1: np.ndarray, tv1: np.ndarray,
                    modes0: np.ndarray, modes1: np.ndarray, gcstate: np.ndarray, h: float,
                    kk: float, bk: float, kmin: float, kmax: float, ky: float, by: float,
                    kx: float, bx: float, mus: float, table: np.ndarray) -> float:
    """Where in a substep its first penalty branch switches, as a fraction of the substep.

    The substep of ``h`` (s) runs from (q0, qd0) to (q1, qd1) (7,) with the branches
    ``modes0`` frozen, and ``modes1`` (8,) are the branches decided at its end with the
    contact memory of its start, ``gcstate`` (order: knees L, R, then per leg touch, normal
    force on, slide sign); ``tv0``, ``tv1`` (8,) are the tips' positions and velocities
    ``[xL, yL, xR, yR, vxL, vyL, vxR, vyR]`` at the two ends; ``qdd0`` (7,) and ``ta0``
    (4,) are the accelerations of the coordinates and of the tips at the start (read only
    where a knee leaves its limiter or a tip's normal force ends).

    Each branch that differs has switching functions that change sign where the branch does
    (the quantities its decision tests): a knee's overlap ``min - gamma`` and its limiter's
    push ``kk (min - gamma) - bk gammadot`` below its range (their mirrors above), on once
    both are positive, off once either is not; a tip's depth ``-yp`` for touching, its
    normal force ``fn = -ky yp - by ypd`` for the normal force, ``|ft| - mus fn`` with the
    sticking force ``ft = -kx d - bx xpd`` for sticking or sliding, and ``xpd`` for the
    direction of a slide. Each is interpolated linearly between the two ends, and the
    fraction is the earliest switch so found; 0.5 where none brackets the change. Where a
    limiter's push or a normal force falls to zero, the substep's end understates the
    force's drift (the stiff spring-damper relaxes within the first cells, and the L-stable
    substep smooths that away), so the force is also extrapolated along its slope at the
    start and the earlier zero taken. (The same extrapolation of a sticking force towards
    the friction bound made the estimates worse, and is not done.)
    """
    best = 2.0
    for i in range(2):
        if modes0[i] == modes1[i]:
            continue
        side = modes0[i] if modes0[i] != 0 else modes1[i]
        if side < 0:
            p0, p1 = kmin - q0[5 + i], kmin - q1[5 + i]
            f0 = kk * (kmin - q0[5 + i]) - bk * qd0[5 + i]
            f1 = kk * (kmin - q1[5 + i]) - bk * qd1[5 + i]
        else:
            p0, p1 = q0[5 + i] - kmax, q1[5 + i] - kmax
            f0 = bk * qd0[5 + i] - kk * (kmax - q0[5 + i])
            f1 = bk * qd1[5 + i] - kk * (kmax - q1[5 + i])
        if modes0[i] == 0:
            # on once both the overlap and the limiter's push are positive: the later zero
            u = 0.0
            if p0 <= 0.0:
                u = _crossing(p0, p1, 2.0)
            if f0 <= 0.0:
                u = max(u, _crossing(f0, f1, 2.0))
            best = min(best, u)
        else:
            # off once either is no longer positive: the earlier zero
            best = _crossing(p0, p1, best)
            best = _crossing(f0, f1, best)
            # the push along its slope at the start
            if side < 0:
                slope = -kk * qd0[5 + i] - bk * qdd0[5 + i]
            else:
                slope = kk * qd0[5 + i] + bk * qdd0[5 + i]
            if f0 > 0.0 and slope < 0.0:
                best = min(best, f0 / (-slope * h))
    for leg in range(2):
        j = 2 + 3 * leg
        if modes0[j] == modes1[j] and modes0[j + 1] == modes1[j + 1] \
                and modes0[j + 2] == modes1[j + 2]:
            continue
        _, tx0, ty0, s0, yp0, xpd0, ypd0 = tip_frame(table, tv0[2 * leg], tv0[2 * leg + 1],
                                                 tv0[4 + 2 * leg], tv0[5 + 2 * leg], -1)
        _, _, _, s1, yp1, xpd1, ypd1 = tip_frame(table, tv1[2 * leg], tv1[2 * leg + 1],
                                                 tv1[4 + 2 * leg], tv1[5 + 2 * leg], -1)
        if modes0[j] != modes1[j]:
            best = _crossing(-yp0, -yp1, best)
            continue
        if modes0[j] == 0:
            continue
        fn0, fn1 = -ky * yp0 - by * ypd0, -ky * yp1 - by * ypd1
        if modes0[j + 1] != modes1[j + 1]:
            best = _crossing(fn0, fn1, best)
            if modes0[j + 1] != 0 and fn0 > 0.0:
                # the normal force along its slope at the start (the tip's acceleration away
                # from the segment: ta0 turned into the segment's frame)
                ypdd0 = -ty0 * ta0[2 * leg] + tx0 * ta0[2 * leg + 1]
                slope = -ky * ypd0 - by * ypdd0
                if slope < 0.0:
                    best = min(best, fn0 / (-slope * h))
        if modes0[j + 2] != modes1[j + 2]:
            if modes0[j + 2] != 0 and modes1[j + 2] != 0:
                best = _crossing(xpd0, xpd1, best)   # the slide turns
            else:
                fn0, fn1 = max(fn0, 0.0), max(fn1, 0.0)
                d0 = d1 = 0.0
                if gcstate[2 * leg + 1] == 0.0:
                    anchor = arc_length_at(table, gcstate[2 * leg], -1)
                    d0, d1 = s0 - anchor, s1 - anchor
                g0 = abs(-kx * d0 - bx * xpd0) - mus * fn0
                g1 = abs(-kx * d1 - bx * xpd1) - mus * fn1
                best = _crossing(g0, g1, best)
    if best > 1.0:
        return 0.5
    return best


def reads_start_accelerations(modes0: np.ndarray, modes1: np.ndarray) -> bool:
    """Whether :func:`switch_fraction` reads ``qdd0`` and ``ta0`` for the branches
    ``modes0`` -> ``modes1``: a knee leaves its limiter, or a touching tip's normal force
    ends (callers that compute the accelerations only where needed ask this)."""
    for i in range(2):
        if modes0[i] != 0 and modes1[i] != modes0[i]:
            return True
    for leg in range(2):
        j = 2 + 3 * leg
        if modes0[j] != 0 and modes1[j] == modes0[j] and modes0[j + 1] != 0 \
                and modes1[j + 1] == 0:
            return True
    return False


def switch_cell(u: float, cells: int) -> int:
    """The cell (0 .. cells-1) of a piece of ``cells`` equal cells in which the fraction
    ``u`` of the piece lies."""
    k = int(math.floor(u * cells))
    return min(max(k, 0), cells - 1)


def moment_work(moments: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> float:
    """The work (J) of the joint moments [ML1, MR1, ML2, MR2] (N m), held over a step from the
    state ``x0`` to ``x1`` ([q, ...]): each acts on its own relative angle (q[3:7]), so the
    work is the moment times that angle's change, exactly."""
    w = 0.0
    for i in range(4):
        w += moments[i] * (x1[3 + i] - x0[3 + i])
    return w


#: The error control's step-size rule: the local error estimate of the embedded
#: first-order solution grows as h**2, so a piece of relative error ``err`` (its estimate
#: over the tolerance) is scaled by SAFETY / sqrt(err), within [SHRINK_MIN, GROW_MAX].
SAFETY, SHRINK_MIN, GROW_MAX = 0.9, 0.2, 4.0


def piece_after_rejection(cells: int, err: float) -> int:
    """Cells of the next try after a piece of ``cells`` cells failed with relative error
    ``err`` > 1: fewer than ``cells``, at least 1."""
    n = int(cells * max(SHRINK_MIN, SAFETY / math.sqrt(err)))
    return max(1, min(cells - 1, n))


def piece_after_acceptance(cells: int, err: float, ncells: int) -> int:
    """The longest piece (cells) to try next after a piece of ``cells`` cells was kept with
    relative error ``err``: at least 1, at most a whole substep's ``ncells``."""
    n = int(cells * min(GROW_MAX, SAFETY / math.sqrt(max(err, 1e-12))))
    return max(1, min(ncells, n))


#: The functions compiled code may call (registered by :mod:`biped_env.physics.compiled.kernel`).
JITABLE = (ground_segment, ground_height, joint_below_ground, is_healthy, is_diverged,
           reward_terms, observation, tip_frame, arc_length_at, _crossing, switch_fraction,
           reads_start_accelerations, switch_cell, piece_after_rejection, piece_after_acceptance,
           moment_work)
