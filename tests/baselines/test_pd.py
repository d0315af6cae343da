"""The PD walking controller: phase detection, leg switching, the D-term zeroing, the moment
conversion, the SB3 interface and a short walk."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import biped_env  # noqa: F401  (registers the env)
from baselines import PDController
from baselines import pd as pdmod
from baselines._switch import switch_legs_moments, switch_legs_state
from biped_env import dynamics
from biped_env.physics.params import make_params

PARAMS = make_params()
ROBOT = PARAMS.robot
# the report's initial state: double support, left tip behind (x = -0.093), right ahead (0.224)
Q0 = PARAMS.initstate.coordinates.copy()
QD0 = PARAMS.initstate.speeds.copy()
# fixed cycle constants, so these tests do not depend on the tuned values
CYCLE = {"dsp_lean": 0.05, "dsp_ddbeta": -0.01, "dsp_dgamma_rear": 0.02, "ssp_ddbeta": -0.01,
         "ssp_dgamma_stance": -0.005, "ssp_dgamma_swing_bend": 0.03,
         "ssp_dgamma_swing_straighten": -0.03, "swing_straighten_dbeta": 0.0,
         "dbeta_min": -0.3, "step_length": 0.3, "step_length_gain": 0.5,
         "dbeta_min_correction": 0.1, "gamma_swing_max": 0.8, "gamma_swing_min": 0.2,
         "gamma_stance_min": 0.03}


def state(q=Q0, qd=QD0, sL=1.0, sR=1.0) -> np.ndarray:
    return np.concatenate([q, qd, [sL, sR]])


def ctrl(**cycle) -> PDController:
    return PDController({"cycle": {**CYCLE, **cycle}})


def test_defaults_are_pdparams_m():
    p = pdmod.load_pdparams()
    assert p.st == 0.01
    np.testing.assert_array_equal(p.ref[1:], [0.3261, 0.0314, 0.2199])
    np.testing.assert_array_equal(p.P, [[60, 70, 70, 2.5], [40, 30, 10, 2.55],
                                        [40, 10, 30, 2.55], [40, 40, 40, 2.5]])
    np.testing.assert_array_equal(p.D, [[1, 6, 6, 0.25], [0.5, 2, 0.1, 0.05],
                                        [0.5, 0.1, 2, 0.05], [2, 2, 2, 0.4]])


@pytest.mark.parametrize("bad, match", [
    ({"P": [[1, 2], [3, 4]]}, "P must have shape"),
    ({"D": [[-1.0] * 4] * 4}, ">= 0"),
    ({"st": 0.0}, "st must be positive"),
    ({"cycle": {"dsp_leann": 0.1}}, "unknown cycle constant"),
    ({"cycle": {"gamma_swing_min": 0.9, "gamma_swing_max": 0.5}}, "must not exceed"),
    ({"cycle": {"dsp_lean": float("nan")}}, "finite"),
    ({"gains": 1}, "unknown entries"),
])
def test_bad_parameters_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        PDController(bad)


def test_parameter_file(tmp_path: Path):
    f = tmp_path / "mine.toml"
    f.write_text("[cycle]\ndsp_lean = 0.123\n")
    c = PDController(f)
    assert c.params.cycle.dsp_lean == 0.123
    np.testing.assert_array_equal(c.params.P, pdmod.load_pdparams().P)


def test_switch_functions():
    s = np.arange(16.0)
    w = switch_legs_state(s)
    np.testing.assert_array_equal(w[[3, 4, 5, 6, 10, 11, 12, 13, 14, 15]],
                                  [4, 3, 6, 5, 11, 10, 13, 12, 15, 14])
    np.testing.assert_array_equal(w[[0, 1, 2, 7, 8, 9]], [0, 1, 2, 7, 8, 9])
    np.testing.assert_array_equal(switch_legs_state(w), s)
    np.testing.assert_array_equal(switch_legs_moments(np.array([1.0, 2, 3, 4])), [2, 1, 4, 3])
    batch = np.stack([s, s + 1])
    np.testing.assert_array_equal(switch_legs_state(batch)[1], w + 1)
    with pytest.raises(ValueError, match="16 values"):
        switch_legs_state(np.zeros(15))
    with pytest.raises(ValueError, match="4 values"):
        switch_legs_moments(np.zeros(3))


@pytest.mark.parametrize("sL, sR, phase", [(1, 1, 0), (1, 0, 1), (0, 1, 2), (0, 0, 3)])
def test_phase_from_sensors(sL, sR, phase):
    assert pdmod.phase_of(sL, sR) == phase


def test_tip_positions_match_the_model():
    q = Q0 + np.array([0.3, 0, 0.05, 0.1, -0.2, 0.4, 0.1])
    tips = dynamics.tip_positions(q, ROBOT)
    xl, xr = pdmod._tips_rel(q, ROBOT.l[1], ROBOT.l[2], ROBOT.r[0])
    assert xl + q[0] == pytest.approx(tips[0], abs=1e-12)
    assert xr + q[0] == pytest.approx(tips[2], abs=1e-12)


def test_first_double_support_waits_and_does_not_switch():
    # at the report's start the front tip is 0.224 m ahead of x0 > dsp_lean: references hold
    c = ctrl()
    m = pdmod.initial_memory(c.params)
    for _ in range(5):
        _, m = c.step(state(), m)
    assert m[pdmod.M_LEFT_SWINGS] == 1.0 and m[pdmod.M_STEPS] == 0
    np.testing.assert_allclose(c.references(m), [c.params.ref[0], *c.params.ref[1:]])


def test_double_support_changes_once_torso_passes_front_tip():
    c = ctrl(dsp_lean=0.25)  # the front tip at 0.224 m is "passed"
    m = pdmod.initial_memory(c.params)
    _, m = c.step(state(), m)
    ref = c.references(m)
    assert ref[1] == pytest.approx(c.params.ref[1] + CYCLE["dsp_ddbeta"])
    assert ref[2] == pytest.approx(c.params.ref[2] + CYCLE["dsp_dgamma_rear"])
    assert ref[3] == pytest.approx(c.params.ref[3])  # the front knee is left alone


def _touchdown_state():
    # the mirrored initial state: the left tip ahead (0.224 m), the right one behind
    return switch_legs_state(state())


def test_leg_switch_after_two_samples_of_touchdown():
    c = ctrl()
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0  # the left leg has swung
    a0 = c.params.ref[0]
    m[pdmod.M_REF] = [a0, -0.31, 0.25, 0.05]  # end-of-swing references (left swings)
    before = c.references(m)
    s = _touchdown_state()
    _, m1 = c.step(s, m)
    assert m1[pdmod.M_LEFT_SWINGS] == 1.0, "one sample of contact must not switch"
    _, m2 = c.step(s, m1)
    assert m2[pdmod.M_LEFT_SWINGS] == 0.0 and m2[pdmod.M_STEPS] == 1
    assert m2[pdmod.M_LIFTED] == 0.0 and m2[pdmod.M_LATCH] == 0.0
    # stored references switched with the legs, so in the real frame they are unchanged
    np.testing.assert_allclose(m2[pdmod.M_REF], [a0, 0.31, 0.05, 0.25])
    np.testing.assert_allclose(c.references(m2), before)
    tips = dynamics.tip_positions(s[:7], ROBOT)
    assert m2[pdmod.M_STEP_ERROR] == pytest.approx((tips[0] - tips[2]) - CYCLE["step_length"])


def test_no_switch_on_a_touch_behind_the_stance_tip_or_a_single_sample():
    c = ctrl()
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0
    for _ in range(4):  # the left tip touches behind the right one: a scuff, not a step
        _, m = c.step(state(), m)
    assert m[pdmod.M_LEFT_SWINGS] == 1.0
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0
    s, air = _touchdown_state(), _touchdown_state()
    air[14] = 0.0
    for obs in (s, air, s, air):  # touches that never last two samples
        _, m = c.step(obs, m)
    assert m[pdmod.M_LEFT_SWINGS] == 1.0


def test_single_support_updates_and_saturations():
    c = ctrl(step_length_gain=0.5, dbeta_min_correction=0.1)
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0
    m[pdmod.M_STEP_ERROR] = 0.04  # the last step was 4 cm too long
    m[pdmod.M_REF] = [0.02, -0.2, 0.5, 0.04]
    s = state(sL=0.0, sR=1.0)  # only the stance (right) tip down; measured dbeta = 0.316
    _, m = c.step(s, m)
    ref = c.references(m)
    assert ref[1] == pytest.approx(-0.21)
    assert ref[2] == pytest.approx(0.53)  # the swing knee bends
    assert ref[3] == pytest.approx(0.035)  # the stance knee straightens
    for _ in range(30):
        _, m = c.step(s, m)
    ref = c.references(m)
    assert ref[1] == pytest.approx(CYCLE["dbeta_min"] + 0.5 * 0.04)  # the step-length feedback
    assert ref[2] == pytest.approx(CYCLE["gamma_swing_max"])
    assert ref[3] == pytest.approx(CYCLE["gamma_stance_min"])
    # once the leg has swung past swing_straighten_dbeta the knee straightens, latched
    swung = s.copy()
    swung[3], swung[4] = 0.3, -0.1  # dbeta = -0.4
    _, m = c.step(swung, m)
    assert m[pdmod.M_LATCH] == 1.0
    assert c.references(m)[2] == pytest.approx(CYCLE["gamma_swing_max"] - 0.03)
    _, m = c.step(s, m)  # dbeta back above the threshold: still straightening
    assert c.references(m)[2] == pytest.approx(CYCLE["gamma_swing_max"] - 0.06)
    for _ in range(40):
        _, m = c.step(s, m)
    assert c.references(m)[2] == pytest.approx(CYCLE["gamma_swing_min"])


def _errors(c: PDController, m: np.ndarray, s: np.ndarray) -> np.ndarray:
    a, db, gl, gr = c.references(m)
    return np.array([db - (s[4] - s[3]), gl - s[5], gr - s[6], a - s[2]])


def test_d_term_zeroed_for_one_sample_when_d_changes():
    c = ctrl()
    P, D, st = c.params.P, c.params.D, c.params.st
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0  # references hold in flight and in an unconfirmed touchdown
    s1 = state(sL=0.0, sR=0.0)
    s2 = s1.copy()
    s2[[2, 3, 4, 5, 6]] += [0.01, -0.02, 0.03, 0.05, -0.04]
    s3 = s2.copy()
    s3[[2, 5]] += [0.02, 0.01]
    s3[14:16] = [1.0, 1.0]  # both touch: phase 0, D changes on every loop

    M1, m1 = c.step(s1, m)  # first sample: no previous error, no D term
    e1 = _errors(c, m1, s1)
    np.testing.assert_allclose(M1, c.to_moments(P[:, 3] * e1, 3), atol=1e-12)

    M2, m2 = c.step(s2, m1)  # same phase: full PD
    e2 = _errors(c, m2, s2)
    np.testing.assert_allclose(M2, c.to_moments(P[:, 3] * e2 + D[:, 3] * (e2 - e1) / st, 3),
                               atol=1e-12)

    M3, m3 = c.step(s3, m2)  # D changed: P term only, for this one sample
    e3 = _errors(c, m3, s3)
    np.testing.assert_allclose(M3, c.to_moments(P[:, 0] * e3, 0), atol=1e-12)
    assert not np.allclose(M3, c.to_moments(P[:, 0] * e3 + D[:, 0] * (e3 - e2) / st, 0))

    M4, m4 = c.step(s3, m3)  # D unchanged again: the D term is back
    e4 = _errors(c, m4, s3)
    np.testing.assert_allclose(M4, c.to_moments(P[:, 0] * e4 + D[:, 0] * (e4 - e3) / st, 0),
                               atol=1e-12)


def test_d_term_kept_where_only_some_gains_change():
    # only left down -> only right down: the dbeta and torso D gains (6 and 2) stay,
    # the knees' swap (2 <-> 0.1)
    c = ctrl()
    m = pdmod.initial_memory(c.params)
    m[pdmod.M_LIFTED] = 1.0
    sa, sb = state(sL=1.0, sR=0.0), state(sL=0.0, sR=1.0)
    sb[[3, 5]] += [0.02, 0.03]
    _, m1 = c.step(sa, m)
    e1 = _errors(c, m1, sa)
    M2, m2 = c.step(sb, m1)
    e2 = _errors(c, m2, sb)
    P, D, st = c.params.P[:, 2], c.params.D[:, 2], c.params.st
    keep = np.array([1.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(M2, c.to_moments(P * e2 + keep * D * (e2 - e1) / st, 2), atol=1e-12)


@pytest.mark.parametrize("phase, u, expected", [
    (0, [1, 0, 0, 0], [-1, 1, 0, 0]),   # dbeta: + right hip, - left hip
    (1, [0, 2, 3, 0], [0, 0, 2, 3]),    # knees straight through
    (0, [0, 0, 0, 4], [2, 2, 0, 0]),    # torso split in double support
    (1, [0, 0, 0, 4], [4, 0, 0, 0]),    # torso to the stance (left) hip
    (2, [0, 0, 0, 4], [0, 4, 0, 0]),    # torso to the stance (right) hip
    (3, [0, 0, 0, 4], [2, 2, 0, 0]),    # no stance leg: split
    (2, [1, 0, 0, 3], [-1, 4, 0, 0]),
])
def test_moment_conversion(phase, u, expected):
    np.testing.assert_allclose(PDController.to_moments(np.array(u, float), phase), expected)


def test_moments_clipped_to_max_torque():
    np.testing.assert_allclose(PDController.to_moments(np.array([80.0, -90, 10, 0]), 0, 50.0),
                               [-50, 50, -50, 10])
    c = PDController(max_torque=5.0)
    s = state()
    s[5] += 1.0  # a large knee error
    M = c.moments(s)
    assert np.max(np.abs(M)) <= 5.0 and np.isclose(np.max(np.abs(M)), 5.0)


def _walk_trajectory(seconds: float) -> np.ndarray:
    env = gym.make("biped_env/FiveLinkBiped-v0", reset_noise_scale=0.0,
                   max_episode_steps=int(seconds * 100))
    c = PDController.from_env(env)
    obs, _ = env.reset(seed=0)
    out = [obs]
    for _ in range(int(seconds * 100)):
        obs, _, term, trunc, _ = env.step(c.moments(obs) / c.max_torque)
        out.append(obs)
        if term or trunc:
            break
    env.close()
    return np.array(out)


@pytest.fixture(scope="module")
def walk():
    return _walk_trajectory(4.0)


def test_mirror_symmetry(walk):
    # the mirrored run (right leg behind at the start, so the right leg swings first) gives
    # mirrored moments at every sample, through phases and leg switches
    c = PDController()
    m = pdmod.initial_memory(c.params)
    mm = m.copy()
    mm[pdmod.M_LEFT_SWINGS] = 0.0
    switches = 0
    for obs in walk:
        M, m = c.step(obs, m)
        Mm, mm = c.step(switch_legs_state(obs), mm)
        np.testing.assert_allclose(Mm, switch_legs_moments(M), atol=1e-9)
        switches = m[pdmod.M_STEPS]
    assert switches >= 2


def test_short_walk(walk):
    # from the report's initial state: walks forward, stepping left and right in turn
    assert walk.shape[0] == 401, "fell within 4 s"
    from baselines.metrics import alternation, find_steps
    tips = np.array([dynamics.tip_positions(o[:7], ROBOT)[[0, 2]] for o in walk])
    steps = find_steps(walk[:, 14:16], tips)
    assert steps.index.size >= 4
    assert alternation(steps) == 1.0
    assert walk[-1, 0] > 1.0  # metres in 4 s


def test_direct_api_matches_predict(walk):
    c = PDController()
    c.reset()
    state_ = None
    for i, obs in enumerate(walk[:60]):
        M = c.moments(obs)
        a, state_ = c.predict(obs, state_, episode_start=np.array([i == 0]))
        np.testing.assert_allclose(a, (M / c.max_torque).astype(np.float32))
        assert a.shape == (4,) and a.dtype == np.float32


def test_predict_batched_memory_and_episode_start(walk):
    c = PDController()
    obs = np.stack([walk[:50], walk[10:60]], axis=1)  # two envs, different histories
    st_b = None
    st_0 = st_1 = None
    for k in range(50):
        a, st_b = c.predict(obs[k], st_b, episode_start=np.array([k == 0, k == 0]))
        a0, st_0 = c.predict(obs[k, 0], st_0)
        a1, st_1 = c.predict(obs[k, 1], st_1)
        np.testing.assert_allclose(a[0], a0)
        np.testing.assert_allclose(a[1], a1)
    assert st_b.shape == (2, pdmod.MEMORY_SIZE)
    # episode_start resets only that env's memory
    _, st_r = c.predict(obs[0], st_b, episode_start=np.array([False, True]))
    fresh, _ = c.predict(obs[0, 1], None)
    a_r, _ = c.predict(obs[0], st_b, episode_start=np.array([False, True]))
    np.testing.assert_allclose(a_r[1], fresh)
    assert not np.allclose(st_r[0], pdmod.initial_memory(c.params), equal_nan=True)


def test_predict_rejects_bad_shapes():
    c = PDController()
    with pytest.raises(ValueError, match="observation"):
        c.predict(np.zeros(7))
    with pytest.raises(ValueError, match="state must be"):
        c.predict(np.zeros((2, 16)), state=np.zeros((3, pdmod.MEMORY_SIZE)))
    with pytest.raises(ValueError, match="episode_start"):
        c.predict(np.zeros((2, 16)), episode_start=np.array([True, False, True]))


def test_observation_without_x0():
    c = PDController()
    s = state()
    s[0] = 3.7  # x0 does not matter
    np.testing.assert_allclose(c.step(s[1:], pdmod.initial_memory(c.params))[0],
                               c.step(s, pdmod.initial_memory(c.params))[0])


def test_evaluate_policy_runs():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    env = gym.make("biped_env/FiveLinkBiped-v0", max_episode_steps=60)
    c = PDController.from_env(env)
    mean, std = evaluate_policy(c, env, n_eval_episodes=2, warn=False)
    assert math.isfinite(mean) and mean > 0
    venv = make_vec_env("biped_env/FiveLinkBiped-v0", n_envs=2,
                        env_kwargs={"max_episode_steps": 60})
    rewards, lengths = evaluate_policy(c, venv, n_eval_episodes=4, return_episode_rewards=True,
                                       warn=False)
    assert len(rewards) == 4 and all(n == 60 for n in lengths)


def test_from_env_checks_sample_time():
    env = gym.make("biped_env/FiveLinkBiped-v0", st=0.02, sim_dt=0.001)
    with pytest.raises(ValueError, match="sample time"):
        PDController.from_env(env)


@pytest.mark.slow
def test_tune_pd_smoke_and_write_round_trip(tmp_path: Path):
    import json
    import subprocess
    import sys
    from baselines import tune_pd
    rec = tmp_path / "rec.json"
    out = subprocess.run([sys.executable, "-m", "baselines.tune_pd", "--evals", "3", "--refine", "0",
                          "--explore-seconds", "0.3", "--workers", "1", "--explore-scenarios", "flat",
                          "--backend", "reference", "--record", str(rec)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = json.loads(rec.read_text())
    assert r["evaluations"] == 3 and len(r["history"]) == 3 and set(r["best"]) == set(tune_pd.NAMES)
    # the writer keeps the file's layout and sets exactly the searched values
    f = tmp_path / "pdparams.toml"
    f.write_text(pdmod.DEFAULTS_FILE.read_text())
    point = {n: 0.5 * (lo + hi) for n, (lo, hi) in tune_pd.SPACE.items()}
    tune_pd.write_params(point, f)
    p = pdmod.load_pdparams(f)
    with pytest.raises(ValueError, match="no \\[presets.ice\\]"):
        tune_pd.write_params(point, f, preset="ice")
    assert p.ref[0] == pytest.approx(point["torso"], rel=1e-5)
    for n, v in point.items():
        if n != "torso":
            assert getattr(p.cycle, n) == pytest.approx(v, rel=1e-5, abs=1e-9)
    np.testing.assert_array_equal(p.P, pdmod.load_pdparams().P)
    assert f.read_text().count("#") == pdmod.DEFAULTS_FILE.read_text().count("#")


def test_search_space_holds_the_shipped_constants():
    from baselines import tune_pd
    x = tune_pd.from_params()
    assert np.all(x >= tune_pd.LOW) and np.all(x <= tune_pd.HIGH)


@pytest.mark.slow
def test_search_rollout_matches_the_env():
    # tune_pd.run steps the simulator directly; it must give the env's trajectory exactly
    from baselines import tune_pd
    sc = tune_pd.SCENARIOS[3]  # uphill, from the report's initial state
    m = tune_pd.run({}, sc, 2.0, "reference")
    env = gym.make("biped_env/FiveLinkBiped-v0", max_episode_steps=200, **sc.env_kwargs)
    c = PDController.from_env(env)
    obs, _ = env.reset(seed=sc.seed)
    x_start, n = obs[0], 0
    while True:
        obs, _, term, trunc, _ = env.step(c.moments(obs) / c.max_torque)
        n += 1
        if term or trunc:
            break
    assert m["time"] == pytest.approx(n * 0.01) and m["fell"] == term
    assert m["distance"] == pytest.approx(obs[0] - x_start, rel=1e-9, abs=1e-12)


def _nyquist_fraction(M: np.ndarray) -> np.ndarray:
    """Per joint, the fraction of samples where the moment's change flips sign: about 1 for an
    oscillation at the sample rate (a discrete D term too large for the 10 ms hold)."""
    d = np.diff(M, axis=0)
    return np.mean(np.sign(d[1:]) * np.sign(d[:-1]) < 0, axis=0)


def test_loops_do_not_ring_under_the_hold(walk):
    c = PDController()
    M = np.array([c.moments(o) for o in walk[:-1]])
    assert np.all(_nyquist_fraction(M) < 0.35), _nyquist_fraction(M)


def test_presets():
    assert "teach" in pdmod.presets()
    p, d = pdmod.load_pdparams(preset="teach"), pdmod.load_pdparams()
    assert p.cycle != d.cycle
    np.testing.assert_array_equal(p.P, d.P)
    np.testing.assert_array_equal(p.ref[1:], d.ref[1:])
    c = PDController({"cycle": {"dsp_lean": 0.01}}, preset="teach")
    assert c.params.cycle.dsp_lean == 0.01
    assert c.params.cycle.dbeta_min == p.cycle.dbeta_min
    with pytest.raises(ValueError, match="unknown PD preset"):
        PDController(preset="ice")
    from baselines import evaluate
    env = evaluate.make_env(0.1)
    assert evaluate.load_policy("pd-teach", env).params.cycle == p.cycle
    with pytest.raises(ValueError, match="unknown PD preset"):
        evaluate.load_policy("pd-ice", env)


@pytest.mark.parametrize("preset", [None, "teach"])
def test_preset_short_walk(preset):
    env = gym.make("biped_env/FiveLinkBiped-v0", reset_noise_scale=0.0, max_episode_steps=300)
    c = PDController.from_env(env, preset=preset)
    obs, _ = env.reset(seed=0)
    for _ in range(300):
        obs, _, term, trunc, _ = env.step(c.moments(obs) / c.max_torque)
        assert not term, "fell within 3 s"
    assert obs[0] > 1.0
