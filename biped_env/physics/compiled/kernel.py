"""The compiled simulator step: the reference integrator's algorithm in numba, one call per ``st``.

The algorithm is that of :mod:`biped_env.physics.integrator`, step for step: per substep of
``sim_dt`` the penalty branches (knee limiter off / below / above, tip off the ground, in
contact, normal force on, sticking or sliding) are decided at the start and frozen; the
substep is Ralston's RK3 where no penalty force is active and the Rosenbrock-W method ROS2
with the penalty Jacobian otherwise; the substep is advanced in pieces on a grid of
``sim_dt / 2**REFINE_DEPTH``: a piece across which a branch switches is split at the cell
where the switch is estimated to lie (``_shared.switch_fraction``), and a piece whose
estimated energy error is above ``ENERGY_TOL`` is shortened by the step-size rule
(``_shared.piece_after_rejection``); a touching tip that sticks with its anchor still to be
set is anchored at the piece's start; the contact memory is advanced at each kept piece's
end. The contact and knee laws are those of :mod:`biped_env.physics.contact` and
:mod:`biped_env.physics.knees`. What differs is only how it is computed:

- the generated A(q), b(q, qd, M, F) and tip kinematics are inlined into one function per
  evaluation, so that the sines and cosines of the shared angles are computed once, and
  A and b take them from the five link angles' only (:mod:`biped_env.physics.compiled.trig`);
- qdd = A^-1 b by eliminating the constant x0, y0 rows first (A[0, 0] = A[1, 1] = total
  mass, A[0, 1] = 0) and an L D L^T (square-root-free Cholesky) factorization of the 5 x 5
  rest; the Rosenbrock matrix W by an LU factorization with partial pivoting, factored once
  per substep; ROS2's first stage uses A0 qdd = b directly instead of solving and
  multiplying back, and keeps its evaluation when a piece of a substep starts where the
  failed try did;
- the ground segment of a tip is searched from the previous one, by bisection only when it
  moved further than one segment;
- everything runs in place on work arrays that the caller allocates once (:func:`make_work`;
  the env step allocates nothing, which also keeps the parallel batch free of contention on
  numba's allocator), passed as unmanaged views (no reference counting), and the stage
  functions are inlined into the step (numba ``inline="always"``): a call passing a dozen
  arrays cost as much as a Cholesky. The exception is a tip's contact law
  (:func:`_leg_contact`, scalars in and out), called where it is used: inlined at its call
  sites it made the first compile a third longer (23 s against 17 s here) for no
  measurable speed.

Stale caches: numba's on-disk cache checks only the file of the cached function, not those
of the functions it calls. The cached entry points here are therefore built as closures over
:data:`SOURCE_HASH`, a hash of every source compiled into them (this file,
``_generated.py``, ``_shared.py``, ``_kernel_trig.py``); numba keys a closure's cache entry
on its cell contents, so any edit to any of those files compiles afresh. Only the entry
points are cached.

Data layout (float64 unless said otherwise):

- ``x`` (18,): the state ``[q (7), qd (7), gcstate (4)]``; for N envs ``X`` (N, 18).
- ``p`` (10,): the generated code's constants ``[l0, l1, l2, r0, r1, r2, m0, m1, m2, g]``.
- ``cfg`` (:data:`NCFG`,): knee and ground parameters, ``sim_dt``, the substep count, the
  refinement depth and the ROS2 tableau, at the ``CFG_*`` indices; see :func:`make_cfg`;
  ``CFG_PUSH_X``, ``CFG_PUSH_Y``: an external force on the torso's centre of mass (N), a
  generalized force on x0, y0 added to b (zero unless the env pushes).
- ``ground``: the (5, N) ground table of :func:`biped_env.physics.shared.ground_table`.
- The batch entry points take one row per env of ``P`` (N, 10), ``CFG`` (N, NCFG) and
  ``ENVCFG`` (N, NENV), and the grounds as a stack ``GROUNDS`` (G, 5, L) of tables of one
  length with ``GIDX`` (N,) int64, the table of each env (all 0 where the envs share one).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from numba import get_thread_id, njit as _numba_njit, prange
from numba.extending import intrinsic, register_jitable
from numba.np.arrayobj import make_array, populate_array

from biped_env.physics import generated as gen
from biped_env.physics.compiled import trig as _kernel_trig
from biped_env.physics import shared as _shared
from biped_env.physics import integrator
from biped_env.physics.compiled.trig import share_trig
from biped_env.physics.contact import GroundGeometry
from biped_env.physics.params import BipedParams


def njit(*args, **kwargs):
    """numba.njit with numpy's error model: a zero pivot gives inf or NaN (the env then
    reports a diverged step) instead of raising inside the kernel."""
    kwargs.setdefault("error_model", "numpy")
    return _numba_njit(*args, **kwargs)


@intrinsic
def _unmanaged(typingctx, arr):
    """A view of ``arr`` without a memory-info pointer: numba does not reference-count it.

    numba increments and decrements (atomically) the reference count of every array argument
    of every call it cannot prune; in the substep loop that cost as much as the physics. The
    caller must keep ``arr`` alive while the view is used (here: the kernel's arguments and
    work arrays, held by the calling frame)."""
    def codegen(context, builder, signature, args):
        src = make_array(signature.args[0])(context, builder, value=args[0])
        dst = make_array(signature.return_type)(context, builder)
        populate_array(dst, data=src.data, shape=src.shape, strides=src.strides,
                       itemsize=src.itemsize, meminfo=None)
        return dst._getvalue()
    return arr(arr), codegen


# -- parameters ---------------------------------------------------------------------------
(CFG_KK, CFG_BK, CFG_KMIN, CFG_KMAX, CFG_KY, CFG_BY, CFG_KX, CFG_BX, CFG_MUS, CFG_MUK,
 CFG_SIM_DT, CFG_SUBSTEPS, CFG_DEPTH, CFG_GAMMA, CFG_A21, CFG_C21, CFG_M1, CFG_M2,
 CFG_ENERGY_TOL, CFG_PUSH_X, CFG_PUSH_Y) = range(21)
NCFG = 21

#: Env-level settings of :func:`env_step` (``envcfg``); ``ENV_MOTOR`` is the first of four
#: motor strengths, the factors on the moments [ML1, MR1, ML2, MR2] (1 unless randomized).
(ENV_MAX_TORQUE, ENV_FORWARD_W, ENV_CTRL_W, ENV_HEALTHY_REWARD, ENV_TERMINATE, ENV_Z_LOW,
 ENV_Z_HIGH, ENV_ANGLE_LOW, ENV_ANGLE_HIGH, ENV_EXCLUDE_X0, ENV_ST, ENV_MOTOR) = range(12)
NENV = ENV_MOTOR + 4

#: Layout of :func:`env_step`'s result row (``res``, float64): reward and its terms, the
#: torso's mean x speed, flags (0 or 1), touch sensors and tip forces.
#: ``RES_BAD_ACTION``: the action was not finite, and nothing was done; ``RES_CLIPPED``: the
#: action was clipped to [-1, 1]; ``RES_ENERGY``: the mechanical energy after the step (J);
#: ``RES_WORK``: the work of the moments over the step (J); ``RES_SOLVES``: the substep
#: solves the step took.
(RES_REWARD, RES_FORWARD, RES_CTRL, RES_SURVIVE, RES_X_VELOCITY, RES_HEALTHY, RES_DIVERGED,
 RES_TERMINATED, RES_SL, RES_SR, RES_FLX, RES_FLY, RES_FRX, RES_FRY, RES_BAD_ACTION,
 RES_CLIPPED, RES_ENERGY, RES_WORK, RES_SOLVES) = range(19)
NRES = 19


def make_cfg(params: BipedParams) -> np.ndarray:
    """The ``cfg`` vector of a parameter set (the ROS2 tableau and the refinement depth are
    read from :mod:`biped_env.physics.integrator`, their one definition)."""
    kn, gp, ros2 = params.knees, params.groundp, integrator.ROS2
    cfg = np.zeros(NCFG)
    cfg[CFG_KK:CFG_KMAX + 1] = kn.kk, kn.bk, kn.min, kn.max
    cfg[CFG_KY:CFG_MUK + 1] = gp.ky, gp.by, gp.kx, gp.bx, gp.mus, gp.muk
    cfg[CFG_SIM_DT], cfg[CFG_SUBSTEPS] = params.sim_dt, params.substeps
    cfg[CFG_DEPTH] = integrator.REFINE_DEPTH
    cfg[CFG_GAMMA], cfg[CFG_A21], cfg[CFG_C21] = ros2.gamma, ros2.a[1][0], ros2.c[1][0]
    cfg[CFG_M1], cfg[CFG_M2] = ros2.m
    cfg[CFG_ENERGY_TOL] = integrator.ENERGY_TOL
    return cfg   # CFG_PUSH_X, CFG_PUSH_Y: no push (set per step by the env)


def make_envcfg(config, st: float, motor_strength=(1.0, 1.0, 1.0, 1.0)) -> np.ndarray:
    """The ``envcfg`` vector of an env's settings (:class:`biped_env.envs.env.EnvConfig`), its
    sample time ``st`` (s) and the motor strengths (4,)."""
    c = np.zeros(NENV)
    c[ENV_MAX_TORQUE] = config.max_torque
    c[ENV_FORWARD_W] = config.forward_reward_weight
    c[ENV_CTRL_W] = config.ctrl_cost_weight
    c[ENV_HEALTHY_REWARD] = config.healthy_reward
    c[ENV_TERMINATE] = float(config.terminate_when_unhealthy)
    c[ENV_Z_LOW], c[ENV_Z_HIGH] = config.healthy_z_range
    c[ENV_ANGLE_LOW], c[ENV_ANGLE_HIGH] = config.healthy_angle_range
    c[ENV_EXCLUDE_X0] = float(config.exclude_current_positions_from_observation)
    c[ENV_ST] = st
    c[ENV_MOTOR:ENV_MOTOR + 4] = motor_strength
    return c


def make_ground(params: BipedParams) -> np.ndarray:
    """The (5, N) ground table of a parameter set."""
    return GroundGeometry.from_ground(params.groundp.ground).table()


for _fn in _shared.JITABLE:
    register_jitable(_fn)

# -- generated functions, compiled; inlined where an evaluation shares their trig ----------
_mass_matrix = njit(inline="always")(share_trig(gen.mass_matrix))
_rhs = njit(inline="always")(share_trig(gen.rhs))
_tip_positions = njit(inline="always")(gen.tip_positions)
_tip_jacobian = njit(inline="always")(gen.tip_jacobian)
_tip_bias = njit(inline="always")(gen.tip_bias)
_link_points = njit(gen.link_points)
_energy_terms = njit(gen.energy)


@njit
def _as_tuple7(v):
    return (v[0], v[1], v[2], v[3], v[4], v[5], v[6])


@njit
def _as_tuple10(v):
    return (v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9])


# -- ground contact and knee limiter (biped_env.physics.contact, biped_env.physics.knees) -----------------
@njit
def _x_at_arc_length(ground, s, hint):
    k = _shared.ground_segment(ground, 2, s, hint)
    return ground[0, k] + (s - ground[2, k]) * ground[3, k]


@njit
def _leg_contact(ground, cfg, px, py, vx, vy, anchor, sliding, decide, m_touch, m_normal,
                 m_sign, memory, hint):
    """One tip's force, as :func:`biped_env.physics.contact.leg_contact`.

    ``decide``: decide the branch here, else use ``(m_touch, m_normal, m_sign)``;
    ``memory``: also compute the contact memory the tip carries on from this state.
    Returns ``(fx, fy, touch, normal_on, sign, new_anchor, new_sliding, k)``.
    """
    k, tx, ty, s_tip, yp, xpd, ypd = _shared.tip_frame(ground, px, py, vx, vy, hint)
    if decide:
        touch = 1.0 if yp < 0.0 else 0.0
    else:
        touch = m_touch
    if touch == 0.0:
        new_anchor = _x_at_arc_length(ground, s_tip, k) if memory else anchor
        return 0.0, 0.0, 0.0, 0.0, 0.0, new_anchor, 1.0, k
    fn = -cfg[CFG_KY] * yp - cfg[CFG_BY] * ypd
    if decide:
        normal_on = 1.0 if fn > 0.0 else 0.0
    else:
        normal_on = m_normal
    if normal_on == 0.0:
        fn = 0.0
    reset = sliding != 0.0
    d = 0.0 if reset else s_tip - _shared.arc_length_at(ground, anchor, k)
    ft = -cfg[CFG_KX] * d - cfg[CFG_BX] * xpd
    if decide:
        if abs(ft) > cfg[CFG_MUS] * fn:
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
        ft = sign * cfg[CFG_MUK] * fn
        if memory:
            new_anchor = _x_at_arc_length(ground, s_tip, k)
        new_sliding = 1.0
    else:
        if memory and reset:
            new_anchor = _x_at_arc_length(ground, s_tip, k)
        new_sliding = 0.0
    fx = ft * tx + fn * -ty
    fy = ft * ty + fn * tx
    return fx, fy, 1.0, normal_on, sign, new_anchor, new_sliding, k


@njit
def _knee(cfg, gamma, gammadot, decide, m_side):
    """One knee's limiter moment and branch, as :func:`biped_env.physics.knees.knee_moments`."""
    kk, bk, kmin, kmax = cfg[CFG_KK], cfg[CFG_BK], cfg[CFG_KMIN], cfg[CFG_KMAX]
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


