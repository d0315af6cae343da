"""The rules of a simulator step that both integrators (the reference one in
:mod:`biped_env.physics.integrator` and the compiled one) share, written once: the Rosenbrock
tableau, the refinement grid and the energy tolerance, where in a piece a penalty branch
switches, how long the next piece is, the work of the held moments, and when a state has
diverged.

The functions are written in the subset numba compiles (:data:`JITABLE`); the reference
integrator calls them as plain Python, the kernel compiles them. ``REFINE_DEPTH`` and
``ENERGY_TOL`` are read when a simulator is made (the compiled backend) or at each step (the
reference backend).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biped_env.physics.groundtable import arc_length_at, tip_frame


@dataclass(frozen=True)
class Tableau:
    """A Rosenbrock-W method in the form

        (I/(gamma h) - J) u_i = F(y + sum_j a_ij u_j) + sum_j (c_ij / h) u_j,
        y_next = y + sum_i m_i u_i.
    """
    name: str
    gamma: float
    a: tuple
    c: tuple
    m: tuple


_G2 = 1.0 + 1.0 / math.sqrt(2.0)
#: Linearly implicit Euler (order 1).
LIE = Tableau("lie", 1.0, ((),), ((),), (1.0,))
#: ROS2 (Verwer et al. 1999): order 2 for any J, L-stable; Heun's method where J = 0.
ROS2 = Tableau("ros2", _G2, ((), (1.0 / _G2,)), ((), (-2.0 / _G2,)),
               (1.5 / _G2, 0.5 / _G2))
TABLEAUS = {t.name: t for t in (LIE, ROS2)}

#: A substep across which a penalty branch switches is redone in pieces on a grid of
#: ``sim_dt / 2**REFINE_DEPTH``: switching instants are resolved to that cell, and the error
#: control shortens pieces down to one cell.
REFINE_DEPTH = 10
#: The error control's tolerance (J): a piece is kept when its estimated energy error
#: (:func:`energy_error`) is at most this, or when it is one cell long.
ENERGY_TOL = 0.6

#: Above these the state is called diverged (m/s or rad/s; m or rad): far past anything a
#: fall reaches, well before overflow.
DIVERGED_SPEED = 1.0e4

DIVERGED_POSITION = 1.0e4

def is_diverged(q: np.ndarray, qd: np.ndarray) -> bool:
    """True for a non-finite state, or one past the divergence bounds; q, qd (7,)."""
    for i in range(q.shape[0]):
        if not (math.isfinite(q[i]) and math.isfinite(qd[i])):
            return True
    for i in range(q.shape[0]):
        if not (abs(qd[i]) < DIVERGED_SPEED and abs(q[i]) < DIVERGED_POSITION):
            return True
    return False

def _crossing(g0: float, g1: float, best: float) -> float:
    """The smaller of ``best`` and the zero (as a fraction) of the line from g0 to g1."""
    if g0 != g1:
        u = g0 / (g0 - g1)
        if 0.0 <= u < best:
            return u
    return best

def switch_fraction(q0: np.ndarray, qd0: np.ndarray, qdd0: np.ndarray, tv0: np.ndarray,
                    ta0: np.ndarray, q1: np.ndarray, qd1: np.ndarray, tv1: np.ndarray,
                    modes0: np.ndarray, modes1: np.ndarray, gcstate: np.ndarray, h: float,
                    kk: float, bk: float, kmin: float, kmax: float, ky: float, by: float,
                    kx: float, bx: float, mus: float, table: np.ndarray) -> float:
    """Where in a substep its first penalty branch switches, as a fraction of the substep.

    The substep of ``h`` (s) runs from (q0, qd0) to (q1, qd1) (7,) with the branches
    ``modes0`` frozen, and ``modes1`` (8,) are the branches decided at its end with the
    contact memory of its start, ``gcstate`` (order: knees L, R, then per leg touch, normal
    force on, slide sign); ``tv0``, ``tv1`` (8,) are the tips' positions and velocities
    ``[xL, yL, xR, yR, vxL, vyL, vxR, vyR]`` at the two ends; ``qdd0`` (7,) and ``ta0``
    (4,) are the accelerations of the coordinates and of the tips at the start (read only
    where a knee leaves its limiter or a tip's normal force ends).

    Each branch that differs has switching functions that change sign where the branch does
    (the quantities its decision tests): a knee's overlap ``min - gamma`` and its limiter's
    push ``kk (min - gamma) - bk gammadot`` below its range (their mirrors above), on once
    both are positive, off once either is not; a tip's depth ``-yp`` for touching, its
    normal force ``fn = -ky yp - by ypd`` for the normal force, ``|ft| - mus fn`` with the
    sticking force ``ft = -kx d - bx xpd`` for sticking or sliding, and ``xpd`` for the
    direction of a slide. Each is interpolated linearly between the two ends, and the
    fraction is the earliest switch so found; 0.5 where none brackets the change. Where a
    limiter's push or a normal force falls to zero, the substep's end understates the
    force's drift (the stiff spring-damper relaxes within the first cells, and the L-stable
    substep smooths that away), so the force is also extrapolated along its slope at the
    start and the earlier zero taken. (The same extrapolation of a sticking force towards
    the friction bound made the estimates worse, and is not done.)
    """
    best = 2.0
    for i in range(2):
        if modes0[i] == modes1[i]:
            continue
        side = modes0[i] if modes0[i] != 0 else modes1[i]
        if side < 0:
            p0, p1 = kmin - q0[5 + i], kmin - q1[5 + i]
            f0 = kk * (kmin - q0[5 + i]) - bk * qd0[5 + i]
            f1 = kk * (kmin - q1[5 + i]) - bk * qd1[5 + i]
        else:
            p0, p1 = q0[5 + i] - kmax, q1[5 + i] - kmax
            f0 = bk * qd0[5 + i] - kk * (kmax - q0[5 + i])
            f1 = bk * qd1[5 + i] - kk * (kmax - q1[5 + i])
        if modes0[i] == 0:
            # on once both the overlap and the limiter's push are positive: the later zero
            u = 0.0
            if p0 <= 0.0:
                u = _crossing(p0, p1, 2.0)
            if f0 <= 0.0:
                u = max(u, _crossing(f0, f1, 2.0))
            best = min(best, u)
        else:
            # off once either is no longer positive: the earlier zero
            best = _crossing(p0, p1, best)
            best = _crossing(f0, f1, best)
            # the push along its slope at the start
            if side < 0:
                slope = -kk * qd0[5 + i] - bk * qdd0[5 + i]
            else:
                slope = kk * qd0[5 + i] + bk * qdd0[5 + i]
            if f0 > 0.0 and slope < 0.0:
                best = min(best, f0 / (-slope * h))
    for leg in range(2):
        j = 2 + 3 * leg
        if modes0[j] == modes1[j] and modes0[j + 1] == modes1[j + 1] \
                and modes0[j + 2] == modes1[j + 2]:
            continue
        _, tx0, ty0, s0, yp0, xpd0, ypd0 = tip_frame(table, tv0[2 * leg], tv0[2 * leg + 1],
                                                 tv0[4 + 2 * leg], tv0[5 + 2 * leg], -1)
        _, _, _, s1, yp1, xpd1, ypd1 = tip_frame(table, tv1[2 * leg], tv1[2 * leg + 1],
                                                 tv1[4 + 2 * leg], tv1[5 + 2 * leg], -1)
        if modes0[j] != modes1[j]:
            best = _crossing(-yp0, -yp1, best)
            continue
        if modes0[j] == 0:
            continue
        fn0, fn1 = -ky * yp0 - by * ypd0, -ky * yp1 - by * ypd1
        if modes0[j + 1] != modes1[j + 1]:
            best = _crossing(fn0, fn1, best)
            if modes0[j + 1] != 0 and fn0 > 0.0:
                # the normal force along its slope at the start (the tip's acceleration away
                # from the segment: ta0 turned into the segment's frame)
                ypdd0 = -ty0 * ta0[2 * leg] + tx0 * ta0[2 * leg + 1]
                slope = -ky * ypd0 - by * ypdd0
                if slope < 0.0:
                    best = min(best, fn0 / (-slope * h))
        if modes0[j + 2] != modes1[j + 2]:
            if modes0[j + 2] != 0 and modes1[j + 2] != 0:
                best = _crossing(xpd0, xpd1, best)   # the slide turns
            else:
                fn0, fn1 = max(fn0, 0.0), max(fn1, 0.0)
                d0 = d1 = 0.0
                if gcstate[2 * leg + 1] == 0.0:
                    anchor = arc_length_at(table, gcstate[2 * leg], -1)
                    d0, d1 = s0 - anchor, s1 - anchor
                g0 = abs(-kx * d0 - bx * xpd0) - mus * fn0
                g1 = abs(-kx * d1 - bx * xpd1) - mus * fn1
                best = _crossing(g0, g1, best)
    if best > 1.0:
        return 0.5
    return best

def reads_start_accelerations(modes0: np.ndarray, modes1: np.ndarray) -> bool:
    """Whether :func:`switch_fraction` reads ``qdd0`` and ``ta0`` for the branches
    ``modes0`` -> ``modes1``: a knee leaves its limiter, or a touching tip's normal force
    ends (callers that compute the accelerations only where needed ask this)."""
    for i in range(2):
        if modes0[i] != 0 and modes1[i] != modes0[i]:
            return True
    for leg in range(2):
        j = 2 + 3 * leg
        if modes0[j] != 0 and modes1[j] == modes0[j] and modes0[j + 1] != 0 \
                and modes1[j + 1] == 0:
            return True
    return False

def switch_cell(u: float, cells: int) -> int:
    """The cell (0 .. cells-1) of a piece of ``cells`` equal cells in which the fraction
    ``u`` of the piece lies."""
    k = int(math.floor(u * cells))
    return min(max(k, 0), cells - 1)

def moment_work(moments: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> float:
    """The work (J) of the joint moments [ML1, MR1, ML2, MR2] (N m), held over a step from the
    state ``x0`` to ``x1`` ([q, ...]): each acts on its own relative angle (q[3:7]), so the
    work is the moment times that angle's change, exactly."""
    w = 0.0
    for i in range(4):
        w += moments[i] * (x1[3 + i] - x0[3 + i])
    return w

