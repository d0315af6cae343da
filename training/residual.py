"""A residual policy on the PD walking controller: the env's action is PD's normalized moments
plus a learned, bounded correction.

:class:`ResidualPD` wraps an SB3 VecEnv of the biped: the agent's action ``a`` in [-1, 1]^4
becomes ``pd(o) + scale * a``, where ``pd(o)`` is :class:`baselines.pd.PDController`'s action
for the observation ``o`` (one controller memory per env, reset with its episode). With
``a = 0`` the envs walk exactly as the PD controller does, so learning starts from a walk
and only has to learn what PD gets wrong (a slope, a push, a slippery floor).

A sum outside [-1, 1] is limited to it before the env sees it (the env would refuse to
apply more than its full moment anyway); how much was cut is not lost: each step's info
holds ``residual_clipped`` (bool), and :attr:`ResidualPD.clipped_steps` counts them.

The observation is the env's, unchanged: PD's phase is a function of the observation and
its memory, and the memory follows the observations the agent also sees.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from biped_env.tool.policies import DEFAULT_RESIDUAL_SCALE, check_residual_scale
from biped_env.tool.policies import ResidualPolicy as _Residual
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from .infos import set_info_column

#: Default bound of the correction, in action units (0.3 of a full moment).
DEFAULT_SCALE = DEFAULT_RESIDUAL_SCALE


class ResidualPD(VecEnvWrapper):
    """The residual-on-PD view of ``venv`` (an SB3 VecEnv of the biped, observations of 16
    values, or 15 without x0). ``scale`` > 0: the largest correction per joint, in action
    units; ``pd_params``, ``pd_preset``: the controller's parameters as
    :class:`baselines.pd.PDController` takes them; ``max_torque``: the env's full moment."""

    def __init__(self, venv: VecEnv, scale: float = DEFAULT_SCALE, pd_params: Any = None,
                 pd_preset: str | None = None, max_torque: float | None = None):
        from baselines.pd import PDController

        check_residual_scale(scale)
        shape = venv.observation_space.shape
        if shape not in ((16,), (15,)) or venv.action_space.shape != (4,):
            raise ValueError(f"ResidualPD needs the biped's envs (observation of 16 or 15 values, "
                             f"4 moments), got {venv.observation_space} and {venv.action_space}")
        super().__init__(venv)
        if max_torque is None:
            max_torque = float(venv.get_attr("max_torque", [0])[0])
        robot = venv.get_attr("params", [0])[0].robot
        self.pd = PDController(pd_params, robot=robot, max_torque=max_torque, preset=pd_preset)
        self.scale = float(scale)
        self.clipped_steps = 0
        self._obs: np.ndarray | None = None
        self._memory: np.ndarray | None = None
        self._starts = np.ones(self.num_envs, dtype=bool)

    def pd_actions(self) -> np.ndarray:
        """PD's actions (num_envs, 4) for the last observations (advancing its memory)."""
        if self._obs is None:
            raise RuntimeError("ResidualPD: reset the env before stepping it")
        actions, self._memory = self.pd.predict(self._obs, self._memory, self._starts)
        self._starts[:] = False
        return actions

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        self._memory = None
        self._starts[:] = True
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, of shape ({self.num_envs}, 4), got {a.shape}")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"a correction must lie in [-1, 1] (times scale = {self.scale}), got "
                             f"{a[np.abs(a) > 1.0 + 1e-6][0]!r}")
        total = self.pd_actions() + self.scale * a
        limited = np.clip(total, -1.0, 1.0)
        self._clipped = np.any(limited != total, axis=1)
        self.clipped_steps += int(self._clipped.sum())
        self.venv.step_async(limited.astype(self.venv.action_space.dtype))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        set_info_column(infos, "residual_clipped", self._clipped)
        self._obs = obs
        self._starts = np.asarray(dones, dtype=bool).copy()   # a new episode: PD starts afresh
        return obs, rewards, dones, infos


class ResidualPolicy(_Residual):
    """A trained residual model as a policy of the env itself (SB3's ``predict``), so that
    the evaluation tools score it like PD: the action is PD's plus ``scale`` times the
    learned correction, limited to [-1, 1] as :class:`ResidualPD` does
    (:class:`biped_env.tool.policies.ResidualPolicy` with PD under it; the policy loader
    builds that one from a run's config). ``learned``: a policy with ``predict`` (e.g.
    :class:`biped_env.tool.policies.SB3Policy`); the state that ``predict`` takes and
    returns is PD's memory."""

    def __init__(self, learned: Any, scale: float = DEFAULT_SCALE, pd_params: Any = None,
                 pd_preset: str | None = None, max_torque: float | None = None):
        from baselines.pd import PDController

        kwargs = {} if max_torque is None else {"max_torque": max_torque}
        self.pd = PDController(pd_params, preset=pd_preset, **kwargs)
        super().__init__(learned, self.pd, scale, name=f"residual-pd:{getattr(learned, 'name', 'learned')}")
