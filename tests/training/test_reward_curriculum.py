"""The gait reward terms (training.reward) and the terrain curriculum (training.curriculum)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.curriculum import (PushCurriculum, TerrainCurriculum, check_curriculum,  # noqa: E402
                                 check_push_curriculum, next_levels)
from training.envs import make_vec_env  # noqa: E402
from training.reward import GaitReward, check_terms  # noqa: E402

KW = {"exclude_current_positions_from_observation": True}


def _pair(kind, n=3, posture_target=0.0):
    plain = make_vec_env(dict(KW), n, 40, kind)
    shaped = GaitReward(make_vec_env(dict(KW), n, 40, kind), energy=0.7, action_rate=0.3, posture=0.4,
                        posture_target=posture_target)
    plain.seed(5)
    shaped.seed(5)
    return plain, shaped


@pytest.mark.parametrize("kind,target", [("dummy", 0.0), ("native", 0.0), ("native", 0.2)])
def test_terms_are_the_hand_computed_power_and_action_change(kind, target):
    plain, shaped = _pair(kind, posture_target=target)
    o1, o2 = plain.reset(), shaped.reset()
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    body_weight = (5.0 + 2 * 2.0 + 2 * 1.0) * 9.81
    last, fresh = None, np.ones(3, dtype=bool)
    seen_done = False
    for _ in range(80):
        a = rng.uniform(-1.2, 1.2, (3, 4))   # beyond the bounds: the env clips, so do the terms
        o1, r1, d1, i1 = plain.step(a)
        o2, r2, d2, i2 = shaped.step(a)
        np.testing.assert_array_equal(o1, o2)
        ac = np.clip(a, -1, 1)
        ends = np.array([i1[k].get("terminal_observation", o1[k]) for k in range(3)])
        power = np.abs(ac * 50.0 * ends[:, 9:13]).sum(axis=1)     # qd[3:7] after the 6 q's
        rate = np.zeros(3) if last is None else np.where(fresh, 0.0, ((ac - last) ** 2).sum(axis=1))
        alpha = ends[:, 1]                                          # q[2], x0 left out
        want = r1 - 0.7 * power / body_weight - 0.3 * rate - 0.4 * (alpha - target) ** 2
        np.testing.assert_allclose(r2, want.astype(np.float32), rtol=1e-6, atol=1e-5)
        assert all(i2[k]["reward_energy"] <= 0 and i2[k]["reward_action_rate"] <= 0 for k in range(3))
        np.testing.assert_allclose([i2[k]["reward_posture"] for k in range(3)], -0.4 * (alpha - target) ** 2,
                                   rtol=1e-12)
        last, fresh = ac, d1.copy()
        seen_done |= bool(d1.any())
    assert seen_done, "no episode ended: the reset case was not exercised"
    plain.close()
    shaped.close()


def test_zero_weights_change_nothing_and_bad_weights_are_refused():
    plain, _ = _pair("native")
    zero = GaitReward(make_vec_env(dict(KW), 3, 40, "native"))
    zero.seed(5)
    plain.reset(), zero.reset()
    a = np.random.default_rng(1).uniform(-1, 1, (3, 4))
    np.testing.assert_array_equal(plain.step(a)[1], zero.step(a)[1])
    assert check_terms(None) == {"energy": 0.0, "action_rate": 0.0, "air_time": 0.0,
                                 "air_time_target": 0.4, "posture": 0.0, "posture_target": 0.0,
                                 "energy_ramp": None}
    with pytest.raises(ValueError, match="reward_terms: unknown key"):
        check_terms({"enrgy": 1.0})
    with pytest.raises(ValueError, match="reward_terms.energy must be >= 0"):
        check_terms({"energy": -1.0})
    with pytest.raises(ValueError, match="reward_terms.action_rate"):
        check_terms({"action_rate": "a lot"})
    assert check_terms({"posture": 1.0, "posture_target": -0.3})["posture_target"] == -0.3
    for bad in (1.0, -1.5, float("nan")):
        with pytest.raises(ValueError, match="posture_target"):
            check_terms({"posture": 1.0, "posture_target": bad})
    with pytest.raises(ValueError, match="air_time_target must be > 0"):
        check_terms({"air_time": 1.0, "air_time_target": 0.0})
    for bad, match in (([3, 1], "start <= end"), ([0, 1, -0.1], "initial weight"), (5, "energy_ramp"),
                       ([0, 1, 2, 3], "energy_ramp")):
        with pytest.raises(ValueError, match=match):
            check_terms({"energy": 1.0, "energy_ramp": bad})


def test_the_energy_ramp_pays_its_initial_then_its_final_weight():
    """energy_ramp [start, end, initial]: the energy term at ``initial`` up to start env steps
    (summed over the envs), linear between, ``energy`` after; the other terms unchanged; the
    evaluation env of ``wrap_envs(..., training=False)`` has no ramp."""
    from training import config as C
    from training import train as T
    from training.ramp import ramped

    ramp = (30, 90, 0.1)
    full = GaitReward(make_vec_env(dict(KW), 3, 40, "native"), energy=0.7, action_rate=0.3)
    ramping = GaitReward(make_vec_env(dict(KW), 3, 40, "native"), energy=0.7, action_rate=0.3,
                         energy_ramp=list(ramp))
    for v in (full, ramping):
        v.seed(5)
        v.reset()
    rng = np.random.default_rng(3)
    for k in range(40):   # 3 envs a step
        a = rng.uniform(-1, 1, (3, 4))
        _, r_f, _, i_f = full.step(a)
        _, r_r, _, i_r = ramping.step(a)
        w = ramped(0.7, 3 * k, ramp)
        assert w == pytest.approx({0: 0.1, 20: 0.1 + 0.6 * 30 / 60, 39: 0.7}.get(k, w))
        e_f = np.array([i["reward_energy"] for i in i_f])
        e_r = np.array([i["reward_energy"] for i in i_r])
        np.testing.assert_allclose(e_r, e_f * w / 0.7, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose([i["reward_action_rate"] for i in i_r], [i["reward_action_rate"] for i in i_f])
        np.testing.assert_allclose(r_r - r_f, e_r - e_f, atol=1e-4)
    assert ramping.current_energy == 0.7
    cfg = C.load_config("ppo", None)
    cfg["reward_terms"] = {"energy": 0.7, "energy_ramp": [30, 90]}
    C.check_config("ppo", cfg)
    assert T.wrap_envs(cfg, make_vec_env(dict(KW), 3, 40, "native")).energy_ramp == (30.0, 90.0)
    assert T.wrap_envs(cfg, make_vec_env(dict(KW), 3, 40, "native"), training=False).energy_ramp is None
    # a ramp down to no energy term still pays its initial weight while it lasts
    cfg["reward_terms"] = {"energy": 0.0, "energy_ramp": [30, 90, 0.2]}
    assert T.wrap_envs(cfg, make_vec_env(dict(KW), 3, 40, "native")).current_energy == 0.2


class _Scripted:
    """Touch-sensor sequences played as a VecEnv (observations of 16 values whose last two
    are s_L, s_R), episodes ending where ``ends`` says."""

    def __init__(self, touch, ends):
        from gymnasium import spaces

        self.touch, self.ends, self.k = touch, ends, 0
        self.num_envs = touch.shape[1]
        self.observation_space = spaces.Box(-np.inf, np.inf, (16,))
        self.action_space = spaces.Box(-1.0, 1.0, (4,))

    def _obs(self, k):
        o = np.zeros((self.num_envs, 16))
        o[:, -2:] = self.touch[k]
        return o

    def reset(self):
        self.k = 0
        return self._obs(0)

    def step_async(self, actions):
        pass

    def step_wait(self):
        self.k += 1
        obs = self._obs(self.k)
        done = self.ends[self.k].copy()
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            # the step's own end state, and the first observation of a new episode
            infos[i]["terminal_observation"] = obs[i].copy()
            obs[i, -2:] = 1.0
        return obs, np.zeros(self.num_envs, np.float32), done, infos

    def get_attr(self, name, indices=None):
        if name == "render_mode":          # SB3's VecEnvWrapper asks
            return [None] * self.num_envs
        raise AssertionError(f"GaitReward was given everything it reads, asked for {name}")


def test_air_time_is_paid_at_each_touchdown():
    """The air-time term against a plain loop over envs and feet: random sensor sequences,
    episodes ending at random; the time off the ground counted per foot, paid at touchdown
    as min(t, 2 T) - T, nothing at the reset's first observation."""
    rng = np.random.default_rng(3)
    T, n, w, target, st = 300, 4, 2.5, 0.05, 0.01
    touch = (rng.uniform(size=(T + 1, n, 2)) < 0.6).astype(float)
    ends = rng.uniform(size=(T + 1, n)) < 0.03
    ends[0] = False
    env = GaitReward(_Scripted(touch, ends), air_time=w, air_time_target=target, max_torque=50.0,
                     body_weight=100.0, st=st)
    env.reset()
    paid_some = False
    was = touch[0] > 0.5
    air = np.zeros((n, 2))
    for k in range(1, T + 1):
        _, r, done, infos = env.step(np.zeros((n, 4)))
        for i in range(n):
            want = 0.0
            for f in range(2):
                if not was[i, f]:
                    air[i, f] += st
                now = touch[k, i, f] > 0.5
                if now and not was[i, f]:
                    want += w * (min(air[i, f], 2 * target) - target)
                if now:
                    air[i, f] = 0.0
                was[i, f] = now
            if done[i]:
                was[i] = True         # the new episode's first observation: both feet down
                air[i] = 0.0
            assert infos[i]["reward_air_time"] == pytest.approx(want, abs=1e-12), (k, i)
            assert r[i] == pytest.approx(want, abs=1e-5)
            paid_some |= want > 0
    assert paid_some and ends.any()


