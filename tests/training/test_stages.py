"""Tests of the staged training command (training/stages.py): a plan of tiny stages run as a
user runs it, each stage against the ``training.train`` command it records."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import zipfile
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
    from training.imitate import policy_parts
    model, _, _ = policy_parts(T.load_policy(model_path))   # through a clock's wrapper
    return {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()}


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
    # another seed's resume is refused before anything is touched
    res = _run("-m", "training.stages", "--plan", str(plan), "--seed", "4", "--run-dir", str(run),
               "--verbose", "0", "--resume")
    assert res.returncode == 2 and "records seed 3, not 4: resume with --seed 3" in res.stderr
    assert (second / "final_model.zip").stat().st_mtime_ns == mtime
    # the first stage as the plan now writes it (a plan-wide set under it) is trained again on
    # --resume, and so is the second, whose start has changed under the same file name
    edited = yaml.safe_load(plan.read_text())
    edited["set"]["hyperparams.learning_rate"] = 1.0e-4
    plan.write_text(yaml.safe_dump(edited, sort_keys=False))
    first_mtime = (first / "final_model.zip").stat().st_mtime_ns
    res = _run("-m", "training.stages", "--plan", str(plan), "--seed", "3", "--run-dir", str(run),
               "--verbose", "0", "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "stage 'first' is trained again: the plan writes it otherwise" in res.stderr
    assert "stage 'second' is trained again: a stage before it was trained again" in res.stderr
    assert (first / "final_model.zip").stat().st_mtime_ns != first_mtime
    assert (second / "final_model.zip").stat().st_mtime_ns != mtime
    assert yaml.safe_load((first / "config.yaml").read_text())["hyperparams"]["learning_rate"] == 1.0e-4
    again = json.loads((run / "stages.json").read_text())["stages"]
    assert again[0]["settings"]["set"]["hyperparams.learning_rate"] == 1.0e-4


def test_resume_keeps_a_stage_only_as_the_plan_writes_it():
    stage = {"name": "a", "timesteps": 10, "pick": "final", "set": {"clock.weight": 0.3}, "env_kwargs": {}}
    kept = {"name": "a", "timesteps": 10, "pick": "final", "stage": json.loads(json.dumps(stage))}
    assert S._same_stage(kept, stage)
    for key, value in (("timesteps", 11), ("pick", "best"), ("set", {"clock.weight": 0.6}),
                       ("env_kwargs", {"pushes": None})):
        assert not S._same_stage(kept, {**stage, key: value}), key
    # a record from before stages were recorded whole: its steps and pick
    legacy = {"name": "a", "timesteps": 10, "pick": "final"}
    assert S._same_stage(legacy, stage) and not S._same_stage(legacy, {**stage, "timesteps": 12})
    # a validated pick recorded before it had walk and from_steps is the same pick with their defaults
    old_pick = {"validate": ["flat"], "episodes": 20, "seed": 50000}
    assert S._same_stage({**legacy, "pick": old_pick}, {**stage, "pick": S._check_pick(old_pick, "x")})
    # a recorded pick that no plan could now write is another stage, not an error
    gone = {"validate": ["push_sideways"], "episodes": 20, "seed": 50000}
    assert not S._same_stage({**legacy, "pick": gone}, {**stage, "pick": S._check_pick(old_pick, "x")})
    # the plan's part: its sets and env kwargs under the stage's, the config, the algorithm
    settings = {"algo": "ppo", "config": "c.yaml", "set": {"clock.weight": 0.3}, "env_kwargs": {}}
    kept["settings"] = json.loads(json.dumps(settings))
    assert S._same_stage(kept, stage, settings)
    for key, value in (("set", {"clock.weight": 0.3, "hyperparams.n_epochs": 5}), ("config", "d.yaml"),
                       ("algo", "sac"), ("env_kwargs", {"st": 0.02})):
        assert not S._same_stage(kept, stage, {**settings, key: value}), key
    # how many searches run at once does not change an imitate stage
    search = {"searches": [{"scenario": "push_back_15", "seeds": [1, 2]}], "own": [], "processes": 2}
    imitate = {"name": "r", "imitate": search}
    assert S._same_stage({"stage": imitate}, {"name": "r", "imitate": {**search, "processes": 8}})
    assert not S._same_stage({"stage": imitate}, {"name": "r", "imitate": {**search, "own_weight": 5}})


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
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "from_steps": -1}}]),
         "(a): pick: from_steps must be an integer >= 0"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "walk": {"runs": 2}}}]),
         "(a): pick: walk: unknown key(s) ['runs']"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "walk": {"seconds": 1}}}]),
         "(a): pick: walk: seconds must be at least 3"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "walk": {"episodes": 0}}}]),
         "(a): pick: walk: episodes must be an integer >= 1"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "walk": "yes"}}]),
         "(a): pick: walk must be true, false or a mapping of ['episodes', 'seconds'], got 'yes'"),
        (dict(stages=[{"name": "a", "timesteps": 10, "pick": {"validate": ["flat"], "from_steps": 10}}]),
         "(a): pick: from_steps (10) must be below the stage's timesteps (10)"),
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

    def fake(models, validate, episodes, seed, walk=None):
        assert validate == ["push_back_15", "push_fwd_15"] and episodes == 7 and seed == 123 and walk is None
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


def test_a_walk_check_ranks_every_walk_first_and_keeps_the_start_in_the_running(tmp_path, monkeypatch):
    stage = tmp_path / "stage"
    (stage / "checkpoints").mkdir(parents=True)
    for n in (1000, 2000, 3000):
        (stage / "checkpoints" / f"model_{n}_steps.zip").write_bytes(b"")
    (stage / "final_model.zip").write_bytes(b"")
    assert [p.name for p in S._candidates(stage, 2000)] == ["model_2000_steps.zip", "model_3000_steps.zip",
                                                            "final_model.zip"]
    start = tmp_path / "start.zip"
    # (rate, fails of the walk): the best rates slide, one checkpoint walks
    table = {"start.zip": (0.2, []), "model_2000_steps.zip": (0.5, []),
             "model_3000_steps.zip": (0.9, ["cadence 21 (60 to 150 steps/min)"]),
             "final_model.zip": (0.8, ["cadence - (60 to 150 steps/min)"])}
    seen = []

    def fake(models, validate, episodes, seed, walk=None):
        seen.append(([Path(m).name for m in models], walk))
        return [{"model": str(m), "rates": {"push_back_15": table[Path(m).name][0]},
                 "worst": table[Path(m).name][0], "mean": table[Path(m).name][0],
                 **({"walk": table[Path(m).name][1]} if walk else {})} for m in models]
    monkeypatch.setattr(S, "validate_models", fake)
    pick = S._check_pick({"validate": ["push_back_15"], "walk": True, "from_steps": 2000}, "x")
    assert pick["walk"] == S.WALK_DEFAULTS
    picked, _ = S._pick_model(stage, pick, str(start))
    assert picked.name == "model_2000_steps.zip"
    assert seen[-1] == (["start.zip", "model_2000_steps.zip", "model_3000_steps.zip", "final_model.zip"],
                        S.WALK_DEFAULTS)
    # every model of the stage lost the walk: the start goes on
    table["model_2000_steps.zip"] = (0.5, ["period asymmetry 0.200 (at most 0.05)"])
    assert S._pick_model(stage, pick, str(start))[0] == start
    # without the walk check the start is not a candidate, and the rates alone rank
    plain = S._check_pick({"validate": ["push_back_15"], "from_steps": 2000}, "x")
    assert plain["walk"] is None and S._pick_model(stage, plain, str(start))[0].name == "model_3000_steps.zip"
    assert seen[-1][0] == ["model_2000_steps.zip", "model_3000_steps.zip", "final_model.zip"]
    assert S._check_pick({"validate": ["flat"], "walk": {"seconds": 6}}, "x")["walk"] == {"episodes": 3,
                                                                                        "seconds": 6.0}
    # a first stage from fresh networks has no start to keep: its own models alone
    table["model_2000_steps.zip"] = (0.5, [])
    assert S._pick_model(stage, pick, None)[0].name == "model_2000_steps.zip"
    assert seen[-1][0] == ["model_2000_steps.zip", "model_3000_steps.zip", "final_model.zip"]


def test_the_walk_check_is_the_metrics_of_the_compare_tool(monkeypatch):
    """walk_check scores as training.compare does (the same episodes, the same bounds)."""
    from baselines.metrics import walk_failures
    from biped_env.tool.policies import load_policy
    from training.compare import compare
    got = S.walk_check(load_policy("pd"), 2, 4.0, 7)
    res = compare([("pd", "pd")], episodes=2, seconds=4.0, seed=7)["results"]["pd"]
    assert res["survived"] == 2 and got == res["walk"] == walk_failures(res["mean"], 2, 2)


def _shipped(monkeypatch, name: str, model: str, plan_name: str):
    """A shipped plan's policy folder: skipped when absent; its plan.yaml must be the plan
    file; returns the folder, the plan and the folder's run record."""
    folder = ROOT / "training" / "policies" / name
    if not (folder / model).is_file():
        pytest.skip(f"policies/{name} is not shipped")
    monkeypatch.chdir(ROOT)
    plan_file = ROOT / "training" / "plans" / plan_name
    assert (folder / "plan.yaml").read_text() == plan_file.read_text()
    plan = S.read_plan(plan_file)
    log = json.loads((folder / "stages.json").read_text())
    assert [s["name"] for s in log["stages"]] == [s["name"] for s in plan["stages"]]
    return folder, plan, log


