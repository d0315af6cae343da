"""Train in stages with one command: each stage a run of :func:`training.train.train` that
starts from the model the stage before it ended with.

    python -m training.stages --plan training/plans/robust_walk.yaml --seed 0 --run-dir runs/robust_s0

A fine-tuning that needs its settings changed on the way (pushes of one direction first,
then both; a light gait clock, then a full one) is a chain of ``training.train
--init-from`` commands, each pointing at a model of the one before. A plan is that chain
written down once, so that the whole road is one command with one seed, and repeatable
over seeds. The plan (YAML):

.. code-block:: yaml

    algo: ppo                                   # default ppo
    config: training/configs/ppo_gait.yaml      # default: the algorithm's shipped config
    init_from: training/policies/gait/ppo_gait.zip   # the first stage's start; none: fresh networks
    set: {hyperparams.learning_rate: 3.0e-4}    # overrides of every stage (dotted key: value)
    env_kwargs: {pushes: {interval: [4.0, 6.0]}}     # env kwargs of every stage
    stages:
      - name: backward                          # a folder name (letters, digits, _ . -)
        timesteps: 4000000
        set: {phase_pushes: {direction: backward}}   # over the plan's set
        env_kwargs: {}                          # over the plan's env_kwargs
        pick: final                             # what the next stage starts from: final, best, or
                                                # {validate: [push_back_15], episodes: 20, seed: 50000,
                                                #  walk: false, from_steps: 0}
      - name: both
        timesteps: 3000000

A stage with ``imitate`` instead of ``timesteps`` trains no PPO: it searches recoveries of
the model so far (``python -m training.recovery``, one process per entry of ``searches``,
run side by side, ``processes`` at a time) and fits them into it (``python -m
training.imitate``); the next stage goes on from the fit:

.. code-block:: yaml

      - name: recoveries
        imitate:
          searches:                               # each: the --demos of one training.recovery run
            - {scenario: push_back_15, seeds: 100-115, rounds: 5, envs: 128}
            - {scenario: push_back_15, seeds: 116-131, rounds: 5, envs: 128}
          own:                                    # walks whose every step is the policy's own (--own)
            - {scenario: push_fwd_15, seeds: 100-131, rounds: 1, envs: 8}
          own_weight: 10                          # training.imitate's --own-weight, --lr, --epochs
          lr: 1.0e-4

``seeds`` is a list of reset seeds or ``FIRST-LAST``; a search's other keys are the
command's options (``rounds``, ``envs``, ``blocks``, ``block_steps``, ``after``,
``sigma``), and its draws are seeded with the plan's seed (``--search-seed``). Where the
search's seeds are split among processes matters (one generator serves a process's seeds
in turn); how many run at once does not. The stage's folder holds each search's
demonstrations and log, the fit (``best_model.zip`` with the start's statistics and config,
``imitate.json``), ``command.sh`` (the commands, to run by hand) and ``run.json`` (its
commands and wall time).

Paths in a plan (``config``, ``init_from``) are read from the working directory, as on the
command line of ``training.train`` (the shipped plans: from the repository's root).

The run folder holds ``plan.yaml`` (the plan as read), ``command.sh``, one ordinary run
folder per stage (``1_backward/``, ``2_both/``: each with its ``command.sh``, the
``training.train`` command that makes the same stage by hand), ``stages.json`` (each
stage's start, folder and wall time; the total) and the last stage's final model with its
statistics and config (``final_model.zip``, ``final_model_vecnormalize.pkl``,
``config.yaml``), which every tool loads like any run's model, and the stages' evaluation
curves joined end to end (``curve.csv``, ``curve.png``). Every stage's config is
checked before the first stage starts. ``--resume`` keeps the stages that ``stages.json``
records as done, from the same start, as the plan now writes them (the stage's mapping,
and the algorithm, config file, sets and env kwargs of the plan it trains with; a record
of before these were kept: its steps, pick and search), with their picked model on disk,
and trains again from the first one that is not: every stage after a stage trained again
is trained again. It refuses a run folder of another seed.

``pick: {validate: [SCENARIO, ...], episodes: N, seed: S}`` picks the stage's model on
held-out episodes: each of the stage's checkpoints and its final model walks ``N`` episodes
of each named scenario of the standard suite (:data:`baselines.suite.STANDARD`) from the
reset seeds ``S, S + 1, ...`` (the suite's own start at 0: set ``S`` apart from them), and
the one whose worst success rate over the scenarios is highest goes on (ties: the higher
mean, then the later model). The candidates' rates are in ``stages.json``. Why: under
pushes the success of a policy swings from checkpoint to checkpoint (35 to 100 % of one
scenario within a million steps), more than the return of the stage's evaluation shows.
``from_steps: S`` leaves out the checkpoints before ``S`` steps (the final model stays).
``walk: true`` (or ``{episodes: 3, seconds: 10}``, the defaults) scores each candidate's
gait on flat ground as well, from the same seeds (:func:`walk_check`), and a candidate that
meets every bound of a walk (:data:`baselines.metrics.WALK_BOUNDS`) ranks above every one
that does not; the stage's start is a candidate too, so a stage whose every model lost the
walk hands on the walk it started from. Why: a stage of pushes at a light clock can trade
the steps for a slide that takes pushes as well (one touchdown in 20 s), and a later stage
does not bring the steps back.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import sys
import time
from pathlib import Path
from collections.abc import Sequence
from typing import Any

from biped_env.util.atomic import atomic_write_text
from biped_env.util.checks import finite_number, known_fields

#: The keys of a plan and of each of its stages.
PLAN_KEYS = ("algo", "config", "init_from", "set", "env_kwargs", "stages")
STAGE_KEYS = ("name", "timesteps", "set", "env_kwargs", "pick", "imitate")
PICKS = ("final", "best")
VALIDATE_KEYS = ("validate", "episodes", "seed", "walk", "from_steps")
#: The keys of a validated pick's ``walk`` check, and their defaults.
WALK_DEFAULTS = {"episodes": 3, "seconds": 10.0}
#: The keys of an ``imitate`` stage's mapping, and of each of its searches (the options of
#: ``python -m training.recovery`` they set).
IMITATE_KEYS = ("searches", "own", "own_weight", "lr", "epochs", "processes")
SEARCH_KEYS = ("scenario", "seeds", "rounds", "envs", "blocks", "block_steps", "after", "sigma")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise ValueError(f"{where} must be a mapping of key: value, got {value!r}")
    return dict(value)


def read_plan(path: str | Path) -> dict[str, Any]:
    """Read a plan file and check its form (ValueError naming the field): the plan with
    every key present (``set`` and ``env_kwargs`` mappings, each stage with ``pick``)."""
    from .config import _need_yaml, _yaml_load
    _need_yaml()
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"plan file {str(p)!r} does not exist")
    try:
        plan = _yaml_load(p.read_text())
    except Exception as exc:   # yaml's errors: a file that is not YAML
        raise ValueError(f"plan {str(p)!r} is not readable YAML: {exc}") from None
    known_fields(f"plan {str(p)!r}", plan, PLAN_KEYS, kind="a YAML mapping")
    out = {"algo": plan.get("algo", "ppo"), "config": plan.get("config"), "init_from": plan.get("init_from"),
           "set": _mapping(plan.get("set"), "plan: set"),
           "env_kwargs": _mapping(plan.get("env_kwargs"), "plan: env_kwargs")}
    stages = plan.get("stages")
    if not isinstance(stages, list) or not stages:
        raise ValueError(f"plan {str(p)!r}: stages must be a non-empty list of stages")
    out["stages"], names = [], set()
    for i, stage in enumerate(stages, 1):
        where = f"plan: stage {i}"
        known_fields(where, stage, STAGE_KEYS, kind="a mapping")
        name = stage.get("name")
        if not isinstance(name, str) or not _NAME.match(name) or name in names:
            raise ValueError(f"{where}: name must be a new name of letters, digits, _ . or -, got {name!r}")
        names.add(name)
        if "imitate" in stage:
            extra = sorted(set(stage) - {"name", "imitate"})
            if extra:
                raise ValueError(f"{where} ({name}): an imitate stage trains no PPO: it takes no {extra}")
            if i == 1 and out["init_from"] is None:
                raise ValueError(f"{where} ({name}): an imitate stage needs a model to start from "
                                 f"(init_from, or a stage before it)")
            out["stages"].append({"name": name, "imitate": _check_imitate(stage["imitate"], f"{where} ({name})")})
            continue
        steps = _int(stage.get("timesteps"), 1, f"{where} ({name}): timesteps")
        pick = _check_pick(stage.get("pick", "final"), f"{where} ({name})")
        if isinstance(pick, dict) and pick["from_steps"] >= steps:
            raise ValueError(f"{where} ({name}): pick: from_steps ({pick['from_steps']}) must be below the "
                             f"stage's timesteps ({steps}), or no checkpoint is a candidate")
        out["stages"].append({"name": name, "timesteps": steps, "pick": pick,
                              "set": _mapping(stage.get("set"), f"{where} ({name}): set"),
                              "env_kwargs": _mapping(stage.get("env_kwargs"), f"{where} ({name}): env_kwargs")})
    return out


def _int(value: Any, low: int, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{where} must be an integer >= {low}, got {value!r}")
    return value


def _number(value: Any, where: str, positive: bool) -> float:
    v = finite_number(where, value)
    if not (v > 0 if positive else v >= 0):
        raise ValueError(f"{where} must be a number {'> 0' if positive else '>= 0'}, got {value!r}")
    return v


def _seeds(value: Any, where: str) -> list[int]:
    """A search's reset seeds: a list of integers >= 0, or ``FIRST-LAST`` (both included)."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", value)
        if m is None or int(m.group(1)) > int(m.group(2)):
            raise ValueError(f"{where}: seeds must be a list of integers or FIRST-LAST, got {value!r}")
        return list(range(int(m.group(1)), int(m.group(2)) + 1))
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where}: seeds must be a list of integers or FIRST-LAST, got {value!r}")
    return [_int(v, 0, f"{where}: seeds") for v in value]


