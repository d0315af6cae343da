"""The equivariant policy (``policy: EquivariantMlpPolicy``) and its mirror-symmetric
normalizer, against the mirror maps of the env and plain statistics computed by hand."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import biped_env  # noqa: F401
from biped_env.envs.symmetry import mirror_action, mirror_observation
from training.symmetry import (EquivariantPolicy, MirrorVecNormalize, equivariance_residual,
                               observation_mirror_signs, sb3_actor)

ENV_ID = "biped_env/FiveLinkBiped-v0"


def _venv(n: int = 2, **kwargs):
    return DummyVecEnv([lambda: gym.make(ENV_ID, **kwargs) for _ in range(n)])


def _ppo(policy, env, **kwargs) -> PPO:
    kwargs = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "seed": 0, "device": "cpu",
              "policy_kwargs": {"net_arch": [8, 8], "log_std_init": -0.5}, **kwargs}
    return PPO(policy, env, **kwargs)


def _perturb(model: PPO, seed: int = 1) -> None:
    """Random weights of the size SB3 starts the hidden layers with, and a log std that
    differs between the legs: nothing equivariant about them."""
    g = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in model.policy.parameters():
            p.copy_(th.randn(p.shape, generator=g) * 0.5)


def _states(n: int, size: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, size)).astype(np.float32)


def _with_clock(obs: np.ndarray, phase: np.ndarray) -> np.ndarray:
    return np.concatenate([obs, np.sin(2 * np.pi * phase)[:, None], np.cos(2 * np.pi * phase)[:, None]],
                          axis=1).astype(np.float32)


class _Stub(gym.Env):
    """The biped's spaces without its dynamics (for an observation with a clock)."""

    def __init__(self, size: int):
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


def test_actions_values_and_probabilities_are_mirrored_exactly_whatever_the_weights():
    model = _ppo(EquivariantPolicy, _venv())
    _perturb(model)
    obs = _states(64, 16)
    mirrored = mirror_observation(obs)
    a = model.predict(obs, deterministic=True)[0]
    b = model.predict(mirrored, deterministic=True)[0]
    assert np.abs(a).mean() > 0.05              # not equivariant by being zero
    # to rounding: a row's products may round differently at another place in the batch
    np.testing.assert_allclose(b, mirror_action(a), atol=1e-6)
    policy = model.policy
    acts = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, (64, 4)).astype(np.float32))
    with th.no_grad():
        v = policy.predict_values(th.as_tensor(obs))
        np.testing.assert_allclose(policy.predict_values(th.as_tensor(mirrored)).numpy(), v.numpy(), atol=1e-6)
        # the same probability for an action and its mirror in the mirrored state
        _, lp, ent = policy.evaluate_actions(th.as_tensor(obs), acts)
        _, lp2, ent2 = policy.evaluate_actions(th.as_tensor(mirrored), acts[:, [1, 0, 3, 2]])
    th.testing.assert_close(lp2, lp, rtol=1e-6, atol=1e-6)
    th.testing.assert_close(ent2, ent)
    # the plain policy with the same weights is not equivariant
    plain = _ppo("MlpPolicy", _venv())
    plain.policy.load_state_dict(policy.state_dict())
    assert equivariance_residual(sb3_actor(plain), obs) > 0.05
    assert equivariance_residual(sb3_actor(model), obs) < 1e-6


def test_the_clock_is_mirrored_half_a_stride_on():
    venv = DummyVecEnv([lambda: _Stub(17)])
    model = _ppo(EquivariantPolicy, venv)
    _perturb(model, seed=4)
    obs, phase = _states(40, 15), np.random.default_rng(1).uniform(0, 1, 40)
    a = model.predict(_with_clock(obs, phase), deterministic=True)[0]
    b = model.predict(_with_clock(mirror_observation(obs), phase + 0.5), deterministic=True)[0]
    np.testing.assert_allclose(b, mirror_action(a), atol=1e-6)


def test_it_has_the_plain_policys_parameters_and_saves_and_loads(tmp_path):
    plain = _ppo("MlpPolicy", _venv())
    model = _ppo(EquivariantPolicy, _venv())
    assert {k: v.shape for k, v in model.policy.state_dict().items()} == \
        {k: v.shape for k, v in plain.policy.state_dict().items()}
    # the optimizer trains the heads the policy uses
    params = {id(p) for group in model.policy.optimizer.param_groups for p in group["params"]}
    assert id(model.policy.action_net.weight) in params and id(model.policy.value_net.bias) in params
    model.learn(64)
    model.save(tmp_path / "m.zip")
    again = PPO.load(tmp_path / "m.zip", device="cpu")
    assert isinstance(again.policy, EquivariantPolicy)
    obs = _states(20, 16)
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])


def test_its_mean_is_the_plain_networks_averaged_with_its_mirror():
    """With a plain model's weights, the mean action is the average of the plain model's on
    the state and, legs swapped back, on the mirrored state (a plain model that is not
    itself equivariant)."""
    plain = _ppo("MlpPolicy", _venv())
    _perturb(plain, seed=3)
    model = _ppo(EquivariantPolicy, _venv())
    model.policy.load_state_dict(plain.policy.state_dict())
    obs = _states(30, 16)
    a, b = sb3_actor(plain)(obs), sb3_actor(plain)(mirror_observation(obs))
    # the equivariant mean is the average of the plain mean and the mirrored plain mean
    with th.no_grad():
        mu = plain.policy.get_distribution(th.as_tensor(obs)).mode().numpy()
        mu_m = plain.policy.get_distribution(th.as_tensor(mirror_observation(obs))).mode().numpy()
        got = model.policy.get_distribution(th.as_tensor(obs)).mode().numpy()
    np.testing.assert_allclose(got, 0.5 * (mu + mirror_action(mu_m)), rtol=1e-5, atol=1e-6)
    assert not np.allclose(a, mirror_action(b), atol=1e-3)


