"""The kernel's data layout, declared once: the ``cfg`` vector of a parameter set, the
branches of a state, and the work arrays of one step, whose offsets are derived here from
the sizes of their parts (:func:`offsets`).

- ``x`` (18,): the state ``[q (7), qd (7), gcstate (4)]``; for N envs ``X`` (N, 18).
- ``p`` (10,): the generated code's constants ``[l0, l1, l2, r0, r1, r2, m0, m1, m2, g]``.
- ``cfg`` (:data:`NCFG`,): knee and ground parameters, ``sim_dt``, the substep count, the
  refinement depth and the ROS2 tableau, at the ``CFG_*`` indices; see :func:`make_cfg`;
  ``CFG_PUSH_X``, ``CFG_PUSH_Y``: an external force on the torso's centre of mass (N), a
  generalized force on x0, y0 added to b (zero unless the env pushes).
- ``ground``: the (5, N) table of :func:`biped_env.physics.groundtable.ground_table`.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics import stepping
from biped_env.physics.groundtable import GroundGeometry


def offsets(start: int, *sizes: int) -> tuple[int, ...]:
    """The offsets of consecutive parts of the given sizes from ``start``, then the end."""
    out = [start]
    for n in sizes:
        out.append(out[-1] + n)
    return tuple(out)


# -- parameters ---------------------------------------------------------------------------
(CFG_KK, CFG_BK, CFG_KMIN, CFG_KMAX, CFG_KY, CFG_BY, CFG_KX, CFG_BX, CFG_MUS, CFG_MUK,
 CFG_SIM_DT, CFG_SUBSTEPS, CFG_DEPTH, CFG_GAMMA, CFG_A21, CFG_C21, CFG_M1, CFG_M2,
 CFG_ENERGY_TOL, CFG_PUSH_X, CFG_PUSH_Y) = range(21)
NCFG = CFG_PUSH_Y + 1


def make_cfg(params) -> np.ndarray:
    """The ``cfg`` vector of a parameter set (the ROS2 tableau and the refinement depth are
    read from :mod:`biped_env.physics.stepping`, their one definition)."""
    kn, gp, ros2 = params.knees, params.groundp, stepping.ROS2
    cfg = np.zeros(NCFG)
    cfg[CFG_KK:CFG_KMAX + 1] = kn.kk, kn.bk, kn.min, kn.max
    cfg[CFG_KY:CFG_MUK + 1] = gp.ky, gp.by, gp.kx, gp.bx, gp.mus, gp.muk
    cfg[CFG_SIM_DT], cfg[CFG_SUBSTEPS] = params.sim_dt, params.substeps
    cfg[CFG_DEPTH] = stepping.REFINE_DEPTH
    cfg[CFG_GAMMA], cfg[CFG_A21], cfg[CFG_C21] = ros2.gamma, ros2.a[1][0], ros2.c[1][0]
    cfg[CFG_M1], cfg[CFG_M2] = ros2.m
    cfg[CFG_ENERGY_TOL] = stepping.ENERGY_TOL
    return cfg   # CFG_PUSH_X, CFG_PUSH_Y: no push (set per step by the env)



def make_ground(params) -> np.ndarray:
    """The (5, N) ground table of a parameter set."""
    return GroundGeometry.from_ground(params.groundp.ground).table




#: Branches of a state: modes[0:2] knees (-1, 0, 1), then per leg (touch, normal_on, sign).
NMODES = 8

#: The deepest refinement the work arrays allow, and the most pieces pending at once
#: (disjoint, of one cell or more).
MAX_DEPTH = 10
NSTACK = 2 ** MAX_DEPTH
#: float64 work of one step (:func:`biped_env.physics.compiled.advance.advance`): nine
#: (7, 7) matrices, twenty-two (7,) rows and nine (8,) rows (``SMALL_ROW`` long); the tip
#: forces decided at the end of the last accepted piece are the first four of small row 6.
NROWS, NSMALL = 22, 9
(W_MATS, W_ROWS, W_SMALL, NWORK_STEP) = offsets(0, 9 * 49, NROWS * 7, NSMALL * 8)
SMALL_ROW = 8
W_F_END = W_SMALL + 6 * SMALL_ROW
#: int64 work of one step: the branches at the start of a piece, at its end and at the end
#: of the bracket of a switch, the LU pivots, the two tips' segment hints, the stack of
#: pending pieces (cell counts), and the numbers of substep solves and of rejected pieces of
#: the last call.
(IW_START, IW_END, IW_BRACKET, IW_PIV, IW_HINTS, IW_STACK, IW_SOLVES, IW_REJECTS,
 NIWORK_STEP) = offsets(0, NMODES, NMODES, NMODES, 7, 2, NSTACK, 1, 1)
#: float64 work of the sensors (:func:`biped_env.physics.compiled.advance.sensors_alloc`): the
#: tip Jacobian, tip positions and velocities, forces, knee moments, segment tangents.
(WS_J, WS_TV, WS_FORCE, WS_KNEE, WS_SEGT, NWORK_SENSE) = offsets(0, 28, 8, 4, 2, 4)