def _check_imitate(spec: Any, where: str) -> dict[str, Any]:
    """An ``imitate`` stage's mapping, checked and filled in (the module's text)."""
    from baselines.suite import PUSHES, STANDARD
    known_fields(f"{where}: imitate", spec, IMITATE_KEYS, kind="a mapping")
    pushed = {n for n, sc in {**STANDARD, **PUSHES}.items() if "pushes" in sc}
    out: dict[str, Any] = {}
    for part in ("searches", "own"):
        runs = spec.get(part, [] if part == "own" else None)
        if not isinstance(runs, list) or (part == "searches" and not runs):
            raise ValueError(f"{where}: imitate: {part} must be a {'non-empty ' * (part == 'searches')}"
                             f"list of searches, got {runs!r}")
        out[part] = []
        for k, run in enumerate(runs, 1):
            at = f"{where}: imitate: {part} {k}"
            known_fields(at, run, SEARCH_KEYS, kind="a mapping")
            scenario = run.get("scenario")
            if scenario not in pushed:
                raise ValueError(f"{at}: scenario must be a suite scenario with pushes ({sorted(pushed)}), "
                                 f"got {scenario!r}")
            checked = {"scenario": scenario, "seeds": _seeds(run.get("seeds"), at)}
            for key in ("rounds", "envs", "blocks", "block_steps"):
                if key in run:
                    checked[key] = _int(run[key], 1, f"{at}: {key}")
            if "after" in run:
                checked["after"] = _int(run["after"], 0, f"{at}: after")
            if "sigma" in run:
                checked["sigma"] = _number(run["sigma"], f"{at}: sigma", positive=True)
            out[part].append(checked)
    out["own_weight"] = _number(spec.get("own_weight", 1.0), f"{where}: imitate: own_weight", positive=False)
    out["lr"] = _number(spec.get("lr", 3e-4), f"{where}: imitate: lr", positive=True)
    out["epochs"] = _int(spec.get("epochs", 300), 0, f"{where}: imitate: epochs")
    out["processes"] = _int(spec.get("processes", os.cpu_count() or 1), 1, f"{where}: imitate: processes")
    return out


