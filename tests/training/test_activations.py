"""training.activations: NumPy's tanh in torch's networks, against torch's own tanh."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from training import bench as B
from training.activations import FastTanh, fast_tanh, use_fast_tanh
from training.config import fast_tanh_setting
from training.rollout import fused_forward

SETS = ["vec_env=native", "n_envs=4", "max_episode_steps=20", "hyperparams.n_steps=16",
        "hyperparams.batch_size=32", "hyperparams.n_epochs=1", "policy_kwargs.net_arch=[16, 16]"]


def _whole_range(dtype) -> np.ndarray:
    """Values over the whole range that tanh resolves: tiny to large, both signs, zero."""
    rng = np.random.default_rng(0)
    mags = np.concatenate([10.0 ** np.linspace(-40, 2, 20_000), rng.uniform(0, 12, 20_000)])
    return np.concatenate([mags, -mags, [0.0, -0.0]]).astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_fast_tanh_is_torchs_tanh_to_a_few_ulp(dtype):
    x = _whole_range(dtype)
    exact = np.tanh(x.astype(np.longdouble))
    got = fast_tanh(th.from_numpy(x)).numpy()
    want = th.tanh(th.from_numpy(x)).numpy()
    assert got.dtype == want.dtype == dtype
    ulp = np.spacing(np.abs(exact).astype(dtype)).astype(np.longdouble)
    assert np.max(np.abs(got - exact) / ulp) <= 4.0          # NumPy's: 1.4 ulp measured
    assert np.max(np.abs(want - exact) / ulp) <= 1.0          # torch's: about half an ulp
    assert np.max(np.abs(got.astype(np.float64) - want)) <= 2e-7
    assert np.array_equal(np.signbit(got), np.signbit(want))  # tanh(-0) = -0
    assert np.all(np.abs(got) <= 1.0)


def test_fast_tanh_gradients_are_torchs_from_the_output():
    x = th.linspace(-6, 6, 1001, dtype=th.float64, requires_grad=True)
    assert th.autograd.gradcheck(fast_tanh, (x[::97].detach().clone().requires_grad_(),))
    g = th.randn(1001, dtype=th.float64)
    fast_tanh(x).backward(g)
    got = x.grad.clone()
    x.grad = None
    th.tanh(x).backward(g)
    assert th.allclose(got, x.grad, rtol=0, atol=1e-15)


def test_fast_tanh_takes_any_shape_and_leaves_other_tensors_to_torch():
    assert fast_tanh(th.tensor(0.5)).shape == ()
    assert float(fast_tanh(th.tensor(0.5))) == pytest.approx(np.tanh(0.5), rel=1e-7)
    x = th.randn(6, 8)[:, ::3]                          # not contiguous
    assert th.allclose(fast_tanh(x), th.tanh(x), rtol=0, atol=2e-7)
    half = th.randn(5).half()                           # not NumPy's: torch's own
    assert th.equal(fast_tanh(half), th.tanh(half))
    y = th.randn(4, requires_grad=True)
    with th.no_grad():
        assert not fast_tanh(y).requires_grad
    assert fast_tanh(y).requires_grad


def test_use_fast_tanh_swaps_every_tanh_and_what_sb3_saves_is_unchanged(tmp_path):
    model, venv, _ = B.build("ppo", SETS + ["fast_tanh=false", "mirror_coef=null"], seed=0)
    assert not any(isinstance(m, FastTanh) for m in model.policy.modules())
    obs = th.as_tensor(np.random.default_rng(1).normal(size=(64, venv.observation_space.shape[0])),
                       dtype=th.float32)
    with th.no_grad():
        before = (model.policy.get_distribution(obs).mode(), model.policy.predict_values(obs))
    keys = list(model.policy.state_dict())
    assert use_fast_tanh(model.policy) == 4          # two layers in the actor, two in the critic
    assert sum(type(m) is th.nn.Tanh for m in model.policy.modules()) == 0
    assert fused_forward(model.policy) is not None   # the rollout's fused pass still applies
    with th.no_grad():
        after = (model.policy.get_distribution(obs).mode(), model.policy.predict_values(obs))
    for a, b in zip(after, before):
        assert th.allclose(a, b, rtol=0, atol=1e-6)
    assert list(model.policy.state_dict()) == keys
    model.save(tmp_path / "m.zip")
    plain = PPO.load(tmp_path / "m.zip", device="cpu")    # plain SB3, torch's tanh
    assert sum(type(m) is th.nn.Tanh for m in plain.policy.modules()) == 4
    assert not any(isinstance(m, FastTanh) for m in plain.policy.modules())
    with th.no_grad():
        assert th.allclose(plain.policy.get_distribution(obs).mode(), before[0], rtol=0, atol=1e-6)
    venv.close()


def test_the_config_key_switches_it():
    model, venv, _ = B.build("ppo", SETS + ["mirror_coef=null"], seed=0)
    assert sum(isinstance(m, FastTanh) for m in model.policy.modules()) == 4
    venv.close()
    assert fast_tanh_setting({}) is True and fast_tanh_setting({"fast_tanh": None}) is True
    assert fast_tanh_setting({"fast_tanh": False}) is False
    with pytest.raises(ValueError, match="fast_tanh must be true or false"):
        fast_tanh_setting({"fast_tanh": "yes"})
