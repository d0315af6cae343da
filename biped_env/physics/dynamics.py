"""Equations of motion A(q) qdd = b(q, qd, M, F) of the five-link biped (report ch. 2, App. A).

Thin, checked wrappers over the sympy-generated code in :mod:`biped_env.physics.generated`
(regenerate with ``python -m biped_env.physics.derive``). Coordinates, in this order everywhere:

    q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]   (m, m, rad, rad, rad, rad, rad)

moments M = [ML1, MR1, ML2, MR2] (N m, hip and knee moments), tip forces
F = [FLx, FLy, FRx, FRy] (N). ``robot`` is a :class:`biped_env.physics.params.Robot` or a dict
with fields ``l``, ``r``, ``m`` (each of 3).
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.physics import generated as gen
from biped_env.util.checks import finite_array
from biped_env.physics.coordinates import CONSTANTS, COORDINATES  # noqa: F401  (re-exported)

NQ = 7


def constants(robot: Any, g: float = 9.81) -> np.ndarray:
    """p = [l0, l1, l2, r0, r1, r2, m0, m1, m2, g] for the generated functions."""
    if isinstance(robot, Mapping):
        l, r, m = robot["l"], robot["r"], robot["m"]
    else:
        l, r, m = robot.l, robot.r, robot.m
    p = np.concatenate([np.asarray(l, float), np.asarray(r, float), np.asarray(m, float), [g]])
    if p.shape != (10,):
        raise ValueError("robot needs l, r and m of 3 values each")
    return p


def _vec(name: str, x: Any, n: int) -> np.ndarray:
    # NaN and inf pass: the model is also evaluated at diverged states
    return finite_array(name, x, (n,), finite=False)


def inertia_matrix(q: Any, robot: Any) -> np.ndarray:
    """A(q), the symmetric positive definite 7 x 7 inertia matrix (kg, kg m, kg m^2)."""
    out = np.empty((NQ, NQ))
    gen.mass_matrix(_vec("q", q, NQ), constants(robot), out)
    return out


def rhs(q: Any, qd: Any, moments: Any, forces: Any, robot: Any, g: float = 9.81) -> np.ndarray:
    """b(q, qd, M, F): generalized moments and forces less Coriolis, centrifugal and gravity."""
    out = np.empty(NQ)
    gen.rhs(_vec("q", q, NQ), _vec("qd", qd, NQ), _vec("moments", moments, 4),
            _vec("forces", forces, 4), constants(robot, g), out)
    return out


def forward_dynamics(q: Any, qd: Any, moments: Any, forces: Any, robot: Any,
                     g: float = 9.81) -> np.ndarray:
    """qdd = A(q)^-1 b(q, qd, M, F)."""
    return np.linalg.solve(inertia_matrix(q, robot), rhs(q, qd, moments, forces, robot, g))


def tip_positions(q: Any, robot: Any) -> np.ndarray:
    """Leg-tip positions [xL, yL, xR, yR] (m)."""
    out = np.empty(4)
    gen.tip_positions(_vec("q", q, NQ), constants(robot), out)
    return out


def tip_jacobian(q: Any, robot: Any) -> np.ndarray:
    """d[xL, yL, xR, yR]/dq, shape (4, 7)."""
    out = np.empty((4, NQ))
    gen.tip_jacobian(_vec("q", q, NQ), constants(robot), out)
    return out


def tip_velocities(q: Any, qd: Any, robot: Any) -> np.ndarray:
    """Leg-tip velocities [vxL, vyL, vxR, vyR] (m/s)."""
    return tip_jacobian(q, robot) @ _vec("qd", qd, NQ)


def tip_accelerations(q: Any, qd: Any, qdd: Any, robot: Any) -> np.ndarray:
    """Leg-tip accelerations [axL, ayL, axR, ayR] (m/s^2): J(q) qdd + (dJ/dt) qd."""
    q, qd = _vec("q", q, NQ), _vec("qd", qd, NQ)
    bias = np.empty(4)
    gen.tip_bias(q, qd, constants(robot), bias)
    return tip_jacobian(q, robot) @ _vec("qdd", qdd, NQ) + bias


def energy_terms(q: Any, qd: Any, robot: Any, g: float = 9.81) -> np.ndarray:
    """[kinetic, potential] energy (J), potential zero at y = 0."""
    out = np.empty(2)
    gen.energy(_vec("q", q, NQ), _vec("qd", qd, NQ), constants(robot, g), out)
    return out


def energy(q: Any, qd: Any, robot: Any, g: float = 9.81) -> float:
    """Total mechanical energy T + V (J), potential zero at y = 0."""
    return float(energy_terms(q, qd, robot, g).sum())


def link_points(q: Any, robot: Any) -> np.ndarray:
    """Points [top, torso, hip, kneeL, tipL, kneeR, tipR] as rows (x, y), shape (7, 2) (m)."""
    out = np.empty((7, 2))
    gen.link_points(_vec("q", q, NQ), constants(robot), out)
    return out