def imitate_commands(spec: dict[str, Any], start: str, stage_dir: Path, seed: int) -> tuple[list[list[str]], list[str]]:
    """The ``training.recovery`` commands of an imitate stage (searches, then own walks) and
    its ``training.imitate`` command, as argument lists (after ``python -m``)."""
    searches, demos, own = [], [], []
    for part, runs in (("search", spec["searches"]), ("own", spec["own"])):
        for k, run in enumerate(runs, 1):
            path = stage_dir / f"{part}_{k}.npz"
            (demos if part == "search" else own).append(str(path))
            words = ["training.recovery", "--policy", start, "--scenario", run["scenario"],
                     "--seeds", *map(str, run["seeds"])]
            for key in ("rounds", "envs", "blocks", "block_steps", "after", "sigma"):
                if key in run:
                    words += ["--" + key.replace("_", "-"), str(run[key])]
            searches.append(words + ["--search-seed", str(seed), "--demos", str(path)])
    fit = ["training.imitate", "--model", start, "--demos", *demos, *(["--own", *own] if own else []),
           "--out", str(stage_dir), "--own-weight", str(spec["own_weight"]), "--lr", str(spec["lr"]),
           "--epochs", str(spec["epochs"]), "--overwrite"]
    return searches, fit


def run_imitate(spec: dict[str, Any], start: str, stage_dir: Path, seed: int) -> dict[str, Any]:
    """Run an imitate stage into ``stage_dir`` (emptied first): the searches side by side,
    ``spec["processes"]`` at a time, each logging to ``<name>.log``, then the fit. Returns
    its ``run.json`` record; a failed command raises RuntimeError naming its log."""
    import subprocess
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    stage_dir.mkdir(parents=True)
    searches, fit = imitate_commands(spec, start, stage_dir, seed)
    lines = [shlex.join(["python", "-m", *w]) for w in (*searches, fit)]
    atomic_write_text(stage_dir / "command.sh",
                      "# the searches (independent: run them side by side or one after another), then the fit\n"
                      + "\n".join(lines) + "\n")
    # each search logs beside its demonstrations (its last argument), the fit to fit.log
    logs = [Path(w[-1]).with_suffix(".log") for w in searches]
    t0 = time.time()

    def launch(words: list[str], log: Path) -> tuple[Any, Path, Any]:
        handle = open(log, "w")
        return subprocess.Popen([sys.executable, "-m", *words], stdout=handle, stderr=subprocess.STDOUT), log, handle

    def finish(job: tuple[Any, Path, Any]) -> None:
        proc, log, handle = job
        rc = proc.wait()
        handle.close()
        if rc != 0:
            tail = log.read_text()[-2000:]
            raise RuntimeError(f"{shlex.join(proc.args[1:])} failed (exit {rc}; {log}):\n{tail}")

    pending, running = [*zip(searches, logs), None], []   # None: the fit, once every search is done
    try:
        while pending or running:
            while pending and pending[0] is not None and len(running) < spec["processes"]:
                running.append(launch(*pending.pop(0)))
            if not running:
                pending.pop(0)
                running.append(launch(fit, stage_dir / "fit.log"))
            finish(running[0])     # waited on while still listed: an interrupt kills it too
            running.pop(0)
    finally:
        for proc, _, handle in running:
            if proc.poll() is None:
                proc.kill()
            handle.close()
    record = {"kind": "imitate", "init_from": start, "commands": lines,
              "timesteps_done": 0, "wall_s": round(time.time() - t0, 1)}
    atomic_write_text(stage_dir / "run.json", json.dumps(record, indent=2) + "\n")
    return record