def _ran_as_planned(folder: Path, plan: dict, log: dict, k: int) -> None:
    """The folder's config.yaml is that of the plan's stage k, resolved."""
    want, _ = T.resolve_config(S.stage_args(plan, k, log["seed"], Path("runs"), None))
    ran = yaml.safe_load((folder / "config.yaml").read_text())
    assert ran == yaml.safe_load(yaml.safe_dump(T._plain(want), sort_keys=False))


def _walks_3s(path: Path) -> None:
    """The clock policy at ``path`` walks 3 s (over 2 m) from a noisy start."""
    from baselines import evaluate
    from biped_env.tool.clock import ClockPolicy
    policy = T.load_policy(path)
    assert type(policy) is ClockPolicy
    env = evaluate.make_env(3.0)
    ro = evaluate.rollout(policy, env, seed=4)
    assert not ro.terminated and ro.q.shape[0] == 301 and ro.q[-1, 0] - ro.q[0, 0] > 2.0
    env.close()


def test_the_shipped_robust_walk_comes_from_its_plan_and_walks(monkeypatch):
    """policies/robust/: its config is the shipped plan's last stage resolved, its plan the
    shipped file, its stages a chain from the plan's start; it walks 3 s from a noisy start."""
    folder, plan, log = _shipped(monkeypatch, "robust", "ppo_robust.zip", "robust_walk.yaml")
    _ran_as_planned(folder, plan, log, len(plan["stages"]) - 1)
    assert log["stages"][0]["init_from"] == plan["init_from"] and Path(plan["init_from"]).is_file()
    for before, after in zip(log["stages"], log["stages"][1:]):
        assert after["init_from"] == f"{before['run_dir']}/final_model.zip"
    _walks_3s(folder / "ppo_robust.zip")


