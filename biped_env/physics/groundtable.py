"""The ground as a table the compiled and the plain code read alike, and the lookups on it.

A ground polyline (``groundp.ground``, x ascending) is packed by :func:`ground_table` into a
(5, N) float64 array, rows ``[x, y, s, tx, ty]``: the ground points (m), each point's arc
length from the first (m), and the unit tangent of the segment that starts at the point (the
last column repeats the last segment's). Beyond its ends the first and last segments extend.

The functions are written in the subset numba compiles (:data:`JITABLE`): the reference
integrator, the envs and the tool call them as plain Python, the kernel compiles them.
:class:`GroundGeometry` is the same ground as named arrays, for plain-Python users.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


def ground_table(x: np.ndarray, y: np.ndarray, s: np.ndarray, tx: np.ndarray,
                 ty: np.ndarray) -> np.ndarray:
    """Pack a ground polyline (points ``x``, ``y`` and arc lengths ``s``, shape (N,); segment
    tangents ``tx``, ``ty``, shape (N-1,)) into the (5, N) table the functions here read."""
    n = x.shape[0]
    table = np.empty((5, n))
    table[0], table[1], table[2] = x, y, s
    table[3, :n - 1], table[4, :n - 1] = tx, ty
    table[3, n - 1], table[4, n - 1] = tx[n - 2], ty[n - 2]
    return table

def ground_segment(table: np.ndarray, row: int, v: float, hint: int) -> int:
    """Index k of the last column with ``table[row, k] <= v``, kept in [0, N-2]; NaN gives N-2.

    ``table[row]`` (N,) is ascending (row 0, ground x, or row 2, arc length). The same index
    as ``numpy.searchsorted(table[row], v, side="right") - 1`` clipped to [0, N-2]. ``hint``
    (-1 for none) is a guess, tried with its right and left neighbours before a bisection.
    """
    n = table.shape[1]
    last = n - 2
    if 0 <= hint <= last:
        k = hint
        if (k == 0 or table[row, k] <= v) and (k == last or v < table[row, k + 1]):
            return k
        k = hint + 1
        if k <= last and table[row, k] <= v and (k == last or v < table[row, k + 1]):
            return k
        k = hint - 1
        if k >= 0 and (k == 0 or table[row, k] <= v) and v < table[row, k + 1]:
            return k
    if v != v:
        return last
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if table[row, mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), last)

def ground_height(table: np.ndarray, xw: float) -> float:
    """Height (m) of the ground at world x ``xw`` (m); the end segments extend beyond."""
    k = ground_segment(table, 0, xw, -1)
    return table[1, k] + (xw - table[0, k]) * table[4, k] / table[3, k]

def tip_frame(table: np.ndarray, x: float, y: float, vx: float, vy: float, hint: int):
    """A tip at (x, y) moving at (vx, vy) in the frame of the ground segment under it:
    ``(k, tx, ty, s_tip, yp, xpd, ypd)``, the segment's index (``hint`` as for
    :func:`ground_segment`) and unit tangent, the arc length of the tip's foot point, its
    distance above the segment and its rates along and away from it (m, m/s)."""
    k = ground_segment(table, 0, x, hint)
    tx = table[3, k]
    ty = table[4, k]
    relx = x - table[0, k]
    rely = y - table[1, k]
    xp = tx * relx + ty * rely
    yp = -ty * relx + tx * rely
    xpd = tx * vx + ty * vy
    ypd = -ty * vx + tx * vy
    return k, tx, ty, table[2, k] + xp, yp, xpd, ypd

def arc_length_at(table: np.ndarray, xw: float, hint: int) -> float:
    """Arc length (m) of the ground point at world x ``xw`` (``hint`` as for
    :func:`ground_segment`)."""
    k = ground_segment(table, 0, xw, hint)
    return table[2, k] + (xw - table[0, k]) / table[3, k]


def x_at_arc_length(table: np.ndarray, s: float, hint: int) -> float:
    """World x (m) of the ground point at arc length ``s`` (``hint`` as for
    :func:`ground_segment`, here a segment index found by arc length)."""
    k = ground_segment(table, 2, s, hint)
    return table[0, k] + (s - table[2, k]) * table[3, k]


@dataclass(frozen=True)
class GroundGeometry:
    """A ground polyline as named arrays: points ``x``, ``y`` (N,), per-segment unit tangents
    ``tx``, ``ty`` (N-1,) and the arc length ``s`` (N,) of each point from the first (m);
    :attr:`table` is its :func:`ground_table`, which every lookup reads."""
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

    @cached_property
    def table(self) -> np.ndarray:
        """The (5, N) ground table."""
        return ground_table(self.x, self.y, self.s, self.tx, self.ty)

    def segment(self, xw: float) -> int:
        """Index k of the segment whose origin is the nearest point at or left of ``xw``."""
        return ground_segment(self.table, 0, float(xw), -1)

    def arc_length_at(self, xw: float) -> float:
        """Arc length of the ground point with world x ``xw``."""
        return float(arc_length_at(self.table, float(xw), -1))

    def x_at_arc_length(self, s: float) -> float:
        """World x of the ground point at arc length ``s``."""
        return float(x_at_arc_length(self.table, float(s), -1))

    def height_at(self, xw: float) -> float:
        """Height (m) of the ground at world x ``xw``; the end segments extend beyond."""
        return float(ground_height(self.table, float(xw)))


#: The functions compiled code may call (registered by :mod:`biped_env.physics.compiled`).
JITABLE = (ground_segment, ground_height, tip_frame, arc_length_at, x_at_arc_length)
