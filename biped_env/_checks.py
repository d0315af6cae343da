"""The one check of a user's number: a real number (no bool, None or string), finite once a
float. Parameters, grounds and their builders all take their scalars through it, so that
every bad value raises the same ``ValueError``, naming the field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_number(name: str, value: Any) -> float:
    """``value`` as a finite float; ``ValueError`` naming ``name`` otherwise (a bool, a
    non-number, an integer too large for a float, inf or NaN)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"{name} must be finite, got a number too large for a float") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v
