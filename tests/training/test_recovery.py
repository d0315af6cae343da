"""training.recovery: copies of one pushed episode, corrections from the push's first step,
and the search over them."""

from __future__ import annotations

import numpy as np
import pytest

from biped_env.tool.policies import load_policy
from training.recovery import PushRollouts, main, search


@pytest.fixture(scope="module")
def rollouts():
    r = PushRollouts(load_policy("pd"), "push_back_1", num_envs=4, blocks=2, block_steps=5, after=20)
    yield r
    r.close()


def test_without_corrections_every_copy_is_the_same_episode(rollouts):
    life, begin = rollouts.run(0, np.zeros((4, 2, 4)))
    assert rollouts.horizon == 30
    assert life.tolist() == [30] * 4                  # PD walks through 1 N s
    assert 300 <= begin <= 500                        # the suite's first push, 3 to 5 s in
    again, begin2 = rollouts.run(0, np.zeros((4, 2, 4)))
    assert begin2 == begin and again.tolist() == life.tolist()
    _, other = rollouts.run(1, np.zeros((4, 2, 4)))
    assert other != begin                             # another seed, another push time


def test_a_correction_changes_only_its_own_copy(rollouts):
    d = np.zeros((4, 2, 4))
    d[2] = 1.0      # every moment at its bound for 0.1 s
    d[3, :, :2] = -1.0
    life, _ = rollouts.run(0, d)
    assert life[0] == life[1] == 30
    assert life[2] < 30 or life[3] < 30               # a bound-to-bound kick fells PD


def test_the_search_records_what_it_found(rollouts):
    rec = search(rollouts, 0, rounds=1, sigma=0.3, rng=np.random.default_rng(0))
    assert rec["alone_steps"] == 30
    assert rec["first_round_survived"] == 1           # its first draw is the mean, zero
    assert np.asarray(rec["mean_correction"]).shape == (2, 4)


def test_bad_arguments_are_named():
    pd = load_policy("pd")
    with pytest.raises(ValueError, match="unknown scenario 'push_sideways'"):
        PushRollouts(pd, "push_sideways", 2, 1, 1, 0)
    with pytest.raises(ValueError, match="has no pushes"):
        PushRollouts(pd, "flat", 2, 1, 1, 0)
    with pytest.raises(ValueError, match="blocks must be >= 1"):
        PushRollouts(pd, "push_back_1", 2, 0, 1, 0)
    r = PushRollouts(pd, "push_back_1", 2, 1, 1, 0)
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        search(r, 0, rounds=0, sigma=0.3, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"correction must have shape \(2, 1, 4\)"):
        r.run(0, np.zeros((2, 4)))
    r.close()
    assert main(["--policy", "pd", "--scenario", "flat"]) == 2
    assert main(["--policy", "pd", "--rounds", "0"]) == 2
    assert main(["--policy", "pd", "--search-seed", "-1"]) == 2