def _check_pick(pick: Any, where: str) -> Any:
    """A stage's ``pick``: ``final``, ``best`` or a validation mapping (filled in)."""
    if isinstance(pick, dict):
        from baselines.suite import STANDARD
        known_fields(f"{where}: pick", pick, VALIDATE_KEYS)
        names = pick.get("validate")
        if not isinstance(names, list) or not names or any(n not in STANDARD for n in names):
            raise ValueError(f"{where}: pick: validate must be a list of the standard suite's scenarios "
                             f"({sorted(STANDARD)}), got {names!r}")
        episodes, seed = pick.get("episodes", 20), pick.get("seed", 50_000)
        from_steps = pick.get("from_steps", 0)
        for key, value, low in (("episodes", episodes, 1), ("seed", seed, 0), ("from_steps", from_steps, 0)):
            _int(value, low, f"{where}: pick: {key}")
        return {"validate": list(names), "episodes": episodes, "seed": seed, "from_steps": from_steps,
                "walk": _check_walk(pick.get("walk", False), f"{where}: pick: walk")}
    if pick not in PICKS:
        raise ValueError(f"{where}: pick must be one of {PICKS} or a mapping with validate, got {pick!r}")
    return pick


def _check_walk(walk: Any, where: str) -> dict[str, Any] | None:
    """A validated pick's ``walk``: false (none), true (the defaults) or ``{episodes,
    seconds}``; filled in."""
    if walk is False or walk is None:
        return None
    if walk is True:
        return dict(WALK_DEFAULTS)
    if not isinstance(walk, dict):
        raise ValueError(f"{where} must be true, false or a mapping of {list(WALK_DEFAULTS)}, got {walk!r}")
    known_fields(where, walk, tuple(WALK_DEFAULTS))
    episodes = _int(walk.get("episodes", WALK_DEFAULTS["episodes"]), 1, f"{where}: episodes")
    seconds = _number(walk.get("seconds", WALK_DEFAULTS["seconds"]), f"{where}: seconds", positive=True)
    if seconds < 3.0:
        raise ValueError(f"{where}: seconds must be at least 3 (a gait needs steps to measure), got {seconds}")
    return {"episodes": episodes, "seconds": seconds}


