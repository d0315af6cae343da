"""The reference simulator step, in plain numpy: moments held for ``st``, error-controlled
pieces of substeps.

Stages, as a table of contents:

1. ``penalty_forces``: the knee limiter and the ground contact at a state, as generalized
   forces with their derivatives K = df/dq and D = df/dqd;
2. ``acceleration``: qdd = A(q)^-1 b(q, qd, M + knee moments, F);
3. ``substep``: one linearly implicit (Rosenbrock-W) step of a piece, the penalty forces
   treated implicitly through K and D, with its local error estimate; the contact memory
   is carried from the start of the piece (``anchor_at_start``) and advanced at its end;
4. ``energy_error``: that estimate as an energy error (J);
5. ``step``: ``st / sim_dt`` substeps with the moments held (zero-order hold), each
   advanced piece by piece on a grid of ``sim_dt / 2**REFINE_DEPTH``, split where a
   penalty branch switches inside a piece (a switch that changes a force: between a tip off
   the ground and one touching without force there is none) or its energy error is above
   ``ENERGY_TOL``.

The model is stiff only through the penalty forces (contact damping on the light tip,
knee-limiter damping on the near-singular knee mode), so only their Jacobian enters the
implicit solve; where no penalty force acts the piece is Ralston's explicit third-order
Runge-Kutta method.
"""

from __future__ import annotations

import numpy as np

from biped_env.physics import generated as gen
from biped_env.physics import stepping
from biped_env.physics import dynamics
from biped_env.physics.contact import leg_contact
from biped_env.physics.groundtable import GroundGeometry
from biped_env.physics.knees import knee_moments
from biped_env.physics.params import BipedParams
from biped_env.physics.stepping import LIE, ROS2, TABLEAUS, Tableau  # noqa: F401  (one definition)



class Model:
    """Parameters prepared for fast repeated use: constants and ground geometry."""

    def __init__(self, params: BipedParams):
        self.params = params
        self.p = params.constants()
        self.geom = GroundGeometry.from_ground(params.groundp.ground)
        self.ground_table = self.geom.table
        #: An external force [Fx, Fy] (N) on the torso's centre of mass, a generalized force
        #: on x0, y0 (the env's pushes; zero otherwise).
        self.push = np.zeros(2)


def penalty_forces(model: Model, q: np.ndarray, qd: np.ndarray, gcstate: np.ndarray,
                   modes: tuple | None = None):
    """Knee-limiter moments and tip forces at (q, qd) with contact memory ``gcstate``.

    ``modes``: the branches (knee, left tip, right tip) to use instead of deciding them.
    Returns ``(knee (2,), tipforce (4,), K (7, 7), D (7, 7), touch (2,), new_gcstate (4,),
    modes)``: K and D are the derivatives of the generalized penalty forces by q and qd
    (active branches; the small terms from the change of the tip Jacobian are left out).
    """
    prm = model.params
    knee, dk, db, kmode = knee_moments(q[5:7], qd[5:7], prm.knees,
                                       None if modes is None else modes[0])
    K = np.zeros((7, 7))
    D = np.zeros((7, 7))
    K[5, 5], K[6, 6] = dk
    D[5, 5], D[6, 6] = db
    tips = np.empty(4)
    gen.tip_positions(q, model.p, tips)
    J = np.empty((4, 7))
    gen.tip_jacobian(q, model.p, J)
    vtips = J @ qd
    force = np.zeros(4)
    touch = np.zeros(2)
    new_gc = np.empty(4)
    out_modes = [kmode, None, None]
    for leg in range(2):
        sl = slice(2 * leg, 2 * leg + 2)
        f, s, anchor, sliding, dFdp, dFdv, out_modes[1 + leg] = leg_contact(
            model.geom, prm.groundp, tips[sl], vtips[sl], gcstate[2 * leg], gcstate[2 * leg + 1],
            None if modes is None else modes[1 + leg])
        force[sl] = f
        touch[leg] = s
        new_gc[2 * leg], new_gc[2 * leg + 1] = anchor, sliding
        if s:
            Jl = J[sl]
            K += Jl.T @ dFdp @ Jl
            D += Jl.T @ dFdv @ Jl
    return knee, force, K, D, touch, new_gc, tuple(out_modes)


