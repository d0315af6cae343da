"""Pushes at a foot's lift-off (config key ``liftoff_pushes``; null: none): on top of the
env's own pushes (``env_kwargs.pushes``, at random times), each training env is also pushed
just after one of its feet leaves the ground, through the vector env's pushes on demand
(:meth:`biped_env.envs.vector.FiveLinkBipedVectorEnv.push_now`).

Why: the pushes that fell the symmetric walks are those of one gait phase
(``python -m training.pushphase``). Of 744 backward pushes of 15 N s (the standard suite's
scenario, 200 episodes of a walk at 1.1 m/s that lived through 90 % of them), every push in
double support was lived through; in single support the walk fell after 57 % of those that
began 0.2 to 0.3 s after the stance foot's touchdown (the first 0.1 s after the other
foot's lift-off) and after 0 to 3 % of the later ones. Pushes at random times put one in six
into that window; here the chosen ones all land in it, while the random ones keep the rest
of the gait in the training.

The spec, every field optional (:data:`DEFAULTS`):

- ``impulse``: [lo, hi] N s, drawn uniformly for each push (times the env's push level
  where a ``push_curriculum`` sets one);
- ``direction``: ``forward``, ``backward`` or ``both`` (each push either way at even odds);
- ``delay``: [lo, hi] s after the lift-off step at which the push begins (0: the next step);
- ``gap``: [lo, hi] s, the least time since the env's last pushed step (of any push) or its
  episode's start before a lift-off may be chosen, drawn afresh after each push;
- ``share``: the probability that a lift-off past the gap is pushed (1: the first one is).

A lift-off is a step whose touch sensor (``info["s_L"]``, ``info["s_R"]``) reads 0 where
the step before read 1; a new episode's first step has no step before. The draws come from
a generator of the given seed, so a run repeats with its seed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from .infos import info_column

#: What ``liftoff_pushes`` takes where it is silent: the suite's moderate push and a little
#: more (its pushes are 15 N s), either way, within the first 0.1 s of single support, no
#: sooner than 3 to 5 s after the last push (the suite's interval), every time.
DEFAULTS: dict[str, Any] = {"impulse": [5.0, 18.0], "direction": "both", "delay": [0.0, 0.1],
                            "gap": [3.0, 5.0], "share": 1.0}
DIRECTIONS = ("forward", "backward", "both")


def check_liftoff_pushes(spec: Any) -> dict[str, Any] | None:
    """``liftoff_pushes`` of a config (None: none) with :data:`DEFAULTS` filled in;
    ValueError naming the field that is wrong."""
    from biped_env.envs.worlds import MAX_IMPULSE
    from biped_env.util.checks import finite_number, known_fields, number_range

    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        raise ValueError(f"liftoff_pushes must be null or a mapping of {list(DEFAULTS)}, got {spec!r}")
    known_fields("liftoff_pushes", spec, tuple(DEFAULTS), kind="a mapping or null")
    s = {**DEFAULTS, **spec}
    out: dict[str, Any] = {}
    out["impulse"] = number_range("liftoff_pushes.impulse", s["impulse"], 0.0, MAX_IMPULSE)
    out["delay"] = number_range("liftoff_pushes.delay", s["delay"], 0.0, 10.0)
    out["gap"] = number_range("liftoff_pushes.gap", s["gap"], 0.0, 1e4)
    if s["direction"] not in DIRECTIONS:
        raise ValueError(f"liftoff_pushes.direction must be one of {list(DIRECTIONS)}, got "
                         f"{s['direction']!r}")
    out["direction"] = s["direction"]
    share = finite_number("liftoff_pushes.share", s["share"])
    if not 0.0 < share <= 1.0:
        raise ValueError(f"liftoff_pushes.share must lie in (0, 1], got {share!r}")
    out["share"] = share
    return out


class LiftoffPushes(VecEnvWrapper):
    """Pushes each env of the native vector env below ``venv`` at its feet's lift-offs as
    ``spec`` says (the module's docstring; checked by :func:`check_liftoff_pushes`);
    ``st`` (s, the env step) is read from the env when None. Needs an env made with
    ``pushes`` (which reports every push in ``info["push"]``); the pushes on demand act
    through ``env_method("push_now", impulses)``. ``active=False`` pushes nothing: the
    evaluation env's layer (SB3 syncs the normalization statistics by walking the training
    and evaluation envs' wrappers side by side, so both need the same layers)."""

    def __init__(self, venv, spec: Mapping[str, Any] | None = None, seed: int | None = None,
                 st: float | None = None, active: bool = True):
        super().__init__(venv)
        self.active = bool(active)
        cfg = check_liftoff_pushes(dict(spec or {}))
        self.impulse, self.delay, self.gap = cfg["impulse"], cfg["delay"], cfg["gap"]
        self.direction, self.share = cfg["direction"], cfg["share"]
        if st is None:
            st = float(venv.get_attr("params")[0].st)
        self.st = float(st)
        self._rng = np.random.default_rng(seed)
        n = self.num_envs
        self._since = np.zeros(n, dtype=np.int64)       # steps since the last pushed step
        self._gap = np.zeros(n, dtype=np.int64)         # the gap each env waits for
        self._due = np.full(n, -1, dtype=np.int64)      # steps until a chosen push (-1: none)
        self._touch = np.full((n, 2), -1.0)             # the sensors of the step before (-1: none)
        self.pushes = 0                                 # pushes given so far
        self._new_gaps(np.arange(n))

    def _steps(self, seconds: np.ndarray) -> np.ndarray:
        return np.floor(np.asarray(seconds) / self.st + 0.5).astype(np.int64)

    def _new_gaps(self, idx: np.ndarray) -> None:
        self._gap[idx] = self._steps(self._rng.uniform(self.gap[0], self.gap[1], idx.size))

    def reset(self):
        obs = self.venv.reset()
        n = self.num_envs
        self._since[:] = 0
        self._due[:] = -1
        self._touch[:] = -1.0
        self._new_gaps(np.arange(n))
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        if not self.active:
            return obs, rewards, dones, infos
        n = self.num_envs
        dones = np.asarray(dones, dtype=bool)
        force = np.asarray(info_column(infos, "push", np.zeros(2)), dtype=np.float64).reshape(n, -1)
        pushed = np.any(force != 0.0, axis=1)
        self._since = np.where(pushed, 0, self._since + 1)
        touch = np.stack([info_column(infos, "s_L", -1.0), info_column(infos, "s_R", -1.0)], axis=1)
        touch = touch.astype(np.float64)
        lift = np.any((self._touch == 1.0) & (touch == 0.0), axis=1)
        self._touch = touch
        # a lift-off past the gap, with no push acting or chosen: choose one (at the share's odds)
        free = lift & (self._due < 0) & ~pushed & (self._since >= self._gap) & ~dones
        if free.any() and self.share < 1.0:
            free &= self._rng.random(n) < self.share
        chosen = np.flatnonzero(free)
        if chosen.size:
            self._due[chosen] = self._steps(self._rng.uniform(self.delay[0], self.delay[1], chosen.size))
        # the pushes due before the next step
        go = (self._due == 0) & ~dones
        self._due[self._due > 0] -= 1
        if go.any():
            idx = np.flatnonzero(go)
            size = self._rng.uniform(self.impulse[0], self.impulse[1], idx.size)
            if self.direction == "backward":
                sign = -np.ones(idx.size)
            elif self.direction == "forward":
                sign = np.ones(idx.size)
            else:
                sign = np.where(self._rng.random(idx.size) < 0.5, -1.0, 1.0)
            levels = self.venv.get_attr("push_levels")[0]
            if levels is not None:
                size = size * levels[idx]
            impulses = np.zeros(n)
            impulses[idx] = sign * size
            self.venv.env_method("push_now", impulses)
            self._due[idx] = -1
            self._since[idx] = 0
            self._new_gaps(idx)
            self.pushes += int(idx.size)
        # an env that ended starts its next episode afresh
        if dones.any():
            ended = np.flatnonzero(dones)
            self._since[ended] = 0
            self._due[ended] = -1
            self._touch[ended] = -1.0
            self._new_gaps(ended)
        return obs, rewards, dones, infos


__all__ = ["DEFAULTS", "LiftoffPushes", "check_liftoff_pushes"]
