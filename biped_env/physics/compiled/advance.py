"""The kernel's step: the algorithm of :func:`biped_env.physics.integrator.step`, step for
step, on preallocated work arrays (:func:`advance`), and the sensors at a state
(:func:`sense`).

Per substep of ``sim_dt`` the penalty branches are decided at the start and frozen; the
substep is Ralston's RK3 where no penalty force is active and the Rosenbrock-W method ROS2
with the penalty Jacobian otherwise; the substep is advanced in pieces on a grid of
``sim_dt / 2**REFINE_DEPTH``: a piece across which a branch switches is split at the cell
where the switch is estimated to lie (:func:`biped_env.physics.stepping.switch_fraction`),
and a piece whose estimated energy error is above ``ENERGY_TOL`` is shortened by the
step-size rule (:func:`biped_env.physics.stepping.piece_after_rejection`); a probe (the
first part of such a split) kept short of its switch places the next probe from the end
state of the split try, without another try; a touching tip that sticks with its anchor
still to be set is anchored at the piece's start; the contact memory is advanced at each
kept piece's end.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics import stepping
from biped_env.physics.compiled.evaluate import evaluate, tip_bias, tips
from biped_env.physics.compiled.jit import as_tuple7, as_tuple10, njit, unmanaged
from biped_env.physics.compiled.layout import (
    CFG_A21, CFG_BK, CFG_BX, CFG_BY, CFG_C21, CFG_DEPTH, CFG_ENERGY_TOL, CFG_GAMMA, CFG_KK, CFG_KMAX,
    CFG_KMIN, CFG_KX, CFG_KY, CFG_M1, CFG_M2, CFG_MUS, CFG_PUSH_X, CFG_PUSH_Y, CFG_SIM_DT, CFG_SUBSTEPS,
    IW_BRACKET, IW_END, IW_HINTS, IW_PIV, IW_REJECTS, IW_SOLVES, IW_STACK, IW_START, MAX_DEPTH,
    NIWORK_STEP, NMODES, NROWS, NSMALL, NSTACK, NWORK_SENSE, NWORK_STEP, SMALL_ROW, W_F_END, W_MATS,
    W_ROWS, W_SMALL, WS_FORCE, WS_J, WS_KNEE, WS_SEGT, WS_TV)
from biped_env.physics.compiled.linalg import cholesky_solve, ldl_factor, ldl_solve, lu_factor, lu_solve
from biped_env.physics.compiled.penalties import penalties, penalty_jacobians


# -- substeps -------------------------------------------------------------------------------
@njit(inline="always")
def symmetric_branches(modes):
    """Whether the penalty Jacobian of the branches ``modes`` is symmetric, which makes the
    Rosenbrock matrix W = A0 - gamma h D - (gamma h)^2 K symmetric positive definite: no tip
    slides with its normal force on (a sliding tip's friction is the normal force's, turned
    into the tangent; a sticking tip's springs and dampers, the knees' and a free tip's
    derivatives are symmetric and negative semidefinite)."""
    for leg in range(2):
        j = 2 + 3 * leg
        if modes[j] != 0 and modes[j + 1] != 0 and modes[j + 2] != 0:
            return False
    return True


@njit(inline="always")
def substep(q, qd, gc, moments, modes, no_penalty, fk, retry, K, D, h, ground, cfg, pt, A,
             A0, W, Js, KQ, KV, V, b, b0, tvs, fs, piv, hints, yq, yv):
    """One substep of ``h`` from (q, qd) with the branches ``modes`` frozen, into (yq, yv):
    Ralston's RK3 where no penalty force is active (``integrator._rk3``), else ROS2 with the
    penalty Jacobian K, D (``integrator.substep``); ``fk`` (6,): the penalty forces at the
    start (see :func:`.evaluate.evaluate`).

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
    symmetric = not no_penalty and symmetric_branches(modes)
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
            evaluate(V, SQ, SV, moments, modes, no_penalty or st == 0, fk, gc, ground, cfg, pt,
                      A, b, Js, tvs, fs, hints)
        if no_penalty:
            if st == 0:
                for i in range(7):
                    for j in range(7):
                        A0[i, j] = A[i, j]
            for i in range(7):
                KQ[st, i] = V[SV, i]
            cholesky_solve(A, b, KV, st)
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
            if symmetric:
                ldl_factor(W)
            else:
                lu_factor(W, piv)
            for i in range(7):
                V[RQ, i] = qd[i]
                V[RV, i] = b0[i]   # A0 @ rv with rv = A0^-1 b is b itself
        else:
            for i in range(7):
                V[RQ, i] = V[SV, i] + ch * KQ[0, i]
            cholesky_solve(A, b, V, RHS)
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
        if symmetric:
            ldl_solve(W, V, RHS, KV, st)
        else:
            lu_solve(W, piv, V, RHS, KV, st)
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
def energy_error(qd, moments, push_x, push_y, fk, J, A0, eq, ev):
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
def anchor_at_start(gc, newgc):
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
def switch_cell(q, qd, tv, yq, yv, tvy, m_start, m_end, gc, h, cells, pt, cfg, ground, J, A,
                 A0, b0, V):
    """The cell (0 .. cells-1) of the first switch in a piece of ``h`` from (q, qd) to
    (yq, yv) whose branches ``m_start`` differ from ``m_end`` at its end
    (:func:`stepping.switch_fraction`); ``J`` the tip Jacobian at the start, ``A0``, ``b0``
    its A and b (of a ROS2 substep, or evaluated for the purpose where a probe is placed
    without a try; read only where :func:`stepping.reads_start_accelerations`), ``A``,
    ``V`` (>= 2 rows) work arrays. Not inlined: it runs only where a piece fails, and the
    step's loop stays small."""
    # the accelerations at the start, where a knee leaves its limiter or a tip's normal
    # force ends
    qdd0, ta0 = V[0], V[1]
    if stepping.reads_start_accelerations(m_start, m_end):
        # (a ROS2 substep: a penalty force is on) A0 qdd0 = b0
        for i in range(7):
            for j in range(7):
                A[i, j] = A0[i, j]
        cholesky_solve(A, b0, V, 0)
        tip_bias(as_tuple7(q), as_tuple7(qd), pt, ta0)
        for r in range(4):
            s = ta0[r]
            for c in range(7):
                s += J[r, c] * qdd0[c]
            ta0[r] = s
    u = stepping.switch_fraction(q, qd, qdd0, tv, ta0, yq, yv, tvy, m_start, m_end, gc, h,
                                cfg[CFG_KK], cfg[CFG_BK], cfg[CFG_KMIN], cfg[CFG_KMAX],
                                cfg[CFG_KY], cfg[CFG_BY], cfg[CFG_KX], cfg[CFG_BX],
                                cfg[CFG_MUS], ground)
    return stepping.switch_cell(u, cells)



