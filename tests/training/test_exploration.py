"""training.exploration: the config key, the AR(1) draws, and PPO's rollout with them (its
stored log-probabilities are the policy's, its draws correlated within an episode only)."""

from __future__ import annotations


import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from training import bench as B
from training.config import check_config
from training.exploration import ColoredNoise, check_exploration, colored_forward, set_policy_std
from training.rollout import FastRolloutPPO
from training.symmetry import MirrorPPO

SETS = ["vec_env=native", "n_envs=6", "max_episode_steps=25", "hyperparams.n_steps=60",
        "hyperparams.batch_size=60", "hyperparams.n_epochs=1", "policy_kwargs.net_arch=[16, 16]"]


def test_the_config_key_is_checked():
    assert check_exploration(None) is None
    assert check_exploration({"std": 0.3}) == {"std": 0.3, "correlation": 0.0}
    assert check_exploration({"correlation": 0.9}) == {"std": None, "correlation": 0.9}
    for bad, words in [({"std": 0}, "exploration.std must be > 0"), ({"std": -1}, "> 0"),
                       ({"correlation": 1.0}, "in [0, 1)"), ({"correlation": -0.1}, "in [0, 1)"),
                       ({"corr": 0.5}, "unknown key(s) ['corr']"), (0.5, "a mapping"),
                       ({"std": "wide"}, "exploration.std")]:
        with pytest.raises(ValueError, match=None) as err:
            check_exploration(bad)
        assert words in str(err.value)
    with pytest.raises(ValueError, match="SAC has its own"):
        check_config("sac", {"exploration": {"std": 0.3}})
    check_config("ppo", {"exploration": {"std": 0.3, "correlation": 0.5}})


@pytest.mark.parametrize("c", [0.0, 0.6, 0.9])
def test_the_draws_are_standard_normal_with_the_lag_one_correlation(c):
    th.manual_seed(0)
    noise = ColoredNoise(200, 4, c)
    e = th.stack([noise.draw(None) for _ in range(600)]).numpy()   # (steps, envs, dim)
    e = e[50:]
    assert abs(e.mean()) < 0.03
    assert abs(e.std() - 1.0) < 0.03
    lag1 = np.mean(e[1:] * e[:-1]) / np.mean(e * e)
    assert abs(lag1 - c) < 0.02
    lag5 = np.mean(e[5:] * e[:-5]) / np.mean(e * e)
    assert abs(lag5 - c ** 5) < 0.03


def test_a_new_episode_starts_from_a_fresh_draw():
    th.manual_seed(1)
    noise = ColoredNoise(4000, 2, 0.95)
    before = noise.draw(None).numpy()
    starts = np.zeros(4000, bool)
    starts[::2] = True
    after = noise.draw(starts).numpy()
    fresh, kept = after[starts], after[~starts]
    assert abs(np.mean(fresh * before[starts])) < 0.05       # independent of the last draw
    assert np.mean(kept * before[~starts]) > 0.9              # carried on
    assert abs(fresh.std() - 1.0) < 0.05


@pytest.mark.parametrize("policy", ["MlpPolicy", "EquivariantMlpPolicy"])
def test_the_colored_forward_is_the_policys_distribution_and_values(policy):
    model, venv, _ = B.build("ppo", SETS + [f"policy={policy}", "mirror_coef=null"], seed=0)
    obs = th.as_tensor(np.random.default_rng(0).normal(size=(6, venv.observation_space.shape[0])),
                       dtype=th.float32)
    noise = ColoredNoise(6, 4, 0.8)
    with th.no_grad():
        th.manual_seed(3)
        actions, values, log_probs = colored_forward(model.policy, noise, obs, None)
        dist = model.policy.get_distribution(obs)
        want_values = model.policy.predict_values(obs)
        want_log = dist.log_prob(actions)
    mean, std = dist.distribution.mean, dist.distribution.stddev
    th.testing.assert_close(values, want_values, rtol=0, atol=1e-6)
    th.testing.assert_close(log_probs, want_log, rtol=0, atol=1e-5)
    th.testing.assert_close((actions - mean) / std, noise._eps, rtol=0, atol=1e-5)
    venv.close()


def test_the_policys_std_is_set_on_every_action():
    model, venv, _ = B.build("ppo", SETS, seed=0)
    set_policy_std(model.policy, 0.3)
    np.testing.assert_allclose(model.policy.log_std.exp().detach().numpy(), 0.3, rtol=1e-6)
    venv.close()

    class NoStd:
        pass
    with pytest.raises(ValueError, match="no state-free log_std"):
        set_policy_std(NoStd(), 0.3)


@pytest.mark.parametrize("policy,cls", [("MlpPolicy", FastRolloutPPO), ("EquivariantMlpPolicy", FastRolloutPPO),
                                        ("MlpPolicy", MirrorPPO)])
def test_the_rollout_takes_the_colored_draws(policy, cls, tmp_path):
    c = 0.9
    sets = SETS + [f"policy={policy}", f"exploration={{std: 0.4, correlation: {c}}}"]
    sets.append("mirror_coef=0.1" if cls is MirrorPPO else "mirror_coef=null")
    model, venv, _ = B.build("ppo", sets, seed=2)
    assert type(model) is cls and model.exploration_noise is not None
    np.testing.assert_allclose(model.policy.log_std.exp().detach().numpy(), 0.4, rtol=1e-6)
    model._setup_learn(model.n_steps * model.n_envs)
    model.collect_rollouts(model.env, _NoCallback(), model.rollout_buffer, model.n_steps)
    buf = model.rollout_buffer
    obs = th.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
    acts = th.as_tensor(buf.actions.reshape(-1, 4))
    with th.no_grad():
        dist = model.policy.get_distribution(obs)
        log_prob = dist.log_prob(acts).numpy().reshape(buf.log_probs.shape)
    np.testing.assert_allclose(buf.log_probs, log_prob, rtol=0, atol=1e-4)
    eps = ((acts - dist.distribution.mean) / dist.distribution.stddev).numpy().reshape(buf.actions.shape)
    starts = buf.episode_starts.astype(bool)
    assert starts[1:].any()                      # episodes ended within the rollout
    same = ~starts[1:]                           # pairs of steps within one episode
    e0, e1 = eps[:-1][same], eps[1:][same]
    assert abs(np.mean(e0 * e1) / np.mean(e0 * e0) - c) < 0.1
    e0, e1 = eps[:-1][~same], eps[1:][~same]     # across an episode's start: unrelated
    assert abs(np.mean(e0 * e1)) < 0.35
    # the noise is not saved: plain SB3 loads the model
    model.save(tmp_path / "m")
    loaded = PPO.load(tmp_path / "m", device="cpu")
    assert getattr(loaded, "exploration_noise", None) is None
    venv.close()


def test_white_noise_is_the_default():
    model, venv, _ = B.build("ppo", SETS, seed=0)
    assert model.exploration_noise is None
    venv.close()


class _NoCallback:
    def on_rollout_start(self):
        pass

    def update_locals(self, _):
        pass

    def on_step(self):
        return True

    def on_rollout_end(self):
        pass


