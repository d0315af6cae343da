"""Per-env rules of the biped env as pure functions: ground lookup, health, reward, observation.

Both envs compute these the same way, operation for operation: the single env
(:class:`biped_env.env.FiveLinkBipedEnv`) calls them as plain Python, and the vector env
(:class:`biped_env.vector.FiveLinkBipedVectorEnv`) has them compiled into its numba kernel
(:mod:`biped_env._kernel`). They are ordinary Python functions, written in the subset numba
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
    :func:`biped_env.dynamics.link_points` returns them (m)."""
    for idx in JOINTS_ABOVE_GROUND:
        if points[idx, 1] <= ground_height(table, points[idx, 0]):
            return True
    return False


def is_healthy(q: np.ndarray, points: np.ndarray, table: np.ndarray, z_low: float,
               z_high: float, angle_low: float, angle_high: float) -> bool:
    """The env's health rule: torso height y0 = q[1] in (z_low, z_high) (m), torso angle
    alpha = q[2] in (angle_low, angle_high) (rad), hip and knees above the ground."""
    return (z_low < q[1] < z_high and angle_low < q[2] < angle_high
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


#: The functions compiled code may call (registered by :mod:`biped_env._kernel`).
JITABLE = (ground_segment, ground_height, joint_below_ground, is_healthy, is_diverged,
           reward_terms, observation)