# Branches of a state: modes[0:2] knees (-1, 0, 1), then per leg (touch, normal_on, sign).
NMODES = 8


@njit(inline="always")
def _penalties(q, qd, tv, gc, ground, cfg, decide, modes, force, knee, newgc, segt, hints):
    """Knee moments (2,) and tip forces (4,) at a state whose tip positions and velocities are
    ``tv`` (8,) = [xL, yL, xR, yR, vxL, vyL, vxR, vyR]; decide the branches into ``modes``
    or use them; with ``newgc`` (not None) also the contact memory carried on; ``segt`` (4,)
    receives each tip's segment tangent."""
    for i in range(2):
        m, side = _knee(cfg, q[5 + i], qd[5 + i], decide, modes[i])
        knee[i] = m
        modes[i] = side
    for leg in range(2):
        j = 2 + 3 * leg
        fx, fy, touch, normal_on, sign, anchor, sliding, k = _leg_contact(
            ground, cfg, tv[2 * leg], tv[2 * leg + 1], tv[4 + 2 * leg], tv[5 + 2 * leg],
            gc[2 * leg], gc[2 * leg + 1], decide, float(modes[j]), float(modes[j + 1]),
            float(modes[j + 2]), newgc is not None, hints[leg])
        hints[leg] = k
        force[2 * leg] = fx
        force[2 * leg + 1] = fy
        modes[j], modes[j + 1], modes[j + 2] = int(touch), int(normal_on), int(sign)
        segt[2 * leg] = ground[3, k]
        segt[2 * leg + 1] = ground[4, k]
        if newgc is not None:
            newgc[2 * leg] = anchor
            newgc[2 * leg + 1] = sliding


