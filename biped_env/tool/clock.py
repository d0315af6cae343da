"""A gait clock: the phase of a prescribed stride, given to a policy beside the observation.

A policy trained with a clock (``clock: {period: ...}`` in a training run's config; the
training side is ``training.clock.GaitClock``) sees the env's observation followed by two
values, ``sin(2 pi phi)`` and ``cos(2 pi phi)``, where

    phi = (t * st / period) mod 1

is the phase of a stride of ``period`` seconds (one left and one right step) and ``t`` the
env steps since the episode's reset (0 in the reset's observation). The clock is a function
of the step count only, so the training wrapper and the policy loader
(:class:`ClockPolicy`) compute the same values from this one module.

Mirror: the mirrored gait is the same gait half a stride later, so the clock's mirror is
``phi + 1/2``, which negates both values (:func:`clock_mirror`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Values the clock adds to the observation.
CLOCK_SIZE = 2


def check_period(period: Any) -> float:
    """A clock's stride period: a number of seconds in (0, 100], or ``ValueError``."""
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not math.isfinite(period) \
            or not 0 < period <= 100:
        raise ValueError(f"clock.period must be a stride time in seconds, in (0, 100], got {period!r}")
    return float(period)


def clock_phase(steps: Any, st: float, period: float) -> np.ndarray:
    """The phase in [0, 1) after ``steps`` env steps of ``st`` seconds, for a stride of
    ``period`` seconds (array in, array out)."""
    t = np.asarray(steps, dtype=np.float64) * float(st)
    return np.mod(t / float(period), 1.0)


def clock_features(steps: Any, st: float, period: float) -> np.ndarray:
    """``[sin(2 pi phi), cos(2 pi phi)]`` for the step count(s) ``steps``: shape
    ``steps.shape + (2,)``."""
    angle = 2.0 * np.pi * clock_phase(steps, st, period)
    return np.stack([np.sin(angle), np.cos(angle)], axis=-1)


def with_clock(observation: Any, steps: Any, st: float, period: float) -> np.ndarray:
    """The observation(s) with the clock's two values appended (float64)."""
    obs = np.asarray(observation, dtype=np.float64)
    feats = clock_features(steps, st, period)
    if feats.shape[:-1] != obs.shape[:-1]:
        raise ValueError(f"{feats.shape[:-1]} step counts for observations of shape {obs.shape}")
    return np.concatenate([obs, feats], axis=-1)


def clock_mirror(obs_size: int) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The mirror of an observation with the clock (``obs_size`` = 18, or 17 without x0) as
    an index map and signs: ``mirrored = obs[..., index] * sign``; the env's part is
    :func:`biped_env.envs.symmetry.observation_mirror`'s, the clock's is ``phi + 1/2``."""
    from biped_env.envs.symmetry import observation_mirror

    base = observation_mirror(obs_size - CLOCK_SIZE)
    n = len(base)
    return base + tuple(range(n, n + CLOCK_SIZE)), (1.0,) * n + (-1.0,) * CLOCK_SIZE


class ClockPolicy:
    """A policy trained with the clock, as a policy of the env itself (SB3's ``predict``):
    ``learned`` (a policy with ``predict`` on the observation with the clock, e.g.
    :class:`biped_env.tool.policies.SB3Policy`) gets each observation with the clock of
    the steps since its episode began. The state that ``predict`` takes and returns is that
    step count (one per observation of a batch); ``episode_start`` sets it to 0."""

    def __init__(self, learned: Any, st: float, period: float, name: str | None = None):
        if not (isinstance(st, (int, float)) and math.isfinite(st) and st > 0):
            raise ValueError(f"st must be a positive step time (s), got {st!r}")
        self.learned = learned
        self.st = float(st)
        self.period = check_period(period)
        self.name = self.description = name or f"clock:{getattr(learned, 'name', 'learned')}"

    @property
    def env_kwargs(self) -> dict:
        """The env settings of the learned policy under the clock
        (:func:`biped_env.tool.policies.policy_env_kwargs`)."""
        from biped_env.tool.policies import policy_env_kwargs
        return policy_env_kwargs(self.learned)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float64)
        shape = obs.shape[:-1]
        steps = np.zeros(shape, dtype=np.int64) if state is None else np.array(state, dtype=np.int64)
        if steps.shape != shape:
            raise ValueError(f"state: {steps.shape} step counts for observations of shape {obs.shape}")
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool)
            # SB3 passes one flag per observation, as (1,) for a single one
            starts = starts.reshape(shape) if starts.size == steps.size else np.broadcast_to(starts, shape)
            steps = np.where(starts, 0, steps)
        action, _ = self.learned.predict(with_clock(obs, steps, self.st, self.period), None,
                                         episode_start, deterministic)
        return action, steps + 1


__all__ = ["CLOCK_SIZE", "check_period", "clock_phase", "clock_features", "with_clock", "clock_mirror",
           "ClockPolicy"]