#: The error control's step-size rule: the local error estimate of the embedded
#: first-order solution grows as h**2, so a piece of relative error ``err`` (its estimate
#: over the tolerance) is scaled by SAFETY / sqrt(err), within [SHRINK_MIN, GROW_MAX].
SAFETY, SHRINK_MIN, GROW_MAX = 0.9, 0.2, 4.0

def piece_after_rejection(cells: int, err: float) -> int:
    """Cells of the next try after a piece of ``cells`` cells failed with relative error
    ``err`` > 1: fewer than ``cells``, at least 1."""
    n = int(cells * max(SHRINK_MIN, SAFETY / math.sqrt(err)))
    return max(1, min(cells - 1, n))

def piece_after_acceptance(cells: int, err: float, ncells: int) -> int:
    """The longest piece (cells) to try next after a piece of ``cells`` cells was kept with
    relative error ``err``: at least 1, at most a whole substep's ``ncells``."""
    n = int(cells * min(GROW_MAX, SAFETY / math.sqrt(max(err, 1e-12))))
    return max(1, min(ncells, n))

def piece_after_kept(cells: int, err: float, ncells: int, pref: int) -> int:
    """The proposal after a piece of ``cells`` cells was kept with relative error ``err``,
    the proposal having been ``pref``: :func:`piece_after_acceptance`, except that a piece
    shorter than the proposal (a branch switch or the substep's end cut it, not the error
    control) does not lower it. Without the exception, every switch resolved to a cell of a
    few microseconds left the next pieces to grow back fourfold at a time."""
    n = piece_after_acceptance(cells, err, ncells)
    if cells < pref and n < pref:
        return pref
    return n