@njit(inline="always")
def _leg_column(n, leg):
    """The n-th (0 .. 4) of the coordinates a leg's tip depends on: x0, y0, alpha, then the
    leg's beta and gamma."""
    if n < 3:
        return n
    return 3 + leg if n == 3 else 5 + leg


@njit(inline="always")
def _penalty_jacobians(modes, J, segt, gc, cfg, K, D):
    """K = d(penalty forces)/dq, D = d/dqd (7, 7) of the branches ``modes`` (the active
    branches' derivatives, without the change of the tip Jacobian, as the reference)."""
    for i in range(7):
        for j in range(7):
            K[i, j] = 0.0
            D[i, j] = 0.0
    for i in range(2):
        if modes[i] != 0:
            K[5 + i, 5 + i] = -cfg[CFG_KK]
            D[5 + i, 5 + i] = -cfg[CFG_BK]
    for leg in range(2):
        j = 2 + 3 * leg
        if modes[j] == 0:
            continue
        tx, ty = segt[2 * leg], segt[2 * leg + 1]
        nx, ny = -ty, tx
        if modes[j + 1] != 0:
            dfn_p = (-cfg[CFG_KY] * nx, -cfg[CFG_KY] * ny)
            dfn_v = (-cfg[CFG_BY] * nx, -cfg[CFG_BY] * ny)
        else:
            dfn_p = (0.0, 0.0)
            dfn_v = (0.0, 0.0)
        sign = float(modes[j + 2])
        if sign != 0.0:
            c = sign * cfg[CFG_MUK]
            dft_p = (c * dfn_p[0], c * dfn_p[1])
            dft_v = (c * dfn_v[0], c * dfn_v[1])
        else:
            if gc[2 * leg + 1] != 0.0:
                dft_p = (0.0, 0.0)
            else:
                dft_p = (-cfg[CFG_KX] * tx, -cfg[CFG_KX] * ty)
            dft_v = (-cfg[CFG_BX] * tx, -cfg[CFG_BX] * ty)
        # d(force)/d(tip position, velocity) (2, 2): row a = force component
        dp00, dp01 = tx * dft_p[0] + nx * dfn_p[0], tx * dft_p[1] + nx * dfn_p[1]
        dp10, dp11 = ty * dft_p[0] + ny * dfn_p[0], ty * dft_p[1] + ny * dfn_p[1]
        dv00, dv01 = tx * dft_v[0] + nx * dfn_v[0], tx * dft_v[1] + nx * dfn_v[1]
        dv10, dv11 = ty * dft_v[0] + ny * dfn_v[0], ty * dft_v[1] + ny * dfn_v[1]
        r = 2 * leg
        # K += Jl^T dp Jl, Jl = J[r:r+2] (2, 7), over the five columns where Jl is not zero
        # (x0, y0, alpha and the leg's own beta and gamma: the rest add exact zeros)
        for cc in range(5):
            c = _leg_column(cc, leg)
            g0 = dp00 * J[r, c] + dp01 * J[r + 1, c]
            g1 = dp10 * J[r, c] + dp11 * J[r + 1, c]
            h0 = dv00 * J[r, c] + dv01 * J[r + 1, c]
            h1 = dv10 * J[r, c] + dv11 * J[r + 1, c]
            for ii in range(5):
                i = _leg_column(ii, leg)
                K[i, c] += J[r, i] * g0 + J[r + 1, i] * g1
                D[i, c] += J[r, i] * h0 + J[r + 1, i] * h1


# -- evaluations -------------------------------------------------------------------------
@njit(inline="always")
def _tips(q, qd, pt, J, tv):
    """Tip positions and velocities ``tv`` (8,) = [xL, yL, xR, yR, vxL, vyL, vxR, vyR] and
    the tip Jacobian ``J`` (4, 7) at (q, qd)."""
    qt = _as_tuple7(q)
    _tip_positions(qt, pt, tv)
    _tip_jacobian(qt, pt, J)
    for r in range(4):
        s = 0.0
        for c in range(7):
            s += J[r, c] * qd[c]
        tv[4 + r] = s


@njit
def _row_tuple7(V, r):
    return (V[r, 0], V[r, 1], V[r, 2], V[r, 3], V[r, 4], V[r, 5], V[r, 6])


@njit(inline="always")
def _evaluate(V, iq, iqd, moments, modes, known, fk, gc, ground, cfg, pt, A, b, J, tv, f,
              hints):
    """A(q) and b(q, qd, M, F) with the penalty branches ``modes`` frozen (the knee moments
    added to M, the tip forces F), as ``integrator.acceleration`` before its solve; q, qd
    are the rows ``iq``, ``iqd`` of ``V``.

    ``known``: the penalty forces are already known, ``fk`` (6,) = [F (4), knee moments
    (2)] (at the substep's start, where the branches were just decided from them).
    The one place where the generated functions are inlined: their sines and cosines of the
    same angles are computed once, the tips' included. ``J``, ``tv``, ``f`` (4,) are work
    arrays.
    """
    qt = _row_tuple7(V, iq)
    qdt = _row_tuple7(V, iqd)
    if known:
        for i in range(4):
            f[i] = fk[i]
        knee_l, knee_r = fk[4], fk[5]
    else:
        _tip_positions(qt, pt, tv)
        _tip_jacobian(qt, pt, J)
        for r in range(4):
            s = 0.0
            for c in range(7):
                s += J[r, c] * qdt[c]
            tv[4 + r] = s
        knee_l, side = _knee(cfg, qt[5], qdt[5], False, modes[0])
        knee_r, side = _knee(cfg, qt[6], qdt[6], False, modes[1])
        for leg in range(2):
            j = 2 + 3 * leg
            fx, fy = 0.0, 0.0
            if modes[j] != 0:
                fx, fy, _t, _n, _s, _a, _sl, k = _leg_contact(
                    ground, cfg, tv[2 * leg], tv[2 * leg + 1], tv[4 + 2 * leg],
                    tv[5 + 2 * leg], gc[2 * leg], gc[2 * leg + 1], False, 1.0,
                    float(modes[j + 1]), float(modes[j + 2]), False, hints[leg])
                hints[leg] = k
            f[2 * leg] = fx
            f[2 * leg + 1] = fy
    _mass_matrix(qt, pt, A)
    _rhs(qt, qdt, (moments[0], moments[1], moments[2] + knee_l, moments[3] + knee_r),
         (f[0], f[1], f[2], f[3]), pt, b)
    # an external force on the torso's centre of mass: x0, y0 are its coordinates, so its
    # generalized force is the force itself on those two rows (integrator.acceleration)
    push_x, push_y = cfg[CFG_PUSH_X], cfg[CFG_PUSH_Y]
    if push_x != 0.0 or push_y != 0.0:
        b[0] += push_x
        b[1] += push_y


