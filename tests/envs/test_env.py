"""The Gymnasium shell: spaces, reward, termination, reset, state, determinism, errors."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import biped_env
from biped_env import grounds
from biped_env.envs.env import FiveLinkBipedEnv

ENV_ID = biped_env.ENV_ID
ALLOWED = ("minimum value is -infinity", "maximum value is infinity")


def _rollout(env, actions):
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, term, trunc, info["x_velocity"]))
        if term or trunc:
            break
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]


def _actions(n, seed=1):
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (n, 4)).astype(np.float32)


def test_registered_and_spaces():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 1000
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float64
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float32
    assert env.unwrapped.max_torque == 50.0
    assert env.unwrapped.st == 0.01
    assert env.metadata["render_fps"] == 100
    np.testing.assert_array_equal(env.unwrapped.robot.l, [0.8, 0.5, 0.5])
    obs, info = env.reset(seed=0)
    assert obs.shape == (16,) and env.observation_space.contains(obs)
    assert obs[14] == 1.0 and obs[15] == 1.0  # the report's initial state is a double support


def test_exclude_positions():
    env = gym.make(ENV_ID, exclude_current_positions_from_observation=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (15,)
    full = gym.make(ENV_ID)
    obs16, _ = full.reset(seed=0)
    np.testing.assert_array_equal(obs, obs16[1:])


def checker_warnings(env, checker: str) -> list[str]:
    """The warnings of Gymnasium's or SB3's env checker on ``env``, less the ALLOWED ones."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if checker == "gymnasium":
            from gymnasium.utils.env_checker import check_env
            check_env(env, skip_render_check=True)
        else:
            from stable_baselines3.common.env_checker import check_env
            check_env(env)
    return [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED)]


@pytest.mark.parametrize("checker", ["gymnasium", "sb3"])
def test_env_checkers(checker):
    assert checker_warnings(gym.make(ENV_ID).unwrapped, checker) == []


def test_reward_is_sum_of_terms():
    env = gym.make(ENV_ID)
    env.reset(seed=3)
    for a in _actions(30):
        _, r, term, _, info = env.step(a)
        assert r == info["reward_forward"] + info["reward_ctrl"] + info["reward_survive"]
        assert info["reward_survive"] == (0.0 if term else 1.0)
        if term:
            break


def test_reward_terms_follow_weights():
    env = gym.make(ENV_ID, forward_reward_weight=2.0, ctrl_cost_weight=0.5, healthy_reward=3.0)
    env.reset(seed=0)
    a = np.array([0.1, -0.2, 0.3, 0.0], dtype=np.float32)
    _, r, _, _, info = env.step(a)
    assert info["reward_forward"] == pytest.approx(2.0 * info["x_velocity"])
    assert info["reward_ctrl"] == pytest.approx(-0.5 * float(np.sum(a.astype(np.float64) ** 2)))
    assert info["reward_survive"] == 3.0


def test_info_fields():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(4, np.float32))
    for key in ("x_position", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive",
                "tip_forces", "s_L", "s_R", "gcstate", "action_clipped", "diverged"):
        assert key in info
    assert info["tip_forces"].shape == (4,) and info["gcstate"].shape == (4,)
    assert info["tip_forces"][1] > 0  # the left tip carries weight at the start


def test_same_seed_bit_identical():
    acts = _actions(60)
    a = gym.make(ENV_ID)
    b = gym.make(ENV_ID)
    a.reset(seed=42)
    b.reset(seed=42)
    _same(_rollout(a, acts), _rollout(b, acts))
    c = gym.make(ENV_ID)
    obs_c, _ = c.reset(seed=43)
    obs_a, _ = a.reset(seed=42)
    assert not np.array_equal(obs_a, obs_c)