def test_the_shipped_walk_from_scratch_comes_from_its_plan_and_walks(monkeypatch):
    """policies/robust_scratch/: its plan the shipped plan from scratch, its stages that plan's
    from fresh networks, each from the model the one before handed on; its model seed 0's
    record's; its config that of the stage its model came from, resolved from the plan; it
    walks 3 s from a noisy start."""
    folder, plan, log = _shipped(monkeypatch, "robust_scratch", "ppo_robust_scratch.zip",
                                 "robust_from_scratch.yaml")
    assert log["stages"][0]["init_from"] is None and plan["init_from"] is None
    for before, after in zip(log["stages"], log["stages"][1:]):
        assert after["init_from"] == before["picked"], after["name"]
    assert log["final_model"] == log["stages"][-1]["picked"] and log["seed"] == 0
    # the shipped model is seed 0's record's final model: the same networks and statistics
    record = ROOT / "training" / "results" / "robust_scratch" / "seed0"
    with zipfile.ZipFile(folder / "ppo_robust_scratch.zip") as a, zipfile.ZipFile(record / "final_model.zip") as b:
        assert a.read("policy.pth") == b.read("policy.pth")
    assert (folder / "ppo_robust_scratch_vecnormalize.pkl").read_bytes() == \
        (record / "final_model_vecnormalize.pkl").read_bytes()
    # the stage that made the final model, and the config it ran with
    k = next(i for i, s in enumerate(log["stages"]) if log["final_model"].startswith(s["run_dir"] + "/"))
    assert "imitate" not in plan["stages"][k]
    _ran_as_planned(folder, plan, log, k)
    _walks_3s(folder / "ppo_robust_scratch.zip")


GAIT = ROOT / "training" / "policies" / "gait" / "ppo_gait.zip"
SEARCH = {"rounds": 2, "envs": 16, "blocks": 4, "after": 40}


