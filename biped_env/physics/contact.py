"""Ground contact forces (report 2.2, B.1 Ground contact) on a tip, as numpy arrays, for
the reference integrator: the law is :func:`biped_env.physics.penalties.contact_law`.

The ground is a polyline through ``groundp.ground`` (x ascending). For a leg tip at world
x, the local frame's origin is the ground point nearest on the -x side (the first or last
segment is extended beyond the ends); x' runs along that segment, y' along its upward normal.

The contact memory ``gcstate = [x0'L, slidingL, x0'R, slidingR]``. Unlike the report, whose
x'0 is measured from the current segment's origin (and so jumps by a segment's length when a
standing foot crosses a ground point), the anchor here is the **world x coordinate of the
anchor point on the ground**, and distances are measured as arc length along the ground:
crossing a ground point changes nothing. The sliding flag is 1 while the tip slides and
also while it is off the ground, so that its anchor is set where it next touches down
(``initstate.gcstate = [0, 1, 0, 1]`` thus means "anchors set at the first contact").
"""

from __future__ import annotations

import numpy as np

from biped_env.physics.groundtable import GroundGeometry
from biped_env.physics.params import GroundParams
from biped_env.physics.penalties import contact_derivatives, contact_law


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
    table = geom.table
    decide = mode is None
    m = (0.0, 0.0, 0.0) if decide else mode
    fx, fy, touch, normal_on, sign, new_anchor, new_sliding, k = contact_law(
        table, gp.ky, gp.by, gp.kx, gp.bx, gp.mus, gp.muk, float(pos[0]), float(pos[1]),
        float(vel[0]), float(vel[1]), float(anchor), float(sliding), decide, float(m[0]),
        float(m[1]), float(m[2]), True, -1)
    if touch == 0.0:
        zero22 = np.zeros((2, 2))
        return np.zeros(2), 0.0, new_anchor, new_sliding, zero22, zero22, (0.0, 0.0, 0.0)
    d = contact_derivatives(table[3, k], table[4, k], normal_on, sign, sliding != 0.0,
                            gp.ky, gp.by, gp.kx, gp.bx, gp.muk)
    dF_dp = np.array([[d[0], d[1]], [d[2], d[3]]])
    dF_dv = np.array([[d[4], d[5]], [d[6], d[7]]])
    return (np.array([fx, fy]), 1.0, float(new_anchor), new_sliding, dF_dp, dF_dv,
            (1.0, normal_on, sign))