def test_reset_noise_from_np_random():
    env = gym.make(ENV_ID, reset_noise_scale=0.0)
    obs, _ = env.reset(seed=1)
    init = env.unwrapped.params.initstate
    np.testing.assert_array_equal(obs[:7], init.coordinates)
    np.testing.assert_array_equal(obs[7:14], init.speeds)
    env = gym.make(ENV_ID, reset_noise_scale=0.01)
    obs, _ = env.reset(seed=1)
    d = np.concatenate([obs[:7] - init.coordinates, obs[7:14] - init.speeds])
    assert np.all(np.abs(d) <= 0.01) and np.any(d != 0)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_pickle_and_deepcopy_continue_identically(how):
    env = gym.make(ENV_ID)
    env.reset(seed=5)
    acts = _actions(40, seed=2)
    _rollout(env, acts[:10])
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    _same(_rollout(env, acts[10:]), _rollout(twin, acts[10:]))


def test_get_set_state_resumes_exactly():
    env = gym.make(ENV_ID)
    env.reset(seed=7)
    acts = _actions(30, seed=3)
    _rollout(env, acts[:10])
    saved = env.unwrapped.get_state()
    assert set(saved) == {"coordinates", "speeds", "gcstate", "t"}
    assert saved["t"] == pytest.approx(0.1)
    first = _rollout(env, acts[10:])
    other = gym.make(ENV_ID)
    other.reset(seed=99)
    other.unwrapped.set_state(saved)
    _same(first, _rollout(other, acts[10:]))


def test_set_state_rejects_bad_state():
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    good = env.get_state()
    with pytest.raises(ValueError, match="coordinates"):
        env.set_state({**good, "coordinates": np.zeros(6)})
    with pytest.raises(ValueError, match="speeds"):
        env.set_state({**good, "speeds": np.full(7, np.nan)})
    with pytest.raises(ValueError, match="missing"):
        env.set_state({"coordinates": good["coordinates"]})


def test_reset_options_initstate_and_groundp():
    env = gym.make(ENV_ID)
    q = [0.0, 1.5, 0.0, -0.2, 0.2, 0.0, 0.0]
    obs, info = env.reset(seed=0, options={"initstate": {"coordinates": q, "speeds": [0.0] * 7}})
    np.testing.assert_array_equal(obs[:7], q)
    assert obs[14] == 0 and obs[15] == 0  # tips above the ground
    ground = grounds.flat(height=0.6)
    obs, _ = env.reset(seed=0, options={"initstate": {"coordinates": q}, "groundp": {"ground": ground}})
    assert obs[14] == 1 and obs[15] == 1  # now below the raised ground
    obs, _ = env.reset(seed=0)  # options hold for one episode only
    assert env.unwrapped.params.groundp.ground[1, 0] == 0.0
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"robot": {}})


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, 0, np.inf, 0], [0, 0, 0], np.zeros((2, 4)), "abc"])
def test_bad_action_raises_and_env_stays_usable(bad):
    env = gym.make(ENV_ID).unwrapped
    twin = gym.make(ENV_ID).unwrapped
    env.reset(seed=11)
    twin.reset(seed=11)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    acts = _actions(5)
    _same(_rollout(env, acts), _rollout(twin, acts))


def test_out_of_box_actions_are_clipped_and_flagged():
    env = gym.make(ENV_ID).unwrapped
    twin = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    twin.reset(seed=0)
    _, _, _, _, info = env.step(np.array([2.0, -3.0, 0.5, 0.0]))
    assert info["action_clipped"]
    _, _, _, _, info2 = twin.step(np.array([1.0, -1.0, 0.5, 0.0]))
    assert not info2["action_clipped"]
    np.testing.assert_array_equal(env.get_state()["coordinates"], twin.get_state()["coordinates"])
    assert info["reward_ctrl"] == info2["reward_ctrl"]


