"""PPO's exploration, made wider and slower (config key ``exploration``): ``{std, correlation}``.

- ``std`` (null: as the model has it): the Gaussian policy's standard deviation, in action
  units, set on every joint when the run starts (after ``--init-from``). A walk trained for
  long has shrunk it to 0.03 to 0.06 (``policies/gait/``: 0.060 at the hips, 0.049 at the
  knees): a fine-tuning run from it explores almost nothing.
- ``correlation`` (0: PPO's own white noise): the rollout's Gaussian draws are an AR(1)
  process per env, ``eps_t = c eps_(t-1) + sqrt(1 - c^2) xi_t`` with ``xi_t`` standard
  normal and a fresh draw at each episode's start, so that a deviation from the mean action
  lasts about ``1 / (1 - c)`` steps (c = 0.9: 10 steps, 0.1 s) instead of one. Each draw is
  still standard normal on its own, so the action's marginal is the policy's Gaussian and
  the stored log-probability is the policy's (``dist.log_prob``), which PPO's ratio and
  clipping use as they are. (The draws of one env are no longer independent of its past,
  so the gradient is that of colored-noise exploration, not PPO's exact one.)

Why: recovering from a push of 15 N s backward needs corrections of 0.3 to 1.5 (of the
bound 1) held on the hips and knees for 0.5 s (a search over such corrections on top of a
push-trained walk finds them within three rounds, ``training/README.md``, "What a recovery
takes"); white noise of 0.03 per step at 100 Hz averages such corrections away.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th

#: The keys of ``exploration`` (checked).
EXPLORATION_KEYS = ("std", "correlation")


def check_exploration(spec: Any) -> dict[str, Any] | None:
    """The config's ``exploration`` as ``{"std": float | None, "correlation": float}``, or None
    where it is null; ``ValueError`` naming what is wrong."""
    from biped_env.util.checks import finite_number, known_fields

    if spec is None:
        return None
    known_fields("exploration", spec, EXPLORATION_KEYS, kind=f"null or a mapping of {list(EXPLORATION_KEYS)}")
    std = spec.get("std")
    if std is not None:
        std = finite_number("exploration.std", std)
        if std <= 0.0:
            raise ValueError(f"exploration.std must be > 0 (action units) or null, got {spec['std']!r}")
    corr = finite_number("exploration.correlation", spec.get("correlation", 0.0) or 0.0)
    if not 0.0 <= corr < 1.0:
        raise ValueError(f"exploration.correlation must be in [0, 1), got {spec['correlation']!r}")
    return {"std": std, "correlation": corr}


def set_policy_std(policy: Any, std: float) -> None:
    """Set a Gaussian policy's state-free standard deviation (``log_std``) to ``std`` on
    every action; ``ValueError`` for a policy without one (gSDE, SAC's squashed Gaussian)."""
    log_std = getattr(policy, "log_std", None)
    if not isinstance(log_std, th.nn.Parameter) or getattr(policy, "use_sde", False):
        raise ValueError("exploration.std: the policy has no state-free log_std to set "
                         "(a Gaussian actor-critic policy without gSDE has one)")
    with th.no_grad():
        log_std.fill_(math.log(std))


class ColoredNoise:
    """Per env, standard normal draws that follow an AR(1) process of lag-1 correlation
    ``correlation`` (module docstring); :meth:`draw` gives the next (num_envs, dim) draws,
    fresh where ``starts`` (an episode's first step) is true. The draws come from torch's
    global generator, as PPO's own do, so a seeded run repeats."""

    def __init__(self, num_envs: int, dim: int, correlation: float):
        self.correlation = float(correlation)
        self._keep = math.sqrt(1.0 - self.correlation ** 2)
        self._eps = th.zeros((num_envs, dim))
        self._fresh = th.ones(num_envs, dtype=th.bool)

    def draw(self, starts: np.ndarray | None) -> th.Tensor:
        """The next draws; ``starts`` (num_envs,) bool, or None for no new episode."""
        xi = th.empty_like(self._eps).normal_()
        fresh = self._fresh
        if starts is not None:
            fresh = fresh | th.as_tensor(np.asarray(starts, dtype=bool))
        nxt = self.correlation * self._eps + self._keep * xi
        self._eps = th.where(fresh[:, None], xi, nxt)
        self._fresh = th.zeros_like(self._fresh)
        return self._eps.clone()


def distribution_and_values(policy: Any, obs: th.Tensor) -> tuple[Any, th.Tensor]:
    """An SB3 actor-critic policy's action distribution and values at ``obs`` from one pass
    of its networks (the operations of SB3's ``forward`` and ``evaluate_actions``): its own
    features, heads and ``_get_action_dist_from_latent`` (which
    :class:`training.symmetry.EquivariantPolicy` overrides)."""
    features = policy.extract_features(obs)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        pi_features, vf_features = features
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
    return policy._get_action_dist_from_latent(latent_pi), policy.value_net(latent_vf)


def colored_forward(policy: Any, noise: ColoredNoise, obs: th.Tensor,
                    starts: np.ndarray | None) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """``policy.forward`` (actions, values, log-probabilities) with the Gaussian's draws taken
    from ``noise`` instead of fresh white noise: the policy's own distribution
    (:func:`distribution_and_values`; any Gaussian actor-critic policy,
    :class:`training.symmetry.EquivariantPolicy` included), its own ``log_prob``."""
    dist, values = distribution_and_values(policy, obs)
    normal = dist.distribution
    actions = normal.mean + normal.stddev * noise.draw(starts).to(normal.mean.dtype)
    return actions, values, dist.log_prob(actions)


__all__ = ["EXPLORATION_KEYS", "check_exploration", "set_policy_std", "ColoredNoise", "colored_forward",
           "distribution_and_values"]
