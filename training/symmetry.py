"""Symmetric learning: PPO with a mirror loss, and the equivariance residual of a policy.

The biped's legs are alike (:mod:`biped_env.envs.symmetry`), so a good walking policy is
equivariant: in the mirrored state it gives the mirrored moments,
``pi(mirror_obs(o)) = mirror_action(pi(o))``. Plain PPO has no reason to find such a policy,
and usually finds a limp. :class:`MirrorPPO` adds the mirror loss

    L_mirror = mean over the minibatch of sum_j (mu(mirror_obs(o)) - mirror_action(mu(o)))_j^2

(``mu`` the policy's mean action, in the env's action units) times ``mirror_coef`` to PPO's
loss, which pulls the policy towards equivariance without changing what it is rewarded for.

Observations stored by a :class:`stable_baselines3.common.vec_env.VecNormalize` are
normalized, ``(o - mean) / sqrt(var + eps)`` clipped, and the running ``mean``, ``var`` are not
symmetric in general; the mirror is therefore taken in the env's own units (unnormalize,
mirror, normalize again) so that the loss means the same thing with and without the
normalizer; a value the normalizer clipped (beyond ``clip_obs`` standard deviations) comes
back as its clipped value.

:class:`EquivariantPolicy` (``policy: EquivariantMlpPolicy`` in a config) is equivariant by
construction instead: its mean action and value are averaged over the observation and its
mirror, ``mu(o) = (f(o) + mirror_action(f(mirror_obs(o)))) / 2``, and its standard
deviations are tied across the legs, so that ``pi(mirror_obs(o))`` is the mirror of
``pi(o)`` exactly, whatever the weights; it is trained beside a :class:`MirrorVecNormalize`,
whose statistics are the same for a value and its mirror, so that mirroring commutes with
normalizing. Its parameters are those of ``MlpPolicy`` of the same ``net_arch``, by name
and shape, so a model of either loads into the other.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Callable

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecNormalize

from biped_env.envs.symmetry import MOMENT_MIRROR, mirror_action, mirror_observation, observation_mirror
from biped_env.tool.clock import clock_mirror
from biped_env.util.checks import finite_number

from .exploration import distribution_and_values
from .rollout import FastRolloutPPO


def observation_mirror_signs(obs_size: int) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The mirror of a policy's observation as an index map and signs (``obs[..., index] *
    sign``): the env's 16 values (15 without x0), or those with a gait clock's two (18, 17;
    :func:`biped_env.tool.clock.clock_mirror`, half a stride on)."""
    if obs_size in (15, 16):
        return observation_mirror(obs_size), (1.0,) * obs_size
    if obs_size in (17, 18):
        return clock_mirror(obs_size)
    raise ValueError(f"the mirror loss needs the biped's observation (16 values, or 15 without x0, "
                     f"and 2 more with a gait clock), got {obs_size} values")


def _check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(f"the mirror loss needs the biped's observation (16 values, or 15 without "
                         f"x0), got {observation_space}")
    observation_mirror_signs(observation_space.shape[0])
    if not isinstance(action_space, spaces.Box) or action_space.shape != (4,):
        raise ValueError(f"the mirror loss needs the biped's 4-moment action, got {action_space}")
    low, high = action_space.low, action_space.high
    m = list(MOMENT_MIRROR)
    if not (np.array_equal(low[m], low) and np.array_equal(high[m], high)):
        raise ValueError("the mirror loss needs an action space whose bounds are the same for the "
                         "left and the right joints")


class _FoldedLinear(th.nn.Linear):
    """A linear head on a batch of 2 n latent rows, the first n of observations and the last
    n of their mirrors: the mean of the first half's outputs and the second half's, whose
    columns are first put through ``perm`` (the action's mirror; None for a value)."""

    def __init__(self, linear: th.nn.Linear, perm: tuple[int, ...] | None):
        super().__init__(linear.in_features, linear.out_features, bias=linear.bias is not None)
        # the same Parameter objects: the optimizer built on the linear layer trains these
        self.weight, self.bias = linear.weight, linear.bias
        self.perm = None if perm is None else list(perm)

    def forward(self, x: th.Tensor) -> th.Tensor:
        y = super().forward(x)
        n = y.shape[0] // 2
        mirrored = y[n:] if self.perm is None else y[n:, self.perm]
        return 0.5 * (y[:n] + mirrored)


def _mirror_rows(x: th.Tensor, index: th.Tensor, sign: th.Tensor | None) -> th.Tensor:
    """The mirrors of a batch of observations: ``x[:, index] * sign`` (sign None: all 1)."""
    return x[:, index] if sign is None else x[:, index] * sign.to(x.dtype)


