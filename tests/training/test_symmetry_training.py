"""The mirror loss of training.symmetry: zero for an exactly equivariant policy, positive
otherwise, the same with a normalizer, and lowered by training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import biped_env  # noqa: F401
from biped_env.envs.symmetry import MOMENT_MIRROR, mirror_observation, observation_mirror
from training.symmetry import MirrorPPO, equivariance_residual, sb3_actor

ENV_ID = "biped_env/FiveLinkBiped-v0"


def _venv(n: int = 2):
    return DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(n)])


def _model(env, **kwargs) -> MirrorPPO:
    kwargs = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "seed": 0, "device": "cpu",
              "policy_kwargs": {"net_arch": [8, 8]}, **kwargs}
    return MirrorPPO("MlpPolicy", env, **kwargs)


def _perm(index) -> th.Tensor:
    n = len(index)
    P = th.zeros(n, n)
    P[th.arange(n), th.as_tensor(index)] = 1.0
    return P


def _make_equivariant(model: MirrorPPO) -> None:
    """Project the actor's weights onto the equivariant ones: each layer W -> (W + Po^T W Pi)/2,
    with the observation mirror at the input, the swap of the two halves of the hidden units
    between layers and the moment mirror at the output (all involutions)."""
    n_obs = model.observation_space.shape[0]
    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)]
    layers.append(model.policy.action_net)
    perm_in = _perm(observation_mirror(n_obs))
    with th.no_grad():
        for k, layer in enumerate(layers):
            h = layer.out_features
            if k < len(layers) - 1:
                perm_out = _perm(list(range(h // 2, h)) + list(range(h // 2)))
            else:
                perm_out = _perm(MOMENT_MIRROR)
            layer.weight.copy_(0.5 * (layer.weight + perm_out.T @ layer.weight @ perm_in))
            layer.bias.copy_(0.5 * (layer.bias + perm_out.T @ layer.bias))
            perm_in = perm_out


def _observations(n: int = 200) -> np.ndarray:
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 4).astype(np.float32))
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out)


def test_mirror_loss_is_zero_for_an_equivariant_policy_and_positive_otherwise():
    model = _model(_venv())
    obs = th.as_tensor(_observations(), dtype=th.float32)
    assert model.mirror_loss(obs).item() > 1e-5   # SB3 starts the action net small (gain 0.01)
    act = sb3_actor(model)
    before = equivariance_residual(act, obs.numpy())
    _make_equivariant(model)
    assert model.mirror_loss(obs).item() < 1e-10
    assert equivariance_residual(act, obs.numpy()) < 1e-6 < 1e-4 < before


def test_the_update_pass_gives_what_evaluate_actions_and_the_mode_give():
    # the update's one pass of the networks (values, log-probabilities, entropy and the mean
    # action for the mirror loss) against SB3's evaluate_actions and a second pass
    model = _model(_venv())
    obs = th.as_tensor(_observations(64), dtype=th.float32)
    actions = th.as_tensor(np.random.default_rng(1).uniform(-1, 1, (64, 4)), dtype=th.float32)
    values, log_prob, entropy, mean = model.evaluate_with_mean(obs, actions)
    for got, want in zip((values, log_prob, entropy), model.policy.evaluate_actions(obs, actions)):
        assert th.equal(got, want)
    assert th.equal(mean, model.policy.get_distribution(obs).mode())
    assert th.equal(model.mirror_loss(obs, mean), model.mirror_loss(obs))


def test_the_mirror_is_taken_in_the_env_units_under_a_normalizer(rng):
    env = VecNormalize(_venv(), norm_reward=False, clip_obs=1e3)   # a clipped value cannot be undone
    env.obs_rms.mean = rng.normal(size=16)
    env.obs_rms.var = rng.uniform(0.5, 3.0, 16)
    model = _model(env)
    raw = _observations(50)
    got = model.mirrored_observations(th.as_tensor(env.normalize_obs(raw))).numpy()
    np.testing.assert_allclose(got, env.normalize_obs(mirror_observation(raw)), rtol=1e-5, atol=1e-5)
    # with the normalizer the plain index map would be wrong
    assert not np.allclose(env.normalize_obs(raw)[:, observation_mirror(16)],
                           env.normalize_obs(mirror_observation(raw)), atol=1e-3)


@pytest.mark.slow
def test_training_with_the_mirror_loss_makes_the_policy_more_equivariant():
    env = _venv()
    obs = th.as_tensor(_observations(), dtype=th.float32)
    model = _model(env, mirror_coef=50.0, learning_rate=3e-3, n_steps=128, batch_size=64, n_epochs=4)
    before = model.mirror_loss(obs).item()
    model.learn(512)
    assert model.mirror_loss(obs).item() < 0.3 * before


@pytest.mark.slow
def test_without_the_mirror_term_the_update_is_ppos():
    kwargs = {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "seed": 3, "device": "cpu",
              "policy_kwargs": {"net_arch": [8, 8]}, "target_kl": 0.5, "clip_range_vf": 0.2}
    mine = MirrorPPO("MlpPolicy", _venv(), mirror_coef=0.0, **kwargs).learn(128)
    ppo = PPO("MlpPolicy", _venv(), **kwargs).learn(128)
    a, b = mine.policy.state_dict(), ppo.policy.state_dict()
    assert a.keys() == b.keys()
    for key in a:
        th.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)


def test_save_and_load_keep_the_coefficient(tmp_path):
    model = _model(_venv(), mirror_coef=0.25)
    model.save(tmp_path / "m.zip")
    again = MirrorPPO.load(tmp_path / "m.zip", device="cpu")
    assert again.mirror_coef == 0.25
    obs = _observations(20)
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])
    plain = PPO.load(tmp_path / "m.zip", device="cpu")   # readable as a PPO model too
    np.testing.assert_array_equal(plain.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("bad", [-1.0, float("nan"), True, "1"])
def test_bad_coefficient_is_refused(bad):
    with pytest.raises(ValueError, match="mirror_coef"):
        _model(_venv(1), mirror_coef=bad)


def test_other_envs_are_refused():
    with pytest.raises(ValueError, match="observation"):
        MirrorPPO("MlpPolicy", DummyVecEnv([lambda: gym.make("Pendulum-v1")]), n_steps=8, device="cpu")
