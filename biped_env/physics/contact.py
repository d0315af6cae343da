"""Ground contact forces (report 2.2, B.1 Ground contact).

The ground is a polyline through ``groundp.ground`` (x ascending). For a leg tip at world
x, the local frame's origin is the ground point nearest on the -x side (the first or last
segment is extended beyond the ends); x' runs along that segment, y' along its upward normal.

- Normal force: ``Fn = -ky y' - by y'dot`` while y' < 0, kept >= 0.
- Tangential force while sticking: ``Ft = -kx d - bx x'dot``, d the tip's distance along
  the ground from its anchor. If ``|Ft| > mus Fn`` the tip slides with ``|Ft| = muk Fn``
  opposing its motion (at rest: in the sticking force's direction), and the anchor follows
  the tip.
- Touch sensor: 1 while y' < 0.

The contact memory ``gcstate = [x0'L, slidingL, x0'R, slidingR]``. Unlike the report, whose
x'0 is measured from the current segment's origin (and so jumps by a segment's length when a
standing foot crosses a ground point), the anchor here is the **world x coordinate of the
anchor point on the ground**, and distances are measured as arc length along the ground:
crossing a ground point changes nothing. The sliding flag is 1 while the tip slides and
also while it is off the ground, so that its anchor is set where it next touches down
(``initstate.gcstate = [0, 1, 0, 1]`` thus means "anchors set at the first contact").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biped_env.physics import shared as _shared
from biped_env.physics.params import GroundParams


@dataclass(frozen=True)
class GroundGeometry:
    """Precomputed polyline: points ``x``, ``y`` (N,), per-segment unit tangents ``tx``,
    ``ty`` (N-1,) and arc length ``s`` (N,) of each point from the first one (m)."""
    x: np.ndarray
    y: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    s: np.ndarray

    @classmethod
    def from_ground(cls, ground: np.ndarray) -> GroundGeometry:
        x = np.ascontiguousarray(ground[0], dtype=np.float64)
        y = np.ascontiguousarray(ground[1], dtype=np.float64)
        dx, dy = np.diff(x), np.diff(y)
        length = np.hypot(dx, dy)
        s = np.concatenate([[0.0], np.cumsum(length)])
        return cls(x, y, dx / length, dy / length, s)

    def segment(self, xw: float) -> int:
        """Index k of the segment whose origin is the nearest point at or left of ``xw``."""
        k = int(np.searchsorted(self.x, xw, side="right")) - 1
        return min(max(k, 0), self.x.size - 2)

    def arc_length_at(self, xw: float) -> float:
        """Arc length of the ground point with world x ``xw``."""
        k = self.segment(xw)
        return float(self.s[k] + (xw - self.x[k]) / self.tx[k])

    def x_at_arc_length(self, s: float) -> float:
        """World x of the ground point at arc length ``s``."""
        k = int(np.searchsorted(self.s, s, side="right")) - 1
        k = min(max(k, 0), self.x.size - 2)
        return float(self.x[k] + (s - self.s[k]) * self.tx[k])

    def table(self) -> np.ndarray:
        """The (5, N) ground table of :func:`biped_env.physics.shared.ground_table` (rows x, y, arc
        length, tangent x, tangent y), which the shared rules and the kernel read."""
        return _shared.ground_table(self.x, self.y, self.s, self.tx, self.ty)

    def height_at(self, xw: float) -> float:
        k = self.segment(xw)
        return float(self.y[k] + (xw - self.x[k]) * self.ty[k] / self.tx[k])


def leg_contact(geom: GroundGeometry, gp: GroundParams, pos: np.ndarray, vel: np.ndarray,
                anchor: float, sliding: float, mode: tuple | None = None):
    """Contact force on one leg tip and its derivatives.

    ``pos``, ``vel``: tip position and velocity (2,) in world coordinates; ``anchor``,
    ``sliding``: that leg's contact memory (world x of the anchor, flag). ``mode``: the branch
    ``(touch, normal_on, slide_sign)`` to use instead of deciding it here; the integrator
    freezes it over a substep so that the force stays smooth within the substep.

    Returns ``(force, touch, new_anchor, new_sliding, dF_dpos, dF_dvel, mode)``: the world
    force (2,) (N), the touch sensor (0 or 1), the memory the tip would carry on from this
    state, the 2 x 2 derivatives of the force of the active branch, and that branch.
    """
    k = geom.segment(pos[0])
    t = np.array([geom.tx[k], geom.ty[k]])
    n = np.array([-geom.ty[k], geom.tx[k]])
    rel = pos - np.array([geom.x[k], geom.y[k]])
    xp, yp = float(t @ rel), float(n @ rel)
    xpd, ypd = float(t @ vel), float(n @ vel)
    s_tip = float(geom.s[k] + xp)
    zero2, zero22 = np.zeros(2), np.zeros((2, 2))
    touch = mode[0] if mode is not None else (1.0 if yp < 0.0 else 0.0)
    if not touch:
        return zero2, 0.0, geom.x_at_arc_length(s_tip), 1.0, zero22, zero22, (0.0, 0.0, 0.0)

    fn = -gp.ky * yp - gp.by * ypd
    normal_on = mode[1] if mode is not None else (1.0 if fn > 0.0 else 0.0)
    dfn_dp, dfn_dv = -gp.ky * n, -gp.by * n
    if not normal_on:
        fn, dfn_dp, dfn_dv = 0.0, zero2, zero2
    reset = sliding != 0.0
    d = 0.0 if reset else s_tip - geom.arc_length_at(anchor)
    ft = -gp.kx * d - gp.bx * xpd
    if mode is not None:
        sign = mode[2]
    else:
        sign = 0.0
        if abs(ft) > gp.mus * fn:
            # kinetic friction opposes the tip's motion (the sticking force's sign at rest)
            if xpd != 0.0:
                sign = -1.0 if xpd > 0 else 1.0
            else:
                sign = 1.0 if ft > 0 else -1.0
    if sign:
        ft = sign * gp.muk * fn
        dft_dp, dft_dv = sign * gp.muk * dfn_dp, sign * gp.muk * dfn_dv
        new_anchor, new_sliding = geom.x_at_arc_length(s_tip), 1.0
    else:
        dft_dp = -gp.kx * t if not reset else zero2
        dft_dv = -gp.bx * t
        new_anchor = geom.x_at_arc_length(s_tip) if reset else anchor
        new_sliding = 0.0
    force = ft * t + fn * n
    dF_dp = np.outer(t, dft_dp) + np.outer(n, dfn_dp)
    dF_dv = np.outer(t, dft_dv) + np.outer(n, dfn_dv)
    return force, 1.0, new_anchor, new_sliding, dF_dp, dF_dv, (1.0, normal_on, sign)
