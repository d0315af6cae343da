"""The one rollout loop (biped_env.tool.rollout.Episode): the runs every tool makes of a
policy agree row for row."""

from __future__ import annotations

import numpy as np
import pytest

import biped_env
from baselines import evaluate, tune_pd
from baselines.pd import PDController
from biped_env.tool.rollout import Episode, SimulationRun

SECONDS = 2.0


@pytest.fixture(scope="module")
def pd_run():
    return biped_env.simulate(PDController(), SECONDS, seed=3)


def test_evaluate_rollout_is_the_simulated_run(pd_run):
    env = evaluate.make_env(SECONDS)
    ro = evaluate.rollout(PDController.from_env(env), env, seed=3)
    np.testing.assert_array_equal(ro.q, pd_run.state[:, :7])
    np.testing.assert_array_equal(ro.qd, pd_run.state[:, 7:14])
    np.testing.assert_array_equal(ro.touch, pd_run.state[:, 14:16])
    np.testing.assert_array_equal(ro.moments, pd_run.controls[:-1])


def test_the_windows_chunked_run_is_the_simulated_run(pd_run):
    run = SimulationRun(PDController(), SECONDS, seed=3)
    while not run.done:
        run.advance(max_steps=37)
    data = run.result()
    for name in ("state", "controls", "gcstate", "t", "tip_forces"):
        np.testing.assert_array_equal(getattr(data, name), getattr(pd_run, name), err_msg=name)
    assert {k: v for k, v in data.meta.items() if k != "wall_time_s"} == \
        {k: v for k, v in pd_run.meta.items() if k != "wall_time_s"}


def test_the_tuning_rollout_runs_the_same_loop():
    scenario = tune_pd.Scenario("flat", {"reset_noise_scale": 0.0})
    m = tune_pd.run({}, scenario, SECONDS)
    data = biped_env.simulate(PDController(), SECONDS)
    # the tuning keeps PD's float64 actions where predict gives float32: a float32 ulp apart
    assert m["distance"] == pytest.approx(data.state[-1, 0] - data.state[0, 0], rel=1e-6)
    assert not m["fell"]


def test_an_episode_checks_the_policys_action():
    env = evaluate.make_env(0.1)
    obs, _ = env.reset(seed=0)

    class Three:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(3), state

    with pytest.raises(ValueError, match="action of shape"):
        Episode(Three(), env, obs).step()
    with pytest.raises(ValueError, match="predict"):
        Episode(object(), env, obs)


def test_a_policy_without_x0_gets_15_values():
    import gymnasium as gym

    seen = []

    class NoX0:
        observation_space = gym.spaces.Box(-np.inf, np.inf, (15,))

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            seen.append(np.shape(observation))
            return np.zeros(4), state

    env = evaluate.make_env(0.05)
    ro = evaluate.rollout(NoX0(), env, seed=0)
    assert set(seen) == {(15,)} and len(ro.moments) == 5
