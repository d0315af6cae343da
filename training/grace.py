"""A grace window after each push (config key ``push_grace``, seconds; null or 0: none): from
the step a push's force acts on to ``push_grace`` seconds after its last step, the gait's
own terms are not paid, the clock's contact term (:class:`training.clock.GaitClock`) and the
gait terms (:class:`training.reward.GaitReward`: energy, action rate, air time, posture);
the env's own reward (forward speed, survival, control cost) is paid throughout.

Why: a push of 15 N s on the torso (the standard suite's moderate pushes) takes a walk at
0.8 m/s to over 2 m/s or to a standstill within 0.1 s; what saves it is a quick, long or
early step and hip moments near their bound, which every gait term charges for (a step out
of the clock's turn, a short swing, power, a jump of the moments, the torso's swing), while
the fall they prevent is paid only through the survival and speed terms lost later. The
walks trained with pushes in their worlds kept their moments under 35 N m of the 50 in
the half second before the fall (``training/README.md``, "A grace window after each
push"). In the window the terms step aside and the reward is the env's: keep going.

The window is read from ``info["push"]`` (the force [Fx, Fy], N, of the step; present in
the infos of an env with ``pushes``), as :class:`PushWindow` tracks it per env.

A floor on the window's reward (config key ``push_grace_floor``, a reward per step; null:
none; :class:`GraceFloor`): in a window, a step pays at least the floor. Why: the env's
own reward, paid in the window, turns negative after a large push. A push of 15 N s on the
11 kg robot changes its speed by 1.4 m/s, from a walk at 0.8 m/s to about -0.6 m/s
backward or 2.2 m/s forward, where the forward term, which peaks at the target speed
(``forward_speed_target``), pays about 3 (0.8 - |v - 0.8|) = -1.7 against the survival
term's 1: every step the walk lives on after the push costs it, and the end of the episode
(a fall, which pays nothing more) is worth more than a recovery that takes some steps to
walk forward again. With a floor of 0 the window's steps cost nothing, so living through
it is never worse than falling.
"""

from __future__ import annotations

from collections.abc import MutableMapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from .infos import info_column, set_info_column

#: Steps since the last pushed step of an episode that has had none.
_NONE_YET = np.iinfo(np.int64).max // 2


def check_grace(value: Any) -> float:
    """The config's ``push_grace`` in seconds (None: 0, no window); ``ValueError`` naming what
    is wrong."""
    from biped_env.util.checks import finite_number

    if value is None:
        return 0.0
    grace = finite_number("push_grace", value)
    if grace < 0.0:
        raise ValueError(f"push_grace must be a duration >= 0 (s) or null, got {value!r}")
    return grace


class PushWindow:
    """Per env of a VecEnv, whether each step lies in a push's grace window: it does where the
    step's push force is not zero, and for the ``grace`` seconds (steps of ``st``) after the
    last such step of the episode; a new episode starts outside one."""

    def __init__(self, num_envs: int, grace: float, st: float):
        self.grace = check_grace(grace)
        self.st = float(st)
        # steps since the last pushed step of each env's episode
        self._since = np.full(num_envs, _NONE_YET, dtype=np.int64)
        # the window's last step after the pushed ones, in steps (a tolerance for st's rounding)
        self._steps = int(np.floor(self.grace / self.st + 1e-9))

    def reset(self) -> None:
        """Every env starts an episode."""
        self._since[:] = _NONE_YET

    def step(self, infos: Sequence[MutableMapping[str, Any]], dones: np.ndarray) -> np.ndarray:
        """The envs (bool array) whose step just taken lies in a window, from the step's
        ``infos`` (its ``push``) and ``dones`` (an env that ended starts outside one)."""
        if self.grace == 0.0:
            in_window = np.zeros(len(self._since), dtype=bool)
        else:
            force = info_column(infos, "push", np.zeros(2))
            pushed = np.any(np.asarray(force, dtype=np.float64).reshape(len(infos), -1) != 0.0, axis=1)
            self._since = np.where(pushed, 0, self._since + 1)
            in_window = self._since <= self._steps
        self._since[np.asarray(dones, dtype=bool)] = _NONE_YET
        return in_window


def check_floor(value: Any) -> float | None:
    """The config's ``push_grace_floor`` (None: no floor), a finite reward per step;
    ``ValueError`` naming what is wrong."""
    from biped_env.util.checks import finite_number

    if value is None:
        return None
    return finite_number("push_grace_floor", value)


class GraceFloor(VecEnvWrapper):
    """The rewards of the steps in a push's grace window (:class:`PushWindow` of ``grace``
    seconds) raised to at least ``floor``; ``info["reward_grace_floor"]`` holds what was
    added (0 outside a window). ``st`` (s, the env step) is read from the env when None."""

    def __init__(self, venv, grace: float, floor: float, st: float | None = None):
        super().__init__(venv)
        self.floor = check_floor(floor)
        if self.floor is None:
            raise ValueError("GraceFloor: floor must be a number (a reward per step)")
        if check_grace(grace) <= 0.0:
            raise ValueError("push_grace_floor: needs a grace window (push_grace > 0)")
        if st is None:
            st = float(venv.get_attr("params")[0].st)
        self._window = PushWindow(self.num_envs, grace, st)

    def reset(self):
        self._window.reset()
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        window = self._window.step(infos, np.asarray(dones, dtype=bool))
        rewards = np.asarray(rewards, dtype=np.float64)
        added = np.where(window, np.maximum(self.floor - rewards, 0.0), 0.0)
        set_info_column(infos, "reward_grace_floor", added)
        return obs, (rewards + added).astype(np.float32), dones, infos


__all__ = ["GraceFloor", "PushWindow", "check_floor", "check_grace"]
