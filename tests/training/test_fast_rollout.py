"""The fast rollout of training.rollout against SB3's own: the same forward pass from the
same random numbers, and the same rollout buffers, episode records and callbacks' view of
each step, with episodes that end, are truncated and start again."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from training import bench as B
from training.rollout import FastRolloutPPO, fused_forward
from training.symmetry import EquivariantPolicy, MirrorPPO

#: short episodes (truncated at 12 steps; random early actions also fell some)
SETS = ["vec_env=native", "n_envs=6", "max_episode_steps=12", "hyperparams.n_steps=40",
        "hyperparams.batch_size=60", "hyperparams.n_epochs=1", "policy_kwargs.net_arch=[16, 16]",
        "policy_kwargs.log_std_init=0.5"]


class _Record(BaseCallback):
    """What a callback sees of each step: its locals' rewards, dones and infos' keys."""

    def __init__(self):
        super().__init__()
        self.seen: list[tuple] = []

    def _on_step(self) -> bool:
        loc = self.locals
        self.seen.append((loc["rewards"].copy(), loc["dones"].copy(), loc["new_obs"].copy(),
                          [sorted(info) for info in loc["infos"]]))
        return True


def _run(cls, sets, monkeypatch_cls):
    model, venv, _ = B.build("ppo", sets, seed=3)
    assert type(model) is monkeypatch_cls
    model.__class__ = cls   # the same model set-up, the other class's rollout
    cb = _Record()
    model.learn(total_timesteps=6 * 40 * 2, callback=cb, progress_bar=False)
    buf = model.rollout_buffer
    out = {k: getattr(buf, k).copy() for k in ("observations", "actions", "rewards", "episode_starts",
                                               "values", "log_probs", "returns", "advantages")}
    out["episodes"] = [(e["r"], e["l"]) for e in model.ep_info_buffer]
    out["params"] = [p.detach().clone() for p in model.policy.parameters()]
    venv.close()
    return out, cb.seen


@pytest.mark.parametrize("sets,cls", [(SETS + ["mirror_coef=null"], FastRolloutPPO), (SETS, MirrorPPO),
                                      (SETS + ["mirror_coef=null", "fast_tanh=false"], FastRolloutPPO)])
def test_the_fast_rollout_gives_sb3s_transitions_to_the_bit(sets, cls):
    slow_base = PPO if cls is FastRolloutPPO else type("SlowMirrorPPO", (MirrorPPO,), {
        "collect_rollouts": PPO.collect_rollouts})
    fast, seen_fast = _run(cls, sets, cls)
    slow, seen_slow = _run(slow_base, sets, cls)
    assert len(slow["episodes"]) > 6                 # episodes ended and were recorded
    assert slow["episodes"] == fast["episodes"]
    for key in ("observations", "actions", "rewards", "episode_starts", "values", "log_probs",
                "returns", "advantages"):
        np.testing.assert_array_equal(fast[key], slow[key], err_msg=key)
    for a, b in zip(fast["params"], slow["params"]):
        assert th.equal(a, b)
    assert len(seen_fast) == len(seen_slow) == 80
    for f, s in zip(seen_fast, seen_slow):
        for a, b in zip(f[:3], s[:3]):
            np.testing.assert_array_equal(a, b)
        assert f[3] == s[3]


def test_the_fused_forward_is_the_policys_forward_from_the_same_random_numbers():
    model, venv, _ = B.build("ppo", SETS, seed=0)
    obs = th.as_tensor(np.random.default_rng(0).normal(size=(9, venv.observation_space.shape[0])),
                       dtype=th.float32)
    fused = fused_forward(model.policy)
    assert fused is not None
    with th.no_grad():
        th.manual_seed(5)
        want = model.policy(obs)
        th.manual_seed(5)
        got = fused(obs)
    for a, b in zip(got, want):
        assert a.shape == b.shape and th.equal(a, b)
    venv.close()


def test_other_policies_keep_their_own_forward():
    model, venv, _ = B.build("ppo", SETS + ["policy=EquivariantMlpPolicy", "mirror_coef=null"], seed=0)
    assert isinstance(model.policy, EquivariantPolicy) and fused_forward(model.policy) is None
    model.learn(total_timesteps=6 * 40, progress_bar=False)   # through the policy's forward
    venv.close()
    model, venv, _ = B.build("ppo", SETS + ["policy_kwargs.activation_fn=elu"], seed=0)
    assert fused_forward(model.policy) is None
    venv.close()