# -- linear algebra ------------------------------------------------------------------------
# Results go into a row ``r`` of a 2-D array: slicing a row off inside the substep loop would
# cost numba a pair of atomic reference-count updates per call.
@njit
def _cholesky_solve(A, b, X, r):
    """X[r] = A^-1 b for the inertia matrix A (7, 7), factored in place.

    Rows and columns 0, 1 (x0, y0) are m_total * I (A[0, 1] = 0): they are eliminated first,
    and the 5 x 5 Schur complement S = A22 - A21 A21^T / m_total is factored as L D L^T
    (unit lower L below the diagonal of A[2:, 2:], 1/D on it): no square roots, and one
    division per column instead of one per use."""
    inv_m = 1.0 / A[0, 0]
    # S into the lower triangle of A[2:, 2:]
    for i in range(2, 7):
        for j in range(2, i + 1):
            A[i, j] -= (A[i, 0] * A[j, 0] + A[i, 1] * A[j, 1]) * inv_m
    # L D L^T of S: L below the diagonal, D on it
    for j in range(2, 7):
        d = A[j, j]
        for k in range(2, j):
            d -= A[j, k] * A[j, k] * A[k, k]
        A[j, j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, 7):
            s = A[i, j]
            for k in range(2, j):
                s -= A[i, k] * A[j, k] * A[k, k]
            A[i, j] = s * inv_d
    # right-hand side of the angular part: b2 - A21 b1 / m
    for i in range(2, 7):
        X[r, i] = b[i] - (A[i, 0] * b[0] + A[i, 1] * b[1]) * inv_m
    # L y = rhs, y /= D, L^T x = y
    for i in range(3, 7):
        s = X[r, i]
        for k in range(2, i):
            s -= A[i, k] * X[r, k]
        X[r, i] = s
    for i in range(2, 7):
        X[r, i] = X[r, i] / A[i, i]
    for i in range(5, 1, -1):
        s = X[r, i]
        for k in range(i + 1, 7):
            s -= A[k, i] * X[r, k]
        X[r, i] = s
    # x0, y0: (b1 - A21^T x2) / m
    for c in range(2):
        s = b[c]
        for k in range(2, 7):
            s -= A[k, c] * X[r, k]
        X[r, c] = s * inv_m


@njit
def _lu_factor(W, piv):
    """LU factorization with partial pivoting of W (7, 7), in place; the diagonal keeps the
    reciprocals of the pivots (no longer needed by the elimination once a column is done),
    so that the solves multiply."""
    n = 7
    for j in range(n):
        p = j
        big = abs(W[j, j])
        for i in range(j + 1, n):
            if abs(W[i, j]) > big:
                big = abs(W[i, j])
                p = i
        piv[j] = p
        if p != j:
            for c in range(n):
                t = W[j, c]
                W[j, c] = W[p, c]
                W[p, c] = t
        inv = 1.0 / W[j, j]
        for i in range(j + 1, n):
            W[i, j] *= inv
            l = W[i, j]
            for c in range(j + 1, n):
                W[i, c] -= l * W[j, c]
        W[j, j] = inv


@njit
def _lu_solve(W, piv, B, rb, X, r):
    """X[r] = W^-1 B[rb] with the factors of :func:`_lu_factor`."""
    n = 7
    for i in range(n):
        X[r, i] = B[rb, i]
    for j in range(n):
        p = piv[j]
        if p != j:
            t = X[r, j]
            X[r, j] = X[r, p]
            X[r, p] = t
    for i in range(1, n):
        s = X[r, i]
        for k in range(i):
            s -= W[i, k] * X[r, k]
        X[r, i] = s
    for i in range(n - 1, -1, -1):
        s = X[r, i]
        for k in range(i + 1, n):
            s -= W[i, k] * X[r, k]
        X[r, i] = s * W[i, i]


