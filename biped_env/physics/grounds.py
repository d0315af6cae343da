"""Ground builders: each returns a ``groundp["ground"]`` array of shape (2, N).

Row 0 holds the x values in strictly ascending order, row 1 the heights, as in the
report's ``groundp.ground`` (Table 3.1). Points are joined by straight lines.

Bounds (the work of a step grows with the ground; see :mod:`biped_env.physics.params`): every
argument is a finite number, every x (``x_start``, ``x_stop``, ``x_from``) and height
within +-:data:`MAX_COORD` m, and a ground has at most :data:`MAX_POINTS` points. Each
builder checks its point count *before* it builds (so ``dx=1e-9`` or stairs of 10 um are a
prompt ``ValueError`` naming the argument and the bound, not a long loop or a
``MemoryError``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from biped_env.util.checks import finite_number

#: Most points of a ground.
MAX_POINTS = 1_000_000
#: Largest magnitude of a ground x or height (m).
MAX_COORD = 1e6


def _num(name: str, value: Any, bound: float | None = MAX_COORD) -> float:
    """``value`` as a finite float (within +-``bound`` when given); ``ValueError`` otherwise."""
    v = finite_number(f"ground {name}", value)
    if bound is not None and abs(v) > bound:
        raise ValueError(f"ground {name} must lie within +-{bound:g} m, got {v}")
    return v


def _count(name: str, n: float) -> None:
    if not n <= MAX_POINTS:
        raise ValueError(f"ground {name}: this ground would have {n:.3g} points; at most "
                         f"{MAX_POINTS} are allowed (make {name} larger or the ground shorter)")


def _xs(x_start: float, x_stop: float, dx: float) -> np.ndarray:
    x_start, x_stop = _num("x_start", x_start), _num("x_stop", x_stop)
    dx = _num("dx", dx, None)
    if not dx > 0:
        raise ValueError(f"ground dx must be positive, got {dx}")
    if not x_stop > x_start:
        raise ValueError(f"ground x_stop ({x_stop}) must exceed x_start ({x_start})")
    _count("dx", (x_stop - x_start) / dx + 1)
    n = int(np.floor((x_stop - x_start) / dx + 1e-9)) + 1
    # Matlab's x_start:dx:x_stop: x_start + k dx, k = 0 .. n-1
    return x_start + dx * np.arange(n, dtype=np.float64)


def flat(x_start: float = -5.0, x_stop: float = 1000.0, dx: float = 0.1,
         height: float = 0.0) -> np.ndarray:
    """Level ground at ``height`` with a point every ``dx`` (the report's default)."""
    x = _xs(x_start, x_stop, dx)
    return np.vstack([x, np.full_like(x, _num("height", height))])


def slope(degrees: float, x_start: float = -5.0, x_stop: float = 1000.0, dx: float = 0.1,
          x_from: float = 0.5) -> np.ndarray:
    """Flat until ``x_from``, then a constant slope of ``degrees`` (positive: uphill)."""
    degrees = _num("degrees", degrees, None)
    if not -90.0 < degrees < 90.0:
        raise ValueError(f"ground degrees must lie in (-90, 90), got {degrees}")
    x_from = _num("x_from", x_from)
    x = _xs(x_start, x_stop, dx)
    y = np.tan(np.radians(degrees)) * np.maximum(x - x_from, 0.0)
    return np.vstack([x, y])


def steps(height: float = 0.02, length: float = 1.0, x_start: float = -5.0,
          x_stop: float = 1000.0, x_from: float = 1.0, ramp: float = 0.01,
          dx: float = 0.1) -> np.ndarray:
    """Stairs of ``height`` every ``length`` metres from ``x_from``, each rise a short ramp.

    A negative ``height`` gives stairs down. Between rises the ground has a point every ``dx``.
    """
    height, length, ramp = _num("height", height), _num("length", length), _num("ramp", ramp)
    x_start, x_stop, x_from = _num("x_start", x_start), _num("x_stop", x_stop), _num("x_from", x_from)
    dx = _num("dx", dx, None)
    if not length > ramp > 0:
        raise ValueError(f"steps need length > ramp > 0, got length={length}, ramp={ramp}")
    if not dx > 0:
        raise ValueError(f"ground dx must be positive, got {dx}")
    if not x_stop > x_start:
        raise ValueError(f"ground x_stop ({x_stop}) must exceed x_start ({x_start})")
    # the points it will make, counted before making them: the flat run before x_from, then
    # per step two points for the rise and one every dx along the tread
    rises = max(x_stop - x_from, 0.0) / length + 1
    _count("length", rises)
    _count("dx", max(x_from - x_start, 0.0) / dx + rises * (2 + length / dx) + 2)
    if abs(height) * rises > MAX_COORD:
        raise ValueError(f"ground height: {rises:.0f} steps of {height} m climb beyond "
                         f"+-{MAX_COORD:g} m")
    xs = list(np.arange(x_start, x_from, dx)) or [x_start]
    ys = [0.0] * len(xs)
    level = 0.0
    x = x_from
    for _ in range(int(rises) + 2):  # the count above, and a margin for rounding
        if not x < x_stop:
            break
        xs.append(x)
        ys.append(level)
        level += height
        xs.append(x + ramp)
        ys.append(level)
        for xi in np.arange(x + ramp + dx, min(x + length, x_stop), dx):
            xs.append(xi)
            ys.append(level)
        x += length
    else:  # x += length stopped advancing (length below the spacing of floats near x)
        raise ValueError(f"ground length ({length}) is too small for x near {x} to advance by it")
    xs.append(max(x_stop, xs[-1] + dx))
    ys.append(level)
    out = np.array([xs, ys], dtype=np.float64)
    keep = np.concatenate([[True], np.diff(out[0]) > 1e-9])
    return out[:, keep]


def rough(amplitude: float = 0.01, seed: int = 0, x_start: float = -5.0,
          x_stop: float = 1000.0, dx: float = 0.1, x_from: float = 0.5) -> np.ndarray:
    """Random heights, uniform in [-amplitude, amplitude], flat before ``x_from``; seeded."""
    amplitude = _num("amplitude", amplitude)
    if amplitude < 0:
        raise ValueError(f"ground amplitude must be >= 0, got {amplitude}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"ground seed must be a non-negative whole number, got {seed!r}")
    x_from = _num("x_from", x_from)
    x = _xs(x_start, x_stop, dx)
    rng = np.random.default_rng(seed)
    y = rng.uniform(-amplitude, amplitude, size=x.shape)
    y[x < x_from] = 0.0
    return np.vstack([x, y])


__all__ = ["flat", "slope", "steps", "rough", "build", "BUILDERS", "MAX_POINTS", "MAX_COORD"]

BUILDERS = {"flat": flat, "slope": slope, "steps": steps, "rough": rough}


def build(spec: dict) -> np.ndarray:
    """Build a ground from a table such as ``{"builder": "slope", "degrees": 2}``;
    ``ValueError`` for an unknown builder or argument, or a bad value."""
    spec = dict(spec)
    name = spec.pop("builder", None)
    if not isinstance(name, str) or name not in BUILDERS:
        raise ValueError(f"groundp.ground: unknown builder {name!r}; choose one of {sorted(BUILDERS)}")
    try:
        return BUILDERS[name](**spec)
    except TypeError as exc:
        raise ValueError(f"groundp.ground: bad arguments for builder {name!r}: {exc}") from None