def walk_check(policy: Any, episodes: int, seconds: float, seed: int) -> list[str]:
    """What keeps ``policy`` from a walk (:func:`baselines.metrics.walk_failures`) in
    ``episodes`` episodes of ``seconds`` on flat ground from the env's noisy starts (reset
    seeds ``seed, seed + 1, ...``, as ``training.compare`` scores a gait); empty: a walk."""
    from baselines import evaluate
    from biped_env.tool.policies import policy_env_kwargs
    env = evaluate.make_env(seconds, **policy_env_kwargs(policy))
    try:
        return evaluate.walk_verdict(evaluate.evaluate(policy, env, episodes, seed), seconds,
                                     env.unwrapped.params.st)
    finally:
        env.close()


def validate_models(models: Sequence[str | Path], validate: Sequence[str], episodes: int,
                    seed: int, walk: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Each model's success rate in ``episodes`` episodes (reset seeds ``seed, seed + 1,
    ...``) of each named scenario of the standard suite: a list of ``{model, rates,
    worst, mean}``; with ``walk`` (``{episodes, seconds}``) also ``walk``, the bounds of a
    walk the model fails on flat ground (:func:`walk_check`, from the same seeds)."""
    from baselines.suite import STANDARD, run_scenario
    from biped_env.tool.policies import load_policy
    out = []
    for m in models:
        policy = load_policy(m)
        rates = {name: float(run_scenario(policy, STANDARD[name], episodes, seed=seed)["success_rate"])
                 for name in validate}
        entry = {"model": str(m), "rates": rates, "worst": min(rates.values()),
                 "mean": sum(rates.values()) / len(rates)}
        if walk is not None:
            entry["walk"] = walk_check(policy, walk["episodes"], walk["seconds"], seed)
        out.append(entry)
    return out


def _candidates(stage_dir: Path, from_steps: int = 0) -> list[Path]:
    """A stage's checkpoints of ``from_steps`` steps or more in order of their steps, then
    its final model."""
    def steps(p: Path) -> int:
        return int(re.search(r"_(\d+)_steps\.zip$", p.name).group(1))
    points = sorted((p for p in (stage_dir / "checkpoints").glob("model_*_steps.zip") if steps(p) >= from_steps),
                    key=steps)
    return [*points, stage_dir / "final_model.zip"]


def _pick_model(stage_dir: Path, pick: Any, start: str | None = None) -> tuple[Path, list[dict[str, Any]] | None]:
    """The model a stage hands on, and the validation that chose it (none for final/best).
    With a walk check the stage's ``start`` is a candidate too, and a model that walks
    ranks above every one that does not."""
    if not isinstance(pick, dict):
        return stage_dir / f"{pick}_model.zip", None
    models = _candidates(stage_dir, pick["from_steps"])
    if pick["walk"] is not None and start is not None:
        models = [Path(start), *models]
    scores = validate_models(models, pick["validate"], pick["episodes"], pick["seed"], pick["walk"])
    order = max(range(len(scores)),
                key=lambda i: (not scores[i].get("walk"), scores[i]["worst"], scores[i]["mean"], i))
    return Path(scores[order]["model"]), scores


def _assignments(values: dict[str, Any]) -> list[str]:
    """``{key: value}`` as ``key=value`` strings (the value in JSON, which YAML reads back)."""
    return [f"{k}={json.dumps(v)}" for k, v in values.items()]


def stage_args(plan: dict[str, Any], index: int, seed: int, run_dir: Path, init_from: str | None,
               **options: Any) -> Any:
    """The :class:`training.train.Args` of stage ``index`` (0-based) of ``plan``: the plan's
    overrides, then the stage's, its folder ``run_dir/<index+1>_<name>``, its start
    ``init_from``; ``options``: the other fields (threads, device, verbosity)."""
    from .train import Args
    settings = _settings(plan, index)
    return Args(algo=settings["algo"], timesteps=plan["stages"][index]["timesteps"], seed=seed,
                config=settings["config"], env_kwargs=_assignments(settings["env_kwargs"]),
                set=_assignments(settings["set"]), run_dir=str(stage_folder(plan, index, run_dir)),
                init_from=init_from, **options)


def stage_folder(plan: dict[str, Any], index: int, run_dir: Path) -> Path:
    """The folder of stage ``index`` (0-based) of ``plan`` in ``run_dir``: ``<index+1>_<name>``."""
    return Path(run_dir) / f"{index + 1}_{plan['stages'][index]['name']}"


def train_command(args: Any) -> str:
    """The ``python -m training.train`` command line that trains as ``args`` say."""
    words = ["python", "-m", "training.train", "--algo", args.algo, "--timesteps", str(args.timesteps),
             "--seed", str(args.seed)]
    if args.config is not None:
        words += ["--config", args.config]
    if args.init_from is not None:
        words += ["--init-from", args.init_from]
    words += ["--run-dir", args.run_dir]
    if args.set:
        words += ["--set", *args.set]
    if args.env_kwargs:
        words += ["--env-kwargs", *args.env_kwargs]
    return shlex.join(words)


def join_curves(run_dir: str | Path, stage_dirs: Sequence[str | Path], title: str = "") -> Path | None:
    """The stages' evaluation curves as one, ``run_dir/curve.csv`` (each stage's env steps
    and wall time after the stages before it: their ``run.json``'s ``timesteps_done`` and
    ``wall_s``) and its plot ``curve.png``; returns the csv's path (none: no curve)."""
    from .records import CURVE_FIELDS, plot_curve, read_curve, write_curve_row
    out = Path(run_dir) / "curve.csv"
    out.unlink(missing_ok=True)
    steps = wall = 0.0
    for stage in map(Path, stage_dirs):
        if (stage / "curve.csv").is_file():
            curve = read_curve(stage / "curve.csv")
            for i in range(len(curve["timesteps"])):
                row = {k: float(curve[k][i]) for k in CURVE_FIELDS}
                row["timesteps"] = int(round(row["timesteps"] + steps))
                row["wall_s"] = round(row["wall_s"] + wall, 1)
                write_curve_row(str(out), row)
        record = json.loads((stage / "run.json").read_text())
        steps += record["timesteps_done"]
        wall += record["wall_s"]
    if not out.is_file():
        return None
    plot_curve(out, out.with_suffix(".png"), title=title)
    return out