class MirroredFlatten(BaseFeaturesExtractor):
    """The features of :class:`EquivariantPolicy`: each observation of a batch of n, and
    after them their mirrors (``obs[:, index] * sign``), 2 n rows of the observation's
    values; no parameters (the index and signs are buffers outside the state dict)."""

    def __init__(self, observation_space: spaces.Box, index: tuple[int, ...], sign: tuple[float, ...]):
        super().__init__(observation_space, int(observation_space.shape[0]))
        self.register_buffer("index", th.as_tensor(index), persistent=False)
        self.register_buffer("sign", None if all(s == 1.0 for s in sign)
                             else th.as_tensor(sign, dtype=th.float32), persistent=False)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        obs = obs.flatten(1)
        return th.cat([obs, _mirror_rows(obs, self.index, self.sign)])


class EquivariantPolicy(ActorCriticPolicy):
    """SB3's actor-critic MLP policy made exactly left-right equivariant (module docstring):
    the features are each observation and its mirror in one batch (:class:`MirroredFlatten`),
    and the action and value heads (:class:`_FoldedLinear`) average the two halves, the
    mirror's mean action with the legs swapped back; the log standard deviations of the left
    and right joints are averaged. Box observations of the biped (15 to 18 values, as the
    mirror loss takes them) and its 4-moment action only; Gaussian actions without gSDE.

    It mirrors the observations it is given: these must be normalized, where they are, with
    statistics that are mirror-symmetric (:class:`MirrorVecNormalize`; ``training.train``
    pairs them)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, *args: Any,
                 **kwargs: Any):
        _check_spaces(observation_space, action_space)
        if kwargs.get("use_sde"):
            raise ValueError("EquivariantMlpPolicy: gSDE (use_sde) is not supported")
        if kwargs.get("features_extractor_class", MirroredFlatten) not in (MirroredFlatten, FlattenExtractor):
            raise ValueError("EquivariantMlpPolicy: its features are the observation and its mirror "
                             "(MirroredFlatten); another features_extractor_class is not supported")
        index, sign = observation_mirror_signs(observation_space.shape[0])
        kwargs["features_extractor_class"] = MirroredFlatten
        kwargs["features_extractor_kwargs"] = {"index": tuple(index), "sign": tuple(sign)}
        self._act_perm = list(MOMENT_MIRROR)
        super().__init__(observation_space, action_space, *args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError(f"EquivariantMlpPolicy needs Gaussian actions, got {type(self.action_dist).__name__}")
        self.action_net = _FoldedLinear(self.action_net, MOMENT_MIRROR)
        self.value_net = _FoldedLinear(self.value_net, None)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Any:
        mean = self.action_net(latent_pi)
        log_std = 0.5 * (self.log_std + self.log_std[self._act_perm])
        return self.action_dist.proba_distribution(mean, log_std)


class MirrorVecNormalize(VecNormalize):
    """:class:`stable_baselines3.common.vec_env.VecNormalize` whose observations are normalized
    with mirror-symmetric statistics: those of the observations seen pooled with their
    mirrors (:func:`observation_mirror_signs`), so that normalizing a mirrored observation
    gives the mirror of the normalized one, which :class:`EquivariantPolicy` needs. The
    running statistics ``obs_rms`` are kept as VecNormalize keeps them (so statistics of
    either class load into the other) and pooled where they are used."""

    def __init__(self, venv: Any, *args: Any, **kwargs: Any):
        super().__init__(venv, *args, **kwargs)
        index, sign = observation_mirror_signs(self.observation_space.shape[0])
        self.mirror_index = np.asarray(index)
        self.mirror_sign = np.asarray(sign)

    def mirrored_rms(self, obs_rms: RunningMeanStd) -> RunningMeanStd:
        """``obs_rms`` pooled with its mirror (the same count of each)."""
        mean, var = np.asarray(obs_rms.mean), np.asarray(obs_rms.var)
        m2 = mean[self.mirror_index] * self.mirror_sign
        out = RunningMeanStd(shape=mean.shape)
        out.mean = 0.5 * (mean + m2)
        out.var = 0.5 * (var + var[self.mirror_index]) + 0.25 * (mean - m2) ** 2
        return out

    def _normalize_obs(self, obs: np.ndarray, obs_rms: RunningMeanStd) -> np.ndarray:
        return super()._normalize_obs(obs, self.mirrored_rms(obs_rms))

    def _unnormalize_obs(self, obs: np.ndarray, obs_rms: RunningMeanStd) -> np.ndarray:
        return super()._unnormalize_obs(obs, self.mirrored_rms(obs_rms))


def loss_coefficient(name: str, value: Any) -> float:
    """A weight of one of :class:`MirrorPPO`'s extra losses (``mirror_coef``,
    ``bound_coef``) as a float; ``ValueError`` naming ``name`` unless it is a finite
    number >= 0."""
    v = finite_number(name, value)
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


class MirrorPPO(FastRolloutPPO):
    """:class:`stable_baselines3.PPO` with the mirror loss of the module docstring
    (``mirror_coef`` >= 0) and the bound loss of :meth:`bound_loss` (``bound_coef`` >= 0)
    added to its loss; both 0 give PPO's update. Every other argument is PPO's; the rollout
    is :class:`training.rollout.FastRolloutPPO`'s (SB3's transitions). The update is PPO's
    clipped surrogate, value and entropy losses, written out here so that the extra terms
    join them before the gradient is clipped; ``train/mirror_loss`` and
    ``train/bound_loss`` are logged beside PPO's figures where their weights are on."""

    def __init__(self, policy: Any, env: Any, *args: Any, mirror_coef: float = 1.0,
                 bound_coef: float = 0.0, **kwargs: Any):
        self.mirror_coef = loss_coefficient("mirror_coef", mirror_coef)
        self.bound_coef = loss_coefficient("bound_coef", bound_coef)
        super().__init__(policy, env, *args, **kwargs)
        if getattr(self, "observation_space", None) is not None:   # unset while PPO.load builds it
            _check_spaces(self.observation_space, self.action_space)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_mirror_index"]

    def _indices(self) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        cached = getattr(self, "_mirror_index", None)
        if cached is None or cached[0].device != self.device:
            index, sign = observation_mirror_signs(self.observation_space.shape[0])
            obs = th.as_tensor(index, device=self.device)
            act = th.as_tensor(MOMENT_MIRROR, device=self.device)
            signs = None if all(s == 1.0 for s in sign) else th.as_tensor(sign, device=self.device)
            cached = self._mirror_index = (obs, act, signs)
        return cached

    def mirrored_observations(self, obs: th.Tensor) -> th.Tensor:
        """The observations as the policy sees them (normalized where the env is a
        VecNormalize with ``norm_obs``) of the mirrored states."""
        index, _, sign = self._indices()
        venv = self.get_vec_normalize_env()
        if venv is None or not venv.norm_obs:
            return _mirror_rows(obs, index, sign)
        rms = venv.obs_rms
        mean = th.as_tensor(rms.mean, dtype=obs.dtype, device=obs.device)
        std = th.sqrt(th.as_tensor(rms.var, dtype=obs.dtype, device=obs.device) + venv.epsilon)
        raw = obs * std + mean
        return th.clamp((_mirror_rows(raw, index, sign) - mean) / std, -venv.clip_obs, venv.clip_obs)

    def mirror_loss(self, obs: th.Tensor, mean: th.Tensor | None = None) -> th.Tensor:
        """The mirror loss of the module docstring on a batch of (stored) observations;
        ``mean``: the policy's mean action at ``obs`` where it is already computed (the
        update's own pass, :meth:`evaluate_with_mean`), so that the actor runs once more,
        on the mirrored observations, not twice."""
        act = self._indices()[1]
        if mean is None:
            mean = self.policy.get_distribution(obs).mode()
        mirrored = self.policy.get_distribution(self.mirrored_observations(obs)).mode()
        return ((mirrored - mean[:, act]) ** 2).sum(dim=1).mean()

    def bound_loss(self, mean: th.Tensor) -> th.Tensor:
        """The bound loss on a batch of mean actions (n, 4): the mean over the batch of
        ``sum_j max(mu_j - high_j, 0)^2 + max(low_j - mu_j, 0)^2``, the squared distance of
        the mean from the action box. Zero inside the box; outside it the action is clipped
        before the env sees it, so the reward says nothing about how far out the mean is,
        and nothing else brings it back."""
        low = th.as_tensor(self.action_space.low, dtype=mean.dtype, device=mean.device)
        high = th.as_tensor(self.action_space.high, dtype=mean.dtype, device=mean.device)
        return (F.relu(mean - high) ** 2 + F.relu(low - mean) ** 2).sum(dim=1).mean()

    def evaluate_with_mean(self, obs: th.Tensor, actions: th.Tensor):
        """``policy.evaluate_actions(obs, actions)`` (values, log-probabilities, entropy)
        and the distribution's mean action, from one pass of the networks (the same
        operations as SB3's ``evaluate_actions``)."""
        distribution, values = distribution_and_values(self.policy, obs)
        return values, distribution.log_prob(actions), distribution.entropy(), distribution.mode()

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        clip_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)
        logs: dict[str, list[float]] = {k: [] for k in (
            "policy_gradient_loss", "value_loss", "entropy_loss", "mirror_loss", "bound_loss", "clip_fraction",
            "approx_kl")}
        loss = th.zeros(())
        stop = False
        for epoch in range(self.n_epochs):
            for batch in self.rollout_buffer.get(self.batch_size):
                values, log_prob, entropy, mean = self.evaluate_with_mean(batch.observations, batch.actions)
                values = values.flatten()
                adv = batch.advantages
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                log_ratio = log_prob - batch.old_log_prob
                ratio = th.exp(log_ratio)
                surrogate = th.min(adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
                policy_loss = -surrogate.mean()
                if clip_vf is not None:
                    values = batch.old_values + th.clamp(values - batch.old_values, -clip_vf, clip_vf)
                value_loss = F.mse_loss(batch.returns, values)
                entropy_loss = -th.mean(-log_prob) if entropy is None else -th.mean(entropy)
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                if self.mirror_coef > 0:
                    mirror = self.mirror_loss(batch.observations, mean)
                    loss = loss + self.mirror_coef * mirror
                    logs["mirror_loss"].append(mirror.item())
                if self.bound_coef > 0:
                    bound = self.bound_loss(mean)
                    loss = loss + self.bound_coef * bound
                    logs["bound_loss"].append(bound.item())
                with th.no_grad():
                    kl = th.mean(ratio - 1 - log_ratio).item()
                logs["policy_gradient_loss"].append(policy_loss.item())
                logs["value_loss"].append(value_loss.item())
                logs["entropy_loss"].append(entropy_loss.item())
                logs["clip_fraction"].append(th.mean((th.abs(ratio - 1) > clip_range).float()).item())
                logs["approx_kl"].append(kl)
                if self.target_kl is not None and kl > 1.5 * self.target_kl:
                    stop = True
                    if self.verbose >= 1:
                        print(f"Early stopping at epoch {epoch}: approximate KL {kl:.3f}")
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if stop:
                break
        for key, v in logs.items():
            if v:
                self.logger.record(f"train/{key}", float(np.mean(v)))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()))
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_vf is not None:
            self.logger.record("train/clip_range_vf", clip_vf)


