"""The gait reward terms (training.reward) and the terrain curriculum (training.curriculum)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.curriculum import TerrainCurriculum, check_curriculum, next_levels  # noqa: E402
from training.envs import make_vec_env  # noqa: E402
from training.reward import GaitReward, check_terms  # noqa: E402

KW = {"exclude_current_positions_from_observation": True}


def _pair(kind, n=3):
    plain = make_vec_env(dict(KW), n, 40, kind)
    shaped = GaitReward(make_vec_env(dict(KW), n, 40, kind), energy=0.7, action_rate=0.3)
    plain.seed(5)
    shaped.seed(5)
    return plain, shaped


@pytest.mark.parametrize("kind", ["dummy", "native"])
def test_terms_are_the_hand_computed_power_and_action_change(kind):
    plain, shaped = _pair(kind)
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
        want = r1 - 0.7 * power / body_weight - 0.3 * rate
        np.testing.assert_allclose(r2, want.astype(np.float32), rtol=1e-6, atol=1e-5)
        assert all(i2[k]["reward_energy"] <= 0 and i2[k]["reward_action_rate"] <= 0 for k in range(3))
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
    assert check_terms(None) == {"energy": 0.0, "action_rate": 0.0}
    with pytest.raises(ValueError, match="reward_terms: unknown key"):
        check_terms({"enrgy": 1.0})
    with pytest.raises(ValueError, match="reward_terms.energy must be >= 0"):
        check_terms({"energy": -1.0})
    with pytest.raises(ValueError, match="reward_terms.action_rate"):
        check_terms({"action_rate": "a lot"})


def test_levels_follow_the_distance_walked():
    levels = np.array([0.0, 0.5, 1.0, 0.5, 0.3])
    ended = np.array([True, True, True, True, False])
    dist = np.array([9.0, 0.5, 9.0, 4.0, 9.0])
    np.testing.assert_allclose(next_levels(levels, ended, dist, up=6.0, down=2.0, step=0.1),
                               [0.1, 0.4, 1.0, 0.5, 0.3])


def test_the_callback_sets_each_envs_difficulty():
    venv = make_vec_env({**KW, "terrain": {"family": "rough"}}, 4, 40, "native")
    cb = TerrainCurriculum(4, up=0.05, down=0.0, step=0.25)

    from stable_baselines3.common.logger import Logger

    class Model:
        logger = Logger(folder=None, output_formats=[])
        num_timesteps = 0

        def get_env(self):
            return venv
    cb.init_callback(Model())
    cb.on_training_start({}, {})
    np.testing.assert_array_equal(venv.get_attr("difficulties")[0], np.zeros(4))
    infos = [{"episode": {"x_position": x}} for x in (0.3, -0.2, 0.1, 0.0)]
    cb.locals = {"dones": np.array([True, True, False, True]), "infos": infos}
    cb.on_step()
    np.testing.assert_allclose(venv.get_attr("difficulties")[0], [0.25, 0.0, 0.0, 0.0])
    venv.close()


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
