"""Ground builders: each returns a ``groundp["ground"]`` array of shape (2, N).

Row 0 holds the x values in strictly ascending order, row 1 the heights, as in the
report's ``groundp.ground`` (Table 3.1). Points are joined by straight lines.
"""

from __future__ import annotations

import numpy as np


def _xs(x_start: float, x_stop: float, dx: float) -> np.ndarray:
    if not dx > 0:
        raise ValueError(f"ground dx must be positive, got {dx}")
    if not x_stop > x_start:
        raise ValueError(f"ground x_stop ({x_stop}) must exceed x_start ({x_start})")
    n = int(np.floor((x_stop - x_start) / dx + 1e-9)) + 1
    # Matlab's x_start:dx:x_stop: x_start + k dx, k = 0 .. n-1
    return x_start + dx * np.arange(n, dtype=np.float64)


def flat(x_start: float = -5.0, x_stop: float = 1000.0, dx: float = 0.1,
         height: float = 0.0) -> np.ndarray:
    """Level ground at ``height`` with a point every ``dx`` (the report's default)."""
    x = _xs(x_start, x_stop, dx)
    return np.vstack([x, np.full_like(x, height)])


def slope(degrees: float, x_start: float = -5.0, x_stop: float = 1000.0, dx: float = 0.1,
          x_from: float = 0.5) -> np.ndarray:
    """Flat until ``x_from``, then a constant slope of ``degrees`` (positive: uphill)."""
    x = _xs(x_start, x_stop, dx)
    y = np.tan(np.radians(degrees)) * np.maximum(x - x_from, 0.0)
    return np.vstack([x, y])


def steps(height: float = 0.02, length: float = 1.0, x_start: float = -5.0,
          x_stop: float = 1000.0, x_from: float = 1.0, ramp: float = 0.01,
          dx: float = 0.1) -> np.ndarray:
    """Stairs of ``height`` every ``length`` metres from ``x_from``, each rise a short ramp.

    A negative ``height`` gives stairs down. Between rises the ground has a point every ``dx``.
    """
    if not length > ramp > 0:
        raise ValueError(f"steps need length > ramp > 0, got length={length}, ramp={ramp}")
    xs = list(np.arange(x_start, x_from, dx)) or [x_start]
    ys = [0.0] * len(xs)
    level = 0.0
    x = x_from
    while x < x_stop:
        xs.append(x)
        ys.append(level)
        level += height
        xs.append(x + ramp)
        ys.append(level)
        for xi in np.arange(x + ramp + dx, min(x + length, x_stop), dx):
            xs.append(xi)
            ys.append(level)
        x += length
    xs.append(max(x_stop, xs[-1] + dx))
    ys.append(level)
    out = np.array([xs, ys], dtype=np.float64)
    keep = np.concatenate([[True], np.diff(out[0]) > 1e-9])
    return out[:, keep]


def rough(amplitude: float = 0.01, seed: int = 0, x_start: float = -5.0,
          x_stop: float = 1000.0, dx: float = 0.1, x_from: float = 0.5) -> np.ndarray:
    """Random heights, uniform in [-amplitude, amplitude], flat before ``x_from``; seeded."""
    x = _xs(x_start, x_stop, dx)
    rng = np.random.default_rng(seed)
    y = rng.uniform(-amplitude, amplitude, size=x.shape)
    y[x < x_from] = 0.0
    return np.vstack([x, y])


BUILDERS = {"flat": flat, "slope": slope, "steps": steps, "rough": rough}


def build(spec: dict) -> np.ndarray:
    """Build a ground from a table such as ``{"builder": "slope", "degrees": 2}``."""
    spec = dict(spec)
    name = spec.pop("builder", None)
    if name not in BUILDERS:
        raise ValueError(f"groundp.ground: unknown builder {name!r}; choose one of {sorted(BUILDERS)}")
    try:
        return BUILDERS[name](**spec)
    except TypeError as exc:
        raise ValueError(f"groundp.ground: bad arguments for builder {name!r}: {exc}") from None
