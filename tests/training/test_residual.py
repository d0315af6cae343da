"""The residual policy on PD (training.residual): with no correction the wrapped envs walk
exactly as the PD controller does; a correction is added, bounded and accounted for."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import biped_env  # noqa: F401
from baselines.pd import PDController
from training.residual import ResidualPD

ENV_ID = "biped_env/FiveLinkBiped-v0"
STEPS = 300


def _venv(n: int, seed: int):
    venv = DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(n)])
    venv.seed(seed)
    return venv


def _pd_rollout(seed: int, steps: int) -> np.ndarray:
    """The obvious way: one env, the controller's predict, episodes reset by hand."""
    env = gym.make(ENV_ID)
    pd = PDController(robot=env.unwrapped.params.robot, max_torque=env.unwrapped.max_torque)
    obs, _ = env.reset(seed=seed)
    memory, start, out = None, True, []
    for _ in range(steps):
        a, memory = pd.predict(obs, memory, np.array([start]))
        obs, _, term, trunc, _ = env.step(a)
        start = term or trunc
        if start:
            obs, _ = env.reset()
        out.append(obs)
    return np.array(out)


def test_no_correction_walks_as_pd():
    venv = ResidualPD(_venv(2, seed=5))
    venv.reset()
    got = []
    for _ in range(STEPS):
        obs, _, _, infos = venv.step(np.zeros((2, 4), np.float32))
        got.append(obs)
        assert not any(i["residual_clipped"] for i in infos)
    got = np.array(got)
    for i in range(2):
        np.testing.assert_allclose(got[:, i], _pd_rollout(5 + i, STEPS), rtol=0, atol=1e-12)
    assert got[-1, :, 0].min() > 1.0, "PD should have walked over a metre in 3 s"
    assert venv.clipped_steps == 0


def test_a_correction_is_added_and_the_sum_limited(monkeypatch):
    venv = ResidualPD(_venv(1, seed=0), scale=0.5)
    venv.reset()
    sent = []
    inner = venv.venv.step_async
    monkeypatch.setattr(venv.venv, "step_async", lambda a: (sent.append(a.copy()), inner(a)))
    pd_next = venv.pd.predict(venv._obs, venv._memory, venv._starts)[0]
    venv.step(np.full((1, 4), 0.2, np.float32))
    np.testing.assert_allclose(sent[-1], np.clip(pd_next + 0.1, -1, 1), atol=1e-6)
    assert sent[-1].dtype == np.float32


def test_limited_steps_are_counted():
    venv = ResidualPD(_venv(1, seed=0), scale=2.0)
    venv.reset()
    _, _, _, infos = venv.step(np.ones((1, 4), np.float32))
    assert infos[0]["residual_clipped"] and venv.clipped_steps == 1


@pytest.mark.parametrize("scale", [0.0, -0.1, 2.5, float("nan"), True])
def test_bad_scale_is_refused(scale):
    with pytest.raises(ValueError, match="scale"):
        ResidualPD(_venv(1, 0), scale=scale)


def test_bad_corrections_are_refused():
    venv = ResidualPD(_venv(1, 0))
    venv.reset()
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        venv.step(np.full((1, 4), 1.5, np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 4), np.float32))


class _Constant:
    """A 'learned' policy giving the same correction everywhere."""

    def __init__(self, value):
        self.value = np.asarray(value, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        return (np.broadcast_to(self.value, obs.shape[:-1] + (4,)).copy(), None)


def test_the_residual_policy_acts_as_the_wrapped_envs():
    """The policy that the evaluation tools load gives the actions the training envs applied."""
    from training.residual import ResidualPolicy
    policy = ResidualPolicy(_Constant([0.5, -0.5, 0.25, 0.0]), scale=0.4)
    venv = ResidualPD(_venv(2, seed=3), scale=0.4)
    obs = venv.reset()
    sent = []
    inner = venv.venv.step_async
    venv.venv.step_async = lambda a: (sent.append(a.copy()), inner(a))
    state, start = None, np.ones(2, dtype=bool)
    for _ in range(60):
        action, state = policy.predict(obs, state, start)
        obs, _, dones, _ = venv.step(np.tile([0.5, -0.5, 0.25, 0.0], (2, 1)).astype(np.float32))
        np.testing.assert_allclose(sent[-1], action, rtol=0, atol=1e-6)
        start = dones


def test_train_config_checks_the_mirror_and_residual_keys():
    from training.train import check_config
    check_config("ppo", {"mirror_coef": 0.5, "residual": {"policy": "pd", "scale": 0.2}})
    for algo, cfg, match in (("sac", {"mirror_coef": 1.0}, "mirror loss"),
                             ("ppo", {"mirror_coef": -1}, "mirror_coef"),
                             ("ppo", {"residual": {"policy": "cr"}}, "policy: pd"),
                             ("ppo", {"residual": {"policy": "pd", "gain": 2}}, "residual: unknown")):
        with pytest.raises(ValueError, match=match):
            check_config(algo, cfg)
