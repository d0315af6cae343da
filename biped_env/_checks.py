"""The one check of a user's number: a real number (no bool, None or string), finite once a
float. Parameters, grounds and their builders all take their scalars through it, so that
every bad value raises the same ``ValueError``, naming the field."""

from __future__ import annotations

import math
from collections.abc import Mapping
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


def number_range(field: str, value: Any, lo_b: float, hi_b: float,
                 lo_open: bool = False) -> tuple[float, float]:
    """``value`` as a range (lo, hi) with lo <= hi within [lo_b, hi_b] (lo_b excluded when
    ``lo_open``); one number v is the range (v, v). ``ValueError`` naming ``field``
    otherwise. The terrain, randomization and push specs take their ranges through it."""
    if isinstance(value, (str, bytes, Mapping)) or (
            not hasattr(value, "__len__") and not isinstance(value, (int, float, np.number))):
        raise ValueError(f"{field} must be a number or a range (lo, hi), got {value!r}")
    if hasattr(value, "__len__"):
        if len(value) != 2:
            raise ValueError(f"{field} must be a range (lo, hi) of two numbers, got {value!r}")
        lo, hi = finite_number(field, value[0]), finite_number(field, value[1])
    else:
        lo = hi = finite_number(field, value)
    if lo > hi:
        raise ValueError(f"{field}: a range (lo, hi) needs lo <= hi, got ({lo}, {hi})")
    if (lo <= lo_b if lo_open else lo < lo_b) or hi > hi_b:
        raise ValueError(f"{field} must lie within {'(' if lo_open else '['}{lo_b:g}, {hi_b:g}], "
                         f"got ({lo}, {hi})")
    return (lo, hi)
