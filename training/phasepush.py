"""Pushes at a gait event (config key ``phase_pushes``; null: none): on top of the env's own
pushes (``env_kwargs.pushes``, at random times), each training env is also pushed just after
one of its feet leaves the ground (``event: liftoff``) or lands (``event: touchdown``),
through the vector env's pushes on demand
(:meth:`biped_env.envs.vector.FiveLinkBipedVectorEnv.push_now`).

Why: the pushes that fell the symmetric walks are those of one gait phase
(``python -m training.pushphase``). Of 744 backward pushes of 15 N s (the standard suite's
scenario, 200 episodes of a walk at 1.1 m/s that lived through 90 % of them), every push in
double support was lived through; in single support the walk fell after 57 % of those that
began 0.2 to 0.3 s after the stance foot's touchdown (the first 0.1 s after the other
foot's lift-off) and after 0 to 3 % of the later ones. Pushes at random times put one in six
into that window; here the chosen ones all land in it, while the random ones keep the rest
of the gait in the training. Once the walk had learned those, its falls after forward
pushes came in double support, the first 0.2 s after a touchdown.

A spec, every field optional (:data:`DEFAULTS`); ``phase_pushes`` is one spec or a list of
them (one layer each, every layer counting the pushes of all):

- ``event``: ``liftoff`` (a touch sensor, ``info["s_L"]`` or ``info["s_R"]``, reads 0 where
  the step before read 1) or ``touchdown`` (1 where it read 0); a new episode's first step
  has no step before;
- ``impulse``: [lo, hi] N s, drawn uniformly for each push (times the env's push level
  where a ``push_curriculum`` sets one);
- ``direction``: ``forward``, ``backward`` or ``both`` (each push either way at even odds);
- ``delay``: [lo, hi] s after the event's step at which the push begins (0: the next step);
- ``gap``: [lo, hi] s, the least time since the env's last pushed step (of any push) or its
  episode's start before an event may be chosen, drawn afresh after each push;
- ``share``: the probability that an event past the gap is pushed (1: the first one is).

The draws come from a generator of the given seed, so a run repeats with its seed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from .infos import info_column

#: What a ``phase_pushes`` spec takes where it is silent: the suite's moderate push and a
#: little more (its pushes are 15 N s), either way, within the first 0.1 s of single
#: support, no sooner than 3 to 5 s after the last push (the suite's interval), every time.
DEFAULTS: dict[str, Any] = {"event": "liftoff", "impulse": [5.0, 18.0], "direction": "both",
                            "delay": [0.0, 0.1], "gap": [3.0, 5.0], "share": 1.0}
DIRECTIONS = ("forward", "backward", "both")
EVENTS = ("liftoff", "touchdown")


def check_phase_pushes(spec: Any, where: str = "phase_pushes") -> dict[str, Any] | None:
    """One ``phase_pushes`` spec (None: none) with :data:`DEFAULTS` filled in; ValueError
    naming the field that is wrong (``where``: the spec's name in the message)."""
    from biped_env.envs.worlds import MAX_IMPULSE
    from biped_env.util.checks import finite_number, known_fields, number_range

    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where} must be null, a mapping of {list(DEFAULTS)} or a list of them, "
                         f"got {spec!r}")
    known_fields(where, spec, tuple(DEFAULTS), kind="a mapping or null")
    s = {**DEFAULTS, **spec}
    out: dict[str, Any] = {}
    for key, choices in (("event", EVENTS), ("direction", DIRECTIONS)):
        if s[key] not in choices:
            raise ValueError(f"{where}.{key} must be one of {list(choices)}, got {s[key]!r}")
        out[key] = s[key]
    out["impulse"] = number_range(f"{where}.impulse", s["impulse"], 0.0, MAX_IMPULSE)
    out["delay"] = number_range(f"{where}.delay", s["delay"], 0.0, 10.0)
    out["gap"] = number_range(f"{where}.gap", s["gap"], 0.0, 1e4)
    share = finite_number(f"{where}.share", s["share"])
    if not 0.0 < share <= 1.0:
        raise ValueError(f"{where}.share must lie in (0, 1], got {share!r}")
    out["share"] = share
    return out


def check_phase_pushes_key(value: Any) -> list[dict[str, Any]]:
    """The config's ``phase_pushes`` as a list of checked specs (null: none; one mapping: one
    spec; a list: one spec per entry, ``phase_pushes[i]`` in the messages)."""
    if value is None:
        return []
    if isinstance(value, Mapping):
        return [check_phase_pushes(value)]
    if not isinstance(value, (list, tuple)) or not value:
        raise ValueError(f"phase_pushes must be null, a mapping of {list(DEFAULTS)} or a non-empty "
                         f"list of them, got {value!r}")
    return [check_phase_pushes(v, f"phase_pushes[{i}]") for i, v in enumerate(value)]


class PhasePushes(VecEnvWrapper):
    """Pushes each env of the native vector env below ``venv`` at a gait event as ``spec``
    says (the module's docstring; checked by :func:`check_phase_pushes`);
    ``st`` (s, the env step) is read from the env when None. Needs an env made with
    ``pushes`` (which reports every push in ``info["push"]``); the pushes on demand act
    through ``env_method("push_now", impulses)``. ``active=False`` pushes nothing: the
    evaluation env's layer (SB3 syncs the normalization statistics by walking the training
    and evaluation envs' wrappers side by side, so both need the same layers)."""

    def __init__(self, venv, spec: Mapping[str, Any] | None = None, seed: int | None = None,
                 st: float | None = None, active: bool = True):
        super().__init__(venv)
        self.active = bool(active)
        cfg = check_phase_pushes(dict(spec or {}))
        self.event = cfg["event"]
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
        self.pushes = 0                                 # pushes given so far (not of size 0)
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
        before, after = (1.0, 0.0) if self.event == "liftoff" else (0.0, 1.0)
        event = np.any((self._touch == before) & (touch == after), axis=1)
        self._touch = touch
        # an event past the gap, with no push acting or chosen: choose one (at the share's odds)
        free = event & (self._due < 0) & ~pushed & (self._since >= self._gap) & ~dones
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
            self.pushes += int(np.count_nonzero(impulses))   # a push level of 0 pushes nothing
        # an env that ended starts its next episode afresh
        if dones.any():
            ended = np.flatnonzero(dones)
            self._since[ended] = 0
            self._due[ended] = -1
            self._touch[ended] = -1.0
            self._new_gaps(ended)
        return obs, rewards, dones, infos


__all__ = ["DEFAULTS", "EVENTS", "PhasePushes", "check_phase_pushes", "check_phase_pushes_key"]