def equivariance_residual(act: Callable[[np.ndarray], np.ndarray], observations: np.ndarray) -> float:
    """Mean over ``observations`` (n, 16 or 15), in the env's raw units, and over the four
    joints of ``|act(mirror_obs(o)) - mirror_action(act(o))|``, in action units; ``act`` maps
    a batch of raw observations to actions (for an SB3 model with a normalizer:
    normalize, then ``model.predict(..., deterministic=True)``; see :func:`sb3_actor`)."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or len(obs) == 0:
        raise ValueError(f"observations must be a non-empty batch (n, 16 or 15), got shape {obs.shape}")
    a = np.asarray(act(obs), dtype=np.float64)
    b = np.asarray(act(mirror_observation(obs)), dtype=np.float64)
    return float(np.mean(np.abs(b - mirror_action(a))))


def clock_equivariance_residual(act: Callable[[np.ndarray], np.ndarray], observations: np.ndarray,
                                steps: np.ndarray, st: float, period: float) -> float:
    """:func:`equivariance_residual` of a policy with a gait clock (:mod:`training.clock`):
    ``act`` maps observations with the clock to actions; each observation ``o`` at step
    count ``t`` is compared with its mirror half a stride on,
    ``|act(mirror(o), t + period / (2 st)) - mirror_action(act(o, t))|``."""
    from biped_env.tool.clock import with_clock

    obs = np.asarray(observations, dtype=np.float64)
    steps = np.asarray(steps, dtype=np.float64)
    if obs.ndim != 2 or len(obs) == 0 or steps.shape != obs.shape[:1]:
        raise ValueError(f"observations (n, 16 or 15) and n step counts, got {obs.shape} and {steps.shape}")
    a = np.asarray(act(with_clock(obs, steps, st, period)), dtype=np.float64)
    half = period / (2.0 * st)
    b = np.asarray(act(with_clock(mirror_observation(obs), steps + half, st, period)), dtype=np.float64)
    return float(np.mean(np.abs(b - mirror_action(a))))


def sb3_actor(model: Any, vec_normalize: Any = None) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic action of an SB3 ``model`` on a batch of raw observations, through
    ``vec_normalize``'s observation normalization where given."""
    def act(obs: np.ndarray) -> np.ndarray:
        if vec_normalize is not None:
            obs = vec_normalize.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]
    return act