def probe_after_undershoot(k: int, cells: int, retained: int) -> int:
    """The last cell (0 .. cells-1) of the next probe into a bracket of ``cells`` cells
    whose switch the switching functions, interpolated linearly from the last probe's end
    to the bracket's end, place in cell ``k``, the probes having fallen short of the switch
    ``retained`` times in a row (the Illinois modification of regula falsi, on one side).

    Where a switching function bends, interpolation towards a kept end falls short of the
    switch again and again and crawls towards it; so from the second shortfall in a row on,
    each time the bracket end's value counts half as much in the interpolation: with u the
    estimate's fraction and f = 2**(retained - 1), the probe ends at f u / (1 + (f - 1) u).
    (The same rule on the other side, for probes beyond the switch, skipped switches that
    come and go within a piece: a slip of a few microseconds that a later piece no longer
    shows, measured as steps off by 5 J; so probes beyond the switch keep the plain
    estimate, which closes in on the earliest switch from above.)"""
    if retained < 2:
        return k
    u = (k + 0.5) / cells
    f = 2.0 ** (retained - 1)
    u = f * u / (1.0 + (f - 1.0) * u)
    return max(k, min(cells - 1, int(math.floor(u * cells))))

def force_free_leg(modes: np.ndarray, j: int) -> bool:
    """Whether the tip whose branch is ``modes[j:j+3]`` (touch, normal force on, slide sign)
    feels no force: off the ground, or touching with its normal force off and sliding (the
    friction bound is then zero). Either way its contact memory is the same (the anchor
    follows the tip, sliding flag 1), so a switch between the two changes nothing but the
    touch sensor, which is read at the step's end."""
    return modes[j] == 0 or (modes[j + 1] == 0 and modes[j + 2] != 0)

def branches_differ(m0: np.ndarray, m1: np.ndarray) -> bool:
    """Whether the branches ``m0`` and ``m1`` (8,) give different forces: a knee's limiter
    side differs, or a tip's branch differs where it is not force free on both
    (:func:`force_free_leg`). Only such a switch needs to be placed in a piece."""
    if m0[0] != m1[0] or m0[1] != m1[1]:
        return True
    for j in (2, 5):
        if force_free_leg(m0, j) and force_free_leg(m1, j):
            continue
        if m0[j] != m1[j] or m0[j + 1] != m1[j + 1] or m0[j + 2] != m1[j + 2]:
            return True
    return False

def penalty_free(m: np.ndarray) -> bool:
    """No penalty force acts on the branches ``m`` (8,): both knees off their limiters and
    both tips force free (the substep is then the explicit RK3)."""
    return m[0] == 0 and m[1] == 0 and force_free_leg(m, 2) and force_free_leg(m, 5)


#: The functions compiled code may call (registered by :mod:`biped_env.physics.compiled`).
JITABLE = (is_diverged, _crossing, switch_fraction, reads_start_accelerations, switch_cell,
           piece_after_rejection, piece_after_acceptance, piece_after_kept,
           probe_after_undershoot, force_free_leg, branches_differ, penalty_free, moment_work)
