"""The one check of a user's values: a real number (no bool, None or string), finite once a
float (:func:`finite_number`), a range of them (:func:`number_range`) and an array of them
(:func:`finite_array`). Every layer takes a user's scalars and arrays through these, so that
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


def finite_array(name: str, value: Any, shape: tuple[int, ...], *, finite: bool = True,
                 any_vector_layout: bool = False) -> np.ndarray:
    """``value`` as a new float64 array of ``shape`` (an entry -1: any length >= 1, shown as
    T); ``ValueError`` naming ``name`` otherwise: not numbers (bools, strings and None are not
    numbers), the wrong shape, or (with ``finite``) a NaN or inf.

    ``any_vector_layout``: a vector of ``shape = (n,)`` may also come as a row or a column
    (1 x n or n x 1, as Matlab files store them)."""
    try:
        kind = np.asarray(value).dtype.kind
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        kind = ""
    want = "(" + ", ".join("T" if n == -1 else str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"
    if kind not in ("i", "u", "f"):
        if len(shape) == 1 and shape[0] != -1:
            raise ValueError(f"{name} must be {shape[0]} finite numbers, got {value!r}")
        raise ValueError(f"{name} must be an array of numbers of shape {want}, got {type(value).__name__}")
    if any_vector_layout and len(shape) == 1 and shape[0] != -1 and a.size == shape[0] and a.squeeze().ndim <= 1:
        a = a.reshape(shape)
    if a.ndim != len(shape) or any(n != -1 and a.shape[i] != n for i, n in enumerate(shape)) or (
            a.size == 0 and -1 in shape):
        raise ValueError(f"{name} must have shape {want}, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist() if a.size <= 20 else 'NaN or inf'}")
    return a


def known_fields(where: str, value: Any, known: Any, *, noun: str = "key",
                 kind: str = "a dict") -> Mapping:
    """``value`` itself where it is a mapping whose keys are all in ``known``; ``ValueError``
    naming ``where`` otherwise (``kind``: what it should have been, ``noun``: what its keys
    are called)."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where} must be {kind}, got {type(value).__name__}")
    unknown = set(value) - set(known)
    if unknown:
        raise ValueError(f"{where}: unknown {noun}(s) {sorted(map(str, unknown))}; known: {list(known)}")
    return value
