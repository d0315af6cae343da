"""PPO's rollout with less Python per step: the same transitions as SB3's
``collect_rollouts``, bit for bit, in less time at many envs.

At 256 envs SB3's rollout spends about a fifth of its time outside the simulator and the
networks: the policy's forward pass through its modules and distribution objects, and
loops over every env's info at every step. :class:`FastRolloutPPO` changes two things:

- the policy's forward pass, for SB3's plain MLP actor-critic (``MlpPolicy``: flatten
  features, one MLP for the actor and one for the critic, a Gaussian with a state-free
  standard deviation), is :func:`fused_forward`: the same tensor operations in the same
  order, called directly (actions, values and log-probabilities equal SB3's, from the same
  random numbers); any other policy runs its own ``forward``;
- only the envs that ended are visited after a step: their episode records go to the
  info buffer and a truncated episode's last value is bootstrapped, as SB3 does for them
  (an env's info holds ``episode`` only at the step its episode ends, as SB3's Monitor and
  VecMonitor give it).

Everything else (callbacks with the same locals, the buffer, the last values, the
advantages) is SB3's; ``tests/training/test_fast_rollout.py`` holds the buffers of both to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor
from stable_baselines3.common.utils import obs_as_tensor

from .activations import FastTanh, fast_tanh
from .exploration import ColoredNoise, colored_forward

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def _layers(net: th.nn.Module) -> list[Callable[[th.Tensor], th.Tensor]] | None:
    """The calls of an MLP ``nn.Sequential`` (linear layers and activations), or None where
    it holds something else."""
    if not isinstance(net, th.nn.Sequential):
        return None
    calls: list[Callable[[th.Tensor], th.Tensor]] = []
    for m in net:
        if type(m) is th.nn.Linear:
            calls.append(lambda x, m=m: F.linear(x, m.weight, m.bias))
        elif type(m) is th.nn.Tanh:
            calls.append(th.tanh)
        elif type(m) is FastTanh:
            calls.append(fast_tanh)
        elif type(m) is th.nn.ReLU:
            calls.append(F.relu)
        else:
            return None
    return calls


def fused_forward(policy: Any) -> Callable[[th.Tensor], tuple[th.Tensor, th.Tensor, th.Tensor]] | None:
    """``policy.forward`` (stochastic actions, values, log-probabilities) as direct tensor
    operations for SB3's plain ``ActorCriticPolicy`` with flattened Box observations, a
    shared features extractor, MLP heads and a diagonal Gaussian without gSDE: the
    operations of SB3's and torch's ``Normal`` in their order, so the same results from the
    same random numbers. None for any other policy (a subclass, another extractor, other
    layers or distributions)."""
    if type(policy) is not ActorCriticPolicy or policy.use_sde or policy.squash_output:
        return None
    if not isinstance(policy.observation_space, spaces.Box) or len(policy.observation_space.shape) != 1:
        return None
    if type(policy.features_extractor) is not FlattenExtractor or not policy.share_features_extractor:
        return None
    if type(policy.mlp_extractor) is not MlpExtractor or type(policy.action_dist) is not DiagGaussianDistribution:
        return None
    if type(policy.action_net) is not th.nn.Linear or type(policy.value_net) is not th.nn.Linear:
        return None
    actor, critic = _layers(policy.mlp_extractor.policy_net), _layers(policy.mlp_extractor.value_net)
    if actor is None or critic is None:
        return None
    action_net, value_net, log_std = policy.action_net, policy.value_net, policy.log_std

    def forward(obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        features = obs.float()
        pi = features
        for call in actor:
            pi = call(pi)
        vf = features
        for call in critic:
            vf = call(vf)
        values = F.linear(vf, value_net.weight, value_net.bias)
        mean = F.linear(pi, action_net.weight, action_net.bias)
        std = th.ones_like(mean) * log_std.exp()
        eps = th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_()
        actions = mean + eps * std
        log_prob = -((actions - mean) ** 2) / (2 * std ** 2) - std.log() - _LOG_SQRT_2PI
        return actions, values, log_prob.sum(dim=1)

    return forward


class FastRolloutPPO(PPO):
    """SB3's PPO with the rollout of the module docstring; training and saving are PPO's.

    ``exploration_noise``: None (PPO's white noise), or a :class:`training.exploration.ColoredNoise`
    whose draws the rollout's Gaussian takes instead (config key ``exploration``); it is not
    saved with the model."""

    exploration_noise: ColoredNoise | None = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "exploration_noise"]

    def collect_rollouts(self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        if self.use_sde or not isinstance(self.action_space, spaces.Box) or self.policy.squash_output:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        noise = self.exploration_noise
        forward = fused_forward(self.policy) or self.policy
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        low, high = self.action_space.low, self.action_space.high
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        new_obs = dones = None
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)
                if noise is None:
                    actions, values, log_probs = forward(obs_tensor)
                else:
                    actions, values, log_probs = colored_forward(self.policy, noise, obs_tensor,
                                                                 self._last_episode_starts)
            actions = actions.cpu().numpy()
            clipped_actions = np.clip(actions, low, high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            ended = np.flatnonzero(dones)
            if ended.size:
                self._update_info_buffer([infos[i] for i in ended], dones[ended])
            n_steps += 1
            for idx in ended.tolist():
                info = infos[idx]
                if info.get("terminal_observation") is not None and info.get("TimeLimit.truncated", False):
                    terminal_obs = self.policy.obs_to_tensor(info["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = self.policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            values = self.policy.predict_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True


__all__ = ["FastRolloutPPO", "fused_forward"]
