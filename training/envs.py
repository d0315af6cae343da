"""The training envs: SB3 vector envs of the biped (DummyVecEnv, SubprocVecEnv or the native
vector env, with VecMonitor), and the forward reward that peaks at a target speed."""

from __future__ import annotations

from typing import Any
from collections.abc import Callable, Mapping

import gymnasium as gym
import numpy as np

ENV_ID = "biped_env/FiveLinkBiped-v0"
VEC_ENVS = ("dummy", "subproc", "native")


def target_speed_reward(reward: float, info: Mapping[str, Any], target: float) -> tuple[float, float]:
    """The env's reward with its forward term ``w * vx`` replaced by
    ``w * (target - |vx - target|)``: the same below the target speed, falling as fast
    above it, so the forward reward peaks at ``target``.

    reward: the env's reward; info: its step info (``reward_forward``, ``x_velocity`` m/s);
    target: m/s. Returns (new reward, the new forward term). With it a policy gains nothing
    by going faster than ``target`` (left alone, PPO finds running gaits of 3 to 6 m/s).
    """
    vx, fwd = float(info["x_velocity"]), float(info["reward_forward"])
    weight = fwd / vx if vx != 0.0 else 0.0
    shaped = weight * (target - abs(vx - target))
    return reward - fwd + shaped, shaped


def _make_env_fn(env_kwargs: dict[str, Any], max_episode_steps: int,
                 forward_speed_target: float | None = None) -> Callable[[], Any]:
    def thunk():
        import biped_env  # noqa: F401  (registers the env in a fresh worker process)

        env = gym.make(ENV_ID, max_episode_steps=max_episode_steps, **env_kwargs)
        if forward_speed_target is not None:
            env = TargetSpeedReward(env, forward_speed_target)
        return env
    return thunk


class TargetSpeedReward(gym.Wrapper):
    """The env's reward with the forward term peaking at ``target`` m/s
    (:func:`target_speed_reward`); ``info["reward_forward_target"]`` holds the paid term."""

    def __init__(self, env: gym.Env, target: float):
        super().__init__(env)
        if not (np.isfinite(target) and target > 0):
            raise ValueError(f"forward_speed_target must be a positive speed (m/s), got {target}")
        self.target = float(target)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward, info["reward_forward_target"] = target_speed_reward(reward, info, self.target)
        return obs, reward, terminated, truncated, info


def make_vec_env(env_kwargs: dict[str, Any], n_envs: int, max_episode_steps: int, kind: str = "dummy",
                 monitor_file: str | None = None, forward_speed_target: float | None = None,
                 env_threads: int = 1):
    """SB3 vector env of ``n_envs`` copies of ``gym.make(ENV_ID, **env_kwargs)`` (with
    :class:`TargetSpeedReward` when ``forward_speed_target`` is given), with VecMonitor:
    ``kind`` dummy (DummyVecEnv), subproc (SubprocVecEnv) or native
    (:class:`training.native.NativeVecEnv`, ``env_threads`` threads; the same transitions
    as dummy). The public :func:`training.make_vec_env` makes the native one alone."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if kind not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {kind!r}")
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if kind == "native":
        from .native import NativeVecEnv
        venv = NativeVecEnv(n_envs, max_episode_steps=max_episode_steps, forward_speed_target=forward_speed_target,
                            num_threads=env_threads, **env_kwargs)
        return VecMonitor(venv, filename=monitor_file, info_keywords=("x_position",))
    fns = [_make_env_fn(env_kwargs, max_episode_steps, forward_speed_target) for _ in range(n_envs)]
    venv = SubprocVecEnv(fns) if kind == "subproc" and n_envs > 1 else DummyVecEnv(fns)
    return VecMonitor(venv, filename=monitor_file, info_keywords=("x_position",))