def test_falls_terminate():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    for _ in range(500):
        _, r, term, _, info = env.step(np.zeros(4, np.float32))
        if term:
            break
    assert term and info["reward_survive"] == 0.0
    env = gym.make(ENV_ID, terminate_when_unhealthy=False, max_episode_steps=150)
    env.reset(seed=0)
    ends = [env.step(np.zeros(4, np.float32))[2:4] for _ in range(150)]
    assert not any(t for t, _ in ends) and ends[-1][1]


def test_hip_below_ground_is_unhealthy():
    env = FiveLinkBipedEnv(healthy_z_range=(-10.0, 10.0))
    env.reset(seed=0)
    state = env.get_state()
    env.set_state(state)
    assert env.is_healthy
    q = np.array(state["coordinates"])
    q[1] = 0.3  # torso low: the hip (0.4 m below the torso's centre) is under the ground
    env.set_state({**state, "coordinates": q})
    assert not env.is_healthy


def test_divergence_ends_with_finite_observation(monkeypatch):
    """A step whose result is not finite (the reference simulator made to return NaN) ends
    the episode with the last finite observation."""
    env = gym.make(ENV_ID, terminate_when_unhealthy=False, backend="reference").unwrapped
    obs0, _ = env.reset(seed=0)
    real_step = env._sim.step

    def blow_up(state, moments, counts=None):
        s = real_step(state, moments, counts)
        return type(s)(s.coordinates * np.nan, s.speeds, s.gcstate, s.t)

    monkeypatch.setattr(env._sim, "step", blow_up)
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and info["diverged"] and np.all(np.isfinite(obs)) and np.isfinite(r)
    np.testing.assert_array_equal(obs, obs0)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
@pytest.mark.slow
def test_divergence_past_the_bounds(backend):
    """Speeds past the divergence bound: the step is called diverged on both backends, the
    state and time stay as they were, and the observation is finite."""
    env = gym.make(ENV_ID, terminate_when_unhealthy=False, backend=backend).unwrapped
    env.reset(seed=0)
    state = env.get_state()
    env.set_state({**state, "speeds": np.full(7, 2e4), "t": 1.5})
    before = env.get_state()
    obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and info["diverged"] and np.all(np.isfinite(obs)) and np.isfinite(r)
    assert info["x_velocity"] == 0.0 and info["reward_survive"] == 0.0
    after = env.get_state()
    assert after["t"] == 1.5
    for k in ("coordinates", "speeds", "gcstate"):
        np.testing.assert_array_equal(after[k], before[k])


@pytest.mark.slow
def test_compiled_step_equals_reference_step():
    """The compiled env step (one kernel call) against the plain-Python step on the
    reference simulator, from the same state at every step of a falling run with actions
    partly outside the box: observation, reward terms, flags and info."""
    rng = np.random.default_rng(4)
    fast = FiveLinkBipedEnv(backend="compiled")
    slow = FiveLinkBipedEnv(backend="reference")
    fast.reset(seed=3)
    kinds = set()
    for _ in range(120):
        slow.set_state(fast.get_state())
        action = rng.uniform(-1.3, 1.3, 4).astype(np.float32)
        of, rf, tf, _, inf_ = fast.step(action)
        os_, rs, ts, _, ins = slow.step(action)
        np.testing.assert_allclose(of, os_, rtol=0, atol=1e-9)
        assert abs(rf - rs) < 1e-7 and tf == ts
        assert set(inf_) == set(ins)
        for key in inf_:
            if isinstance(inf_[key], (bool, np.bool_)):
                assert inf_[key] == ins[key], key
            else:
                np.testing.assert_allclose(inf_[key], ins[key], rtol=1e-9, atol=1e-7, err_msg=key)
        kinds.add((tf, bool(inf_["action_clipped"])))
        if tf:
            fast.reset()
    assert {c for _, c in kinds} == {False, True} and {t for t, _ in kinds} == {False, True}


