"""Tests of the staged training command (training/stages.py): a plan of tiny stages run as a
user runs it, each stage against the ``training.train`` command it records."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from training import stages as S
from training import train as T

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
SHORT = {"eval.freq": 128, "eval.episodes": 1, "eval.max_episode_steps": 40, "checkpoint.freq": 0}


def _plan(tmp_path: Path, tiny: dict, **changes) -> Path:
    plan = {"algo": "ppo", "set": {**tiny, **SHORT},
            "stages": [{"name": "first", "timesteps": 128},
                       {"name": "second", "timesteps": 128, "pick": "final",
                        "set": {"hyperparams.learning_rate": 2.0e-4, "max_episode_steps": 300},
                        "env_kwargs": {"ctrl_cost_weight": 0.02}}]}
    plan.update(changes)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan, sort_keys=False))
    return path


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=600, env=ENV)


def _params(model_path: Path) -> dict[str, np.ndarray]:
    pol = T.load_policy(model_path)
    return {k: v.detach().numpy().copy() for k, v in pol.model.policy.state_dict().items()}


@pytest.mark.slow
def test_a_plan_trains_each_stage_from_the_last_and_equals_its_commands(tmp_path, tiny_ppo_sets):
    plan = _plan(tmp_path, tiny_ppo_sets)
    run = tmp_path / "run"
    res = _run("-m", "training.stages", "--plan", str(plan), "--seed", "3", "--run-dir", str(run),
               "--verbose", "0", "--torch-threads", "1", "--env-threads", "1")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    first, second = run / "1_first", run / "2_second"
    for name in ("plan.yaml", "command.sh", "stages.json", "final_model.zip", "final_model_vecnormalize.pkl",
                 "config.yaml", "1_first/final_model.zip", "2_second/final_model.zip"):
        assert (run / name).is_file(), name
    log = json.loads((run / "stages.json").read_text())
    assert [s["name"] for s in log["stages"]] == ["first", "second"]
    assert log["stages"][0]["init_from"] is None
    assert log["stages"][1]["init_from"] == str(first / "final_model.zip")
    assert log["wall_s"] == pytest.approx(sum(s["wall_s"] for s in log["stages"]), abs=0.2)
    assert json.loads((second / "run.json").read_text())["init_from"] == str((first / "final_model.zip").resolve())
    cfg1 = yaml.safe_load((first / "config.yaml").read_text())
    cfg2 = yaml.safe_load((second / "config.yaml").read_text())
    # the plan's overrides in both, the stage's only in its own
    assert cfg1["n_envs"] == cfg2["n_envs"] == 2 and cfg1["eval"]["freq"] == 128
    assert cfg2["hyperparams"]["learning_rate"] == 2.0e-4 and cfg2["max_episode_steps"] == 300
    assert cfg2["env_kwargs"]["ctrl_cost_weight"] == 0.02 and cfg1["env_kwargs"].get("ctrl_cost_weight") != 0.02
    assert cfg1["hyperparams"]["learning_rate"] != 2.0e-4
    assert (run / "final_model.zip").read_bytes() == (second / "final_model.zip").read_bytes()
    assert (run / "config.yaml").read_text() == (second / "config.yaml").read_text()
    T.load_policy(run / "final_model.zip")
    joined, parts = T.read_curve(run / "curve.csv"), [T.read_curve(d / "curve.csv") for d in (first, second)]
    done1 = json.loads((first / "run.json").read_text())["timesteps_done"]
    assert np.array_equal(joined["timesteps"], np.concatenate([parts[0]["timesteps"], parts[1]["timesteps"] + done1]))
    assert np.array_equal(joined["mean_reward"], np.concatenate([p["mean_reward"] for p in parts]))
    assert np.all(np.diff(joined["wall_s"]) > 0) and (run / "curve.png").is_file()

    # each stage is the training.train command in its command.sh: run by hand into another
    # folder, the same networks bit for bit
    for stage, start in ((first, None), (second, first / "final_model.zip")):
        words = (stage / "command.sh").read_text().split("\n")[0]
        argv = shlex.split(words)
        assert argv[:3] == ["python", "-m", "training.train"]
        again = tmp_path / f"again_{stage.name}"
        argv[argv.index("--run-dir") + 1] = str(again)
        assert ("--init-from" in argv) == (start is not None)
        res = _run(*argv[1:], "--verbose", "0", "--no-progress-bar", "--torch-threads", "1", "--env-threads", "1")
        assert res.returncode == 0, res.stderr[-3000:]
        a, b = _params(stage / "final_model.zip"), _params(again / "final_model.zip")
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), stage.name
    # the second stage moved away from the first's networks
    a, b = _params(first / "final_model.zip"), _params(second / "final_model.zip")
    assert any(not np.array_equal(a[k], b[k]) for k in a)

    # --resume with every stage done trains nothing; without it the folder is refused
    mtime = (second / "final_model.zip").stat().st_mtime_ns
    res = _run("-m", "training.stages", "--plan", str(plan), "--seed", "3", "--run-dir", str(run),
               "--verbose", "0", "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    assert (second / "final_model.zip").stat().st_mtime_ns == mtime
    assert json.loads((run / "stages.json").read_text())["stages"] == log["stages"]
    res = _run("-m", "training.stages", "--plan", str(plan), "--seed", "3", "--run-dir", str(run), "--verbose", "0")
    assert res.returncode == 2 and "exists and is not empty" in res.stderr and "Traceback" not in res.stderr


def test_a_bad_plan_is_refused_before_anything_is_written(tmp_path, tiny_ppo_sets):
    run = tmp_path / "run"
    cases = [
        (dict(stages=[]), "stages must be a non-empty list"),
        (dict(stage=[{"name": "a", "timesteps": 1}]), "unknown key(s) ['stage']"),
        (dict(stages=[{"name": "a", "timesteps": 10, "steps": 3}]), "stage 1: unknown key(s) ['steps']"),
        (dict(stages=[{"name": "a b", "timesteps": 10}]), "stage 1: name must be"),
        (dict(stages=[{"name": "a", "timesteps": 10}, {"name": "a", "timesteps": 10}]), "stage 2: name must be"),
        (dict(stages=[{"name": "a", "timesteps": 0}]), "(a): timesteps must be an integer >= 1"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": "last"}]), "(a): pick must be one of"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["push_sideways"]}}]),
         "(a): pick: validate must be a list of the standard suite's scenarios"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "episodes": 0}}]),
         "(a): pick: episodes must be an integer >= 1"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "runs": 3}}]),
         "(a): pick: unknown key(s) ['runs']"),
        (dict(stages=[{"name": "a", "timesteps": 10, "set": [1]}]), "(a): set must be a mapping"),
        (dict(init_from=str(tmp_path / "none.zip")), "init_from: no model file"),
        # a bad override of the last stage fails before the first stage trains
        (dict(stages=[{"name": "a", "timesteps": 10}, {"name": "b", "timesteps": 10,
                                                       "set": {"hyperparams.gama": 0.9}}]), "gama"),
        (dict(stages=[{"name": "a", "timesteps": 10}, {"name": "b", "timesteps": 10,
                                                       "set": {"clok.weight": 1.0}}]), "unknown config key 'clok'"),
    ]
    for changes, message in cases:
        with pytest.raises(ValueError) as info:
            S.run_plan(_plan(tmp_path, tiny_ppo_sets, **changes), 0, run)
        assert message in str(info.value), (changes, str(info.value))
        assert not run.exists()
    with pytest.raises(ValueError, match="does not exist"):
        S.read_plan(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("stages: [name: a\n")
    with pytest.raises(ValueError, match="is not readable YAML"):
        S.read_plan(tmp_path / "bad.yaml")


def test_a_stage_is_the_plan_then_the_stage(tmp_path, tiny_ppo_sets):
    plan = S.read_plan(_plan(tmp_path, tiny_ppo_sets))
    args = S.stage_args(plan, 1, 5, tmp_path / "r", "m.zip")
    assert args.run_dir == str(tmp_path / "r" / "2_second") and args.seed == 5 and args.init_from == "m.zip"
    cfg, hyper = T.resolve_config(args)
    assert hyper["learning_rate"] == 2.0e-4 and cfg["n_envs"] == 2 and cfg["env_kwargs"]["ctrl_cost_weight"] == 0.02
    cmd = S.train_command(args)
    assert T.resolve_config(T.parse_args(shlex.split(cmd)[3:]))[0] == cfg


def test_a_validated_pick_takes_the_model_that_walks_the_worst_scenario_best(tmp_path, monkeypatch,
                                                                             saved_tiny_ppo):
    stage = tmp_path / "stage"
    (stage / "checkpoints").mkdir(parents=True)
    for n in (1000, 200, 30):
        (stage / "checkpoints" / f"model_{n}_steps.zip").write_bytes(b"")
    (stage / "final_model.zip").write_bytes(b"")
    names = [p.name for p in S._candidates(stage)]
    assert names == ["model_30_steps.zip", "model_200_steps.zip", "model_1000_steps.zip", "final_model.zip"]
    table = {"model_30_steps.zip": (0.9, 0.2), "model_200_steps.zip": (0.6, 0.7),
             "model_1000_steps.zip": (0.7, 0.6), "final_model.zip": (0.6, 0.65)}

    def fake(models, validate, episodes, seed):
        assert validate == ["push_back_15", "push_fwd_15"] and episodes == 7 and seed == 123
        return [{"model": str(m), "rates": dict(zip(validate, table[Path(m).name])),
                 "worst": min(table[Path(m).name]), "mean": sum(table[Path(m).name]) / 2} for m in models]
    monkeypatch.setattr(S, "validate_models", fake)
    pick = S._check_pick({"validate": ["push_back_15", "push_fwd_15"], "episodes": 7, "seed": 123}, "x")
    picked, scores = S._pick_model(stage, pick)
    # worst 0.6 for three of them: the higher mean (0.65) of 200 and 1000, then the later one
    assert picked.name == "model_1000_steps.zip" and len(scores) == 4
    assert S._pick_model(stage, "final") == (stage / "final_model.zip", None)
    monkeypatch.undo()

    # the rates are those of the suite's own scenario run from the given seeds
    from baselines.suite import STANDARD, run_scenario
    from biped_env.tool.policies import load_policy
    scores = S.validate_models(["pd", tmp_path / "a.zip"], ["flat", "latency_1"], 2, 77)
    for spec, score in zip(["pd", tmp_path / "a.zip"], scores):
        policy = load_policy(spec)
        for name in ("flat", "latency_1"):
            assert score["rates"][name] == run_scenario(policy, STANDARD[name], 2, seed=77)["success_rate"]
        assert score["worst"] == min(score["rates"].values())
    # PD walks flat ground and falls with a step of latency (the suite's table)
    assert scores[0]["rates"] == {"flat": 1.0, "latency_1": 0.0} and scores[1]["rates"]["flat"] == 0.0


def test_the_shipped_robust_walk_comes_from_its_plan_and_walks(monkeypatch):
    """policies/robust/: its config is the shipped plan's last stage resolved, its plan the
    shipped file, its stages a chain from the plan's start; it walks 3 s from a noisy start."""
    folder = ROOT / "training" / "policies" / "robust"
    if not (folder / "ppo_robust.zip").is_file():
        pytest.skip("policies/robust is not shipped")
    monkeypatch.chdir(ROOT)
    plan_file = ROOT / "training" / "plans" / "robust_walk.yaml"
    assert (folder / "plan.yaml").read_text() == plan_file.read_text()
    plan = S.read_plan(plan_file)
    log = json.loads((folder / "stages.json").read_text())
    args = S.stage_args(plan, len(plan["stages"]) - 1, log["seed"], Path("runs"), None)
    want, _ = T.resolve_config(args)
    ran = yaml.safe_load((folder / "config.yaml").read_text())
    assert ran == yaml.safe_load(yaml.safe_dump(T._plain(want), sort_keys=False))
    assert [s["name"] for s in log["stages"]] == [s["name"] for s in plan["stages"]]
    assert log["stages"][0]["init_from"] == plan["init_from"] and Path(plan["init_from"]).is_file()
    for before, after in zip(log["stages"], log["stages"][1:]):
        assert after["init_from"] == f"{before['run_dir']}/final_model.zip"
    from baselines import evaluate
    from biped_env.tool.clock import ClockPolicy
    policy = T.load_policy(folder / "ppo_robust.zip")
    assert type(policy) is ClockPolicy
    env = evaluate.make_env(3.0)
    ro = evaluate.rollout(policy, env, seed=4)
    assert not ro.terminated and ro.q.shape[0] == 301 and ro.q[-1, 0] - ro.q[0, 0] > 2.0
    env.close()