@pytest.mark.parametrize("bad", [{"use_sde": True}])
def test_unsupported_set_ups_are_refused(bad):
    with pytest.raises(ValueError, match="EquivariantMlpPolicy"):
        _ppo(EquivariantPolicy, _venv(1), **bad)
    with pytest.raises(ValueError, match="mirror loss needs the biped's observation"):
        _ppo(EquivariantPolicy, DummyVecEnv([lambda: _Stub(12)]))


def test_the_normalizer_pools_the_statistics_with_their_mirrors(rng):
    size = 17
    norm = MirrorVecNormalize(DummyVecEnv([lambda: _Stub(size)]), norm_reward=False, clip_obs=1e3)
    data = rng.normal(size=(500, size)) * rng.uniform(0.2, 3.0, size) + rng.normal(size=size)
    norm.obs_rms.mean, norm.obs_rms.var = data.mean(axis=0), data.var(axis=0)
    index, sign = observation_mirror_signs(size)
    pooled = np.concatenate([data, data[:, list(index)] * np.asarray(sign)])
    rms = norm.mirrored_rms(norm.obs_rms)
    np.testing.assert_allclose(rms.mean, pooled.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(rms.var, pooled.var(axis=0), rtol=1e-12)
    # normalizing commutes with mirroring, as it does not with the plain statistics
    obs = data[:20]
    mirrored = obs[:, list(index)] * np.asarray(sign)
    np.testing.assert_allclose(norm.normalize_obs(mirrored),
                               norm.normalize_obs(obs)[:, list(index)] * np.asarray(sign), atol=1e-5)  # float32
    np.testing.assert_allclose(norm.unnormalize_obs(norm.normalize_obs(obs)), obs, atol=1e-5)
    plain = VecNormalize(DummyVecEnv([lambda: _Stub(size)]), norm_reward=False, clip_obs=1e3)
    plain.obs_rms = norm.obs_rms
    assert not np.allclose(plain.normalize_obs(mirrored),
                           plain.normalize_obs(obs)[:, list(index)] * np.asarray(sign), atol=1e-3)


TINY = ["vec_env=native", "n_envs=2", "hyperparams.n_steps=64", "hyperparams.batch_size=32",
        "hyperparams.n_epochs=1", "policy_kwargs.net_arch=[8]", "mirror_coef=null",
        "policy=EquivariantMlpPolicy"]


def test_a_run_pairs_it_with_the_normalizer_starts_from_a_plain_model_and_loads(tmp_path, saved_tiny_ppo):
    """The config's name builds the policy with the mirror-symmetric normalizer; --init-from
    a plain model of the same net_arch takes its parameters and statistics; the saved run
    loads through the tools' loader and acts as it did."""
    import torch
    import yaml

    from training import bench as B
    from training import train as T
    from training.loading import load_policy

    plain, plain_venv, _ = saved_tiny_ppo
    model, venv, cfg = B.build("ppo", TINY, seed=0)
    try:
        assert isinstance(model.policy, EquivariantPolicy) and isinstance(venv, MirrorVecNormalize)
        T._start_from(model, venv, tmp_path / "a.zip", tmp_path / "a_vecnormalize.pkl", "cpu")
        for (name, pa), pb in zip(plain.policy.state_dict().items(), model.policy.state_dict().values()):
            assert torch.equal(pa, pb), name
        np.testing.assert_array_equal(venv.obs_rms.mean, plain_venv.obs_rms.mean)
        model.learn(total_timesteps=128, progress_bar=False)
        raw = venv.get_original_obs()
        assert not np.allclose(venv.obs_rms.mean, venv.mirrored_rms(venv.obs_rms).mean)
        act = sb3_actor(model, venv)
        assert equivariance_residual(act, raw) < 1e-6
        run = tmp_path / "run"
        run.mkdir()
        model.save(run / "best_model.zip")
        venv.save(str(run / "best_model_vecnormalize.pkl"))
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
        loaded = load_policy(run / "best_model.zip")
        for o in raw:
            np.testing.assert_allclose(loaded.predict(o, deterministic=True)[0], act(o[None])[0], atol=1e-6)
    finally:
        venv.close()


@pytest.mark.parametrize("sets, match", [
    (["mirror_coef=1.0"], "equivariant by construction"),
])
def test_the_config_refuses_a_mirror_loss_beside_it(sets, match):
    from training import train as T
    cfg = T.apply_overrides(T.load_config("ppo"), [], ["policy=EquivariantMlpPolicy", *sets])
    with pytest.raises(ValueError, match=match):
        T.check_config("ppo", cfg)
    cfg = T.apply_overrides(T.load_config("sac"), [], ["policy=EquivariantMlpPolicy"])
    with pytest.raises(ValueError, match="for PPO, not SAC"):
        T.check_config("sac", cfg)
