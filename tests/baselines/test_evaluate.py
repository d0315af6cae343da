"""Gait metrics on hand-made data, and the rollout evaluation tool."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from baselines import evaluate, metrics


def _gait(n_steps: int = 6, period: int = 50, air: int = 30, lengths=(0.4, 0.4)):
    """Touch pattern of a clean walk: each leg in the air ``air`` samples before its
    touchdown, touchdowns every ``period`` samples, alternating left and right."""
    T = n_steps * period + 20
    touch = np.ones((T, 2))
    tip_x = np.zeros((T, 2))
    downs = []
    for i in range(n_steps):
        leg = i % 2
        k = 10 + (i + 1) * period - 1
        if k >= T:
            break
        touch[k - air:k, leg] = 0.0
        tip_x[k:, leg] = tip_x[k - 1, 1 - leg] + lengths[leg]
        tip_x[k:, 1 - leg] = tip_x[k - 1, 1 - leg]
        downs.append((k, leg))
    return touch, tip_x, downs


def test_find_steps_on_a_hand_made_gait():
    touch, tip_x, downs = _gait(lengths=(0.4, 0.3))
    steps = metrics.find_steps(touch, tip_x, st=0.01)
    assert [(int(k), int(l)) for k, l in zip(steps.index, steps.leg)] == downs
    np.testing.assert_allclose(steps.length, [0.4, 0.3] * 3)
    np.testing.assert_allclose(steps.time, [k * 0.01 for k, _ in downs])
    assert metrics.alternation(steps) == 1.0
    sym = metrics.step_symmetry(steps)
    assert sym["length_left"] == pytest.approx(0.4) and sym["length_right"] == pytest.approx(0.3)
    assert sym["length_asymmetry"] == pytest.approx(0.1 / 0.35)
    assert sym["period_asymmetry"] == pytest.approx(0.0)


def test_find_steps_ignores_short_blips_and_flicker():
    touch, tip_x, downs = _gait()
    k, leg = downs[2]
    touch[k - 15, leg] = 1.0   # a one-sample scuff mid-swing
    touch[k + 1, leg] = 0.0    # contact that flickers right after touchdown
    steps = metrics.find_steps(touch, tip_x)
    assert steps.index.size == len(downs)
    assert steps.index[2] == k + 2  # the first contact that lasts two samples
    touch[k + 2:k + 4, leg] = [1.0, 0.0]  # now no contact lasts two samples until k + 4
    steps = metrics.find_steps(touch, tip_x)
    assert steps.index[2] == k + 4
    assert metrics.find_steps(touch, tip_x, confirm=80).index.size == 0  # stances last 70 samples


def test_find_steps_same_leg_twice_breaks_alternation():
    touch, tip_x, _ = _gait()
    touch[:, 1] = 1.0  # the right leg never lifts: only left steps
    steps = metrics.find_steps(touch, tip_x)
    assert set(steps.leg.tolist()) == {0}
    assert metrics.alternation(steps) == 0.0
    assert math.isnan(metrics.step_symmetry(steps)["length_asymmetry"])


def test_cost_of_transport_and_moment_stats():
    T, st = 100, 0.01
    M = np.zeros((T, 4))
    w = np.zeros((T, 4))
    M[:, 0], w[:, 0] = 10.0, 2.0     # 20 W positive work
    M[:, 2], w[:, 2] = -5.0, 2.0     # 10 W negative work counts as well
    cot = metrics.cost_of_transport(M, w, st, total_mass=11.0, g=9.81, distance=0.5)
    assert cot == pytest.approx(30.0 * T * st / (11.0 * 9.81 * 0.5))
    assert math.isnan(metrics.cost_of_transport(M, w, st, 11.0, 9.81, 0.0))
    M[10:20, 1] = -50.0
    s = metrics.moment_stats(M, max_torque=50.0)
    assert s["peak_moment"] == 50.0
    assert s["saturated_fraction"] == pytest.approx(0.1)
    assert s["rms_moment"] == pytest.approx(np.sqrt(np.mean(M ** 2)))
    with pytest.raises(ValueError, match="same shape"):
        metrics.cost_of_transport(M, w[:5], st, 11.0, 9.81, 1.0)


def test_gait_metrics_of_a_hand_made_walk():
    touch, tip_x, downs = _gait(n_steps=8, period=50)
    T = touch.shape[0]
    x0 = np.linspace(0.0, 0.5 * T * 0.01, T + 1)  # 0.5 m/s
    M = np.ones((T, 4))
    rates = np.ones((T, 4))
    m = metrics.gait_metrics(x0, touch, tip_x, M, rates, 0.01, 11.0, 9.81, 50.0)
    assert m["time"] == pytest.approx(T * 0.01)
    assert m["speed"] == pytest.approx(0.5)
    assert m["steps"] == len(downs)
    assert m["step_length"] == pytest.approx(0.4)
    assert m["step_period"] == pytest.approx(0.5)
    assert m["cadence"] == pytest.approx(120.0)
    assert m["length_asymmetry"] == pytest.approx(0.0)
    assert m["saturated_fraction"] == 0.0
    with pytest.raises(ValueError, match="T \\+ 1"):
        metrics.gait_metrics(x0[:-1], touch, tip_x, M, rates, 0.01, 11.0, 9.81, 50.0)


def test_walk_failures_name_each_bound_a_gait_misses():
    walk = {"length_asymmetry": 0.01, "period_asymmetry": 0.05, "cadence": 120.0, "speed": 1.0,
            "cost_of_transport": 0.4}
    assert metrics.walk_failures(walk, 10, 10) == []
    # the bounds themselves are inside
    edge = {"length_asymmetry": 0.05, "period_asymmetry": 0.05, "cadence": 150.0, "speed": 0.5,
            "cost_of_transport": metrics.WALK_BOUNDS["cost_of_transport"]}
    assert metrics.walk_failures(edge, 3, 3) == [] and metrics.walk_failures({**edge, "cadence": 60.0}, 3, 3) == []
    cases = [({"length_asymmetry": 0.051}, "length asymmetry 0.051 (at most 0.05)"),
             ({"period_asymmetry": 0.2}, "period asymmetry 0.200 (at most 0.05)"),
             ({"cadence": 21.0}, "cadence 21 (60 to 150 steps/min)"),
             ({"cadence": 378.0}, "cadence 378 (60 to 150 steps/min)"),
             ({"speed": 0.49}, "speed 0.490 (at least 0.5 m/s)"),
             ({"cost_of_transport": 1.88}, "cost of transport 1.880 (at most 0.53)")]
    for change, phrase in cases:
        assert metrics.walk_failures({**walk, **change}, 10, 10) == [phrase], change
    # a slide: no steps to measure fails each measure of the steps, and a fall is named
    slide = {**walk, "length_asymmetry": math.nan, "period_asymmetry": math.nan, "cadence": math.nan}
    assert metrics.walk_failures(slide, 9, 10) == [
        "survived 9/10", "length asymmetry - (at most 0.05)", "period asymmetry - (at most 0.05)",
        "cadence - (60 to 150 steps/min)"]
    assert metrics.walk_failures({}, 1, 1)[-1] == "cost of transport - (at most 0.53)"
    # a mean over the measured episodes alone would pass a gait that slides in some of them
    assert metrics.walk_failures(walk, 2, 2, unmeasured=1) == ["1/2 episodes without steps to measure"]


def test_walk_verdict_fails_a_gait_that_slides_in_one_episode():
    walk = {"length_asymmetry": 0.01, "period_asymmetry": 0.02, "cadence": 120.0, "speed": 1.0,
            "cost_of_transport": 0.4, "terminated": False, "time": 10.0}
    slide = {**walk, "length_asymmetry": math.nan, "period_asymmetry": math.nan, "cadence": math.nan}
    mean = {k: float(np.nanmean([walk[k], slide[k]])) for k in metrics.WALK_BOUNDS}
    assert metrics.walk_failures(mean, 2, 2) == []          # the NaN-skipping mean hides the slide
    assert evaluate.walk_verdict({"episodes": [walk, slide], "mean": mean}, 10.0, 0.01) == [
        "1/2 episodes without steps to measure"]
    assert evaluate.walk_verdict({"episodes": [walk, walk], "mean": mean}, 10.0, 0.01) == []
    fell = {**walk, "terminated": True, "time": 4.0}
    assert evaluate.walk_verdict({"episodes": [walk, fell], "mean": mean}, 10.0, 0.01) == ["survived 1/2"]


def test_survivors_count_the_whole_episodes_that_did_not_fall():
    res = {"episodes": [{"terminated": False, "time": 2.0}, {"terminated": True, "time": 2.0},
                        {"terminated": False, "time": 1.5}, {"terminated": False, "time": 1.999999}]}
    assert evaluate.survivors(res, 2.0, 0.01) == 2


def test_load_policy_registry_and_errors():
    env = evaluate.make_env(0.1)
    from baselines import PDController
    assert isinstance(evaluate.load_policy("pd", env), PDController)
    assert isinstance(evaluate.load_policy("baselines.pd:PDController", env), PDController)
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate.load_policy("nope", env)
    with pytest.raises(ValueError, match="no such model file"):
        evaluate.load_policy("missing/model.zip", env)
    if importlib.util.find_spec("baselines.cr") is None:
        with pytest.raises(ValueError, match="not available"):
            evaluate.load_policy("cr", env)


def test_sb3_zip_with_vecnormalize(tmp_path: Path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    env = evaluate.make_env(0.05)
    venv = VecNormalize(DummyVecEnv([lambda: evaluate.make_env(0.05)]))
    model = SAC("MlpPolicy", venv, learning_starts=10, buffer_size=100, seed=0)
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    policy = evaluate.load_policy(str(tmp_path / "model.zip"), env)
    from biped_env.tool.policies import SB3Policy
    assert isinstance(policy, SB3Policy) and policy.obs_normalizer is not None
    res = evaluate.evaluate(policy, env, episodes=1)
    assert res["episodes"][0]["time"] > 0


def test_rollout_and_metrics_of_pd():
    env = evaluate.make_env(1.0, noise=0.0)
    from baselines import PDController
    ro = evaluate.rollout(PDController.from_env(env), env, seed=0)
    T = ro.moments.shape[0]
    assert T == 100 and ro.q.shape == (T + 1, 7) and not ro.terminated
    m = evaluate.rollout_metrics(ro, env.unwrapped.params, env.unwrapped.max_torque)
    assert m["distance"] > 0.3 and m["peak_moment"] <= 50.0
    assert 0.0 <= m["saturated_fraction"] <= 1.0


def test_cli_writes_json(tmp_path: Path, capsys):
    out = tmp_path / "out.json"
    ground = tmp_path / "ground.toml"
    ground.write_text('[groundp]\nground = { builder = "slope", degrees = 1.0 }\n')
    rc = evaluate.main(["--policy", "pd", "--seconds", "0.3", "--episodes", "2", "--seed", "3",
                        "--groundp", str(ground), "--healthy-z-range", "-10", "10",
                        "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "cost_of_transport" in printed and "saturated_fraction" in printed
    d = json.loads(out.read_text())  # strict JSON: NaN written as null
    assert len(d["results"]["pd"]["episodes"]) == 2
    assert d["results"]["pd"]["episodes"][0]["time"] == pytest.approx(0.3)
    assert "--groundp" in d["config"]["command"]


def test_cli_reports_bad_input(capsys):
    assert evaluate.main(["--policy", "nope", "--seconds", "0.1", "--episodes", "1"]) == 2
    assert "unknown policy" in capsys.readouterr().err