def _settings(plan: dict[str, Any], index: int) -> dict[str, Any]:
    """What stage ``index`` of ``plan`` trains with beyond its own mapping: the algorithm,
    the config file and the plan's overrides under the stage's (none for an imitate stage)."""
    stage = plan["stages"][index]
    if "imitate" in stage:
        return {}
    return {"algo": plan["algo"], "config": plan["config"], "set": {**plan["set"], **stage["set"]},
            "env_kwargs": {**plan["env_kwargs"], **stage["env_kwargs"]}}


def _comparable(stage: dict[str, Any]) -> Any:
    """A stage's mapping as JSON keeps it, less what does not change what it trains (an
    imitate stage's ``processes``)."""
    out = json.loads(json.dumps(stage))
    if isinstance(out.get("imitate"), dict):
        out["imitate"].pop("processes", None)
    if isinstance(out.get("pick"), dict):
        try:   # a record of before a key had its default, filled in as the plan's is
            out["pick"] = _check_pick(out["pick"], "recorded stage")
        except ValueError:   # a pick no plan could now write (a scenario since renamed): not the same
            pass
    return out


def _same_stage(kept: dict[str, Any], stage: dict[str, Any], settings: dict[str, Any] | None = None) -> bool:
    """Whether the recorded stage ``kept`` was trained as the plan's ``stage`` says (its
    whole mapping as read, and ``settings``, the plan's part of it: :func:`_settings`); a
    record without them: its steps, pick and search."""
    if "stage" in kept:
        same = _comparable(kept["stage"]) == _comparable(stage)
        if "settings" in kept and settings is not None:
            same = same and kept["settings"] == json.loads(json.dumps(settings))
        return same
    return all(_comparable({k: kept.get(k)}) == _comparable({k: stage.get(k)})
               for k in ("timesteps", "pick", "imitate"))