# -- substeps -------------------------------------------------------------------------------
@njit(inline="always")
def _substep(q, qd, gc, moments, modes, no_penalty, fk, retry, K, D, h, ground, cfg, pt, A,
             A0, W, Js, KQ, KV, V, b, b0, tvs, fs, piv, hints, yq, yv):
    """One substep of ``h`` from (q, qd) with the branches ``modes`` frozen, into (yq, yv):
    Ralston's RK3 where no penalty force is active (``integrator._rk3``), else ROS2 with the
    penalty Jacobian K, D (``integrator.substep``); ``fk`` (6,): the penalty forces at the
    start (see :func:`_evaluate`).

    ``retry``: the same start as the previous call, with a shorter h: the first stage's
    evaluation, which does not depend on h, is kept (RK3: KQ[0], KV[0]; ROS2: A0, b0).
    One loop over the stages, so that the evaluation is compiled once. Work arrays: A, A0, W,
    Js (7, 7); KQ, KV (4, 7), the stage slopes (RK3) or increments u (ROS2); V (6, 7) rows
    tmp, rv, rq, rhs, stage q, stage qd; b, b0 (7,), tvs (8,), fs (4,).
    """
    if no_penalty:
        nstages = 3
        half = 0.5 * h
        h34 = 0.75 * h
        gh = ch = a21 = 0.0
    else:
        nstages = 2
        half = h34 = 0.0
        gh = cfg[CFG_GAMMA] * h
        ch = cfg[CFG_C21] / h
        a21 = cfg[CFG_A21]
    TMP, RV, RQ, RHS, SQ, SV = 0, 1, 2, 3, 4, 5
    for st in range(nstages):
        # the stage state
        if st == 0:
            if no_penalty and retry:
                continue            # k1 kept
            for i in range(7):
                V[SQ, i] = q[i]
                V[SV, i] = qd[i]
        elif no_penalty:
            if st == 1:
                for i in range(7):
                    V[SQ, i] = q[i] + half * KQ[0, i]
                    V[SV, i] = qd[i] + half * KV[0, i]
            else:
                for i in range(7):
                    V[SQ, i] = q[i] + h34 * KQ[1, i]
                    V[SV, i] = qd[i] + h34 * KV[1, i]
        else:
            for i in range(7):
                V[SQ, i] = q[i] + a21 * KQ[0, i]
                V[SV, i] = qd[i] + a21 * KV[0, i]
        if st > 0 or not retry:
            # the forces are known at the start, and zero throughout an RK3 substep
            _evaluate(V, SQ, SV, moments, modes, no_penalty or st == 0, fk, gc, ground, cfg, pt,
                      A, b, Js, tvs, fs, hints)
        if no_penalty:
            if st == 0:
                for i in range(7):
                    for j in range(7):
                        A0[i, j] = A[i, j]
            for i in range(7):
                KQ[st, i] = V[SV, i]
            _cholesky_solve(A, b, KV, st)
            continue
        # ROS2: (I/(gamma h) - J) u = r reduces to W uv = gh (A0 rv + gh K rq)
        if st == 0:
            if not retry:
                for i in range(7):
                    b0[i] = b[i]
                    for j in range(7):
                        A0[i, j] = A[i, j]
            ghgh = gh * gh
            for i in range(7):
                for j in range(7):
                    W[i, j] = A0[i, j] - gh * D[i, j] - ghgh * K[i, j]
            _lu_factor(W, piv)
            for i in range(7):
                V[RQ, i] = qd[i]
                V[RV, i] = b0[i]   # A0 @ rv with rv = A0^-1 b is b itself
        else:
            for i in range(7):
                V[RQ, i] = V[SV, i] + ch * KQ[0, i]
            _cholesky_solve(A, b, V, RHS)
            for i in range(7):
                V[TMP, i] = V[RHS, i] + ch * KV[0, i]
            for i in range(7):
                s = 0.0
                for j in range(7):
                    s += A0[i, j] * V[TMP, j]
                V[RV, i] = s
        for i in range(7):
            s = 0.0
            for j in range(7):
                s += K[i, j] * V[RQ, j]
            V[RHS, i] = gh * (V[RV, i] + gh * s)
        _lu_solve(W, piv, V, RHS, KV, st)
        for i in range(7):
            KQ[st, i] = gh * (V[RQ, i] + KV[st, i])
    # the local error estimate, into KQ[3], KV[3] (rows the stages leave free)
    if no_penalty:
        h9 = h / 9
        for i in range(7):
            yq[i] = q[i] + h9 * (2 * KQ[0, i] + 3 * KQ[1, i] + 4 * KQ[2, i])
            yv[i] = qd[i] + h9 * (2 * KV[0, i] + 3 * KV[1, i] + 4 * KV[2, i])
            # against the embedded second-order midpoint rule y + h k2
            KQ[3, i] = yq[i] - q[i] - h * KQ[1, i]
            KV[3, i] = yv[i] - qd[i] - h * KV[1, i]
    else:
        m1, m2 = cfg[CFG_M1], cfg[CFG_M2]
        e = 0.5 / cfg[CFG_GAMMA]
        for i in range(7):
            yq[i] = q[i] + m1 * KQ[0, i] + m2 * KQ[1, i]
            yv[i] = qd[i] + m1 * KV[0, i] + m2 * KV[1, i]
            # against the embedded first-order y + u1 / gamma
            KQ[3, i] = e * (KQ[0, i] + KQ[1, i])
            KV[3, i] = e * (KV[0, i] + KV[1, i])


@njit(inline="always")
def _energy_error(qd, moments, push_x, push_y, fk, J, A0, eq, ev):
    """The first-order energy error (J) of a piece whose local error is ``eq``, ``ev`` (7,)
    (``integrator.energy_error``): the work of the held moments and of the penalty forces at
    the start, ``fk`` = [tip forces (4), knee moments (2)], through the position error,
    and the momentum A0 qd through the velocity error; ``J`` is the tip Jacobian and ``A0``
    the mass matrix at the start; a push (``push_x``, ``push_y``, N) works through the error
    of x0, y0."""
    w = 0.0
    for i in range(4):
        w += moments[i] * eq[3 + i]
    w += push_x * eq[0] + push_y * eq[1]
    wp = fk[4] * eq[5] + fk[5] * eq[6]
    for r in range(4):
        s = 0.0
        for c in range(7):
            s += J[r, c] * eq[c]
        wp += fk[r] * s
    pv = 0.0
    for i in range(7):
        s = 0.0
        for j in range(7):
            s += A0[i, j] * qd[j]
        pv += s * ev[i]
    return abs(w) + abs(wp) + abs(pv)


@njit(inline="always")
def _anchor_at_start(gc, newgc):
    """A touching tip that sticks while its anchor is still to be set (it has just touched
    down, or its slide has ended) is anchored at the start of the piece, so that its
    tangential spring acts over the piece (``integrator.anchor_at_start``): the memory
    ``gc`` takes such a leg's values from ``newgc``, the memory decided at the start.
    Returns whether it changed."""
    changed = False
    for leg in range(2):
        if gc[2 * leg + 1] != 0.0 and newgc[2 * leg + 1] == 0.0:
            gc[2 * leg] = newgc[2 * leg]
            gc[2 * leg + 1] = 0.0
            changed = True
    return changed


@njit
def _modes_differ(a, b):
    for i in range(NMODES):
        if a[i] != b[i]:
            return True
    return False


@njit
def _switch_cell(q, qd, tv, yq, yv, tvy, m_start, m_end, gc, h, cells, pt, cfg, ground, J, A,
                 A0, b0, V):
    """The cell (0 .. cells-1) of the first switch in a piece of ``h`` from (q, qd) to
    (yq, yv) whose branches ``m_start`` differ from ``m_end`` at its end
    (:func:`_shared.switch_fraction`); ``J`` the tip Jacobian at the start, ``A0``, ``b0``
    its A and b (of a ROS2 substep), ``A``, ``V`` (>= 2 rows) work arrays. Not inlined: it
    runs only where a piece fails, and the step's loop stays small."""
    # the accelerations at the start, where a knee leaves its limiter or a tip's normal
    # force ends
    qdd0, ta0 = V[0], V[1]
    if _shared.reads_start_accelerations(m_start, m_end):
        # (a ROS2 substep: a penalty force is on) A0 qdd0 = b0
        for i in range(7):
            for j in range(7):
                A[i, j] = A0[i, j]
        _cholesky_solve(A, b0, V, 0)
        _tip_bias(_as_tuple7(q), _as_tuple7(qd), pt, ta0)
        for r in range(4):
            s = ta0[r]
            for c in range(7):
                s += J[r, c] * qdd0[c]
            ta0[r] = s
    u = _shared.switch_fraction(q, qd, qdd0, tv, ta0, yq, yv, tvy, m_start, m_end, gc, h,
                                cfg[CFG_KK], cfg[CFG_BK], cfg[CFG_KMIN], cfg[CFG_KMAX],
                                cfg[CFG_KY], cfg[CFG_BY], cfg[CFG_KX], cfg[CFG_BX],
                                cfg[CFG_MUS], ground)
    return _shared.switch_cell(u, cells)


