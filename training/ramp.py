"""Ramps of a reward weight over training: a weight that comes in gradually once the run
has learned something else first (``clock.ramp``, ``reward_terms.energy_ramp``).

A ramp is ``[start, end]`` or ``[start, end, initial]`` in env steps of training (summed over
the envs): the weight is ``initial`` (0 by default) up to ``start``, rises linearly to its
final value at ``end``, and stays there. The training env's wrapper counts its own env
steps from the run's start (a run ``--init-from`` another starts its ramps afresh); the
evaluation env has no ramp and scores with the final weights from the start.
"""

from __future__ import annotations

from typing import Any


def check_ramp(name: str, ramp: Any) -> tuple[float, ...] | None:
    """The ramp ``ramp`` of the config key ``name``: None, or (start, end) or (start, end,
    initial) with 0 <= start <= end and initial >= 0; ``ValueError`` naming ``name``."""
    from biped_env.util.checks import finite_number

    if ramp is None:
        return None
    if isinstance(ramp, (str, bytes)) or not hasattr(ramp, "__len__") or len(ramp) not in (2, 3):
        raise ValueError(f"{name} must be null, [start, end] or [start, end, initial] (env steps), "
                         f"got {ramp!r}")
    values = tuple(finite_number(f"{name}[{i}]", v) for i, v in enumerate(ramp))
    if not 0 <= values[0] <= values[1]:
        raise ValueError(f"{name} must have 0 <= start <= end, got [{values[0]}, {values[1]}]")
    if len(values) == 3 and values[2] < 0:
        raise ValueError(f"{name}: the initial weight must be >= 0, got {values[2]}")
    return values


def ramp_factor(steps: float, ramp: tuple[float, ...] | None) -> float:
    """The share (0 to 1) of the way from the initial weight to the final one after ``steps``
    env steps of training."""
    if ramp is None:
        return 1.0
    start, end = ramp[0], ramp[1]
    if steps >= end:
        return 1.0
    if steps <= start:
        return 0.0
    return (steps - start) / (end - start)


def initial_weight(ramp: tuple[float, ...] | None) -> float:
    """The weight a ramp starts from (0 where it gives none, or where there is no ramp)."""
    return ramp[2] if ramp is not None and len(ramp) == 3 else 0.0


def ramped(final: float, steps: float, ramp: tuple[float, ...] | None) -> float:
    """The weight after ``steps`` env steps of a ramp to ``final``."""
    initial = initial_weight(ramp)
    return initial + (final - initial) * ramp_factor(steps, ramp)


__all__ = ["check_ramp", "initial_weight", "ramp_factor", "ramped"]