def acceleration(model: Model, q, qd, moments, gcstate, modes=None):
    """qdd with the held ``moments`` (4,), the knee limiter and the contact forces."""
    knee, force, *_ = penalty_forces(model, q, qd, gcstate, modes)
    M = moments.copy()
    M[2:] += knee
    A = np.empty((7, 7))
    gen.mass_matrix(q, model.p, A)
    b = np.empty(7)
    gen.rhs(q, qd, M, force, model.p, b)
    if model.push[0] != 0.0 or model.push[1] != 0.0:
        b[0] += model.push[0]
        b[1] += model.push[1]
    return np.linalg.solve(A, b)


def _rk3(model: Model, q, qd, gcstate, moments, h: float, modes):
    """Ralston's third-order Runge-Kutta step (the one of least error bound, all weights
    positive), for substeps in which no penalty force is active: three evaluations where
    classical RK4 takes four, for an error in flight far below that of the switching
    instants either way (see the README)."""
    def f(qq, vv):
        return vv, acceleration(model, qq, vv, moments, gcstate, modes)
    k1q, k1v = f(q, qd)
    k2q, k2v = f(q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
    k3q, k3v = f(q + 0.75 * h * k2q, qd + 0.75 * h * k2v)
    yq = q + h / 9 * (2 * k1q + 3 * k2q + 4 * k3q)
    yv = qd + h / 9 * (2 * k1v + 3 * k2v + 4 * k3v)
    # the local error against the embedded second-order midpoint rule y + h k2
    return yq, yv, yq - q - h * k2q, yv - qd - h * k2v


def substep(model: Model, q, qd, gcstate, moments, h: float, tableau: Tableau = ROS2):
    """One substep of length ``h``; returns ``(q, qd, gcstate, eq, ev)``, the last two the
    local error estimate (7,) each: the difference to the embedded solution of one order
    less (RK3: the midpoint rule; ROS2: y + u1 / gamma).

    The branches of the penalty forces (knee limiter on or off, tip off the ground, in
    contact, sticking or sliding) are decided at the start and held over the substep, so the
    forces are smooth within it. If no penalty force is active the system is not stiff and the
    substep is Ralston's explicit RK3; otherwise it is the Rosenbrock-W ``tableau`` with the
    penalty Jacobian.
    """
    _, _, K, D, _, _, modes = penalty_forces(model, q, qd, gcstate)
    if stepping.penalty_free(_flat_modes(modes)) and tableau is not LIE:
        yq, yv, eq, ev = _rk3(model, q, qd, gcstate, moments, h, modes)
        return yq, yv, penalty_forces(model, yq, yv, gcstate)[5], eq, ev
    A0 = np.empty((7, 7))
    gen.mass_matrix(q, model.p, A0)
    gh = tableau.gamma * h
    W = A0 - gh * D - gh * gh * K
    us_q, us_v = [], []
    yq, yv = q.copy(), qd.copy()
    for i in range(len(tableau.m)):
        sq, sv = q.copy(), qd.copy()
        cq, cv = np.zeros(7), np.zeros(7)
        for j in range(i):
            sq += tableau.a[i][j] * us_q[j]
            sv += tableau.a[i][j] * us_v[j]
            cq += (tableau.c[i][j] / h) * us_q[j]
            cv += (tableau.c[i][j] / h) * us_v[j]
        rq = sv + cq
        rv = acceleration(model, sq, sv, moments, gcstate, modes) + cv
        # (I/gh - J) u = r with J = [[0, I], [A0^-1 K, A0^-1 D]] reduces to one 7 x 7 solve.
        uv = np.linalg.solve(W, gh * (A0 @ rv + gh * (K @ rq)))
        uq = gh * (rq + uv)
        us_q.append(uq)
        us_v.append(uv)
        yq += tableau.m[i] * uq
        yv += tableau.m[i] * uv
    new_gc = penalty_forces(model, yq, yv, gcstate)[5]
    if len(us_q) < 2:
        return yq, yv, new_gc, np.zeros(7), np.zeros(7)   # LIE: no embedded solution
    e = 0.5 / tableau.gamma
    return yq, yv, new_gc, e * (us_q[0] + us_q[1]), e * (us_v[0] + us_v[1])





def _flat_modes(modes: tuple) -> np.ndarray:
    """The branches as 8 numbers: knees L, R, then per leg (touch, normal on, slide sign)."""
    return np.array([modes[0][0], modes[0][1], *modes[1], *modes[2]], dtype=np.float64)


def _tip_states(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """[xL, yL, xR, yR, vxL, vyL, vxR, vyR] of the tips at (q, qd)."""
    robot = model.params.robot
    return np.concatenate([dynamics.tip_positions(q, robot), dynamics.tip_velocities(q, qd, robot)])


def energy_error(model: Model, q, qd, knee, force, moments, eq, ev) -> float:
    """The first-order energy error (J) of a piece from (q, qd) whose local error estimate
    is ``eq``, ``ev`` (7,): the work that the held ``moments`` and the penalty forces at the
    start (knee-limiter moments ``knee`` (2,), tip forces ``force`` (4,), as
    :func:`penalty_forces` gives them) would do through the position error, plus the
    momentum A(q) qd through the velocity error, each term taken in absolute value. A push
    (``model.push``, held like the moments) works through the error of x0, y0."""
    J = dynamics.tip_jacobian(q, model.params.robot)
    A = dynamics.inertia_matrix(q, model.params.robot)
    work = abs(float(moments @ eq[3:7]) + float(model.push @ eq[0:2]))
    penalty = abs(float(knee @ eq[5:7] + force @ (J @ eq)))
    return work + penalty + abs(float((A @ qd) @ ev))


def anchor_at_start(model: Model, q, qd, gcstate) -> np.ndarray:
    """The contact memory for a piece starting at (q, qd): a touching tip that sticks while
    its anchor is still to be set (sliding flag 1: it has just touched down, or its slide
    has ended) is anchored here, at the piece's start. Held to the end of the piece, the
    flag would leave the tip without its tangential spring for the whole piece, an error
    that grows with the piece's length."""
    new = penalty_forces(model, q, qd, gcstate)[5]
    out = gcstate
    for leg in range(2):
        if gcstate[2 * leg + 1] != 0.0 and new[2 * leg + 1] == 0.0:
            if out is gcstate:
                out = gcstate.copy()
            out[2 * leg], out[2 * leg + 1] = new[2 * leg], 0.0
    return out


def _switch_cell(model: Model, q, qd, gcstate, moments, start, end, yq, yv, h: float,
                 cells: int) -> int:
    """The cell (0 .. cells-1) of a piece of ``cells`` cells from (q, qd) to (yq, yv) in
    which the first branch switch is estimated to lie (:func:`stepping.switch_fraction`)."""
    kn, gp = model.params.knees, model.params.groundp
    qdd = acceleration(model, q, qd, moments, gcstate, start)
    ta = dynamics.tip_accelerations(q, qd, qdd, model.params.robot)
    u = stepping.switch_fraction(q, qd, qdd, _tip_states(model, q, qd), ta, yq, yv,
                                _tip_states(model, yq, yv), _flat_modes(start),
                                _flat_modes(end), gcstate, h, kn.kk, kn.bk, kn.min,
                                kn.max, gp.ky, gp.by, gp.kx, gp.bx, gp.mus, model.ground_table)
    return stepping.switch_cell(u, cells)


def step(model: Model, q, qd, gcstate, moments, tableau: Tableau = ROS2,
         depth: int | None = None, energy_tol: float | None = None,
         counts: dict | None = None):
    """Advance by ``st`` with ``moments`` held; returns ``(q, qd, gcstate)``.

    ``st / sim_dt`` substeps, each cut into pieces on a grid of ``2**depth`` cells and
    advanced piece by piece (a stack of the pieces still to do, the next one on top):

    - a piece longer than the error control's proposal is split, the proposal first;
    - a piece across which the forces' branches switch (:func:`stepping.branches_differ`),
      not in its last cell, is split into the cells up to and including the switch's cell
      (a *probe*) and the rest;
    - otherwise a piece whose estimated energy error (:func:`energy_error`) exceeds
      ``energy_tol`` is split, the first part as long as the step-size rule proposes
      (:func:`biped_env.physics.stepping.piece_after_rejection`); a piece of one cell is always kept;
    - a piece that is kept sets the next proposal (``piece_after_acceptance``), but one
      shorter than the proposal (a switch or the substep's end cut it) does not lower it;
      the proposal starts at a whole substep and is carried from substep to substep;
    - a probe kept without reaching its switch leaves the switch in the rest, whose end
      state the try that found the switch already gave (the *bracket*): the next probe is
      placed from the probe's end and that state without another try; probes that fall
      short again and again are moved towards the bracket's end
      (:func:`stepping.probe_after_undershoot`).

    ``depth``, ``energy_tol``: default :data:`REFINE_DEPTH`, :data:`ENERGY_TOL` (read at
    the call, as the compiled backend reads them when its simulator is made).
    ``counts``: a dict that receives the numbers of substep solves (``solves``), of tries
    split at a branch switch (``splits``) and of rejections by the error control
    (``rejects``), the rest of the solves being the pieces kept, and of probes placed from
    a bracket without a try (``placed``).
    """
    depth = stepping.REFINE_DEPTH if depth is None else depth
    energy_tol = stepping.ENERGY_TOL if energy_tol is None else energy_tol
    ncells = 2 ** depth
    cell = model.params.sim_dt / ncells
    pref = ncells
    solves = rejects = splits = placed = 0
    for _ in range(model.params.substeps):
        stack = [ncells]
        probing = False    # the next try is a probe
        unders = 0         # probes in a row kept short of their switch
        bracket = None     # (stack index of the rest after a probe, its end state, branches)
        while stack:
            cells = stack.pop()
            if cells > pref:
                stack += [cells - pref, pref]
                continue
            h = cells * cell
            gcstate = anchor_at_start(model, q, qd, gcstate)
            knee, force, *_, start = penalty_forces(model, q, qd, gcstate)
            yq, yv, gc, eq, ev = substep(model, q, qd, gcstate, moments, h, tableau)
            solves += 1
            err = energy_error(model, q, qd, knee, force, moments, eq, ev) / energy_tol
            probe, probing = probing, False
            k = cells - 1
            switched = False
            if cells > 1:
                end = penalty_forces(model, yq, yv, gcstate)[6]
                if stepping.branches_differ(_flat_modes(start), _flat_modes(end)):
                    switched = True
                    k = _switch_cell(model, q, qd, gcstate, moments, start, end, yq, yv, h,
                                     cells)
                    if not probe or k < cells - 1:
                        unders = 0
                    splits += k < cells - 1
            if k == cells - 1:
                if err > 1.0 and cells > 1:
                    rejects += 1
                    pref = stepping.piece_after_rejection(cells, err)
                    k = pref - 1
                    bracket = None
                else:
                    pref = stepping.piece_after_kept(cells, err, ncells, pref)
            if k < cells - 1:
                stack += [cells - k - 1, k + 1]
                if switched:
                    probing = True
                    bracket = (len(stack) - 2, yq, yv, end)
                continue
            q, qd, gcstate = yq, yv, gc
            if not (probe and not switched and bracket is not None
                    and bracket[0] == len(stack) - 1 and stack[-1] > 1):
                bracket = None
                continue
            # the probe fell short of its switch: the next probe, from here to the bracket
            rest = stack[-1]
            gcstate = anchor_at_start(model, q, qd, gcstate)
            now = penalty_forces(model, q, qd, gcstate)[6]
            if stepping.branches_differ(_flat_modes(now), _flat_modes(bracket[3])):
                unders += 1
                k = stepping.probe_after_undershoot(
                    _switch_cell(model, q, qd, gcstate, moments, now, bracket[3], bracket[1],
                                 bracket[2], rest * cell, rest), rest, unders)
                probing = True
                placed += 1
                if k < rest - 1:
                    stack[-1] = rest - k - 1
                    stack.append(k + 1)
    if counts is not None:
        counts.update(solves=solves, rejects=rejects, splits=splits, placed=placed)
    return q, qd, gcstate


def sensors(model: Model, q, qd, gcstate):
    """Touch sensors (2,) and tip forces (4,) at a state."""
    _, force, _, _, touch, _, _ = penalty_forces(model, q, qd, gcstate)
    return touch, force