def test_the_command_prints_its_table(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["--policy", "pd", "--scenario", "push_back_1", "--seeds", "0", "--envs", "4", "--rounds", "1",
                 "--blocks", "1", "--after", "5", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| seed | push at step |" in text and "| 0 | " in text
    import json
    rec = json.loads(out.read_text())
    assert rec["scenario"] == "push_back_1" and rec["records"][0]["horizon"] == 10


def test_the_push_step_is_where_the_env_first_pushes(rollouts):
    import gymnasium as gym

    import biped_env
    from baselines.suite import PUSHES, SEED

    _, begin = rollouts.run(0, np.zeros((4, 2, 4)))
    pd = load_policy("pd")
    env = gym.make_vec(biped_env.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point",
                       **PUSHES["push_back_1"])
    obs, _ = env.reset(seed=SEED)
    state, start = None, np.ones(1, dtype=bool)
    first = None
    for k in range(600):
        a, state = pd.predict(obs, state=state, episode_start=start, deterministic=True)
        start[:] = False
        obs, _, term, _, info = env.step(a)
        assert not term[0]
        push = info.get("push")
        if push is not None and push[0][0] != 0.0:
            first = (k, push[0][0])
            break
    env.close()
    assert first is not None and first[0] == begin and first[1] < 0.0          # backward


def test_a_demonstration_records_the_corrected_episode(rollouts):
    """Every step from the reset to the horizon's end; the applied action is the policy's
    own outside the corrected blocks and own + correction (clipped) inside them; the
    survivor of a search is a correction that lives to the end."""
    from training.recovery import demonstration

    d = np.array([[0.05, -0.1, 0.0, 0.2], [0.0, 0.0, -0.05, 0.0]])
    demo = demonstration(rollouts, 0, d)
    begin = int(demo["push_step"])
    assert len(demo["step"]) == begin + rollouts.horizon
    assert demo["step"].tolist() == list(range(begin + rollouts.horizon))
    assert demo["obs"].shape == (begin + rollouts.horizon, 16)
    k = np.arange(len(demo["step"])) - begin
    inside = (k >= 0) & (k < 10)
    np.testing.assert_array_equal(demo["action"][~inside], demo["own"][~inside])
    want = np.clip(demo["own"][inside] + np.repeat(d, 5, axis=0), -1.0, 1.0).astype(np.float32)
    np.testing.assert_array_equal(demo["action"][inside], want)
    fell = np.zeros((2, 4))
    fell[:, :] = 1.0                                  # a bound-to-bound kick fells PD (above)
    assert demonstration(rollouts, 0, -fell) is None or demonstration(rollouts, 0, fell) is None
    rec = search(rollouts, 0, rounds=1, sigma=0.3, rng=np.random.default_rng(0))
    assert np.asarray(rec["survivor"]).shape == (2, 4)
    assert demonstration(rollouts, 0, np.array(rec["survivor"])) is not None


def test_the_command_writes_demonstrations(tmp_path, capsys):
    from training.imitate import load_demos

    out = tmp_path / "d.npz"
    assert main(["--policy", "pd", "--scenario", "push_back_1", "--seeds", "0", "1", "--envs", "4",
                 "--rounds", "1", "--blocks", "1", "--after", "5", "--demos", str(out)]) == 0
    assert "2 demonstrations of 2 seeds" in capsys.readouterr().out
    demos = load_demos([out])
    assert sorted(set(demos["episode"].tolist())) == [0, 1]
    # round 1's first draw is no correction: PD alone walks through 1 N s, the smallest survivor
    assert not demos["corrected"].any()


def test_demonstrations_from_the_search_mean(tmp_path, capsys):
    from training.imitate import load_demos
    from training.recovery import demo_corrections

    out = tmp_path / "m.npz"
    assert main(["--policy", "pd", "--scenario", "push_back_1", "--seeds", "0", "--envs", "4",
                 "--rounds", "1", "--blocks", "1", "--after", "5", "--demos", str(out),
                 "--demo-correction", "mean"]) == 0
    # PD lives through 1 N s alone: its own episode, though the search's mean is not zero
    assert not load_demos([out])["corrected"].any()
    capsys.readouterr()
    mu, best = np.full((2, 4), 0.3), np.full((2, 4), 0.1)
    rec = {"alone_steps": 12, "horizon": 30, "mean_correction": mu.tolist(), "survivor": best.tolist()}
    got = demo_corrections(rec, "mean")
    assert len(got) == 2 and np.array_equal(got[0], mu) and np.array_equal(got[1], best)
    assert len(demo_corrections(rec)) == 1 and np.array_equal(demo_corrections(rec)[0], best)
    assert demo_corrections({**rec, "survivor": None}, "mean") == []
    alone = demo_corrections({**rec, "alone_steps": 30}, "mean")
    assert len(alone) == 1 and not alone[0].any() and alone[0].shape == (2, 4)
    with pytest.raises(ValueError, match="mode must be"):
        demo_corrections(rec, "median")
