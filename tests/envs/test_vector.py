"""The native vector env against Gymnasium's SyncVectorEnv of single envs.

The oracle is ``gym.make_vec(..., vectorization_mode="sync", backend="compiled")``: single
``FiveLinkBipedEnv`` envs (through ``gym.make``, with its TimeLimit) run one by one by
Gymnasium's own autoreset logic. The native env must give the same observations, rewards,
terminations, truncations and infos, bit for bit, for the same seeds and actions.
"""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import biped_env  # noqa: F401  (registers the env)
from biped_env import ENV_ID
from biped_env.envs.vector import FiveLinkBipedVectorEnv

MAX_STEPS = 25


def _pair(num_envs: int, mode: AutoresetMode = AutoresetMode.NEXT_STEP, num_threads=None,
          **kwargs):
    native = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                          max_episode_steps=MAX_STEPS, autoreset_mode=mode,
                          num_threads=num_threads, **kwargs)
    oracle = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="sync",
                          vector_kwargs={"autoreset_mode": mode}, max_episode_steps=MAX_STEPS,
                          backend="compiled", **kwargs)
    return native, oracle


def _assert_same(a, b, where: str) -> None:
    if isinstance(b, tuple):
        assert isinstance(a, tuple) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{k}]")
    elif isinstance(b, dict):
        assert set(a) == set(b), f"{where}: keys differ by {set(a) ^ set(b)}"
        for key in b:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(b, np.ndarray) and b.dtype == object:
        assert a.shape == b.shape, where
        for x, y in zip(a, b):
            assert (x is None) == (y is None), where
            if y is not None:
                np.testing.assert_array_equal(x, y, err_msg=where)
    else:
        assert np.asarray(a).dtype == np.asarray(b).dtype, f"{where}: dtype"
        np.testing.assert_array_equal(a, b, err_msg=where)


def _run(native, oracle, steps, seed, mask_resets=False):
    """Step both with the same actions; returns the numbers of terminations, truncations."""
    rng = np.random.default_rng(seed)
    n = native.num_envs
    _assert_same(native.reset(seed=seed), oracle.reset(seed=seed), "reset")
    ends = np.zeros(2, dtype=int)
    for k in range(steps):
        # random actions, some outside the box (clipped), that fell the robot soon; env 0
        # gets weak ones and lasts to the time limit
        a = rng.uniform(-1.3, 1.3, (n, 4)).astype(np.float32)
        a[0] *= 0.05
        out_n, out_o = native.step(a), oracle.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated", "info"), out_n, out_o):
            _assert_same(x, y, f"step {k} {name}")
        ends += out_o[2].sum(), out_o[3].sum()
        if mask_resets:
            ended = out_o[2] | out_o[3]
            if ended.any():
                _assert_same(native.reset(options={"reset_mask": ended.copy()}),
                             oracle.reset(options={"reset_mask": ended.copy()}),
                             f"step {k} masked reset")
    return ends


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.slow
def test_each_env_equals_a_single_env(mode):
    native, oracle = _pair(4, mode)
    assert isinstance(native, FiveLinkBipedVectorEnv)
    assert native.metadata["autoreset_mode"] == mode
    terminations, truncations = _run(native, oracle, 200, seed=11,
                                     mask_resets=mode == AutoresetMode.DISABLED)
    assert terminations > 0 and truncations > 0, "the run must end episodes both ways"


@pytest.mark.parametrize("num_threads", [None, 1])
def test_parallel_kernel_equals_single_envs(num_threads):
    native, oracle = _pair(16, num_threads=num_threads)
    assert native.unwrapped._parallel == (num_threads is None)
    terminations, truncations = _run(native, oracle, 60, seed=5)
    assert terminations + truncations > 0


def test_one_env_and_options_match():
    """Kwargs reach every env: here no x0 in the observation, other weights, no termination."""
    kwargs = dict(exclude_current_positions_from_observation=True, ctrl_cost_weight=0.1,
                  terminate_when_unhealthy=False, reset_noise_scale=0.02)
    native, oracle = _pair(1, **kwargs)
    assert native.single_observation_space.shape == (15,)
    assert native.observation_space.shape == (1, 15)
    _run(native, oracle, 60, seed=2)


def test_matches_the_reference_backend():
    """The first steps of each env against a single env on the plain-numpy reference."""
    native = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    singles = [gym.make(ENV_ID, backend="reference") for _ in range(2)]
    obs, _ = native.reset(seed=7)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=7 + i)
        np.testing.assert_array_equal(obs[i], o)
    for _ in range(15):
        a = np.tile(np.array([0.2, -0.2, 0.1, 0.05], np.float32), (2, 1))
        obs, rew, term, trunc, _ = native.step(a)
        for i, env in enumerate(singles):
            o, r, t, _, _ = env.step(a[i])
            np.testing.assert_allclose(obs[i], o, rtol=0, atol=1e-9)
            assert abs(rew[i] - r) < 1e-7 and term[i] == t