def _imitate_plan(tmp_path: Path) -> Path:
    plan = {"config": "training/configs/ppo_gait.yaml", "init_from": str(GAIT),
            "set": {"vec_env": "native", "n_envs": 2, "hyperparams.n_steps": 64, "hyperparams.batch_size": 32,
                    "hyperparams.n_epochs": 1, "clock.ramp": None, "reward_terms.energy_ramp": None,
                    "eval.best_from": 0, **SHORT},
            "stages": [{"name": "recoveries",
                        "imitate": {"searches": [{"scenario": "push_back_15", "seeds": "100-101", **SEARCH},
                                                 {"scenario": "push_back_15", "seeds": [102], **SEARCH}],
                                    "own": [{"scenario": "push_fwd_15", "seeds": [100], "rounds": 1, "envs": 2,
                                             "blocks": 4, "after": 40}],
                                    "own_weight": 10, "lr": 1.0e-4, "epochs": 5}},
                       {"name": "after", "timesteps": 128}]}
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan, sort_keys=False))
    return path


@pytest.mark.slow
def test_an_imitate_stage_fits_its_searches_and_equals_its_commands(tmp_path):
    if not GAIT.is_file():
        pytest.skip("policies/gait is not shipped")
    run = tmp_path / "run"
    res = _run("-m", "training.stages", "--plan", str(_imitate_plan(tmp_path)), "--seed", "3", "--run-dir",
               str(run), "--verbose", "0", "--torch-threads", "1", "--env-threads", "1")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    fit, after = run / "1_recoveries", run / "2_after"
    for name in ("search_1.npz", "search_2.npz", "own_1.npz", "search_1.log", "fit.log", "best_model.zip",
                 "best_model_vecnormalize.pkl", "config.yaml", "imitate.json", "command.sh", "run.json"):
        assert (fit / name).is_file(), name
    log = json.loads((run / "stages.json").read_text())
    first, second = log["stages"]
    assert first["init_from"] == str(GAIT) and first["picked"] == str(fit / "best_model.zip")
    assert first["imitate"]["searches"][0]["seeds"] == [100, 101] and first["imitate"]["processes"] >= 1
    assert second["init_from"] == str(fit / "best_model.zip")
    assert json.loads((after / "run.json").read_text())["init_from"] == str((fit / "best_model.zip").resolve())
    record = json.loads((fit / "imitate.json").read_text())
    assert record["own_weight"] == 10 and record["epochs"] == 5 and record["corrected_steps"] > 0
    # the fit moved the gait's networks; its statistics are the gait's
    a, b = _params(GAIT), _params(fit / "best_model.zip")
    assert any(not np.array_equal(a[k], b[k]) for k in a if "log_std" not in k)
    assert (fit / "best_model_vecnormalize.pkl").read_bytes() == \
        (GAIT.parent / "ppo_gait_vecnormalize.pkl").read_bytes()
    # the joined curve: the fit adds no steps, only its time
    joined, part = T.read_curve(run / "curve.csv"), T.read_curve(after / "curve.csv")
    assert np.array_equal(joined["timesteps"], part["timesteps"])
    assert np.allclose(joined["wall_s"], part["wall_s"] + first["wall_s"], atol=0.11)

    # command.sh run by hand into another folder: the same demonstrations and fit
    lines = [ln for ln in (fit / "command.sh").read_text().splitlines() if ln and not ln.startswith("#")]
    assert len(lines) == 4 and all("--search-seed 3" in ln for ln in lines[:3])
    again = tmp_path / "again"
    again.mkdir()
    for line in lines:
        argv = [w.replace(str(fit), str(again)) for w in shlex.split(line)]
        res = _run(*argv[1:])
        assert res.returncode == 0, res.stderr[-3000:]
    for name in ("search_1.npz", "search_2.npz", "own_1.npz"):
        x, y = np.load(fit / name), np.load(again / name)
        assert all(np.array_equal(x[k], y[k]) for k in x.files), name
    a, b = _params(fit / "best_model.zip"), _params(again / "best_model.zip")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_bad_imitate_stage_is_refused(tmp_path):
    good = {"searches": [{"scenario": "push_back_15", "seeds": [1]}]}
    cases = [
        ([{"name": "a", "imitate": good, "timesteps": 10}], str(GAIT), "takes no ['timesteps']"),
        ([{"name": "a", "imitate": good}], None, "needs a model to start from"),
        ([{"name": "a", "imitate": {**good, "rounds": 3}}], str(GAIT), "imitate: unknown key(s) ['rounds']"),
        ([{"name": "a", "imitate": {"searches": []}}], str(GAIT), "searches must be a non-empty list"),
        ([{"name": "a", "imitate": {"searches": [{"scenario": "flat", "seeds": [1]}]}}], str(GAIT),
         "scenario must be a suite scenario with pushes"),
        ([{"name": "a", "imitate": {"searches": [{"scenario": "push_back_15", "seeds": "5-2"}]}}], str(GAIT),
         "seeds must be a list of integers or FIRST-LAST"),
        ([{"name": "a", "imitate": {"searches": [{"scenario": "push_back_15", "seeds": [1], "rnds": 2}]}}],
         str(GAIT), "searches 1: unknown key(s) ['rnds']"),
        ([{"name": "a", "imitate": {"searches": [{"scenario": "push_back_15", "seeds": [1], "envs": 0}]}}],
         str(GAIT), "envs must be an integer >= 1"),
        ([{"name": "a", "imitate": {**good, "lr": 0}}], str(GAIT), "lr must be a number > 0"),
    ]
    for stages, init_from, message in cases:
        path = tmp_path / "plan.yaml"
        path.write_text(yaml.safe_dump({"init_from": init_from, "stages": stages}))
        with pytest.raises(ValueError) as info:
            S.read_plan(path)
        assert message in str(info.value), (stages, str(info.value))
    # the commands: the options named, the plan's seed as the search's seed
    spec = S._check_imitate({**good, "own": [{"scenario": "push_fwd_15", "seeds": "3-4", "block_steps": 2}]}, "x")
    searches, fitting = S.imitate_commands(spec, "m.zip", tmp_path, 7)
    assert searches[1][:6] == ["training.recovery", "--policy", "m.zip", "--scenario", "push_fwd_15", "--seeds"]
    assert searches[1][6:] == ["3", "4", "--block-steps", "2", "--search-seed", "7", "--demos",
                               str(tmp_path / "own_1.npz")]
    assert fitting[fitting.index("--own") + 1] == str(tmp_path / "own_1.npz")
    # a command that fails stops the stage, naming its log; nothing runs on after it
    with pytest.raises(RuntimeError, match=r"failed \(exit 2; .*search_1\.log\)") as info:
        S.run_imitate(S._check_imitate(good, "x"), str(tmp_path / "missing.zip"), tmp_path / "stage", 0)
    assert "training.recovery" in str(info.value) and not (tmp_path / "stage" / "fit.log").exists()


