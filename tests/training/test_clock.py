"""The gait clock: its features and mirror, the training wrapper's observations and reward
against a hand computation, the loader's policy seeing what training saw, and the mirror
loss with the clock."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import biped_env  # noqa: F401
from biped_env.envs.symmetry import MOMENT_MIRROR, mirror_observation
from biped_env.tool.clock import ClockPolicy, clock_features, clock_mirror, clock_phase, with_clock
from training import config as C
from training.clock import GaitClock, check_clock, desired_contact
from training.symmetry import MirrorPPO, clock_equivariance_residual, observation_mirror_signs, sb3_actor

ENV_ID = "biped_env/FiveLinkBiped-v0"
ST = 0.01


def test_features_and_their_mirror_half_a_stride_on():
    f = clock_features(np.array([0, 25, 50, 75, 100]), ST, 1.0)
    np.testing.assert_allclose(f, [[0, 1], [1, 0], [0, -1], [-1, 0], [0, 1]], atol=1e-12)
    rng = np.random.default_rng(0)
    for size in (16, 15):
        obs = rng.normal(size=(7, size))
        steps = rng.integers(0, 1000, 7)
        index, sign = clock_mirror(size + 2)
        mirrored = with_clock(obs, steps, ST, 1.0)[:, list(index)] * np.array(sign)
        # the mirrored state's observation, half a stride (50 steps of a 1 s stride) later
        np.testing.assert_allclose(mirrored, with_clock(mirror_observation(obs), steps + 50, ST, 1.0),
                                   atol=1e-12)
        assert observation_mirror_signs(size + 2) == (index, sign)
    with pytest.raises(ValueError, match="mirror loss needs"):
        observation_mirror_signs(19)


def test_desired_contact_alternates_with_bands_at_the_switches():
    c = desired_contact(np.array([0.0, 0.04, 0.06, 0.3, 0.46, 0.5, 0.56, 0.8, 0.96, 0.99]), 0.1)
    np.testing.assert_array_equal(c[:, 0], [0, 0, 1, 1, 0, 0, -1, -1, 0, 0])
    np.testing.assert_array_equal(c[:, 1], [0, 0, -1, -1, 0, 0, 1, 1, 0, 0])
    # the right foot's is the left's half a stride later
    p = np.linspace(0, 1, 101, endpoint=False)
    np.testing.assert_array_equal(desired_contact(p, 0.2)[:, 1], desired_contact(np.mod(p + 0.5, 1), 0.2)[:, 0])


def _inner(n=3, max_steps=40):
    return DummyVecEnv([lambda: gym.make(ENV_ID, max_episode_steps=max_steps) for _ in range(n)])


def test_wrapper_appends_the_clock_and_pays_the_contact_term_by_hand():
    inner, wrapped = _inner(), GaitClock(_inner(), period=0.6, weight=2.0, band=0.2)
    for v in (inner, wrapped):
        v.seed(3)
    o_in, o_w = inner.reset(), wrapped.reset()
    assert wrapped.observation_space.shape == (18,) and o_w.shape == (3, 18)
    np.testing.assert_allclose(o_w, with_clock(o_in, np.zeros(3), ST, 0.6).astype(np.float32))
    rng = np.random.default_rng(1)
    steps = np.zeros(3, dtype=int)
    ended = 0
    for _ in range(120):
        a = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        o_in, r_in, d_in, i_in = inner.step(a)
        o_w, r_w, d_w, i_w = wrapped.step(a)
        np.testing.assert_array_equal(d_w, d_in)
        after = steps + 1
        end = o_in[:, -2:].copy()
        for i in np.flatnonzero(d_in):
            ended += 1
            term = i_in[i]["terminal_observation"]
            end[i] = term[-2:]
            np.testing.assert_allclose(i_w[i]["terminal_observation"],
                                       with_clock(term, after[i], ST, 0.6).astype(np.float32))
        phase = np.mod(after * ST / 0.6, 1.0)
        want = np.zeros((3, 2))
        for i in range(3):
            for f, p in enumerate((phase[i], (phase[i] + 0.5) % 1.0)):
                want[i, f] = 1.0 if 0.1 <= p < 0.4 else (-1.0 if 0.6 <= p < 0.9 else 0.0)
        term = 2.0 * 0.5 * np.sum(want * np.where(end > 0.5, 1.0, -1.0), axis=1)
        np.testing.assert_allclose(r_w, (r_in + term).astype(np.float32), rtol=1e-6)
        assert [info["reward_clock"] for info in i_w] == pytest.approx(term)
        steps = np.where(d_in, 0, after)
        np.testing.assert_allclose(o_w, with_clock(o_in, steps, ST, 0.6).astype(np.float32))
    assert ended >= 3       # episodes ended (falls and the 40-step limit) and the clock restarted


class _Recorder:
    """A 'learned' policy that records what it is given and answers with fixed moments."""

    def __init__(self):
        self.seen = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(observation, dtype=np.float64))
        return np.full(np.shape(observation)[:-1] + (4,), 0.1, dtype=np.float32), None


def test_the_loaders_policy_sees_the_observations_training_saw():
    from baselines import evaluate
    rec = _Recorder()
    policy = ClockPolicy(rec, ST, 0.8)
    env = evaluate.make_env(0.6)
    evaluate.rollout(policy, env, seed=4)
    wrapped = GaitClock(DummyVecEnv([lambda: evaluate.make_env(0.6)]), period=0.8)
    wrapped.seed(4)
    obs = [wrapped.reset()[0]]
    for _ in range(len(rec.seen) - 1):
        obs.append(wrapped.step(np.full((1, 4), 0.1, dtype=np.float32))[0][0])
    assert 10 <= len(rec.seen) <= 61       # it falls or runs to the end (0.6 s)
    np.testing.assert_allclose(np.array(rec.seen)[:, -2:], np.array(obs, dtype=np.float64)[:, -2:], atol=1e-6)
    np.testing.assert_allclose(np.array(rec.seen)[:, :-2], np.array(obs, dtype=np.float64)[:, :-2],
                               rtol=1e-6, atol=1e-6)
    # a batch: one count per observation, each restarted by its episode_start
    a, s = policy.predict(np.zeros((2, 16)), np.array([7, 3]), np.array([False, True]))
    np.testing.assert_array_equal(s, [8, 1])
    np.testing.assert_allclose(rec.seen[-1][:, -2:], clock_features(np.array([7, 0]), ST, 0.8))


def _signed_perm(index, sign) -> th.Tensor:
    n = len(index)
    P = th.zeros(n, n)
    P[th.arange(n), th.as_tensor(index)] = th.as_tensor(sign, dtype=th.float32)
    return P


def test_mirror_loss_with_the_clock_is_zero_for_an_equivariant_policy():
    venv = GaitClock(_inner(2), period=1.0)
    model = MirrorPPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu",
                      policy_kwargs={"net_arch": [8, 8]})
    obs = venv.reset()
    rows = []
    rng = np.random.default_rng(0)
    for _ in range(150):
        rows.append(obs)
        obs = venv.step(rng.uniform(-0.3, 0.3, (2, 4)).astype(np.float32))[0]
    obs = th.as_tensor(np.concatenate(rows), dtype=th.float32)
    assert obs.shape[1] == 18 and model.mirror_loss(obs).item() > 1e-5
    raw, steps = np.concatenate(rows)[:, :16], rng.integers(0, 500, len(obs))
    act = sb3_actor(model)
    before = clock_equivariance_residual(act, raw, steps, ST, 1.0)
    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)]
    layers.append(model.policy.action_net)
    perm_in = _signed_perm(*observation_mirror_signs(18))
    with th.no_grad():
        for k, layer in enumerate(layers):
            h = layer.out_features
            perm_out = _signed_perm(list(range(h // 2, h)) + list(range(h // 2)), [1.0] * h) \
                if k < len(layers) - 1 else _signed_perm(MOMENT_MIRROR, [1.0] * 4)
            layer.weight.copy_(0.5 * (layer.weight + perm_out.T @ layer.weight @ perm_in))
            layer.bias.copy_(0.5 * (layer.bias + perm_out.T @ layer.bias))
            perm_in = perm_out
    assert model.mirror_loss(obs).item() < 1e-10
    assert clock_equivariance_residual(act, raw, steps, ST, 1.0) < 1e-6 < 1e-4 < before
    # the unsigned mirror (the clock left as it is) is not what the policy is equivariant to
    model._mirror_index = (model._indices()[0], model._indices()[1], None)
    assert model.mirror_loss(obs).item() > 1e-6


@pytest.mark.parametrize("spec, match", [
    ({"period": 0}, "clock.period"), ({"period": "1"}, "clock.period"), ({"weight": -1}, "clock.weight"),
    ({"band": 0.5}, "clock.band"), ({"phase": 1}, "phase"), (3, "clock"),
    ({"ramp": [5, 2]}, "start <= end"), ({"ramp": [-1, 2]}, "start <= end"), ({"ramp": 3}, "clock.ramp"),
    ({"ramp": "0 1"}, "clock.ramp"), ({"ramp": [0, "x"]}, r"clock.ramp\[1\]")])
def test_bad_clocks_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        check_clock(spec)


def test_the_ramp_brings_the_contact_term_in_and_the_evaluation_pays_it_whole():
    """clock.ramp [start, end]: the training wrapper pays 0 x the term up to start env steps
    (summed over the envs), weight x (steps - start) / (end - start) between, weight after;
    its observations are those of the clock without a ramp; the evaluation's wrapper (as
    ``wrap_envs(..., training=False)`` builds it) pays the whole weight from its first step."""
    from training import train as T
    from training.ramp import ramp_factor

    assert [ramp_factor(s, (6, 12)) for s in (0, 6, 9, 12, 30)] == [0, 0, 0.5, 1, 1]
    assert ramp_factor(0, None) == 1.0 and ramp_factor(5, (5, 5)) == 1.0
    ramp = (60, 120)
    full, ramped = GaitClock(_inner(), period=0.4, weight=2.0), GaitClock(_inner(), period=0.4, weight=2.0, ramp=ramp)
    for v in (full, ramped):
        v.seed(3)
        v.reset()
    rng = np.random.default_rng(2)
    paid, between = [], []
    for k in range(60):   # 3 envs a step: 3, 6, ..., 180 env steps after each
        a = rng.uniform(-1, 1, (3, 4)).astype(np.float32)
        o_f, r_f, _, i_f = full.step(a)
        o_r, r_r, _, i_r = ramped.step(a)
        np.testing.assert_array_equal(o_r, o_f)
        share = ramp_factor(3 * k, ramp)
        assert ramped.current_weight == pytest.approx(2.0 * ramp_factor(3 * (k + 1), ramp))
        clock_f = np.array([i["reward_clock"] for i in i_f])
        clock_r = np.array([i["reward_clock"] for i in i_r])
        np.testing.assert_allclose(clock_r, share * clock_f, atol=1e-12)
        np.testing.assert_allclose(r_r - r_f, clock_r - clock_f, atol=1e-5)
        paid.append(np.abs(clock_r).sum())
        if 0 < share < 1:
            between.append(np.abs(clock_f).sum() > 0)
    assert sum(paid[:20]) == 0 < sum(paid[40:])
    assert any(between)   # the linear part was tested where the full term was not zero
    cfg = C.load_config("ppo", None)
    cfg["clock"] = {"ramp": [6, 12]}
    C.check_config("ppo", cfg)
    assert T.wrap_envs(cfg, _inner()).ramp == (6.0, 12.0)
    assert T.wrap_envs(cfg, _inner(), training=False).ramp is None


def test_config_refuses_a_clock_with_a_residual():
    cfg = C.load_config("ppo", None)
    cfg["clock"] = {"period": 1.0}
    C.check_config("ppo", cfg)
    cfg["residual"] = {"policy": "pd"}
    with pytest.raises(ValueError, match="residual policy with a clock"):
        C.check_config("ppo", cfg)
    assert check_clock(None) is None
    assert check_clock({}) == {"period": 1.0, "weight": 1.0, "band": 0.1, "ramp": None}
    assert clock_phase(150, ST, 1.0) == pytest.approx(0.5)


def test_a_clock_run_starts_from_a_model_without_one(tmp_path, saved_tiny_ppo):
    """--init-from a model without the clock into a config with one: the same networks with
    zero weights on the clock's inputs, so the new policy acts as the old one at every phase;
    the statistics gain the clock's (mean 0, variance 1/2); other shapes are still refused."""
    from training import bench as B
    from training import train as T

    a, venv_a, tiny = saved_tiny_ppo
    b, venv_b, _ = B.build("ppo", tiny + ["clock={period: 0.8}"], seed=1)
    assert b.observation_space.shape == (17,)
    stats = T._check_init_from(str(tmp_path / "a.zip"), True)
    T._start_from(b, venv_b, tmp_path / "a.zip", stats, "cpu")
    np.testing.assert_array_equal(venv_b.obs_rms.mean[:15], venv_a.obs_rms.mean)
    np.testing.assert_array_equal(venv_b.obs_rms.mean[15:], [0, 0])
    np.testing.assert_array_equal(venv_b.obs_rms.var[15:], [0.5, 0.5])
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(20, 15))
    old = a.predict(venv_a.normalize_obs(raw), deterministic=True)[0]
    for steps in (np.zeros(20), rng.integers(0, 400, 20)):
        new = b.predict(venv_b.normalize_obs(with_clock(raw, steps, ST, 0.8)), deterministic=True)[0]
        np.testing.assert_allclose(new, old, atol=1e-6)
    c, venv_c, _ = B.build("ppo", tiny[:-1] + ["policy_kwargs.net_arch=[16]", "clock={period: 0.8}"], seed=0)
    with pytest.raises(ValueError, match="its networks do not fit this config"):
        T._start_from(c, venv_c, tmp_path / "a.zip", None, "cpu")
    for v in (venv_b, venv_c):
        v.close()