#: Work array sizes of one step (float64 and int64), and the deepest refinement they allow.
MAX_DEPTH = 10
_NSTACK = 2 ** MAX_DEPTH   # pieces pending: disjoint, of one cell or more
_NWORK_STEP = 9 * 49 + 20 * 7 + 8 * 8
_NIWORK_STEP = 2 * NMODES + 7 + 2 + _NSTACK + 2
#: iwork index of the count of substep solves of the last call of :func:`_advance`.
IW_SOLVES = _NIWORK_STEP - 2
IW_REJECTS = _NIWORK_STEP - 1
#: Work of one env step (:func:`_env_step`): the step's, then the state before the step
#: (18), the clipped action (4), the moments (4), the sensors (6, with 22 of their own
#: scratch: tip velocities 8, forces 4, knee moments 2, tangents 4, the energy's two terms
#: 2, 2 spare), the link points (14) and the sensors' tip Jacobian (28); integers:
#: branches and segment hints.
NWORK = _NWORK_STEP + 18 + 4 + 4 + 6 + 22 + 14 + 28
NIWORK = _NIWORK_STEP + NMODES + 2


def make_work(rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Work arrays of :func:`env_step` (``(NWORK,)``, ``(NIWORK,)`` int64), or ``rows``
    of them (``(rows, NWORK)``, ``(rows, NIWORK)``) for the batch entry points, which use
    row k in numba's thread k (so ``rows`` = ``numba.config.NUMBA_NUM_THREADS``; the
    one-thread batch and :func:`reset_batch` use row 0). Nothing in them lives from one
    call to the next."""
    if rows is None:
        return np.zeros(NWORK), np.zeros(NIWORK, dtype=np.int64)
    return np.zeros((rows, NWORK)), np.zeros((rows, NIWORK), dtype=np.int64)


@njit
def _step(x, moments, p, cfg, ground):
    """Advance the state ``x`` (18,) = [q, qd, gcstate] in place by ``st``, ``moments`` (4,)
    (N m) held: ``cfg[CFG_SUBSTEPS]`` substeps of ``cfg[CFG_SIM_DT]``, each advanced in
    pieces on a grid of ``2**cfg[CFG_DEPTH]`` cells, split where a branch switches inside
    a piece or its estimated energy error is above ``cfg[CFG_ENERGY_TOL]``, as
    ``integrator.step`` (the same stack of pending pieces). Returns the numbers of substep
    solves and of pieces rejected by the error control."""
    work = np.empty(_NWORK_STEP)
    iwork = np.zeros(_NIWORK_STEP, dtype=np.int64)
    _advance(x, moments, p, cfg, ground, work, iwork)
    return iwork[IW_SOLVES], iwork[IW_REJECTS]


@njit(inline="always")
def _end_branches(work, iwork):
    """Views of :func:`_advance`'s work arrays: the branches (NMODES,) and tip forces (4,)
    decided at the end of its last accepted piece."""
    o = 9 * 49 + 20 * 7 + 6 * 8
    return iwork[NMODES:2 * NMODES], work[o:o + 4]


@njit
def _advance(x_in, moments_in, p, cfg_in, ground_in, work, iwork):
    """:func:`_step` on the work arrays ``work``, ``iwork``, which the caller keeps alive.
    Returns True where the last accepted piece left the contact memory as it was: then the
    branches and tip forces decided at its end (:func:`_end_branches`) are those of the new
    state, as :func:`_sensors` would decide them.

    Every array used below is an unmanaged view (see :func:`_unmanaged`), so that passing
    it to the stage functions costs no reference counting."""
    x, moments = _unmanaged(x_in), _unmanaged(moments_in)
    cfg, ground = _unmanaged(cfg_in), _unmanaged(ground_in)
    w, iw = _unmanaged(work), _unmanaged(iwork)
    pt = _as_tuple10(p)
    mats = w[0:9 * 49].reshape((9, 7, 7))
    A, A0, W, Js, K, D, J, Jy = (mats[0], mats[1], mats[2], mats[3], mats[4], mats[5],
                                 mats[6], mats[7])
    o = 9 * 49
    rows = w[o:o + 20 * 7].reshape((20, 7))
    KQ, KV, V = rows[0:4], rows[4:8], rows[8:14]
    q, qd, yq, yv, bvec = rows[14], rows[15], rows[16], rows[17], rows[19]
    o += 20 * 7
    small = w[o:o + 8 * 8].reshape((8, 8))
    tv, tvy, tvs = small[0], small[1], small[2]
    force, knee, fs = small[3, 0:4], small[3, 4:6], small[4, 0:4]
    segt, gc, newgc = small[4, 4:8], small[5, 0:4], small[5, 4:8]
    m_end, f_end = _end_branches(w, iw)
    s_end, k_end = small[6, 4:8], small[7, 0:2]
    fk, b0 = small[7, 2:8], rows[18]
    o += 8 * 8
    m_start = iw[0:NMODES]
    piv = iw[2 * NMODES:2 * NMODES + 7]
    hints = iw[2 * NMODES + 7:2 * NMODES + 9]
    stack = iw[2 * NMODES + 9:2 * NMODES + 9 + _NSTACK]   # cell counts of pending pieces
    hints[0] = -1
    hints[1] = -1
    for i in range(7):
        q[i] = x[i]
        qd[i] = x[7 + i]
    for i in range(4):
        gc[i] = x[14 + i]
    depth = min(int(cfg[CFG_DEPTH]), MAX_DEPTH)
    ncells = 1 << depth
    cell = cfg[CFG_SIM_DT] / ncells
    _tips(q, qd, pt, J, tv)
    # the branches, forces and tangents at the start are already known (from the end of the
    # substep just accepted, when that left the contact memory as it was)
    start_known = False
    pref = ncells   # the longest piece (cells) to try next: the error control's proposal
    iw[IW_SOLVES] = 0
    iw[IW_REJECTS] = 0
    for _ in range(int(cfg[CFG_SUBSTEPS])):
        stack[0] = ncells
        top = 1
        fresh = True
        retry = False
        no_penalty = True
        while top > 0:
            top -= 1
            cells = stack[top]
            if cells > pref:
                stack[top] = cells - pref
                stack[top + 1] = pref
                top += 2
                continue
            hh = cells * cell
            if fresh:
                # branches at the start, with the contact memory as it now is
                if start_known:
                    for i in range(NMODES):
                        m_start[i] = m_end[i]
                    for i in range(4):
                        force[i] = f_end[i]
                        segt[i] = s_end[i]
                    knee[0], knee[1] = k_end[0], k_end[1]
                else:
                    _penalties(q, qd, tv, gc, ground, cfg, True, m_start, force, knee, newgc,
                               segt, hints)
                    if _anchor_at_start(gc, newgc):
                        _penalties(q, qd, tv, gc, ground, cfg, True, m_start, force, knee,
                                   None, segt, hints)
                no_penalty = True
                for i in range(NMODES):
                    if m_start[i] != 0:
                        no_penalty = False
                if not no_penalty:
                    _penalty_jacobians(m_start, J, segt, gc, cfg, K, D)
                for i in range(4):
                    fk[i] = force[i]
                fk[4], fk[5] = knee[0], knee[1]
                fresh = False
                retry = False
            iw[IW_SOLVES] += 1
            _substep(q, qd, gc, moments, m_start, no_penalty, fk, retry, K, D, hh, ground, cfg,
                     pt, A, A0, W, Js, KQ, KV, V, bvec, b0, tvs, fs, piv, hints, yq, yv)
            err = _energy_error(qd, moments, cfg[CFG_PUSH_X], cfg[CFG_PUSH_Y], fk, J, A0, KQ[3],
                                KV[3]) / cfg[CFG_ENERGY_TOL]
            retry = True
            # branches at the end, with the memory of the start; the memory carried on
            _tips(yq, yv, pt, Jy, tvy)
            _penalties(yq, yv, tvy, gc, ground, cfg, True, m_end, f_end, k_end, newgc, s_end,
                       hints)
            k = cells - 1
            if cells > 1 and _modes_differ(m_start, m_end):
                k = _switch_cell(q, qd, tv, yq, yv, tvy, m_start, m_end, gc, hh, cells, pt,
                                 cfg, ground, J, A, A0, b0, V)
            if k == cells - 1:
                # no switch across the piece, or in its last cell: the error control
                if err > 1.0 and cells > 1:
                    iw[IW_REJECTS] += 1
                    pref = _shared.piece_after_rejection(cells, err)
                    k = pref - 1
                else:
                    pref = _shared.piece_after_acceptance(cells, err, ncells)
            if k < cells - 1:
                # the cells up to and including the switch's on top, the rest below
                stack[top] = cells - k - 1
                stack[top + 1] = k + 1
                top += 2
            else:
                for i in range(7):
                    q[i] = yq[i]
                    qd[i] = yv[i]
                start_known = True
                for i in range(4):
                    if gc[i] != newgc[i]:
                        start_known = False
                    gc[i] = newgc[i]
                for i in range(8):
                    tv[i] = tvy[i]
                for r in range(4):
                    for c in range(7):
                        J[r, c] = Jy[r, c]
                fresh = True
    for i in range(7):
        x[i] = q[i]
        x[7 + i] = qd[i]
    for i in range(4):
        x[14 + i] = gc[i]
    return start_known


@njit
def _sense(x, pt, cfg, ground, out, J, tv, force, knee, segt, modes, hints):
    """Touch sensors and tip forces at ``x`` into ``out`` (6,) = [s_L, s_R, FLx, FLy, FRx,
    FRy], on the given work arrays (``J`` (4, 7), ``tv`` (8,), ``force`` (4,), ``knee`` (2,),
    ``segt`` (4,), ``modes`` (NMODES,) and ``hints`` (2,) int64)."""
    hints[0] = -1
    hints[1] = -1
    q, qd, gc = x[0:7], x[7:14], x[14:18]
    _tips(q, qd, pt, J, tv)
    _penalties(q, qd, tv, gc, ground, cfg, True, modes, force, knee, None, segt, hints)
    out[0] = float(modes[2])
    out[1] = float(modes[5])
    for i in range(4):
        out[2 + i] = force[i]


@njit
def _sensors(x, p, cfg, ground, out):
    """Touch sensors and tip forces at ``x``: ``out`` (6,) = [s_L, s_R, FLx, FLy, FRx, FRy]."""
    work = np.empty(50)
    J = work[0:28].reshape((4, 7))
    iwork = np.empty(NMODES + 2, dtype=np.int64)
    _sense(x, _as_tuple10(p), cfg, ground, out, J, work[28:36], work[36:40], work[40:42],
           work[42:46], iwork[0:NMODES], iwork[NMODES:NMODES + 2])


# -- one env step: simulator, divergence, sensors, health, reward, observation -----------
@njit(inline="always")
def _env_work(work, iwork):
    """The env step's views of its work arrays after the simulator step's part (layout
    :data:`NWORK`): ``(before, action, moments, sens, tv, force, knee, segt, points, J,
    modes, hints, energy)``; ``energy`` (2,) takes two of the sensors' spare places."""
    o = _NWORK_STEP
    before = work[o:o + 18]
    action = work[o + 18:o + 22]
    moments = work[o + 22:o + 26]
    sens = work[o + 26:o + 32]
    tv, force = work[o + 32:o + 40], work[o + 40:o + 44]
    knee, segt = work[o + 44:o + 46], work[o + 46:o + 50]
    points = work[o + 54:o + 68].reshape((7, 2))
    J = work[o + 68:o + 96].reshape((4, 7))
    energy = work[o + 50:o + 52]
    modes = iwork[_NIWORK_STEP:_NIWORK_STEP + NMODES]
    hints = iwork[_NIWORK_STEP + NMODES:_NIWORK_STEP + NMODES + 2]
    return before, action, moments, sens, tv, force, knee, segt, points, J, modes, hints, energy


