"""The bound loss of training.symmetry.MirrorPPO: the squared distance of the policy's mean
action outside the action box, zero inside it, and what it does to training."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import biped_env  # noqa: F401
from training.config import check_config
from training.symmetry import MirrorPPO
from training.train import model_class

ENV_ID = "biped_env/FiveLinkBiped-v0"


def _model(**kwargs) -> MirrorPPO:
    venv = DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(2)])
    kwargs = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "seed": 0, "device": "cpu",
              "mirror_coef": 0.0, "policy_kwargs": {"net_arch": [8, 8]}, **kwargs}
    return MirrorPPO("MlpPolicy", venv, **kwargs)


def test_the_bound_loss_is_the_squared_distance_outside_the_box():
    model = _model()
    mean = np.array([[0.0, 0.5, -0.99, 1.0],          # inside, and on the bound: zero
                     [1.5, -2.0, 0.0, 0.0],           # 0.25 + 1.0
                     [0.0, 0.0, 3.0, -1.25]])         # 4.0 + 0.0625
    want = np.mean([0.0, 1.25, 4.0625])
    got = model.bound_loss(th.as_tensor(mean, dtype=th.float32)).item()
    assert got == pytest.approx(want, rel=1e-6)
    assert model.bound_loss(th.as_tensor(mean[:1], dtype=th.float32)).item() == 0.0


def _mean_action(model: MirrorPPO, obs: np.ndarray) -> np.ndarray:
    with th.no_grad():
        return model.policy.get_distribution(th.as_tensor(obs, dtype=th.float32)).mode().numpy()


def _observations(n: int = 64) -> np.ndarray:
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    out = [obs]
    rng = np.random.default_rng(0)
    while len(out) < n:
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 4))
        out.append(obs if not (term or trunc) else env.reset()[0])
    return np.asarray(out)


@pytest.mark.slow
def test_training_with_the_bound_loss_brings_the_mean_back_into_the_box():
    obs = _observations()
    far, size = {}, {}
    for coef in (0.0, 10.0):
        model = _model(bound_coef=coef, learning_rate=0.02, batch_size=16, n_epochs=10)
        with th.no_grad():
            model.policy.action_net.bias.fill_(2.5)     # every mean far outside the box
        model.learn(256)
        mean = np.abs(_mean_action(model, obs))
        far[coef], size[coef] = float(np.mean(mean > 1.0)), float(mean.mean())
    assert far[0.0] > 0.9 and size[0.0] > 2.0   # the reward of clipped actions does not bring it back
    assert far[10.0] < 0.25 and size[10.0] < 1.0


def test_save_and_load_keep_the_coefficient(tmp_path):
    model = _model(bound_coef=0.5)
    model.save(tmp_path / "m.zip")
    assert MirrorPPO.load(tmp_path / "m.zip", device="cpu").bound_coef == 0.5


@pytest.mark.parametrize("bad", [-1.0, float("nan"), True, "1"])
def test_bad_coefficient_is_refused(bad):
    with pytest.raises(ValueError, match="bound_coef"):
        _model(bound_coef=bad)


def test_the_config_key_chooses_the_update_and_is_checked():
    hyper: dict = {}
    assert model_class("ppo", {"bound_coef": 2.0, "mirror_coef": None}, hyper) is MirrorPPO
    assert hyper == {"mirror_coef": 0.0, "bound_coef": 2.0}
    check_config("ppo", {"bound_coef": 0.5})
    for algo, cfg, match in (("sac", {"bound_coef": 1.0}, "bound loss"),
                             ("ppo", {"bound_coef": -1}, "bound_coef"),
                             ("ppo", {"bound_coef": float("inf")}, "bound_coef")):
        with pytest.raises(ValueError, match=match):
            check_config(algo, cfg)
