"""Knee-angle limiter (report 2.3, B.1 Knee stopper).

Below ``knees.min`` a spring-damper moment ``kk (min - gamma) - bk gammadot``, kept >= 0, is
added to the knee moment; above ``knees.max`` the moment ``kk (max - gamma) - bk gammadot``,
kept <= 0. Inside the range it is zero.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics.params import Knees


def knee_moments(gamma: np.ndarray, gammadot: np.ndarray, knees: Knees,
                 mode: tuple | None = None):
    """Limiter moments for [gammaL, gammaR] and their derivatives.

    ``mode``: per knee the branch to use (-1 below min, 0 off, +1 above max) instead of
    deciding it here; the integrator freezes it over a substep.
    Returns ``(moments, dmoments_dgamma, dmoments_dgammadot, mode)``; the derivatives are
    those of the active branch (zero where the moment is zero).
    """
    moments = np.zeros(2)
    dk = np.zeros(2)
    db = np.zeros(2)
    branch = [0, 0]
    for i in range(2):
        if mode is not None:
            side = mode[i]
        else:
            side = 0
            if gamma[i] < knees.min:
                if knees.kk * (knees.min - gamma[i]) - knees.bk * gammadot[i] > 0.0:
                    side = -1
            elif gamma[i] > knees.max:
                if knees.kk * (knees.max - gamma[i]) - knees.bk * gammadot[i] < 0.0:
                    side = 1
        if side:
            limit = knees.min if side < 0 else knees.max
            moments[i] = knees.kk * (limit - gamma[i]) - knees.bk * gammadot[i]
            dk[i], db[i] = -knees.kk, -knees.bk
        branch[i] = side
    return moments, dk, db, tuple(branch)