@njit
def _env_step(x, action_in, p, cfg, ground, envcfg, obs, res, work_in, iwork_in):
    """One step of the env, as ``FiveLinkBipedEnv.step`` does it on the reference backend.

    ``x`` (18,) is advanced in place (left as it was if the step diverged); ``action_in``
    (4,) is the normalized action: if any value is not finite, ``res[RES_BAD_ACTION]`` is set
    and nothing else is done; else it is clipped to [-1, 1] (``res[RES_CLIPPED]`` says if
    it was). ``obs`` (16,) or (15,) and ``res`` (:data:`NRES`,) receive the observation and
    the results (see ``RES_*``); ``work_in``, ``iwork_in``: see :func:`make_work`. No
    allocations.
    """
    work, iwork = _unmanaged(work_in), _unmanaged(iwork_in)
    (before, action, moments, sens, tv, force, knee, segt, points, J, modes,
     hints, energy) = _env_work(work, iwork)
    for i in range(NRES):
        res[i] = 0.0
    clipped = False
    for i in range(4):
        a = action_in[i]
        if not math.isfinite(a):
            res[RES_BAD_ACTION] = 1.0
            return
        if a > 1.0:
            a = 1.0
            clipped = True
        elif a < -1.0:
            a = -1.0
            clipped = True
        action[i] = a
        moments[i] = envcfg[ENV_MAX_TORQUE] * a * envcfg[ENV_MOTOR + i]
    for i in range(18):
        before[i] = x[i]
    known = _advance(x, moments, p, cfg, ground, work, iwork)
    q, qd = x[0:7], x[7:14]
    diverged = _shared.is_diverged(q, qd)
    res[RES_SOLVES] = float(iwork[IW_SOLVES])
    if diverged:
        for i in range(18):
            x[i] = before[i]
        x_velocity = 0.0
    else:
        x_velocity = (x[0] - before[0]) / envcfg[ENV_ST]
        res[RES_WORK] = _shared.moment_work(moments, before, x)
    _energy_terms(q, qd, p, energy)
    res[RES_ENERGY] = energy[0] + energy[1]
    if known and not diverged:
        # the sensors as the step's last piece decided them at this state
        m_end, f_end = _end_branches(work, iwork)
        sens[0] = float(m_end[2])
        sens[1] = float(m_end[5])
        for i in range(4):
            sens[2 + i] = f_end[i]
    else:
        _sense(x, _as_tuple10(p), cfg, ground, sens, J, tv, force, knee, segt, modes, hints)
    healthy = False
    if not diverged:
        _link_points(q, p, points)
        healthy = _shared.is_healthy(q, points, ground, envcfg[ENV_Z_LOW], envcfg[ENV_Z_HIGH],
                                     envcfg[ENV_ANGLE_LOW], envcfg[ENV_ANGLE_HIGH])
    reward, r_fwd, r_ctrl, r_surv = _shared.reward_terms(
        x_velocity, action, healthy, envcfg[ENV_FORWARD_W], envcfg[ENV_CTRL_W],
        envcfg[ENV_HEALTHY_REWARD])
    terminated = diverged or ((not healthy) and envcfg[ENV_TERMINATE] != 0.0)
    _shared.observation(q, qd, sens[0:2], envcfg[ENV_EXCLUDE_X0] != 0.0, obs)
    res[RES_REWARD] = reward
    res[RES_FORWARD] = r_fwd
    res[RES_CTRL] = r_ctrl
    res[RES_SURVIVE] = r_surv
    res[RES_X_VELOCITY] = x_velocity
    res[RES_HEALTHY] = 1.0 if healthy else 0.0
    res[RES_DIVERGED] = 1.0 if diverged else 0.0
    res[RES_TERMINATED] = 1.0 if terminated else 0.0
    res[RES_CLIPPED] = 1.0 if clipped else 0.0
    for i in range(6):
        res[RES_SL + i] = sens[i]