@njit
def step_alloc(x, moments, p, cfg, ground):
    """Advance the state ``x`` (18,) = [q, qd, gcstate] in place by ``st``, ``moments`` (4,)
    (N m) held: ``cfg[CFG_SUBSTEPS]`` substeps of ``cfg[CFG_SIM_DT]``, each advanced in
    pieces on a grid of ``2**cfg[CFG_DEPTH]`` cells, split where a branch switches inside
    a piece or its estimated energy error is above ``cfg[CFG_ENERGY_TOL]``, as
    ``integrator.step`` (the same stack of pending pieces, probes and brackets). Returns the
    numbers of substep solves and of pieces rejected by the error control."""
    work = np.empty(NWORK_STEP)
    iwork = np.zeros(NIWORK_STEP, dtype=np.int64)
    advance(x, moments, p, cfg, ground, work, iwork)
    return iwork[IW_SOLVES], iwork[IW_REJECTS]


@njit(inline="always")
def end_branches(work, iwork):
    """Views of :func:`advance`'s work arrays: the branches (NMODES,) and tip forces (4,)
    decided at the end of its last accepted piece."""
    return iwork[IW_END:IW_END + NMODES], work[W_F_END:W_F_END + 4]


@njit
def advance(x_in, moments_in, p, cfg_in, ground_in, work, iwork):
    """:func:`step_alloc` on the work arrays ``work``, ``iwork``, which the caller keeps alive.
    Returns True where the last accepted piece left the contact memory as it was: then the
    branches and tip forces decided at its end (:func:`end_branches`) are those of the new
    state, as :func:`sensors_alloc` would decide them.

    Every array used below is an unmanaged view (see :func:`.jit.unmanaged`), so that passing
    it to the stage functions costs no reference counting."""
    x, moments = unmanaged(x_in), unmanaged(moments_in)
    cfg, ground = unmanaged(cfg_in), unmanaged(ground_in)
    w, iw = unmanaged(work), unmanaged(iwork)
    pt = as_tuple10(p)
    mats = w[W_MATS:W_ROWS].reshape((9, 7, 7))
    A, A0, W, Js, K, D, J, Jy = (mats[0], mats[1], mats[2], mats[3], mats[4], mats[5],
                                 mats[6], mats[7])
    rows = w[W_ROWS:W_SMALL].reshape((NROWS, 7))
    KQ, KV, V = rows[0:4], rows[4:8], rows[8:14]
    q, qd, yq, yv, bvec = rows[14], rows[15], rows[16], rows[17], rows[19]
    small = w[W_SMALL:NWORK_STEP].reshape((NSMALL, SMALL_ROW))
    tv, tvy, tvs = small[0], small[1], small[2]
    force, knee, fs = small[3, 0:4], small[3, 4:6], small[4, 0:4]
    segt, gc, newgc = small[4, 4:8], small[5, 0:4], small[5, 4:8]
    m_end, f_end = end_branches(w, iw)
    s_end, k_end = small[6, 4:8], small[7, 0:2]
    fk, b0 = small[7, 2:8], rows[18]
    # the end of a switch's bracket: state, tips and branches
    bq, bv, btv = rows[20], rows[21], small[8]
    m_bracket = iw[IW_BRACKET:IW_BRACKET + NMODES]
    m_start = iw[IW_START:IW_START + NMODES]
    piv = iw[IW_PIV:IW_PIV + 7]
    hints = iw[IW_HINTS:IW_HINTS + 2]
    stack = iw[IW_STACK:IW_STACK + NSTACK]   # cell counts of pending pieces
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
    tips(q, qd, pt, J, tv)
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
        probing = False   # the next try is a probe
        unders = 0        # probes in a row kept short of their switch
        bracket = -1      # the stack index of the rest after a probe (-1: none)
        place = False     # a probe fell short: place the next one from the bracket
        while top > 0:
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
                    penalties(q, qd, tv, gc, ground, cfg, True, m_start, force, knee, newgc,
                               segt, hints)
                    if anchor_at_start(gc, newgc):
                        penalties(q, qd, tv, gc, ground, cfg, True, m_start, force, knee,
                                   None, segt, hints)
                no_penalty = stepping.penalty_free(m_start)
                if not no_penalty:
                    penalty_jacobians(m_start, J, segt, gc, cfg, K, D)
                for i in range(4):
                    fk[i] = force[i]
                fk[4], fk[5] = knee[0], knee[1]
                fresh = False
                retry = False
                if place:
                    place = False
                    rest = stack[top - 1]
                    if stepping.branches_differ(m_start, m_bracket):
                        if stepping.reads_start_accelerations(m_start, m_bracket):
                            # A0, b0 at this start, which no try has evaluated yet
                            for i in range(7):
                                V[4, i] = q[i]
                                V[5, i] = qd[i]
                            evaluate(V, 4, 5, moments, m_start, True, fk, gc, ground, cfg, pt,
                                      A0, b0, Js, tvs, fs, hints)
                        unders += 1
                        k = stepping.probe_after_undershoot(
                            switch_cell(q, qd, tv, bq, bv, btv, m_start, m_bracket, gc,
                                        rest * cell, rest, pt, cfg, ground, J, A, A0, b0, V),
                            rest, unders)
                        probing = True
                        if k < rest - 1:
                            stack[top - 1] = rest - k - 1
                            stack[top] = k + 1
                            top += 1
            top -= 1
            cells = stack[top]
            if cells > pref:
                stack[top] = cells - pref
                stack[top + 1] = pref
                top += 2
                continue
            hh = cells * cell
            iw[IW_SOLVES] += 1
            substep(q, qd, gc, moments, m_start, no_penalty, fk, retry, K, D, hh, ground, cfg,
                     pt, A, A0, W, Js, KQ, KV, V, bvec, b0, tvs, fs, piv, hints, yq, yv)
            err = energy_error(qd, moments, cfg[CFG_PUSH_X], cfg[CFG_PUSH_Y], fk, J, A0, KQ[3],
                                KV[3]) / cfg[CFG_ENERGY_TOL]
            retry = True
            probe = probing
            probing = False
            # branches at the end, with the memory of the start; the memory carried on
            tips(yq, yv, pt, Jy, tvy)
            penalties(yq, yv, tvy, gc, ground, cfg, True, m_end, f_end, k_end, newgc, s_end,
                       hints)
            k = cells - 1
            switched = False
            if cells > 1 and stepping.branches_differ(m_start, m_end):
                switched = True
                k = switch_cell(q, qd, tv, yq, yv, tvy, m_start, m_end, gc, hh, cells, pt,
                                 cfg, ground, J, A, A0, b0, V)
                if not probe or k < cells - 1:
                    unders = 0
            if k == cells - 1:
                # no switch across the piece, or in its last cell: the error control
                if err > 1.0 and cells > 1:
                    iw[IW_REJECTS] += 1
                    pref = stepping.piece_after_rejection(cells, err)
                    k = pref - 1
                    bracket = -1
                else:
                    pref = stepping.piece_after_kept(cells, err, ncells, pref)
            if k < cells - 1:
                # the cells up to and including the switch's on top, the rest below
                stack[top] = cells - k - 1
                stack[top + 1] = k + 1
                top += 2
                if switched:
                    probing = True
                    bracket = top - 2
                    for i in range(7):
                        bq[i] = yq[i]
                        bv[i] = yv[i]
                    for i in range(8):
                        btv[i] = tvy[i]
                    for i in range(NMODES):
                        m_bracket[i] = m_end[i]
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
                if probe and not switched and bracket == top - 1 and stack[top - 1] > 1:
                    place = True
                else:
                    bracket = -1
    for i in range(7):
        x[i] = q[i]
        x[7 + i] = qd[i]
    for i in range(4):
        x[14 + i] = gc[i]
    return start_known


