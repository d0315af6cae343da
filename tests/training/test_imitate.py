"""training.imitate: demonstrations saved and read back, the network's inputs as the policy's
own predict builds them, and the fit that takes the policy's mean to the corrected actions
while it keeps its own elsewhere."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from biped_env.tool.policies import load_policy  # noqa: E402
from training.imitate import (action_means, imitate, load_demos, main, network_inputs,  # noqa: E402
                              save_demos)

GAIT = Path(__file__).resolve().parents[2] / "training" / "policies" / "gait" / "ppo_gait.zip"


def walk(policy, steps: int = 120, seed: int = 0) -> dict[str, np.ndarray]:
    """A demonstration of the policy alone on flat ground, its steps 60 to 69 corrected."""
    import gymnasium as gym

    import biped_env
    from biped_env.tool.policies import policy_env_kwargs

    env = gym.make_vec(biped_env.ENV_ID, num_envs=1, vectorization_mode="vector_entry_point",
                       **policy_env_kwargs(policy))
    obs, _ = env.reset(seed=seed)
    rows = {"obs": [], "step": [], "own": [], "action": []}
    state, start = None, np.ones(1, dtype=bool)
    for t in range(steps):
        own, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        start[:] = False
        a = own.copy()
        if 60 <= t < 70:
            a = np.clip(own + np.array([0.3, -0.3, 0.2, 0.0]), -1.0, 1.0).astype(np.float32)
        for k, v in (("obs", obs[0]), ("step", t), ("own", own[0]), ("action", a[0])):
            rows[k].append(np.array(v))
        obs, *_ = env.step(a)
    env.close()
    return {**{k: np.array(v) for k, v in rows.items()}, "push_step": np.array(60), "seed": np.array(seed)}


def test_demonstrations_round_trip_and_bad_files_are_named(tmp_path):
    demo = walk(load_policy("pd"), steps=80)
    path = tmp_path / "d.npz"
    save_demos(path, [demo, demo], policy="pd", scenario="flat")
    back = load_demos([path, path])
    assert len(back["step"]) == 4 * 80
    assert sorted(set(back["episode"].tolist())) == [0, 1, 2, 3]      # numbered across the files
    assert back["corrected"].sum() == 4 * 10
    np.testing.assert_array_equal(back["obs"][:80], demo["obs"])
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        load_demos([bad])
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a demonstrations file"):
        load_demos([other])


def test_network_inputs_are_what_predict_feeds_the_network():
    import torch

    policy = load_policy(str(GAIT))
    demo = walk(policy, steps=40)
    x = torch.as_tensor(network_inputs(policy, demo["obs"], demo["step"]), dtype=torch.float32)
    model = policy.learned.model
    with torch.no_grad():
        mean = action_means(model, x).numpy()
    np.testing.assert_allclose(np.clip(mean, -1, 1), demo["own"], atol=1e-5)


def test_the_fit_takes_the_mean_to_the_corrections_and_keeps_the_rest():
    import torch

    policy = load_policy(str(GAIT))
    demo = walk(policy)
    demos = {**demo, "episode": np.zeros(len(demo["step"]), np.int64),
             "corrected": np.any(demo["action"] != demo["own"], axis=1)}
    assert demos["corrected"].sum() == 10
    rec = imitate(policy, demos, epochs=200, lr=1e-3)
    assert rec["corrected_steps"] == 10 and rec["own_steps"] == 110
    assert rec["loss_before"]["own"] < 1e-10                        # its own means, to rounding
    assert rec["loss_after"]["corrected"] < 0.2 * rec["loss_before"]["corrected"]
    assert rec["loss_after"]["own"] < 0.2 * rec["loss_before"]["corrected"]
    x = torch.as_tensor(network_inputs(policy, demo["obs"], demo["step"]), dtype=torch.float32)
    with torch.no_grad():
        after = action_means(policy.learned.model, x).numpy()
    c = demos["corrected"]
    assert np.abs(after[c] - demo["action"][c]).mean() < np.abs(demo["own"][c] - demo["action"][c]).mean()
    with pytest.raises(ValueError, match="no corrected steps"):
        imitate(policy, {**demos, "corrected": np.zeros_like(c)})
    with pytest.raises(ValueError, match="epochs must be >= 0"):
        imitate(policy, demos, epochs=-1)


def test_the_command_writes_a_model_every_tool_loads(tmp_path, capsys):
    policy = load_policy(str(GAIT))
    path = tmp_path / "d.npz"
    save_demos(path, [walk(policy, steps=80)], policy=str(GAIT), scenario="flat")
    out = tmp_path / "taught"
    assert main(["--model", str(GAIT), "--demos", str(path), "--out", str(out), "--epochs", "5"]) == 0
    assert "10 corrected, 70 own steps" in capsys.readouterr().out
    for name in ("best_model.zip", "best_model_vecnormalize.pkl", "config.yaml", "imitate.json"):
        assert (out / name).is_file(), name
    taught = load_policy(str(out / "best_model.zip"))
    a, _ = taught.predict(np.asarray(walk(policy, steps=2)["obs"]), state=None, episode_start=np.ones(2, bool))
    assert a.shape == (2, 4)
    assert main(["--model", str(GAIT), "--demos", str(path), "--out", str(out)]) == 2   # exists
    assert "exists" in capsys.readouterr().err
    assert main(["--model", "pd", "--demos", str(path), "--out", str(tmp_path / "x")]) == 2
    import shutil
    lone = tmp_path / "lone" / "m.zip"
    lone.parent.mkdir()
    shutil.copy(GAIT, lone)
    capsys.readouterr()
    assert main(["--model", str(lone), "--demos", str(path), "--out", str(tmp_path / "y")]) == 2
    assert "no config.yaml beside" in capsys.readouterr().err
