"""Tests of the SB3 training scripts (training/train.py) and the gait comparison (training/compare.py).

The training runs are smoke tests: each algorithm trains a few hundred steps in a subprocess
with tiny networks and buffers, as a user would run it.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from biped_env.tool.policies import vecnormalize_path
from training import train as T

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "training" / "policies"

# Tiny settings for each algorithm: a few hundred steps, an 8-unit network, short evaluations.
TINY = {
    "ppo": ["n_envs=2", "hyperparams.n_steps=64", "hyperparams.batch_size=32", "hyperparams.n_epochs=1"],
    "sac": ["hyperparams.learning_starts=50", "hyperparams.buffer_size=500", "hyperparams.batch_size=16",
            "hyperparams.train_freq=4", "hyperparams.gradient_steps=1"],
    "td3": ["hyperparams.learning_starts=50", "hyperparams.buffer_size=500", "hyperparams.batch_size=16",
            "hyperparams.train_freq=4", "hyperparams.gradient_steps=1"],
}
COMMON = ["eval.freq=128", "eval.episodes=1", "eval.max_episode_steps=40", "checkpoint.freq=128",
          "policy_kwargs.net_arch=[8]"]


def run_train(algo: str, run_dir: Path, seed: int = 0, timesteps: int = 256, extra: list[str] = ()):
    cmd = [sys.executable, "-m", "training.train", "--algo", algo, "--timesteps", str(timesteps),
           "--seed", str(seed), "--run-dir", str(run_dir), "--no-progress-bar", "--verbose", "0",
           "--set", *TINY[algo], *COMMON, *extra]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res


def final_params(run_dir: Path) -> dict[str, np.ndarray]:
    pol = T.load_policy(run_dir / "final_model.zip")
    return {k: v.detach().numpy().copy() for k, v in pol.model.policy.state_dict().items()}


# --------------------------------------------------------------------------------------
# Smoke tests: every algorithm trains and leaves a complete run folder
# --------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_algorithm_trains_a_few_hundred_steps(algo, tmp_path):
    run_dir = tmp_path / algo
    run_train(algo, run_dir)
    for name in ("config.yaml", "command.sh", "run.json", "best_model.zip", "best_model_vecnormalize.pkl",
                 "final_model.zip", "final_model_vecnormalize.pkl", "curve.csv", "curve.png",
                 "evaluations.npz", "monitor.csv", "progress.csv"):
        assert (run_dir / name).is_file(), name
    assert list(run_dir.glob("events.out.tfevents.*")), "no TensorBoard events"
    assert list((run_dir / "checkpoints").glob("model_*_steps.zip"))
    assert list((run_dir / "checkpoints").glob("model_vecnormalize_*_steps.pkl"))

    record = json.loads((run_dir / "run.json").read_text())
    assert record["seed"] == 0 and record["algo"] == algo
    assert record["timesteps_done"] >= 256
    assert record["best_model_timesteps"] in (128, 256)
    assert set(record["source_sha256"]) == {"biped_env", "baselines", "training"}
    assert record["versions"]["stable-baselines3"] and record["versions"]["torch"]
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["algo"] == algo
    assert cfg["env_kwargs"]["backend"] in ("reference", "compiled")  # "auto" resolved
    assert cfg["policy_kwargs"]["net_arch"] == [8]
    assert "--algo " + algo in (run_dir / "command.sh").read_text()
    curve = T.read_curve(run_dir / "curve.csv")
    assert list(curve["timesteps"]) == [128, 256]

    # The saved model acts on the env's full observation (x0 included) and on a batch.
    import gymnasium as gym
    import biped_env  # noqa: F401

    pol = T.load_policy(run_dir / "best_model.zip")
    assert pol.exclude_x0 and pol.n_obs == 15
    env = gym.make("biped_env/FiveLinkBiped-v0")
    obs, _ = env.reset(seed=3)
    action, _ = pol.predict(obs, deterministic=True)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
    actions, _ = pol.predict(np.stack([obs, obs]), deterministic=True)
    # (torch may take another matrix kernel for a batch: a float32 ulp apart)
    np.testing.assert_allclose(actions[0], actions[1], rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="observation has 3 values"):
        pol.predict(np.zeros(3))
    # Checkpoints load with their own statistics.
    ckpt = sorted((run_dir / "checkpoints").glob("model_*_steps.zip"))[0]
    assert T.load_policy(ckpt).obs_normalizer is not None


@pytest.mark.slow
def test_same_seed_same_training_different_seed_differs(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    run_train("sac", a, seed=5)
    run_train("sac", b, seed=5)
    run_train("sac", c, seed=6)
    ca, cb = T.read_curve(a / "curve.csv"), T.read_curve(b / "curve.csv")
    for key in ("timesteps", "mean_reward", "mean_ep_length", "mean_distance_m"):
        np.testing.assert_array_equal(ca[key], cb[key])
    pa, pb, pc = final_params(a), final_params(b), final_params(c)
    for k in pa:
        np.testing.assert_array_equal(pa[k], pb[k])
    assert any(not np.array_equal(pa[k], pc[k]) for k in pa)


# --------------------------------------------------------------------------------------
# Config handling (no training)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", sorted(T.CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_every_config_file_passes_the_checks(path):
    """Every config in training/configs loads, passes the checks a run makes and builds its
    policy and hyperparameter arguments."""
    import yaml
    algo = yaml.safe_load(path.read_text())["algo"]
    cfg = T.load_config(algo, path)
    T.check_env_kwargs(cfg["env_kwargs"])
    T.check_config(algo, cfg)
    T.build_policy_kwargs(cfg.get("policy_kwargs"))
    T.build_hyperparams(algo, cfg.get("hyperparams"))


def test_shipped_configs_load_and_build():
    for algo in T.ALGOS:
        cfg = T.load_config(algo)
        assert cfg["algo"] == algo
        env_kwargs = cfg["env_kwargs"]
        assert env_kwargs["exclude_current_positions_from_observation"] is True
        T.check_env_kwargs({k: v for k, v in env_kwargs.items()})
        pk = T.build_policy_kwargs(cfg.get("policy_kwargs"))
        if "activation_fn" in pk:
            import torch
            assert issubclass(pk["activation_fn"], torch.nn.Module)
        T.build_hyperparams(algo, cfg.get("hyperparams"))


def test_assignments_are_yaml_values_never_code():
    assert T.parse_assignment("a=2.0") == ("a", 2.0)
    assert T.parse_assignment("flag=true") == ("flag", True)
    assert T.parse_assignment("r=[0.9, 2.0]") == ("r", [0.9, 2.0])
    assert T.parse_assignment("name=tanh") == ("name", "tanh")
    # exponents without a dot are numbers (YAML 1.1 alone would keep '3e-4' a string)
    assert T.parse_assignment("lr=3e-4") == ("lr", 3e-4)
    assert T.parse_assignment("n=[1E5, -2e+1, 1e, e5]") == ("n", [1e5, -20.0, "1e", "e5"])
    # Something that would run as Python is only a string here.
    assert T.parse_assignment("x=__import__('os').getcwd()") == ("x", "__import__('os').getcwd()")
    with pytest.raises(ValueError, match="key=value"):
        T.parse_assignment("novalue")


def test_overrides_nest_and_reject_unknown_keys():
    cfg = T.load_config("ppo")
    out = T.apply_overrides(cfg, ["forward_reward_weight=5"], ["hyperparams.gamma=0.98", "n_envs=3",
                                                                "eval.episodes=2"])
    assert out["env_kwargs"]["forward_reward_weight"] == 5
    assert out["hyperparams"]["gamma"] == 0.98 and out["n_envs"] == 3 and out["eval"]["episodes"] == 2
    assert cfg["hyperparams"]["gamma"] == T.load_config("ppo")["hyperparams"]["gamma"]
    with pytest.raises(ValueError, match="unknown config key 'lr'"):
        T.apply_overrides(cfg, [], ["lr=1"])
    with pytest.raises(ValueError, match="not a mapping"):
        T.apply_overrides(cfg, [], ["n_envs.x=1"])


def test_bad_configs_raise_clear_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo: ppo\nlearning_rate: 1\n")
    with pytest.raises(ValueError, match="unknown key"):
        T.load_config("ppo", bad)
    bad.write_text("algo: sac\n")
    with pytest.raises(ValueError, match="is for algo 'sac'"):
        T.load_config("ppo", bad)
    with pytest.raises(ValueError, match="does not exist"):
        T.load_config("ppo", tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="algo must be one of"):
        T.load_config("a2c")
    with pytest.raises(ValueError, match="activation_fn must be one of"):
        T.build_policy_kwargs({"activation_fn": "nn.Tanh"})
    with pytest.raises(ValueError, match="net_arch"):
        T.build_policy_kwargs({"net_arch": "[64, 64]"})
    with pytest.raises(ValueError, match="unknown key"):
        T.check_env_kwargs({"forward_weight": 1.0})
    with pytest.raises(ValueError, match="schedule must be"):
        T.build_hyperparams("ppo", {"learning_rate": {"schedule": "cosine", "initial": 1e-3}})
    with pytest.raises(ValueError, match="hyperparams.seed"):
        T.build_hyperparams("ppo", {"seed": 3})
    with pytest.raises(ValueError, match="action_noise.type"):
        T.build_action_noise({"type": "uniform", "sigma": 0.1}, 4)


def test_eval_settings_fill_defaults_and_refuse_bad_counts():
    from training.config import EVAL_DEFAULTS, eval_settings

    assert eval_settings(None) == {**EVAL_DEFAULTS, "n_envs": EVAL_DEFAULTS["episodes"]}
    assert eval_settings({"episodes": 10})["n_envs"] == 10      # one env per episode
    assert eval_settings({"episodes": 10, "n_envs": 1})["n_envs"] == 1
    for bad in (0, 11, 2.5, True, "4"):
        with pytest.raises(ValueError, match=r"eval.n_envs must be null or a whole number from 1 to "
                                             r"eval.episodes \(10\)"):
            eval_settings({"episodes": 10, "n_envs": bad})
    with pytest.raises(ValueError, match="eval.episodes must be a whole number >= 1"):
        eval_settings({"episodes": 0})
    assert eval_settings(None)["best_from"] == 0 and eval_settings({"best_from": 7})["best_from"] == 7
    for bad in (-1, 2.5, True, "7"):
        with pytest.raises(ValueError, match="eval.best_from must be a whole number of env steps >= 0"):
            eval_settings({"best_from": bad})
    cfg = T.load_config("ppo")
    cfg["eval"] = {**cfg["eval"], "n_envs": 20}
    with pytest.raises(ValueError, match="eval.n_envs"):
        T.check_config("ppo", cfg)


def test_schedules_and_noise():
    lr = T.build_hyperparams("ppo", {"learning_rate": {"schedule": "linear", "initial": 1e-3, "final": 1e-4}})
    sched = lr["learning_rate"]
    assert sched(1.0) == pytest.approx(1e-3) and sched(0.0) == pytest.approx(1e-4)
    assert sched(0.5) == pytest.approx(5.5e-4)
    hp = T.build_hyperparams("sac", {"train_freq": [1, "episode"]})
    assert hp["train_freq"] == (1, "episode")
    noise = T.build_action_noise({"type": "normal", "sigma": 0.2}, 4)
    assert noise().shape == (4,)


def test_backend_auto_resolves_to_the_envs_default():
    assert T.resolve_backend({"backend": "auto"})["backend"] == "compiled"
    assert T.resolve_backend({})["backend"] == "compiled"
    assert T.resolve_backend({"backend": "reference"})["backend"] == "reference"
    with pytest.raises(ValueError, match="backend must be auto or one of"):
        T.resolve_backend({"backend": "fast"})


def test_help_lists_every_field():
    res = subprocess.run([sys.executable, "-m", "training.train", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0
    import dataclasses
    for f in dataclasses.fields(T.Args):
        assert "--" + f.name.replace("_", "-") in res.stdout
    args = T.parse_args(["--algo", "sac", "--env-kwargs", "a=1", "b=2", "--no-progress-bar"])
    assert args.algo == "sac" and args.env_kwargs == ["a=1", "b=2"] and args.progress_bar is False


def test_vecnormalize_found_beside_each_kind_of_model(tmp_path):
    for name in ("best_model.zip", "best_model_vecnormalize.pkl", "model_1000_steps.zip",
                 "model_vecnormalize_1000_steps.pkl"):
        (tmp_path / name).write_bytes(b"")
    assert vecnormalize_path(tmp_path / "best_model.zip").name == "best_model_vecnormalize.pkl"
    assert vecnormalize_path(tmp_path / "model_1000_steps.zip").name == "model_vecnormalize_1000_steps.pkl"
    assert vecnormalize_path(tmp_path / "other.zip") is None


# --------------------------------------------------------------------------------------
# The comparison
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def learned_policy(tmp_path_factory) -> Path:
    """The shipped policy, or (before one is shipped) a tiny freshly trained one."""
    shipped = sorted(SHIPPED.glob("*.zip"))
    if shipped:
        return shipped[0]
    run_dir = tmp_path_factory.mktemp("tiny") / "ppo"
    run_train("ppo", run_dir, timesteps=128)
    return run_dir / "best_model.zip"


@pytest.mark.slow
def test_compare_writes_table_json_and_plots(learned_policy, tmp_path):

    out = tmp_path / "report"
    cmd = [sys.executable, "-m", "training.compare", "--policy", "pd", "--policy", f"learned={learned_policy}",
           "--episodes", "2", "--seconds", "0.5", "--out", str(out)]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    for name in ("results.md", "results.json", "bars.png", "phase_portraits.png", "stick_figures.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    data = json.loads((out / "results.json").read_text())
    assert set(data["results"]) == {"pd", "learned"}
    for r in data["results"].values():
        assert len(r["episodes"]) == 2 and r["episodes_run"] == 2
        assert 0 <= r["survived"] <= 2
        # survived counts exactly the episodes that were not ended early
        assert r["survived"] == sum(1 for ep in r["episodes"] if not ep["terminated"])
        assert "cost_of_transport" in r["mean"] and "distance" in r["mean"]
        # the bounds of a walk each gait misses: half a second is too short to measure a step
        assert "2/2 episodes without steps to measure" in r["walk"]
        assert "cadence - (60 to 150 steps/min)" in r["walk"]
    assert data["results"]["pd"]["equivariance_residual"] is None       # PD has memory
    eq = data["results"]["learned"]["equivariance_residual"]
    assert eq is not None and 0.0 < eq <= 2.0     # an untrained net is not equivariant
    md = (out / "results.md").read_text()
    assert "| `pd` |" in md and "| `learned` |" in md and "cost of transport" in md
    assert "flat-ground criteria (baselines.metrics.WALK_BOUNDS)" in md
    assert "not met: " + "; ".join(data["results"]["pd"]["walk"]) in md
    # The plots are real images.
    from PIL import Image
    for name in ("bars.png", "phase_portraits.png", "stick_figures.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 200 and im.size[1] > 100


def test_policy_specs_and_table():
    from training import compare as C

    assert C.parse_policy_spec("pd") == ("pd", "pd")
    assert C.parse_policy_spec("mine=runs/a/best_model.zip") == ("mine", "runs/a/best_model.zip")
    assert C.parse_policy_spec("runs/a/best_model.zip") == ("a/best_model.zip", "runs/a/best_model.zip")
    assert C.parse_policy_spec("runs/x=1/best_model.zip")[1] == "runs/x=1/best_model.zip"
    with pytest.raises(ValueError, match="LABEL=SPEC"):
        C.parse_policy_spec("=pd")
    results = {"pd": {"mean": {"time": 20.0, "distance": 10.0, "cost_of_transport": 0.25},
                      "std": {"time": 0.0, "distance": 0.5, "cost_of_transport": float("nan")},
                      "survived": 10, "episodes_run": 10}}
    table = C.markdown_table(results, 20.0)
    lines = table.splitlines()
    assert len(lines) == 3 and lines[2].startswith("| `pd` | 10/10 | 20.0 | 10.00 ± 0.50 |")
    assert "0.250" in lines[2] and lines[2].endswith("| - | - |")   # no residual, no walk check
    results["pd"]["walk"] = []
    assert C.markdown_table(results, 20.0).splitlines()[2].endswith("| met |")
    with pytest.raises(ValueError, match="labels must differ"):
        C.compare([("a", "pd"), ("a", "pd")], episodes=1, seconds=0.1)


def test_target_speed_reward_peaks_at_the_target():
    info = {"x_velocity": 2.0, "reward_forward": 6.0}   # weight 3, above a 1.5 m/s target
    reward, shaped = T.target_speed_reward(7.0, info, target=1.5)
    assert shaped == pytest.approx(3.0) and reward == pytest.approx(4.0)
    info = {"x_velocity": 1.0, "reward_forward": 3.0}   # below it: unchanged
    assert T.target_speed_reward(4.0, info, target=1.5) == (4.0, 3.0)
    info = {"x_velocity": -0.5, "reward_forward": -1.5}  # backwards still costs
    assert T.target_speed_reward(-0.5, info, target=1.5) == (-0.5, -1.5)
    vs = np.linspace(0.1, 3.0, 30)
    shaped = [T.target_speed_reward(0.0, {"x_velocity": v, "reward_forward": 3.0 * v}, 1.5)[1] for v in vs]
    assert vs[int(np.argmax(shaped))] == pytest.approx(1.5, abs=0.1)


def test_target_speed_env_reward_is_the_sum_of_its_terms():
    import gymnasium as gym
    import biped_env  # noqa: F401

    env = T.TargetSpeedReward(gym.make("biped_env/FiveLinkBiped-v0", forward_reward_weight=2.0), target=0.2)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(4))
    vx = info["x_velocity"]
    assert vx > 0.2  # the initial state walks at about 0.49 m/s
    assert info["reward_forward_target"] == pytest.approx(2.0 * (0.2 - (vx - 0.2)))
    assert reward == pytest.approx(info["reward_forward_target"] + info["reward_ctrl"] + info["reward_survive"])
    with pytest.raises(ValueError, match="forward_speed_target"):
        T.TargetSpeedReward(env, target=0.0)


@pytest.mark.slow
def test_a_short_run_finishes_with_an_evaluation_and_refuses_its_folder_again(tmp_path):
    """No scheduled evaluation (freq beyond the run): the final one still gives the best
    model, the curve and a finite best reward; the same folder is refused, then replaced
    with --overwrite; an unknown hyperparameter is refused before anything is written."""
    run_dir = tmp_path / "short"
    run_train("ppo", run_dir, timesteps=64, extra=["eval.freq=1000000", "checkpoint.freq=0"])
    for name in ("best_model.zip", "best_model_vecnormalize.pkl", "final_model.zip",
                 "final_model_vecnormalize.pkl", "curve.csv", "curve.png", "evaluations.npz"):
        assert (run_dir / name).is_file(), name
    record = json.loads((run_dir / "run.json").read_text())
    assert np.isfinite(record["best_mean_reward"]) and record["evaluations"] == 1
    assert record["final_mean_reward"] == record["best_mean_reward"]
    assert len(T.read_curve(run_dir / "curve.csv")["timesteps"]) == 1
    T.load_policy(run_dir / "best_model.zip")
    cmd = [sys.executable, "-m", "training.train", "--algo", "ppo", "--timesteps", "64",
           "--run-dir", str(run_dir), "--no-progress-bar", "--verbose", "0", "--set", *TINY["ppo"],
           *COMMON]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 2 and "exists and is not empty" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run(cmd + ["--overwrite"], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert len(list(run_dir.glob("events.out.tfevents.*"))) == 1  # the old run's events are gone
    bad = tmp_path / "bad"
    res = subprocess.run([*cmd[:8], str(bad), *cmd[9:], "hyperparams.gama=0.9"], cwd=ROOT,
                         capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 2 and "unknown key(s) ['gama']" in res.stderr and "gamma" in res.stderr
    assert not bad.exists()
    res = subprocess.run([*cmd[:8], str(bad), *cmd[9:], "eval.every=3"], cwd=ROOT,
                         capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 2 and "eval: unknown key(s) ['every']" in res.stderr and not bad.exists()


# --------------------------------------------------------------------------------------
# The SB3 adapter over the native vector env
# --------------------------------------------------------------------------------------
def _native_and_dummy(n: int, seed: int, max_steps: int, target: float | None):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training import make_vec_env

    kw = {"exclude_current_positions_from_observation": True, "forward_reward_weight": 3.0}
    native = make_vec_env(n, seed=seed, max_episode_steps=max_steps, forward_speed_target=target, **kw)
    dummy = DummyVecEnv([T._make_env_fn({**kw, "backend": "compiled"}, max_steps, target) for _ in range(n)])
    dummy.seed(seed)
    return native, dummy


@pytest.mark.parametrize("target", [1.3, None])
@pytest.mark.slow
def test_native_adapter_gives_the_transitions_of_a_dummy_vec_env(target):
    """Same seeds and actions (large ones, clipped by the env): the same observations,
    rewards, dones, infos (keys, values and types, terminal_observation and
    TimeLimit.truncated included) and reset infos, through falls and time limits."""
    n = 6
    native, dummy = _native_and_dummy(n, seed=3, max_steps=20, target=target)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    scale = np.array([2.0, 2.0, 2.0, 0.05, 0.05, 0.05])[:, None]  # half fall, half reach the limit
    falls = limits = 0
    for t in range(240):
        actions = (scale * rng.uniform(-1.0, 1.0, (n, 4))).astype(np.float32)
        obs_a, rew_a, done_a, info_a = native.step(actions)
        obs_b, rew_b, done_b, info_b = dummy.step(actions)
        for x, y in ((obs_a, obs_b), (rew_a, rew_b), (done_a, done_b)):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y, err_msg=f"step {t}")
        for ia, ib in zip(info_a, info_b):
            assert set(ia) == set(ib), set(ia) ^ set(ib)
            for key in ia:
                assert type(ia[key]) is type(ib[key]), key
                np.testing.assert_array_equal(ia[key], ib[key], err_msg=f"step {t} {key}")
            if "terminal_observation" in ia:
                limits += ia["TimeLimit.truncated"]
                falls += not ia["TimeLimit.truncated"]
        for ra, rb in zip(native.reset_infos, dummy.reset_infos):
            assert set(ra) == set(rb)
            for key in ra:
                np.testing.assert_array_equal(ra[key], rb[key])
    assert falls > 0 and limits > 0, (falls, limits)  # both ways of ending were compared
    # seeding again gives the first observations again, in both
    native.seed(3)
    dummy.seed(3)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    native.close()
    dummy.close()


def _assert_same_info(a, b, where):
    assert set(a) == set(b), (where, set(a) ^ set(b))
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_info(a[key], b[key], f"{where} {key}")
        else:
            assert type(a[key]) is type(b[key]), (where, key)
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{where} {key}")


def test_native_adapter_gives_the_worlds_records_of_a_dummy_vec_env():
    """Varied worlds: the reset infos hold nested records (terrain, randomization, pushes),
    which the adapter hands out per env as the single envs do, at the first reset and at
    each autoreset."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training import make_vec_env

    kw = {"exclude_current_positions_from_observation": True, "terrain": {"family": "mixed"},
          "randomize": {"mass": 0.2, "friction": [0.5, 1.0], "latency": [0, 1]},
          "pushes": {"interval": [0.1, 0.2], "impulse": [1.0, 2.0], "duration": 0.05}}
    n = 4
    native = make_vec_env(n, seed=2, max_episode_steps=15, **kw)
    dummy = DummyVecEnv([T._make_env_fn({**kw, "backend": "compiled"}, 15) for _ in range(n)])
    dummy.seed(2)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    for ra, rb in zip(native.reset_infos, dummy.reset_infos):
        assert {"terrain", "randomization", "pushes"} <= set(ra)
        _assert_same_info(ra, rb, "reset")
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(40):
        a = rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32)
        obs_a, rew_a, done_a, _ = native.step(a)
        obs_b, rew_b, done_b, _ = dummy.step(a)
        np.testing.assert_array_equal(obs_a, obs_b, err_msg=f"step {t}")
        np.testing.assert_array_equal(rew_a, rew_b, err_msg=f"step {t}")
        ended += int(done_a.sum())
        for i in np.flatnonzero(done_a):
            _assert_same_info(native.reset_infos[i], dummy.reset_infos[i], f"step {t} env {i}")
    assert ended >= n
    native.close()
    dummy.close()