def test_levels_follow_the_distance_walked():
    levels = np.array([0.0, 0.5, 1.0, 0.5, 0.3])
    ended = np.array([True, True, True, True, False])
    dist = np.array([9.0, 0.5, 9.0, 4.0, 9.0])
    np.testing.assert_allclose(next_levels(levels, ended, dist, up=6.0, down=2.0, step=0.1),
                               [0.1, 0.4, 1.0, 0.5, 0.3])


def _start(cb, venv):
    """Start the curriculum callback ``cb`` on ``venv`` as SB3's learn() would."""
    from stable_baselines3.common.logger import Logger

    class Model:
        logger = Logger(folder=None, output_formats=[])
        num_timesteps = 0

        def get_env(self):
            return venv
    cb.init_callback(Model())
    cb.on_training_start({}, {})


def test_the_callback_sets_each_envs_difficulty():
    venv = make_vec_env({**KW, "terrain": {"family": "rough"}}, 4, 40, "native")
    cb = TerrainCurriculum(4, up=0.05, down=0.0, step=0.25)
    _start(cb, venv)
    np.testing.assert_array_equal(venv.get_attr("difficulties")[0], np.zeros(4))
    infos = [{"episode": {"x_position": x}} for x in (0.3, -0.2, 0.1, 0.0)]
    cb.locals = {"dones": np.array([True, True, False, True]), "infos": infos}
    cb.on_step()
    np.testing.assert_allclose(venv.get_attr("difficulties")[0], [0.25, 0.0, 0.0, 0.0])
    venv.close()


