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

import numpy as np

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