def test_bound_step_equals_the_dispatched_step():
    """The single env calls its compiled step without numba's type dispatch
    (``jit.bound``); the dispatcher's call of the same function on copies of the env's
    arrays gives the same state, observation and result row bit for bit, along a run with
    falls and resets; and an action of another layout (float32, strided, read-only,
    a list) steps as its float64 copy does."""
    from biped_env.envs import compiled as K
    from biped_env.envs.env import _RES_SENSORS
    # the env unpacks the result row by position
    assert (_RES_SENSORS.start, _RES_SENSORS.stop) == (K.RES_SL, K.RES_FRY + 1)
    assert (K.RES_REWARD, K.RES_X_VELOCITY, K.RES_DIVERGED, K.RES_TERMINATED, K.RES_BAD_ACTION,
            K.RES_ENERGY, K.NRES) == (0, 4, 6, 7, 14, 16, 19)
    rng = np.random.default_rng(7)
    env = FiveLinkBipedEnv()
    env.reset(seed=5)
    for _ in range(150):
        a = rng.uniform(-1.2, 1.2, 4)
        x, res, work, iwork = env._x.copy(), env._res.copy(), env._work.copy(), env._iwork.copy()
        obs = np.empty(env.config.obs_size)
        K.env_step(x, a, *env._kargs, obs, res, work, iwork)
        o, r, term, _, info = env.step(a)
        np.testing.assert_array_equal(env._x, x)
        np.testing.assert_array_equal(env._res, res)
        np.testing.assert_array_equal(o, obs)
        assert r == res[K.RES_REWARD] and info["substeps"] == res[K.RES_SOLVES]
        if term:
            env.reset()
    twin = FiveLinkBipedEnv()
    a = np.array([0.4, -0.7, 0.9, -0.1])
    strided = np.zeros((4, 3))
    strided[:, 1] = a
    frozen = a.copy()
    frozen.setflags(write=False)
    assert not strided[:, 1].flags.c_contiguous
    for other in (a.astype(np.float32), strided[:, 1], frozen, a.tolist()):
        env.reset(seed=2)
        twin.reset(seed=2)
        o1, r1, *_ = env.step(np.array(other, dtype=np.float64))
        o2, r2, *_ = twin.step(other)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(env._x, twin._x)
        assert r1 == r2


def test_compiled_action_errors_leave_the_env_as_it_was():
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    before = env.get_state()
    for bad in ([0.0, np.nan, 0.0, 0.0], [np.inf, 0, 0, 0], [0.0, 0.0, 0.0]):
        with pytest.raises(ValueError, match="action must"):
            env.step(np.array(bad))
    after = env.get_state()
    for k in ("coordinates", "speeds", "gcstate"):
        np.testing.assert_array_equal(after[k], before[k])
    assert after["t"] == before["t"]
    env.step(np.zeros(4))


@pytest.mark.parametrize("kwargs, field", [
    ({"robot": {"l": [0.8, -0.5, 0.5]}}, "robot.l"),
    ({"knees": {"min": 1.0, "max": 0.5}}, "knees.min"),
    ({"groundp": {"mus": 0.1}}, "groundp.mus"),
    ({"st": 0.01, "sim_dt": 0.003}, "whole multiple"),
    ({"max_torque": -1.0}, "max_torque"),
    ({"healthy_z_range": (2.0, 1.0)}, "healthy_z_range"),
    ({"render_mode": "video"}, "render_mode"),
])
def test_bad_kwargs_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make(ENV_ID, **kwargs)


def test_params_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("st = 0.02\n[robot]\nm = [6.0, 2.0, 1.0]\n")
    env = gym.make(ENV_ID, params_file=str(f))
    assert env.unwrapped.st == 0.02 and env.unwrapped.robot.m[0] == 6.0
    assert env.unwrapped.metadata["render_fps"] == 50
    bad = tmp_path / "bad.toml"
    bad.write_text("st = [\n")
    with pytest.raises(ValueError, match="bad.toml"):
        gym.make(ENV_ID, params_file=str(bad))