@njit
def sense(x, pt, cfg, ground, out, J, tv, force, knee, segt, modes, hints):
    """Touch sensors and tip forces at ``x`` into ``out`` (6,) = [s_L, s_R, FLx, FLy, FRx,
    FRy], on the given work arrays (``J`` (4, 7), ``tv`` (8,), ``force`` (4,), ``knee`` (2,),
    ``segt`` (4,), ``modes`` (NMODES,) and ``hints`` (2,) int64)."""
    hints[0] = -1
    hints[1] = -1
    q, qd, gc = x[0:7], x[7:14], x[14:18]
    tips(q, qd, pt, J, tv)
    penalties(q, qd, tv, gc, ground, cfg, True, modes, force, knee, None, segt, hints)
    out[0] = float(modes[2])
    out[1] = float(modes[5])
    for i in range(4):
        out[2 + i] = force[i]


@njit
def sensors_alloc(x, p, cfg, ground, out):
    """Touch sensors and tip forces at ``x``: ``out`` (6,) = [s_L, s_R, FLx, FLy, FRx, FRy]."""
    work = np.empty(NWORK_SENSE)
    J = work[WS_J:WS_TV].reshape((4, 7))
    iwork = np.empty(NMODES + 2, dtype=np.int64)
    sense(x, as_tuple10(p), cfg, ground, out, J, work[WS_TV:WS_FORCE], work[WS_FORCE:WS_KNEE],
          work[WS_KNEE:WS_SEGT], work[WS_SEGT:NWORK_SENSE], iwork[0:NMODES], iwork[NMODES:NMODES + 2])