def _not_kept(kept: dict[str, Any] | None, stage: dict[str, Any], settings: dict[str, Any], start: Any,
              trained_here: bool) -> str | None:
    """Why the recorded stage ``kept`` cannot be kept on a resume, or None when it can."""
    if kept is None:
        return "no record of it"
    if trained_here:
        return "a stage before it was trained again"
    if kept.get("init_from") != start:
        return "its start differs"
    if not _same_stage(kept, stage, settings):
        return "the plan writes it otherwise"
    if not Path(kept.get("picked", "")).is_file():
        return "its picked model is not on disk"
    return None


def run_plan(plan_path: str | Path, seed: int, run_dir: str | Path, resume: bool = False,
             overwrite: bool = False, command: str | None = None, **options: Any) -> Path:
    """Train every stage of the plan at ``plan_path`` in turn (see the module's text) with
    ``options`` (:class:`training.train.Args` fields: threads, device, verbosity); return
    the run folder. ``command``: the command line for ``command.sh`` (none: no file)."""
    from biped_env.tool.policies import run_config_path, vecnormalize_path
    from .train import _check_init_from, claim_run_dir, resolve_config, train

    plan = read_plan(plan_path)
    run_dir = Path(run_dir)
    if plan["init_from"] is not None and not Path(plan["init_from"]).is_file():
        raise ValueError(f"plan: init_from: no model file {plan['init_from']!r}")
    # every stage's config checked before anything is trained (a typo in the last stage
    # fails now, not after the first ones)
    for i, stage in enumerate(plan["stages"]):
        if "imitate" in stage:
            continue
        args = stage_args(plan, i, seed, run_dir, plan["init_from"] if i == 0 else None, **options)
        cfg, _ = resolve_config(args)
        if i == 0:
            _check_init_from(args.init_from, cfg.get("normalize") is not None)
    log_path = run_dir / "stages.json"
    log = json.loads(log_path.read_text()) if resume and log_path.is_file() else {}
    if log.get("seed", seed) != seed:
        raise ValueError(f"run folder {str(run_dir)!r}: its stages.json records seed {log['seed']}, not {seed}: "
                         f"resume with --seed {log['seed']}, or give another --run-dir for seed {seed}")
    claim_run_dir(run_dir, overwrite, keep=resume,
                  choices="--resume to go on with its stages, or --overwrite to replace it")
    atomic_write_text(run_dir / "plan.yaml", Path(plan_path).read_text())
    if command is not None:
        atomic_write_text(run_dir / "command.sh", command + "\n")
    done = {s["name"]: s for s in log.get("stages", [])}
    record = {"plan": str(plan_path), "seed": seed, "stages": []}
    t0 = time.time()
    start = plan["init_from"]
    trained_here = False   # once a stage is trained anew, every stage after it is too
    for i, stage in enumerate(plan["stages"]):
        stage_dir = stage_folder(plan, i, run_dir)
        kept, settings = done.get(stage["name"]), _settings(plan, i)
        why = _not_kept(kept, stage, settings, start, trained_here)
        if why is not None:
            trained_here = True
            if kept is not None:
                print(f"training.stages: stage {stage['name']!r} is trained again: {why}", file=sys.stderr)
        if why is None:
            record["stages"].append(kept)
        elif "imitate" in stage:
            ran = run_imitate(stage["imitate"], start, stage_dir, seed)
            record["stages"].append({"name": stage["name"], "run_dir": str(stage_dir), "init_from": start,
                                     "imitate": stage["imitate"], "picked": str(stage_dir / "best_model.zip"),
                                     "wall_s": ran["wall_s"], "stage": stage})
        else:
            args = stage_args(plan, i, seed, run_dir, start, **options)
            t = time.time()
            args.overwrite = True   # a stage folder of an unfinished run is trained again
            train(args, command=train_command(args))
            trained = round(time.time() - t, 1)
            picked, scores = _pick_model(stage_dir, stage["pick"], start)
            entry = {"name": stage["name"], "run_dir": str(stage_dir), "init_from": start,
                     "timesteps": stage["timesteps"], "pick": stage["pick"], "picked": str(picked),
                     "train_s": trained, "wall_s": round(time.time() - t, 1), "stage": stage,
                     "settings": settings}
            if scores is not None:
                entry["validation"] = scores
            record["stages"].append(entry)
        record["wall_s"] = round(sum(s["wall_s"] for s in record["stages"]), 1)
        atomic_write_text(log_path, json.dumps(record, indent=2) + "\n")
        start = record["stages"][-1]["picked"]
    last = Path(start)
    shutil.copyfile(last, run_dir / "final_model.zip")
    stats = vecnormalize_path(last)
    if stats is not None:
        shutil.copyfile(stats, run_dir / "final_model_vecnormalize.pkl")
    # the config of the run the final model comes from (a pick may hand on a stage's start)
    config = run_config_path(last) or Path(record["stages"][-1]["run_dir"]) / "config.yaml"
    shutil.copyfile(config, run_dir / "config.yaml")
    join_curves(run_dir, [s["run_dir"] for s in record["stages"]],
                title=f"{Path(plan_path).stem}, seed {seed}: " + ", ".join(s["name"] for s in record["stages"]))
    record.update(final_model=str(last), this_call_s=round(time.time() - t0, 1))
    atomic_write_text(log_path, json.dumps(record, indent=2) + "\n")
    return run_dir


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.stages``: exit status 2, with the reason, for a bad plan."""
    parser = argparse.ArgumentParser(prog="python -m training.stages", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--plan", required=True, help="the plan's YAML file")
    parser.add_argument("--seed", type=int, default=0, help="seed of every stage")
    parser.add_argument("--run-dir", required=True, help="the run folder (a folder per stage inside)")
    parser.add_argument("--resume", action="store_true", help="keep the stages already trained and go on")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    parser.add_argument("--torch-threads", type=int, default=None, help="as training.train's")
    parser.add_argument("--env-threads", type=int, default=None, help="as training.train's")
    parser.add_argument("--device", default="cpu", help="torch device")
    parser.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, default=False,
                        help="show SB3's progress bar")
    parser.add_argument("--verbose", type=int, default=1, help="as training.train's")
    ns = parser.parse_args(argv)
    from .train import run_command
    command = shlex.join([Path(sys.executable).name, "-m", "training.stages",
                          *(sys.argv[1:] if argv is None else argv)])
    return run_command("python -m training.stages", ns.torch_threads, ns.env_threads, lambda: run_plan(
        ns.plan, ns.seed, ns.run_dir, resume=ns.resume, overwrite=ns.overwrite, command=command,
        torch_threads=ns.torch_threads, env_threads=ns.env_threads, device=ns.device,
        progress_bar=ns.progress_bar, verbose=ns.verbose))


__all__ = ["PLAN_KEYS", "STAGE_KEYS", "PICKS", "VALIDATE_KEYS", "IMITATE_KEYS", "SEARCH_KEYS", "read_plan",
           "stage_args", "stage_folder", "train_command", "imitate_commands", "run_imitate", "validate_models",
           "join_curves", "run_plan", "main"]

if __name__ == "__main__":
    from biped_env.util.extras import run_main
    sys.exit(run_main("python -m training.stages", main))