def test_the_push_curriculum_sets_each_envs_push_level():
    pushes = {"interval": (1.0, 2.0), "impulse": (0.0, 6.0), "duration": 0.1, "direction": "both"}
    venv = make_vec_env({**KW, "pushes": pushes}, 3, 40, "native")
    cb = PushCurriculum(3, step=0.25)
    assert (cb.up, cb.down) == (6.0, 6.0)   # a fall lowers the pushes, a walk raises them
    _start(cb, venv)
    np.testing.assert_array_equal(venv.get_attr("push_levels")[0], np.zeros(3))
    infos = [{"episode": {"x_position": x}} for x in (7.0, 3.0, 9.0)]
    cb.locals = {"dones": np.array([True, True, False]), "infos": infos}
    cb.on_step()
    np.testing.assert_allclose(venv.get_attr("push_levels")[0], [0.25, 0.0, 0.0])
    venv.close()


def test_config_checks_the_push_curriculum():
    cfg = C.load_config("ppo")
    with pytest.raises(ValueError, match="push_curriculum: the training envs need pushes"):
        C.check_config("ppo", {**cfg, "push_curriculum": {}})
    good = {**cfg, "push_curriculum": {"step": 0.1},
            "env_kwargs": {**cfg["env_kwargs"], "pushes": {"impulse": [0.0, 15.0]}}}
    C.check_config("ppo", good)
    with pytest.raises(ValueError, match="push_curriculum: needs vec_env: native"):
        C.check_config("ppo", {**good, "vec_env": "dummy"})
    with pytest.raises(ValueError, match="push_curriculum: unknown key"):
        check_push_curriculum({"upp": 3})
    assert check_push_curriculum(None) is None
    assert check_push_curriculum({}) == {"up": 6.0, "down": 6.0, "step": 0.05, "start": 0.0}


def test_config_checks_the_curriculum_and_the_terms():
    cfg = C.load_config("ppo")
    C.check_config("ppo", {**cfg, "reward_terms": {"energy": 0.5}})
    with pytest.raises(ValueError, match="curriculum: the training envs need a terrain"):
        C.check_config("ppo", {**cfg, "curriculum": {"up": 5.0}})
    good = {**cfg, "curriculum": {"up": 5.0}, "env_kwargs": {**cfg["env_kwargs"], "terrain": {"family": "mixed"}}}
    C.check_config("ppo", good)
    with pytest.raises(ValueError, match="curriculum: needs vec_env: native"):
        C.check_config("ppo", {**good, "vec_env": "dummy"})
    with pytest.raises(ValueError, match="curriculum: unknown key"):
        check_curriculum({"upp": 3})
    with pytest.raises(ValueError, match="down .* must be at most up"):
        check_curriculum({"up": 1.0, "down": 2.0})
