"""Reward terms for a natural gait, added to the env's reward by a VecEnv wrapper
(:class:`GaitReward`, config key ``reward_terms``).

The env's reward (Walker2d-v5's: forward speed, a survive bonus, a small cost on the
squared action) pays for distance and says nothing about how it is covered; left alone PPO
finds a fast shuffle. The terms here, each with a weight (0 switches it off):

- ``energy``: the mechanical power of the joint moments, ``sum_i |M_i w_i|`` (W), the
  moments M (N m) as commanded (the action times ``max_torque``) and w the rates of the
  relative angles they act on (rad/s) at the end of the step, over the body weight
  ``m g`` (N): a speed (m/s), so that a weight of 1 costs a gait of cost of transport c at
  speed v as much as ``c v``, in the units of the forward term ``w_f v``. It is the power
  that :func:`baselines.metrics.cost_of_transport` integrates.
- ``action_rate``: ``sum_i (a_i - a'_i)^2`` with a and a' this step's and the previous
  step's actions (in [-1, 1]); zero on an episode's first step. It damps the bang-bang
  chatter that the 10 ms hold turns into shaking.

Each term's value (already weighted, negative) is in the step's info as
``reward_energy`` and ``reward_action_rate``. The wrapper sits below VecNormalize, on the
envs' own rewards and observations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

#: The terms and their default weights (0: off).
TERMS = {"energy": 0.0, "action_rate": 0.0}


def check_terms(spec: Any) -> dict[str, float]:
    """``reward_terms`` of a config (None: all off) as weights; ``ValueError`` naming the key."""
    from biped_env.util.checks import finite_number, known_fields

    if spec is None:
        return dict(TERMS)
    known_fields("reward_terms", spec, TERMS, kind="a mapping of weights or null")
    out = dict(TERMS)
    for k, v in spec.items():
        w = finite_number(f"reward_terms.{k}", v)
        if w < 0:
            raise ValueError(f"reward_terms.{k} must be >= 0 (a cost's weight), got {w}")
        out[k] = w
    return out


class GaitReward(VecEnvWrapper):
    """The env's reward minus the weighted gait terms of this module.

    ``venv``: SB3 VecEnv of the biped (its observation [q (without x0 where the env excludes
    it), qd, s_L, s_R]); ``energy``, ``action_rate``: the weights; ``max_torque`` (N m) and
    ``body_weight`` (N, m g) of the envs' robot, read from the env when None.
    """

    def __init__(self, venv, energy: float = 0.0, action_rate: float = 0.0,
                 max_torque: float | None = None, body_weight: float | None = None):
        super().__init__(venv)
        weights = check_terms({"energy": energy, "action_rate": action_rate})
        self.energy, self.action_rate = weights["energy"], weights["action_rate"]
        n = self.observation_space.shape[0]
        if n not in (15, 16):
            raise ValueError(f"GaitReward: expected the biped's 15 or 16 observations, got {n}")
        # the joint rates qd[3:7] (betaL, betaR, gammaL, gammaR), after q (6 or 7) in the observation
        self._rates = slice(n - 2 - 4, n - 2)
        if max_torque is None:
            max_torque = float(venv.get_attr("config")[0].max_torque)
        if body_weight is None:
            params = venv.get_attr("params")[0]
            body_weight = float(params.robot.total_mass * params.g)
        self.max_torque, self.body_weight = float(max_torque), float(body_weight)
        self._last = np.zeros((self.num_envs, 4))
        self._fresh = np.ones(self.num_envs, dtype=bool)
        self._actions = np.zeros((self.num_envs, 4))

    def reset(self):
        self._fresh[:] = True
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 4), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        a = self._actions
        rewards = np.asarray(rewards, dtype=np.float64).copy()
        # the rates at the end of the step: for an env that just ended, those of its last
        # observation (SB3 keeps it in the info), not of the new episode's first one
        rates = np.asarray(obs, dtype=np.float64)[:, self._rates].copy()
        for i in np.flatnonzero(dones):
            term = infos[i].get("terminal_observation")
            if term is not None:
                rates[i] = np.asarray(term, dtype=np.float64)[self._rates]
        power = np.sum(np.abs(a * self.max_torque * rates), axis=1)
        energy = -self.energy * power / self.body_weight
        rate = -self.action_rate * np.where(self._fresh, 0.0, np.sum((a - self._last) ** 2, axis=1))
        rewards += energy + rate
        for i, info in enumerate(infos):
            info["reward_energy"] = float(energy[i])
            info["reward_action_rate"] = float(rate[i])
        self._last = a.copy()
        self._fresh = np.asarray(dones, dtype=bool).copy()
        return obs, rewards.astype(np.float32), dones, infos
