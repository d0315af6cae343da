"""The env's per-step rules as pure functions: health, reward, observation.

Both envs compute these the same way, operation for operation: the single env
(:class:`biped_env.envs.env.FiveLinkBipedEnv`) calls them as plain Python on its reference
backend, and the compiled env step (:mod:`biped_env.envs.compiled`) compiles them. They are
written in the subset numba compiles (:data:`JITABLE`), so that this module does not import
numba. The ground is a table of :func:`biped_env.physics.groundtable.ground_table`.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics.groundtable import ground_height


#: Rows of :func:`link_points`'s output that must stay above the ground: hip, left knee,
#: right knee.
JOINTS_ABOVE_GROUND = (2, 3, 5)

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
                above_ground: bool, table: np.ndarray, out: np.ndarray) -> None:
    """The observation [q, qd, s_L, s_R] (16,), or without x0 (15,), into ``out``; with
    ``above_ground`` its y0 is the torso's height above the ground under it,
    y0 - ground(x0) (the ground ``table``), instead of its world coordinate."""
    start = 1 if exclude_x0 else 0
    j = 0
    for i in range(start, 7):
        out[j] = q[i]
        if i == 1 and above_ground:
            out[j] = q[1] - ground_height(table, q[0])
        j += 1
    for i in range(7):
        out[j] = qd[i]
        j += 1
    out[j] = touch[0]
    out[j + 1] = touch[1]


#: The functions compiled code may call (registered by :mod:`biped_env.envs.compiled`).
JITABLE = (joint_below_ground, is_healthy, reward_terms, observation)
