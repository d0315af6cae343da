"""Compiled builders of the per-episode worlds: terrain tables and observation noise.

The algorithms are those of :func:`biped_env.envs.terrain.build_reference` and
:func:`biped_env.envs.worlds.normal_reference`, the plain-Python versions they are tested
against (equal bit for bit). Both draw their numbers from :func:`u01`, a counter-based
generator (splitmix64's mixing function of ``seed + (counter + 1) * golden``), so that a
world is a pure function of its record's seed: the vector env builds the terrains of the
envs that reset in one call, and the noise of every env in one call per step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from biped_env.physics.compiled.cache import cached

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0

#: Family codes of :data:`biped_env.envs.terrain.FAMILIES`, in its order.
FLAT, SLOPE, ROUGH, STEPS, STAIRS, MIXED = range(6)
#: Layout of a terrain's parameter vector ``prm``: the ranges (lo, hi) then the flight.
(P_DEG, P_AMP, P_HEIGHT, P_TREAD, P_RISER, P_STAIR_TREAD, P_SEGMENT) = (0, 2, 4, 6, 8, 10, 12)
P_FLIGHT = 14
NPRM = 15


@njit(inline="always")
def u01(seed, counter):
    """A uniform number in [0, 1) for (``seed``, ``counter``), both uint64."""
    z = seed + (counter + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _TWO53


@njit(inline="always")
def _cells(v, dx):
    return int(math.floor(v / dx + 0.5))


@njit
def _terrain(table, family, cells, seed, prm, start_cells, tail_cells, min_tread, landing_cells,
             x_start, dx, ramp):
    """Fill rows 0, 1 (x, y) of ``table`` (5, L) with the terrain's points (see
    ``terrain.build_reference``, the same operations); returns the number of points."""
    seed = np.uint64(seed)
    c = np.uint64(0)
    w = 0
    cap = table.shape[1]
    for i in range(start_cells + 1):
        table[0, w] = x_start + dx * i
        table[1, w] = 0.0
        w += 1
    level = 0.0
    k = start_cells
    left = cells
    while left > 0:
        if family == MIXED:
            lo, hi = prm[P_SEGMENT], prm[P_SEGMENT + 1]
            n = _cells(lo + (hi - lo) * u01(seed, c), dx)
            c += np.uint64(1)
            n = max(1, min(left, n))
            kind = min(int(u01(seed, c) * 5.0), 4)
            c += np.uint64(1)
        else:
            n = left
            kind = family
        if kind == FLAT:
            for j in range(1, n + 1):
                table[0, w] = x_start + dx * (k + j)
                table[1, w] = level
                w += 1
        elif kind == SLOPE:
            lo, hi = prm[P_DEG], prm[P_DEG + 1]
            t = math.tan(math.radians(lo + (hi - lo) * u01(seed, c)))
            c += np.uint64(1)
            for j in range(1, n + 1):
                table[0, w] = x_start + dx * (k + j)
                table[1, w] = level + t * (j * dx)
                w += 1
            level = level + t * (n * dx)
        elif kind == ROUGH:
            lo, hi = prm[P_AMP], prm[P_AMP + 1]
            a = lo + (hi - lo) * u01(seed, c)
            c += np.uint64(1)
            for j in range(1, n):
                table[0, w] = x_start + dx * (k + j)
                table[1, w] = level + a * (2.0 * u01(seed, c) - 1.0)
                c += np.uint64(1)
                w += 1
            table[0, w] = x_start + dx * (k + n)
            table[1, w] = level
            w += 1
        else:
            stairs = kind == STAIRS
            if stairs:
                lo, hi = prm[P_RISER], prm[P_RISER + 1]
                riser = lo + (hi - lo) * u01(seed, c)
                c += np.uint64(1)
                lo, hi = prm[P_STAIR_TREAD], prm[P_STAIR_TREAD + 1]
                tread = max(_cells(lo + (hi - lo) * u01(seed, c), dx), min_tread)
                c += np.uint64(1)
                land = max(landing_cells, tread)
                flight = int(prm[P_FLIGHT])
            else:
                riser = 0.0
                land = 0
                flight = 0
                lo, hi = prm[P_TREAD], prm[P_TREAD + 1]
                tread = max(_cells(lo + (hi - lo) * u01(seed, c), dx), min_tread)
                c += np.uint64(1)
            nxt = k + tread
            count = 0
            sign = 1.0
            for j in range(1, n + 1):
                i = k + j
                xi = x_start + dx * i
                table[0, w] = xi
                table[1, w] = level
                w += 1
                if i == nxt and j <= n - 1:
                    if stairs:
                        level = level + sign * riser
                        count += 1
                        if count == flight:
                            count = 0
                            sign = -sign
                            nxt = i + land
                        else:
                            nxt = i + tread
                    else:
                        lo, hi = prm[P_HEIGHT], prm[P_HEIGHT + 1]
                        level = level + (lo + (hi - lo) * u01(seed, c))
                        c += np.uint64(1)
                        lo, hi = prm[P_TREAD], prm[P_TREAD + 1]
                        nxt = i + max(_cells(lo + (hi - lo) * u01(seed, c), dx), min_tread)
                        c += np.uint64(1)
                    table[0, w] = xi + ramp
                    table[1, w] = level
                    w += 1
        left -= n
        k += n
    for i in range(k + 1, k + tail_cells + 1):
        table[0, w] = x_start + dx * i
        table[1, w] = level
        w += 1
    while w < cap:
        table[0, w] = table[0, w - 1] + dx
        table[1, w] = level
        w += 1
    return w


@njit
def _table(table):
    """Rows 2-4 (arc length, unit tangent) of a ground table from its rows 0, 1, as
    :attr:`biped_env.physics.groundtable.GroundGeometry.table` computes them."""
    n = table.shape[1]
    table[2, 0] = 0.0
    for i in range(n - 1):
        dx = table[0, i + 1] - table[0, i]
        dy = table[1, i + 1] - table[1, i]
        length = math.hypot(dx, dy)
        table[2, i + 1] = table[2, i] + length
        table[3, i] = dx / length
        table[4, i] = dy / length
    table[3, n - 1] = table[3, n - 2]
    table[4, n - 1] = table[4, n - 2]


@cached(njit)
def build_tables(tables, rows, families, cells, seeds, prms, start_cells, tail_cells, min_tread,
                 landing_cells, x_start, dx, ramp):
    """Build the terrains of ``rows`` (int64) into ``tables[rows[j]]`` (G, 5, L) from their
    family codes, cell counts, seeds (uint64) and parameter vectors (``prms`` (M, NPRM));
    returns the least point count written (L when all fit)."""
    least = tables.shape[2]
    for j in range(rows.shape[0]):
        t = tables[rows[j]]
        w = _terrain(t, families[j], cells[j], seeds[j], prms[j], start_cells, tail_cells,
                     min_tread, landing_cells, x_start, dx, ramp)
        least = min(least, w)
        _table(t)
    return least


@cached(njit)
def add_noise(obs, rows, seeds, counters, std):
    """``obs[i] += std[i] * z`` for the rows ``i`` of ``rows`` (int64), z standard normal:
    components 2p and 2p + 1 of the noise of the observation with counter ``counters[i]``
    are the Box-Muller pair (cosine, sine) of the uniforms of counters 2 m, 2 m + 1,
    m = counters[i] * ceil(obs.shape[1] / 2) + p, under ``seeds[i]`` (uint64)."""
    ncol = obs.shape[1]
    npair = (ncol + 1) // 2
    for r in range(rows.shape[0]):
        i = rows[r]
        seed = seeds[i]
        base = np.uint64(counters[i]) * np.uint64(npair)
        for p in range(npair):
            j = 2 * p
            m = (base + np.uint64(p)) * np.uint64(2)
            u1 = u01(seed, m)
            u2 = u01(seed, m + np.uint64(1))
            rad = math.sqrt(-2.0 * math.log(1.0 - u1))
            ang = 2.0 * math.pi * u2
            obs[i, j] += std[i, j] * (rad * math.cos(ang))
            if j + 1 < ncol:
                obs[i, j + 1] += std[i, j + 1] * (rad * math.sin(ang))


@cached(njit)
def delay_actions(buf, actions, active, elapsed, latency, out):
    """The actions that reach the motors, into ``out`` (N, 4): env i's action of
    ``latency[i]`` steps before (zero before its first), its actions kept in the ring
    ``buf[i]`` (N, R, 4) at ``elapsed[i] % R``; inactive envs pass theirs unchanged."""
    size = buf.shape[1]
    for i in range(actions.shape[0]):
        if not active[i]:
            for c in range(4):
                out[i, c] = actions[i, c]
            continue
        k = elapsed[i]
        for c in range(4):
            buf[i, k % size, c] = actions[i, c]
        lag = latency[i]
        for c in range(4):
            out[i, c] = buf[i, (k - lag) % size, c] if k >= lag else 0.0