@njit
def _env_reset(x, p, cfg, ground, envcfg, obs, res, work_in, iwork_in):
    """The sensors (into ``res[RES_SL:RES_FRY + 1]``) and the observation at a reset state
    ``x``, as the env's reset computes them; no allocations."""
    work, iwork = _unmanaged(work_in), _unmanaged(iwork_in)
    _, _, _, sens, tv, force, knee, segt, _, J, modes, hints, _ = _env_work(work, iwork)
    _sense(x, _as_tuple10(p), cfg, ground, sens, J, tv, force, knee, segt, modes, hints)
    for i in range(6):
        res[RES_SL + i] = sens[i]
    _shared.observation(x[0:7], x[7:14], sens[0:2], envcfg[ENV_EXCLUDE_X0] != 0.0, obs)


@njit(inline="always")
def _batch_row(i, k, X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
               iwork, T, elapsed):
    """Row ``i`` of the batch entry points, on the work row ``k`` (the thread's), with its
    own parameters ``P[i]``, ``CFG[i]``, ``ENVCFG[i]`` and ground ``GROUNDS[GIDX[i]]``. The
    rows are taken from unmanaged views: with reference counts, the threads of the parallel
    loop would update the same counters of the shared arrays atomically at every row."""
    envcfg = _unmanaged(ENVCFG)[i]
    if active[i]:
        _env_step(_unmanaged(X)[i], _unmanaged(actions)[i], _unmanaged(P)[i], _unmanaged(CFG)[i],
                  _unmanaged(GROUNDS)[GIDX[i]], envcfg, _unmanaged(obs)[i],
                  _unmanaged(res)[i], _unmanaged(work)[k], _unmanaged(iwork)[k])
        elapsed[i] += 1
        if res[i, RES_DIVERGED] == 0.0:
            T[i] += envcfg[ENV_ST]
    else:
        res[i, RES_REWARD] = 0.0
        res[i, RES_TERMINATED] = 0.0


# -- cached entry points --------------------------------------------------------------------
#: The sources compiled into the entry points. Every module whose functions the kernel
#: compiles must be listed here, or edits to it could run stale.
KERNEL_SOURCES = (Path(__file__), Path(gen.__file__), Path(_shared.__file__),
                  Path(_kernel_trig.__file__))


def sources_hash(paths=KERNEL_SOURCES) -> str:
    """sha256 over the given source files' bytes (hex)."""
    h = hashlib.sha256()
    for path in paths:
        h.update(Path(path).name.encode())
        h.update(Path(path).read_bytes())
    return h.hexdigest()


SOURCE_HASH = sources_hash()


def _entry_points(key: str):
    """The cached entry points, closures over ``key`` (the sources' hash) so that numba's
    cache index, which hashes a closure's cell contents, changes with every source.

    Cached by :func:`biped_env.physics.compiled.cache.cached` rather than ``cache=True``: an unwritable
    cache folder falls back to a writable one and a damaged entry is rebuilt, so the cache
    never stops the package from working."""
    from biped_env.physics.compiled.cache import cached

    @cached(njit)
    def step(x, moments, p, cfg, ground):
        """Advance ``x`` (18,) in place by st with ``moments`` (4,) (N m) held; returns
        the numbers of substep solves and of rejected pieces."""
        _key = key  # noqa: F841  (ties the cache entry to the sources)
        return _step(x, moments, p, cfg, ground)

    @cached(njit)
    def sensors(x, p, cfg, ground, out):
        """``out`` (6,) = [s_L, s_R, FLx, FLy, FRx, FRy] at ``x`` (18,)."""
        _key = key  # noqa: F841
        _sensors(x, p, cfg, ground, out)

    @cached(njit)
    def env_step(x, action, p, cfg, ground, envcfg, obs, res, work, iwork):
        """One env step (:func:`_env_step`): ``x`` (18,) in place, ``obs`` and ``res`` out."""
        _key = key  # noqa: F841
        _env_step(x, action, p, cfg, ground, envcfg, obs, res, work, iwork)

    @cached(njit)
    def env_step_batch(X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
                       iwork, T, elapsed):
        """:func:`env_step` for each row i of ``X`` (N, 18) with ``active[i]``, in one thread
        (``work``, ``iwork``: row 0 used), with env i's parameters (``P[i]``, ``CFG[i]``,
        ``ENVCFG[i]``) and ground ``GROUNDS[GIDX[i]]``; then its time ``T[i]`` advances by
        st unless the step diverged, and its step count ``elapsed[i]`` by one. Rows not
        active get reward 0 and are not terminated."""
        _key = key  # noqa: F841
        for i in range(X.shape[0]):
            _batch_row(i, 0, X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
                       iwork, T, elapsed)

    @cached(njit, parallel=True)
    def env_step_batch_parallel(X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res,
                                work, iwork, T, elapsed):
        """:func:`env_step_batch` across numba's threads."""
        _key = key  # noqa: F841
        for i in prange(X.shape[0]):
            # one row of work per thread, which stays in its core's cache
            _batch_row(i, get_thread_id(), X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG,
                       obs, res, work, iwork, T, elapsed)

    @cached(njit)
    def reset_batch(X, mask, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work, iwork):
        """Sensors (into ``res``) and observations (into ``obs``) of the rows of ``X`` with
        ``mask[i]``, after a reset (:func:`_env_reset`), each with its own parameters and
        ground as in :func:`env_step_batch`."""
        _key = key  # noqa: F841
        for i in range(X.shape[0]):
            if mask[i]:
                _env_reset(X[i], P[i], CFG[i], GROUNDS[GIDX[i]], ENVCFG[i], obs[i], res[i],
                           work[0], iwork[0])

    return step, sensors, env_step, env_step_batch, env_step_batch_parallel, reset_batch


(step, sensors, env_step, env_step_batch, env_step_batch_parallel,
 reset_batch) = _entry_points(SOURCE_HASH)
