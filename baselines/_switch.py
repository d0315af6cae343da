"""Left/right switching of the biped's signals: the one place where legs are swapped.

The report's controllers are written for "the left leg swings" (3.2, B.2, B.3); at every
other step the state is switched before the controller reads it, and the controller's
outputs are switched back. Both the PD controller and the clustered-regression controller
use these functions, so that the convention lives in one place.

Layouts (the env's observation and action, report (2.2) and (3.1)):

- state, 16 values: ``[x0, y0, alpha, betaL, betaR, gammaL, gammaR]`` (q), the same seven
  rates (qd), then ``[s_L, s_R]``. Switching swaps betaL/betaR, gammaL/gammaR, their rates
  and the two sensors; x0, y0, alpha and their rates are unchanged. The thighs' difference
  ``dbeta = betaR - betaL`` changes sign.
- moments, 4 values: ``[ML1, MR1, ML2, MR2]`` (hips, knees). Switching swaps ML1/MR1 and
  ML2/MR2.

Both functions accept a leading batch axis (shape ``(..., 16)`` or ``(..., 4)``), return a
new array and are their own inverse. :func:`new_step` is the rule that says when the legs
switch (a new step begins), also shared by both controllers.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np

#: The switch signal's values (crcparams.m's ``initswitch``): 1 while the left leg swings.
LEFT_SWINGS = 1
RIGHT_SWINGS = 0

#: Index permutation of the 16-value state that swaps the legs.
STATE_SWITCH = np.array([0, 1, 2, 4, 3, 6, 5, 7, 8, 9, 11, 10, 13, 12, 15, 14])
#: Index permutation of the 4 moments that swaps the legs.
MOMENTS_SWITCH = np.array([1, 0, 3, 2])


def switch_legs_state(obs16: np.ndarray) -> np.ndarray:
    """The state with the left and right leg entries swapped.

    obs16: shape (..., 16), ``[q(7), qd(7), s_L, s_R]`` (m, rad, m/s, rad/s, -).
    Returns a new array of the same shape.
    """
    a = np.asarray(obs16)
    if a.shape[-1:] != (16,):
        raise ValueError(f"switch_legs_state needs states of 16 values [q, qd, s_L, s_R], "
                         f"got shape {a.shape}")
    return a[..., STATE_SWITCH]


def switch_legs_moments(m4: np.ndarray) -> np.ndarray:
    """The moments ``[ML1, MR1, ML2, MR2]`` (N m) with the legs swapped: shape (..., 4)."""
    a = np.asarray(m4)
    if a.shape[-1:] != (4,):
        raise ValueError(f"switch_legs_moments needs moment vectors of 4 values "
                         f"[ML1, MR1, ML2, MR2], got shape {a.shape}")
    return a[..., MOMENTS_SWITCH]


def new_step(lifted, count, s_sw, s_st, ahead):
    """The leg-switch rule, one sample: ``(lifted, count, switch)`` after this sample.

    ``lifted`` (1 once the swing tip has left the ground since the last switch) and
    ``count`` (samples the swing tip has been down) are the rule's memory; ``s_sw``,
    ``s_st`` the swing and stance tips' touch sensors, ``ahead`` whether the swing tip lies
    ahead of the stance tip. A new step begins (``switch`` 1) when the swing tip, having
    lifted, has been down for two samples while the stance tip is down and behind it; the
    caller then swaps the legs and clears the memory. Plain 0/1 arithmetic, so that it works
    on floats (the PD controller's fast path) and on arrays of envs (numpy) alike.
    """
    s_sw, s_st, ahead = 1.0 * s_sw, 1.0 * s_st, 1.0 * ahead
    count = (count + 1.0) * s_sw
    lifted = lifted + (1.0 - lifted) * (1.0 - s_sw)
    switch = lifted * (count >= 2) * s_st * ahead
    return lifted, count, switch


class SwitchDetector:
    """The Detect switch block (B.3; the same rule as the PD controller's Phase block, B.2).

    The switch signal is 1 while the left leg swings and 0 while the right leg swings. A new
    step begins when the swinging leg, having left the ground in this step, has touched down
    for two samples while the stance leg is down and the swinging tip lies ahead (+x) of the
    stance tip; then the signal toggles, so the legs are switched once at the start of each
    double support phase. An episode starting in double support (the report's initial
    state) keeps ``initswitch``: the swinging leg has not left the ground yet.

    ``robot``: link lengths for the tip positions, an object or dict with ``l`` (3,) (m);
    None: bipedparams' robot. Memory, one row per env (:attr:`memory`, shape (n_envs, 3)):
    ``[switch, lifted (the swinging leg has left the ground in this step), samples the
    swinging leg has touched since]``.
    """

    MEMORY_SIZE = 3

    def __init__(self, n_envs: int = 1, initswitch: int = LEFT_SWINGS, robot: Any = None):
        if isinstance(initswitch, bool) or initswitch not in (LEFT_SWINGS, RIGHT_SWINGS):
            raise ValueError(f"initswitch must be 1 (left leg swings) or 0 (right), got {initswitch!r}")
        self.initswitch = int(initswitch)
        if robot is None:
            from biped_env.physics.params import make_params
            robot = make_params().robot
        lengths = np.asarray(robot["l"] if isinstance(robot, Mapping) else robot.l, dtype=np.float64)
        if lengths.shape != (3,) or not np.all(np.isfinite(lengths)):
            raise ValueError(f"robot.l must be 3 finite link lengths (m), got {lengths.tolist()}")
        self._l1, self._l2 = float(lengths[1]), float(lengths[2])
        self.memory = self.fresh(n_envs)

    def fresh(self, n_envs: int) -> np.ndarray:
        """Memory rows (n_envs, 3) of a new episode."""
        m = np.zeros((n_envs, self.MEMORY_SIZE))
        m[:, 0] = self.initswitch
        return m

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start a new episode in every env, or in those where ``mask`` (n_envs,) is true."""
        if mask is None:
            self.memory = self.fresh(self.memory.shape[0])
        else:
            self.memory[np.asarray(mask, dtype=bool)] = self.fresh(1)[0]

    def _tip_x(self, q: np.ndarray, leg: int) -> np.ndarray:
        """Tip x relative to the hip (m) of leg 0 (left) or 1 (right), q (E, 7)."""
        phi = q[:, 2] - q[:, 3 + leg]
        return -self._l1 * np.sin(phi) - self._l2 * np.sin(phi + q[:, 5 + leg])

    def step(self, obs: np.ndarray) -> np.ndarray:
        """Advance by one sample with the states (n_envs, 16); return the switch signal
        (n_envs,) that holds for this sample (1: the left leg swings)."""
        obs = np.asarray(obs, dtype=np.float64)
        m = self.memory
        left = m[:, 0] > 0.5
        sensors = obs[:, 14:16] > 0.5
        s_sw = np.where(left, sensors[:, 0], sensors[:, 1])
        s_st = np.where(left, sensors[:, 1], sensors[:, 0])
        x_l, x_r = self._tip_x(obs, 0), self._tip_x(obs, 1)
        ahead = np.where(left, x_l > x_r, x_r > x_l)
        m[:, 1], m[:, 2], switch = new_step(m[:, 1], m[:, 2], s_sw, s_st, ahead)
        toggle = switch > 0.5
        m[:, 0] = np.where(toggle, 1.0 - m[:, 0], m[:, 0])
        m[:, 1:3] = np.where(toggle[:, None], 0.0, m[:, 1:3])
        return m[:, 0].copy()


def detect_switch(state: np.ndarray, initswitch: int = LEFT_SWINGS, robot: Any = None) -> np.ndarray:
    """The switch signal (T,) along a trajectory of states (T, 16), row 0 the episode's
    first sample: 1 where the left leg swings, 0 where the right one does."""
    state = np.asarray(state, dtype=np.float64)
    det = SwitchDetector(1, initswitch, robot)
    return np.array([det.step(row[None])[0] for row in state])


def _switched_where_right(a: np.ndarray, switch: np.ndarray, swap) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    right = np.asarray(switch) < 0.5
    out = a.copy()
    out[right] = swap(a[right])
    return out


def to_left_swings(state: np.ndarray, switch: np.ndarray) -> np.ndarray:
    """States (T, 16) in the "left leg swings" frame: legs switched where switch is 0."""
    return _switched_where_right(state, switch, switch_legs_state)


def moments_to_left_swings(moments: np.ndarray, switch: np.ndarray) -> np.ndarray:
    """Moments (T, 4) in the "left leg swings" frame (the switch is its own inverse)."""
    return _switched_where_right(moments, switch, switch_legs_moments)
