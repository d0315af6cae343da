"""Knee-angle limiter (report 2.3, B.1 Knee stopper) on both knees, as numpy arrays, for
the reference integrator: the law is :func:`biped_env.physics.penalties.knee_law`.

Below ``knees.min`` a spring-damper moment ``kk (min - gamma) - bk gammadot``, kept >= 0, is
added to the knee moment; above ``knees.max`` the moment ``kk (max - gamma) - bk gammadot``,
kept <= 0. Inside the range it is zero.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics.params import Knees
from biped_env.physics.penalties import knee_derivatives, knee_law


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
        m, side = knee_law(float(gamma[i]), float(gammadot[i]), knees.kk, knees.bk, knees.min,
                           knees.max, mode is None, 0 if mode is None else int(mode[i]))
        moments[i] = m
        dk[i], db[i] = knee_derivatives(knees.kk, knees.bk, side)
        branch[i] = side
    return moments, dk, db, tuple(branch)