def test_the_plan_from_scratch_ends_in_the_robust_plans_stages(monkeypatch):
    """plans/robust_from_scratch.yaml: read as a plan; its first stage is configs/ppo_gait.yaml
    as it is, and its last three stages train with the configs of plans/robust_walk.yaml's
    three stages, the first two with harder and closer phase pushes and the last exactly;
    from its fast stage on, its picks keep a walk."""
    monkeypatch.chdir(ROOT)
    scratch = S.read_plan(ROOT / "training" / "plans" / "robust_from_scratch.yaml")
    robust = S.read_plan(ROOT / "training" / "plans" / "robust_walk.yaml")
    assert scratch["init_from"] is None and [s["name"] for s in scratch["stages"]][-3:] == \
        [s["name"] for s in robust["stages"]]
    assert "imitate" in scratch["stages"][2]
    gait = S.stage_args(scratch, 0, 0, Path("runs"), None)
    assert gait.set == [] and gait.env_kwargs == [] and scratch["stages"][0]["pick"] == "best"
    n = len(scratch["stages"])
    for k in range(3):
        a = T.resolve_config(S.stage_args(scratch, n - 3 + k, 0, Path("runs"), None))[0]
        b = T.resolve_config(S.stage_args(robust, k, 0, Path("runs"), None))[0]
        if k < 2:
            assert b["phase_pushes"]["impulse"] == [8.0, 18.0] and b["phase_pushes"]["gap"] == [2.0, 4.0]
            assert a["phase_pushes"] == {**b["phase_pushes"], "impulse": [10.0, 20.0], "gap": [1.5, 3.0]}
            a, b = {**a, "phase_pushes": None}, {**b, "phase_pushes": None}
        assert a == b, robust["stages"][k]["name"]
    # from the fast stage on, each stage hands on a model that still walks
    picks = [s["pick"] for s in scratch["stages"][n - 4:]]
    assert all(p["walk"] == {"episodes": 2, "seconds": 10.0} and p["validate"] == ["push_back_15", "push_fwd_15"]
               for p in picks)
    assert [p["from_steps"] for p in picks] == [5_000_000, 0, 0, 0]