def test_native_adapter_attributes_methods_and_errors():
    from training import make_vec_env

    venv = make_vec_env(4, seed=0)
    venv.reset()
    assert venv.get_attr("num_envs") == [4] * 4 and venv.get_attr("max_episode_steps", [1, 2]) == [1000] * 2
    assert venv.get_attr("render_mode") == [None] * 4 and venv.env_is_wrapped(object) == [False] * 4
    # a method of the vector env, called once for all envs
    states = venv.env_method("get_state", 2)
    assert len(states) == 4 and states[0]["t"] == 0.0
    venv.step(np.zeros((4, 4), dtype=np.float32))
    assert venv.env_method("get_state", 2)[0]["t"] == pytest.approx(0.01)
    venv.set_attr("max_episode_steps", 3)
    assert venv.get_attr("max_episode_steps") == [3] * 4
    for _ in range(2):
        *_, dones, infos = venv.step(np.zeros((4, 4), dtype=np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    with pytest.raises(ValueError, match="indices=None"):
        venv.set_attr("max_episode_steps", 5, indices=[0])
    with pytest.raises(ValueError, match="indices=None"):
        venv.env_method("get_state", 0, indices=1)
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        venv.get_images()
    venv.set_options([{"initstate": {}}, {}, {}, {}])
    with pytest.raises(ValueError, match="one set of reset options"):
        venv.reset()
    venv.close()
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(0)
    with pytest.raises(ValueError, match="compiled backend only"):
        make_vec_env(2, backend="reference")
    bad = make_vec_env(2, info_keys=("x_pos",))
    bad.reset()
    with pytest.raises(ValueError, match=r"info_keys: unknown key\(s\) \['x_pos'\]"):
        bad.step(np.zeros((2, 4), dtype=np.float32))
    few = make_vec_env(2, seed=0, info_keys=("x_position",))
    few.reset()
    *_, infos = few.step(np.zeros((2, 4), dtype=np.float32))
    assert set(infos[0]) == {"x_position", "TimeLimit.truncated"}
    with pytest.raises(ValueError, match="info_keys must be"):
        make_vec_env(2, info_keys="x_position")
    with pytest.raises(ValueError, match="forward_speed_target"):
        make_vec_env(2, forward_speed_target=-1.0)
    with pytest.raises(ValueError, match="seed"):
        make_vec_env(2, seed=-1)


def test_native_adapter_renders_one_frame_per_env():
    pytest.importorskip("PIL")
    from training import make_vec_env

    venv = make_vec_env(2, seed=0, render_mode="rgb_array")
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    tiled = venv.render()  # SB3 tiles the frames: two rows of one
    assert tiled.shape == (2 * frames[0].shape[0], frames[0].shape[1], 3)
    venv.close()


def test_thread_rule_sets_torch_and_env_threads_together(monkeypatch):
    from training import threads as TH

    assert TH.thread_plan(None, None, cores=2) == (1, 1, False)
    assert TH.thread_plan(4, None, cores=2) == (2, 1, True)       # capped at the cores
    assert TH.thread_plan(None, 2, cores=8) == (1, 2, True)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="--torch-threads"):
            TH.thread_plan(bad, None)
        with pytest.raises(ValueError, match="--env-threads"):
            TH.thread_plan(None, bad)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    assert TH.apply_thread_plan(None, None) == (1, 1) and "OMP_WAIT_POLICY" not in os.environ
    TH.apply_thread_plan(None, 2)
    assert os.environ["OMP_WAIT_POLICY"] == "passive"
    monkeypatch.setenv("OMP_WAIT_POLICY", "active")  # the user's choice stays
    TH.apply_thread_plan(2, 2)
    assert os.environ["OMP_WAIT_POLICY"] == "active"
    # the training script states the rule in its help, and the vector env defaults to one thread
    res = subprocess.run([sys.executable, "-m", "training.train", "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert "thread rule" in res.stdout and "OMP_WAIT_POLICY=passive" in res.stdout
    res = subprocess.run([sys.executable, "-m", "training.train", "--env-threads", "0"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--env-threads must be a whole number >= 1" in res.stderr
    import gymnasium as gym
    venv = gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=16, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.num_threads == 1 and not venv.unwrapped._parallel
    venv.close()


@pytest.mark.slow
def test_native_vec_env_trains_exactly_as_dummy(tmp_path):
    """The training script with vec_env native (VecMonitor, VecNormalize, the evaluation
    callback on top) learns exactly what it learns with DummyVecEnv: the same curve and the
    same final network, bit for bit."""
    a, b = tmp_path / "dummy", tmp_path / "native"
    run_train("ppo", a, seed=2, extra=["n_envs=3", "vec_env=dummy"])
    run_train("ppo", b, seed=2, extra=["n_envs=3", "vec_env=native"])
    ca, cb = T.read_curve(a / "curve.csv"), T.read_curve(b / "curve.csv")
    for key in ("timesteps", "mean_reward", "mean_ep_length", "mean_distance_m"):
        np.testing.assert_array_equal(ca[key], cb[key])
    pa, pb = final_params(a), final_params(b)
    for k in pa:
        np.testing.assert_array_equal(pa[k], pb[k])
    assert (a / "monitor.csv").read_text().count("\n") == (b / "monitor.csv").read_text().count("\n")
    record = json.loads((b / "run.json").read_text())
    assert record["torch_threads"] == 1 and record["env_threads"] == 1
    assert yaml.safe_load((b / "config.yaml").read_text())["vec_env"] == "native"


# --------------------------------------------------------------------------------------
# Sweeps with Ray Tune
# --------------------------------------------------------------------------------------
def test_sweep_values_grid_and_trial_commands():
    from training import sweep as S

    assert S.split_values("hyperparams.n_epochs=4,8") == ("hyperparams.n_epochs", [4, 8])
    assert S.split_values("policy_kwargs.net_arch=[64,64],[256, 256]") == \
        ("policy_kwargs.net_arch", [[64, 64], [256, 256]])
    assert S.split_values("a={x: 1, y: 2},null") == ("a", [{"x": 1, "y": 2}, None])
    assert S.split_values("name='a,b',c") == ("name", ["a,b", "c"])
    for bad, msg in (("novalue", "key=v1,v2"), ("a=[1,2", "unbalanced"), ("a=1,,2", "empty value")):
        with pytest.raises(ValueError, match=msg):
            S.split_values(bad)
    grid = S.trial_grid([0, 1, 2], ["hyperparams.n_epochs=4,8", "n_envs=64,256"])
    assert len(grid) == 12 and len({S.trial_name(t) for t in grid}) == 12
    assert {t["seed"] for t in grid} == {0, 1, 2}
    assert {(t["overrides"]["hyperparams.n_epochs"], t["overrides"]["n_envs"]) for t in grid} == \
        {(4, 64), (4, 256), (8, 64), (8, 256)}
    with pytest.raises(ValueError, match="given twice"):
        S.trial_grid([0], ["n_envs=1,2", "n_envs=3"])
    common = {"algo": "ppo", "config": "c.yaml", "timesteps": 100, "sets": ["eval.freq=50"],
              "env_kwargs": ["healthy_reward=2.0"], "out": "o"}
    spec = {"seed": 1, "overrides": {"policy_kwargs.net_arch": [8, 8], "hyperparams.gamma": 0.98}}
    argv = S.trial_argv(spec, common, "o/trials/x")
    args = T.parse_args(argv)
    assert args.seed == 1 and args.timesteps == 100 and args.run_dir == "o/trials/x" and args.config == "c.yaml"
    assert args.set == ["eval.freq=50", "policy_kwargs.net_arch=[8, 8]", "hyperparams.gamma=0.98"]
    assert args.env_kwargs == ["healthy_reward=2.0"]
    # the values go through the same YAML reading as a hand-written --set
    assert [T.parse_assignment(s)[1] for s in args.set[1:]] == [[8, 8], 0.98]
    rows, best = S.summarize(grid[:4], [{"best_eval_return": r, "final_distance_m": 1.0, "wall_s": 2.0}
                                        if r is not None else None for r in (1.0, 5.0, None, 3.0)])
    assert [r["status"] for r in rows] == ["done", "done", "failed", "done"]
    # seeds 0, 1 of (4, 64) average 3.0; seed 2 of (4, 64) failed; (4, 256) seed 0 has 3.0
    assert best["mean_best_eval_return"] == pytest.approx(3.0) and best["seeds"] in (1, 2)
    assert "| final distance (m) | best eval return | wall (s) |" in S.markdown(rows)


@pytest.mark.slow
def test_sweep_refuses_a_bad_config_before_starting_ray(tmp_path):
    pytest.importorskip("ray.tune")   # without it the sweep says so first (exit 2, the pip line)
    cmd = [sys.executable, "-m", "training.sweep", "--config", str(ROOT / "training/configs/ppo.yaml"),
           "--set", "hyperparams.n_epoch=1,2", "--out", str(tmp_path / "s")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "unknown key(s) ['n_epoch']" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "s").exists()
    res = subprocess.run(cmd[:5] + ["--algo", "sac"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "is for 'ppo'" in res.stderr


@pytest.mark.slow
def test_two_trial_sweep_runs_locally_and_writes_its_table(tmp_path):
    pytest.importorskip("ray.tune")
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "training.sweep", "--config", str(ROOT / "training/configs/ppo.yaml"),
           "--seeds", "0", "--set", "hyperparams.n_epochs=1,2", "--timesteps", "128", "--out", str(out),
           "--num-cpus", "2", "--base-set", *TINY["ppo"][:3], *COMMON]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    data = json.loads((out / "results.json").read_text())
    assert [t["status"] for t in data["trials"]] == ["done", "done"]
    assert {t["values"] for t in data["trials"]} == {"hyperparams.n_epochs=1", "hyperparams.n_epochs=2"}
    for t in data["trials"]:
        assert np.isfinite(t["best_eval_return"]) and np.isfinite(t["final_distance_m"]) and t["wall_s"] > 0
        run = out / "trials" / t["trial"]
        record = json.loads((run / "run.json").read_text())   # each trial is a full training run
        assert record["best_mean_reward"] == t["best_eval_return"] and (run / "final_model.zip").is_file()
        assert yaml.safe_load((run / "config.yaml").read_text())["hyperparams"]["n_epochs"] == \
            int(t["values"].rsplit("=", 1)[1])
    best = yaml.safe_load((out / "best_config.yaml").read_text())
    assert best["hyperparams"]["n_epochs"] == data["best"]["overrides"]["hyperparams.n_epochs"]
    assert "| trial | seed |" in (out / "results.md").read_text()
    assert (out / "results.csv").read_text().count("\n") == 3


def test_native_adapter_under_vecnormalize_ppo_and_the_evaluation_callback(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from training import make_vec_env

    venv = VecNormalize(VecMonitor(make_vec_env(4, seed=0, max_episode_steps=30)))
    eval_env = VecNormalize(VecMonitor(make_vec_env(2, seed=100, max_episode_steps=30)), training=False,
                            norm_reward=False)
    cb = EvalCallback(eval_env, n_eval_episodes=2, eval_freq=16, log_path=str(tmp_path), verbose=0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    model.learn(total_timesteps=256, callback=cb)
    assert len(cb.evaluations_results) >= 2 and all(len(r) == 2 for r in cb.evaluations_results)
    assert np.all(np.asarray(cb.evaluations_length) <= 30)
    # the evaluation env got the training statistics
    np.testing.assert_array_equal(eval_env.obs_rms.mean, venv.obs_rms.mean)
    assert venv.obs_rms.count > 256
    venv.close()
    eval_env.close()


def test_bench_times_collection_and_learning_of_a_training_setup():
    from training import bench as B

    model, venv, cfg = B.build("ppo", ["vec_env=native", "n_envs=2", "hyperparams.n_steps=64",
                                       "hyperparams.batch_size=32", "hyperparams.n_epochs=1",
                                       "policy_kwargs.net_arch=[8]"])
    assert cfg["vec_env"] == "native" and model.n_envs == 2
    model.learn(total_timesteps=128, progress_bar=False)
    r = B.time_learn(model, 256)
    assert r["steps"] == 256 and model.num_timesteps == 384
    assert 0 < r["collect_fraction"] < 1 and 0 < r["learner_fraction"] < 1
    assert r["collect_fraction"] + r["learner_fraction"] <= 1.0
    assert r["steps_per_s"] == pytest.approx(r["steps"] / r["wall_s"])
    # the methods are put back after timing
    assert "collect_rollouts" not in vars(model) and "train" not in vars(model)
    venv.close()
    detail = {"n_envs": 8, "vec_env": "dummy", "collect_fraction": 0.5, "learner_fraction": 0.5}
    res = {a: {"dummy8": 100.0, "native": 250.0, "dummy8_detail": detail, "native_detail": detail}
           for a in ("ppo", "sac")}
    table = B.markdown_table(res)
    assert "| PPO | native (dummy) | 8 | 250 | 50% | 50% | 2.5x |" in table
    # the old set-up is the config as shipped before: DummyVecEnv of 8, n_steps 512
    old = T.apply_overrides(T.load_config("ppo"), [], B.OLD_PPO)
    assert (old["vec_env"], old["n_envs"], old["hyperparams"]["n_steps"]) == ("dummy", 8, 512)


@pytest.mark.slow
def test_a_symmetric_residual_run_trains_and_loads_as_a_residual_policy(tmp_path):
    """mirror_coef trains with MirrorPPO (its loss logged), residual: pd wraps the envs, and
    load_policy gives back a policy that adds PD's action."""
    import gymnasium as gym

    from biped_env.tool.policies import ResidualPolicy
    run_dir = tmp_path / "sym"
    run_train("ppo", run_dir, timesteps=384,
              extra=["mirror_coef=0.5", "residual={policy: pd, scale: 0.2}"])
    assert "train/mirror_loss" in (run_dir / "progress.csv").read_text()
    policy = T.load_policy(run_dir / "final_model.zip")
    assert isinstance(policy, ResidualPolicy) and policy.scale == 0.2
    env = gym.make(T.ENV_ID)
    obs, _ = env.reset(seed=0)
    action, memory = policy.predict(obs, None, np.array([True]))
    assert action.shape == (4,) and np.all(np.abs(action) <= 1) and memory is not None


def test_compare_runs_the_suite_into_the_report(learned_policy, tmp_path, monkeypatch):
    """``--suite``: every policy through the suite's scenarios, the totals over the moderate
    ones, the tables, JSON and heat map in the report (a two-scenario suite here, so that it
    is quick: one moderate scenario and one that is not)."""
    from baselines import suite as S
    from training import compare as C

    monkeypatch.setitem(S.SUITES, "tiny", {"flat": {}, "rough_3cm": S.STANDARD["rough_3cm"]})
    out = tmp_path / "report"
    assert C.main(["--policy", "pd", "--policy", f"learned={learned_policy}", "--episodes", "1",
                   "--seconds", "0.3", "--suite", "tiny", "--suite-episodes", "2",
                   "--out", str(out)]) == 0
    data = json.loads((out / "suite.json").read_text())
    assert data["suite"] == "tiny" and data["episodes"] == 2
    assert set(data["results"]) == {"pd", "learned"}
    for name, res in data["results"].items():
        assert set(res) == {"flat", "rough_3cm"}
        t = data["totals"][name]
        rates = [res[s]["success_rate"] for s in ("flat", "rough_3cm")]
        assert t["all"] == pytest.approx(sum(rates) / 2)
        assert t["moderate"] == res["flat"]["success_rate"] == t["moderate_worst"]
        assert t["moderate_worst_scenario"] == "flat"
    assert data["results"]["pd"]["flat"]["success_rate"] == 1.0   # PD walks 20 s on flat ground
    md = (out / "results.md").read_text()
    assert "robustness suite" in md and "![suite](suite.png)" in md and "| flat |" in md
    assert "| `pd` | " in (out / "suite.md").read_text()
    from PIL import Image
    with Image.open(out / "suite.png") as im:
        assert im.size[0] > 100 and im.size[1] > 100


def test_compare_refuses_an_unknown_suite(capsys):
    from training import compare as C

    with pytest.raises(SystemExit):
        C.main(["--policy", "pd", "--suite", "nope", "--out", "unused"])
    assert "unknown suite 'nope'" in capsys.readouterr().err


def test_suite_totals():
    from baselines import suite as S

    res = {s: {"success_rate": r} for s, r in (("flat", 1.0), ("slope_up_3", 0.5), ("slope_up_6", 0.0))}
    t = S.totals(res)
    assert t == {"all": pytest.approx(0.5), "moderate": pytest.approx(0.75), "moderate_worst": 0.5,
                 "moderate_worst_scenario": "slope_up_3"}
    t = S.totals({"slope_up_6": {"success_rate": 0.25}})
    assert t["all"] == 0.25 and t["moderate_worst_scenario"] is None and math.isnan(t["moderate"])
    with pytest.raises(ValueError, match="at least one scenario"):
        S.totals({})
    assert set(S.MODERATE) <= set(S.STANDARD) and len(S.MODERATE) == 15


@pytest.mark.parametrize("best_from, run_steps", [(300, None), (10**6, 512)])
def test_best_from_keeps_early_evaluations_out_of_the_best_model(tmp_path, monkeypatch, saved_tiny_ppo,
                                                                 best_from, run_steps):
    """eval.best_from: evaluations before it are recorded but do not compete; the best model
    (and its statistics) is the best evaluation from it on, however good an earlier one was;
    one at the run's end (``run_steps``) competes even before it. The evaluation returns are
    scripted: 9, 5, 3, 4 at 128 to 512 env steps."""
    import stable_baselines3.common.callbacks as sb3_callbacks
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from training import bench as B
    from training.callbacks import _callbacks

    script = iter([9.0, 5.0, 3.0, 4.0])

    def scripted(model, env, n_eval_episodes, **kw):
        r = next(script)
        return ([r] * n_eval_episodes, [7] * n_eval_episodes) if kw.get("return_episode_rewards") else (r, 0.0)
    monkeypatch.setattr(sb3_callbacks, "evaluate_policy", scripted)
    model, venv, _ = B.build("ppo", saved_tiny_ppo[2], seed=0)
    SaveVecNormalize, GaitEvalCallback = _callbacks()
    import time
    ev = GaitEvalCallback(venv, n_eval_episodes=1, eval_freq=64, best_model_save_path=str(tmp_path),
                          log_path=str(tmp_path), verbose=0,
                          callback_on_new_best=SaveVecNormalize(str(tmp_path / "best_model_vecnormalize.pkl")),
                          curve_path=str(tmp_path / "curve.csv"), start_time=time.time(),
                          best_from=best_from, run_steps=run_steps)
    ckpt = CheckpointCallback(64, str(tmp_path / "checkpoints"), name_prefix="model")
    model.learn(total_timesteps=512, callback=CallbackList([ev, ckpt]), progress_bar=False)
    assert list(ev.evaluations_timesteps) == [128, 256, 384, 512]
    assert ev.best_timesteps == 512 and ev.best_mean_reward == 4.0      # not the 9 at 128 steps
    from stable_baselines3 import PPO
    best = PPO.load(tmp_path / "best_model.zip").policy.state_dict()
    ckpt_512 = PPO.load(tmp_path / "checkpoints" / "model_512_steps.zip").policy.state_dict()
    for k in best:
        assert np.array_equal(best[k].numpy(), ckpt_512[k].numpy()), k
    assert (tmp_path / "best_model_vecnormalize.pkl").is_file()
    venv.close()


@pytest.mark.slow
def test_a_run_that_ends_before_best_from_keeps_its_last_evaluation():
    """A run shorter than eval.best_from still has its best model: its last evaluation."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        short = Path(tmp) / "short"
        run_train("ppo", short, timesteps=256, extra=["eval.best_from=100000"])
        assert json.loads((short / "run.json").read_text())["best_model_timesteps"] == 256
        assert (short / "best_model.zip").is_file() and (short / "best_model_vecnormalize.pkl").is_file()


@pytest.mark.parametrize("folder, model, config", [
    ("symmetric", "ppo_symmetric.zip", "ppo.yaml"), ("residual", "ppo_residual.zip", "ppo_residual.yaml"),
    ("finetuned", "ppo_finetuned.zip", "ppo_robust.yaml"), ("clock", "ppo_clock.zip", "ppo_clock.yaml"),
    ("terrain", "ppo_terrain.zip", "ppo_clock_terrain.yaml"), ("gait", "ppo_gait.zip", "ppo_gait.yaml")])
def test_shipped_policies_come_from_the_shipped_configs_and_walk(folder, model, config):
    """Each shipped learned policy's run config is the shipped config file (the backend
    resolved), and the policy loads through the common loader and walks 3 s from a noisy
    start."""
    from biped_env.tool.policies import ResidualPolicy, SB3Policy
    path = SHIPPED / folder / model
    if not path.is_file():
        pytest.skip(f"{path} is not shipped")
    ran = yaml.safe_load((SHIPPED / folder / "config.yaml").read_text())
    want = yaml.safe_load((ROOT / "training" / "configs" / config).read_text())
    from training.config import eval_settings
    for cfg in (ran, want):
        cfg["env_kwargs"].pop("backend")
        cfg.pop("checkpoint")          # how often it saved, not what it learned
        cfg["eval"] = eval_settings(cfg.get("eval"))   # the defaults a run writes out
    assert ran == want
    policy = T.load_policy(path)
    from biped_env.tool.clock import ClockPolicy
    kinds = {"residual": ResidualPolicy, "clock": ClockPolicy, "terrain": ClockPolicy, "gait": ClockPolicy}
    assert type(policy) is kinds.get(folder, SB3Policy)
    from baselines import evaluate
    env = evaluate.make_env(3.0)
    ro = evaluate.rollout(policy, env, seed=4)     # the loop of every tool (PD's memory kept)
    assert not ro.terminated and ro.q.shape[0] == 301 and ro.q[-1, 0] - ro.q[0, 0] > 1.0
    env.close()


def test_init_from_loads_the_networks_and_statistics_of_a_saved_model(tmp_path, saved_tiny_ppo):
    """--init-from: a fresh model takes the saved model's parameters (policy and value nets)
    and its VecNormalize statistics; a missing file, missing statistics and networks of
    another shape are refused with what is wrong."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from training import bench as B

    a, venv_a, tiny = saved_tiny_ppo
    b, venv_b, _ = B.build("ppo", tiny, seed=1)
    assert isinstance(venv_b, VecNormalize)
    stats = T._check_init_from(str(tmp_path / "a.zip"), True)
    assert stats == tmp_path / "a_vecnormalize.pkl"
    T._start_from(b, venv_b, tmp_path / "a.zip", stats, "cpu")
    for (name, pa), pb in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(pa, pb), name
    np.testing.assert_array_equal(venv_b.obs_rms.mean, venv_a.obs_rms.mean)
    np.testing.assert_array_equal(venv_b.obs_rms.var, venv_a.obs_rms.var)
    with pytest.raises(ValueError, match="no model file"):
        T._check_init_from(str(tmp_path / "none.zip"), True)
    (tmp_path / "lone").mkdir()
    a.save(tmp_path / "lone" / "a.zip")
    with pytest.raises(ValueError, match="no VecNormalize statistics are beside"):
        T._check_init_from(str(tmp_path / "lone" / "a.zip"), True)
    assert T._check_init_from(str(tmp_path / "lone" / "a.zip"), False) is None
    c, venv_c, _ = B.build("ppo", tiny[:-1] + ["policy_kwargs.net_arch=[16]"], seed=0)
    with pytest.raises(ValueError, match="its networks do not fit this config"):
        T._start_from(c, venv_c, tmp_path / "a.zip", None, "cpu")
    for v in (venv_b, venv_c):
        v.close()


def test_bench_times_the_bare_vector_env_as_the_hosts_speed(monkeypatch):
    """The host's speed in a bench run: the bare vector env's env steps over its wall time
    (the clock counted by hand), of the envs asked for."""
    import gymnasium as gym

    from training import bench as B

    made = []
    real = gym.make_vec

    def make_vec(*args, **kwargs):
        made.append(kwargs)
        return real(*args, **kwargs)
    monkeypatch.setattr(gym, "make_vec", make_vec)
    ticks = iter(range(100))
    monkeypatch.setattr(B.time, "perf_counter", lambda: 0.1 * next(ticks))
    rate = B.vector_env_rate({"forward_reward_weight": 2.0}, 3, env_threads=1, seconds=0.45)
    # perf_counter read at 0.0 (start), then after each step 0.1, 0.2, ...: five steps reach 0.5
    assert rate == pytest.approx(5 * 3 / 0.5)
    assert made[0]["num_envs"] == 3 and made[0]["num_threads"] == 1
    assert made[0]["forward_reward_weight"] == 2.0