def test_initstate_option_and_reset_mask():
    native = FiveLinkBipedVectorEnv(num_envs=3)
    native.reset(seed=0)
    start = {"coordinates": [0.0, 1.3749, -0.0851, -0.1084, 0.2075, 0.2096, 0.2016],
             "speeds": [0.0] * 7, "gcstate": [0.0, 1.0, 0.0, 1.0]}
    before = native.get_state(0)
    obs, info = native.reset(options={"initstate": start,
                                      "reset_mask": np.array([False, True, True])})
    np.testing.assert_array_equal(native.get_state(0)["coordinates"], before["coordinates"])
    for i in (1, 2):
        np.testing.assert_array_equal(obs[i, :7], start["coordinates"])
        np.testing.assert_array_equal(obs[i, 7:14], 0.0)
    assert info["_x_position"].tolist() == [False, True, True]


@pytest.mark.parametrize("bad", [np.zeros((3, 4)), np.zeros((2, 3)), "left"])
def test_bad_actions_raise_and_leave_the_env_usable(bad):
    native = FiveLinkBipedVectorEnv(num_envs=2)
    native.reset(seed=0)
    state = native.get_state(1)
    with pytest.raises(ValueError, match="actions"):
        native.step(bad)
    nan = np.zeros((2, 4))
    nan[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"env\(s\) \[1\]"):
        native.step(nan)
    np.testing.assert_array_equal(native.get_state(1)["coordinates"], state["coordinates"])
    native.step(np.zeros((2, 4)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(num_envs=0), "num_envs"),
    (dict(backend="reference"), "compiled"),
    (dict(autoreset_mode="later"), "autoreset_mode"),
    (dict(max_episode_steps=0), "max_episode_steps"),
    (dict(render_mode="human"), "render_mode"),
    (dict(num_threads=0), "num_threads"),
    (dict(max_torque=-1.0), "max_torque"),
    (dict(knees={"min": 1.0, "max": 0.5}), "knees"),
])
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FiveLinkBipedVectorEnv(**kwargs)


def test_bad_reset_options_raise():
    native = FiveLinkBipedVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="groundp"):
        native.reset(options={"groundp": {"mus": 0.5}})
    with pytest.raises(ValueError, match="reset_mask"):
        native.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="seed"):
        native.reset(seed=[1, 2, 3])


def test_disabled_autoreset_refuses_to_step_an_ended_env():
    native = FiveLinkBipedVectorEnv(num_envs=2, max_episode_steps=2,
                                    autoreset_mode=AutoresetMode.DISABLED)
    native.reset(seed=0)
    native.step(np.zeros((2, 4)))
    _, _, _, truncated, _ = native.step(np.zeros((2, 4)))
    assert truncated.all()
    with pytest.raises(ValueError, match="reset"):
        native.step(np.zeros((2, 4)))
    native.reset(options={"reset_mask": np.array([True, True])})
    native.step(np.zeros((2, 4)))


def test_render_rgb_array():
    pytest.importorskip("PIL")
    native = FiveLinkBipedVectorEnv(num_envs=2, render_mode="rgb_array", width=64, height=48)
    native.reset(seed=0)
    frames = native.render()
    assert len(frames) == 2 and frames[0].shape == (48, 64, 3) and frames[0].dtype == np.uint8
    native.close()


@pytest.mark.slow
def test_bench_smoke(tmp_path):
    """The benchmark runs end to end with tiny sizes and writes its figures."""
    out = tmp_path / "bench.json"
    done = subprocess.run([sys.executable, "-m", "biped_env.tool.bench", "--steps", "30",
                           "--vector-env-steps", "40", "--sizes", "1,8", "--repeats", "1",
                           "--no-startup", "--no-accuracy", "--no-walker", "--work-steps", "20",
                           "--json", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    res = json.loads(out.read_text())
    assert res["single_env_steps_per_s"]["gym_make"]["wall"] > 0
    assert set(res["vector_env_steps_per_s"]) == {"1", "8"}
    assert "vector env, N = 8" in done.stdout
    work = res["solves_per_step"]
    assert set(work) == {"uniform", "bang_bang", "pd"}
    for d in work.values():   # five substeps of 2 ms a step, one kept piece each at least
        assert d["kept"] >= 5 and d["solves"] == pytest.approx(d["kept"] + d["splits"] + d["rejects"])
    assert "solves per step, bang-bang" in done.stdout


