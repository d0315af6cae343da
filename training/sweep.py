"""Sweeps of ``training.train`` runs with Ray Tune, on this machine or a Ray cluster.

    python -m training.sweep --config training/configs/ppo.yaml --seeds 0 1 2 \\
        --set hyperparams.n_epochs=4,8 --set hyperparams.batch_size=2048,8192 \\
        --timesteps 1000000 --out sweeps/ppo_epochs [--address auto]

One trial per combination of a seed and one value of each ``--set`` (here 3 x 2 x 2 = 12),
each a full ``training.train`` run (its run folder under ``OUT/trials/<trial>`` on the node
that ran it). ``--set key=v1,v2`` splits at the commas outside brackets, each value read as
YAML like ``training.train --set`` (``net_arch=[64,64],[256,256]`` is two values). Ray
starts on this machine unless ``--address`` names a cluster (``auto``: the one this machine
belongs to; ``ray://host:10001``: a remote one); the sources go to the workers with Ray's
``working_dir`` there (``--no-upload`` where every node has the project installed), and on
this machine through ``PYTHONPATH``. Each trial imports ``biped_env`` (which registers the
env) in its worker, so nothing is to be done on the nodes but installing.

OUT gets ``results.md`` and ``results.csv`` (a row per trial: seed, values, final distance,
best evaluation return, wall time, status), ``results.json`` and ``best_config.yaml`` (the
config with the values whose mean best evaluation return over the seeds is highest).
Needs the ``ray`` extra: ``pip install -e ".[train,ray]"``.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any
from collections.abc import Sequence

from biped_env.util.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parent.parent
RESULT_FIELDS = ("trial", "seed", "values", "final_distance_m", "best_eval_return", "final_eval_return",
                 "timesteps", "wall_s", "status")


def split_values(text: str) -> tuple[str, list[Any]]:
    """``"key=v1,v2"`` -> (key, [v1, v2]): split at commas outside brackets and quotes, each
    value read as YAML (never code)."""
    from .train import parse_assignment

    if "=" not in text:
        raise ValueError(f"--set: expected key=v1,v2,..., got {text!r}")
    key, raw = text.split("=", 1)
    parts, depth, quote, cur = [], 0, None, ""
    for ch in raw:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        cur += ch
    parts.append(cur)
    if depth != 0 or quote:
        raise ValueError(f"--set {key}: unbalanced brackets or quotes in {raw!r}")
    if any(not p.strip() for p in parts):
        raise ValueError(f"--set {key}: an empty value in {raw!r}")
    values = [parse_assignment(f"{key}={p}")[1] for p in parts]
    return key.strip(), values


def trial_grid(seeds: Sequence[int], sets: Sequence[str]) -> list[dict[str, Any]]:
    """One trial spec per (seed, value of each --set): {"seed", "overrides": {key: value}}."""
    axes = [split_values(s) for s in sets]
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        raise ValueError(f"--set: a key is given twice in {keys}")
    if not seeds:
        raise ValueError("--seeds: give at least one seed")
    trials = []
    for values in itertools.product(*[v for _, v in axes]):
        for seed in seeds:
            trials.append({"seed": int(seed), "overrides": dict(zip(keys, values))})
    return trials


def _assignment(key: str, value: Any) -> str:
    """``key=value`` with the value written as YAML (flow style), for training.train --set."""
    import yaml
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    if text.endswith("\n..."):
        text = text[:-4].strip()
    return f"{key}={text}"


def trial_argv(spec: dict[str, Any], common: dict[str, Any], run_dir: str) -> list[str]:
    """The ``training.train`` command line of one trial."""
    argv = ["--algo", common["algo"], "--config", common["config"], "--timesteps", str(common["timesteps"]),
            "--seed", str(spec["seed"]), "--run-dir", run_dir, "--overwrite", "--no-progress-bar",
            "--verbose", "0"]
    sets = list(common["sets"]) + [_assignment(k, v) for k, v in spec["overrides"].items()]
    if sets:
        argv += ["--set", *sets]
    if common["env_kwargs"]:
        argv += ["--env-kwargs", *common["env_kwargs"]]
    return argv


def run_trial(config: dict[str, Any]) -> dict[str, Any]:
    """A Ray Tune trial: one ``training.train`` run, its figures reported to Tune."""
    import biped_env  # noqa: F401  (registers the env in this worker)

    from . import train as T

    spec, common = config["trial"], config["common"]
    out = Path(common["out"]) / "trials" / trial_name(spec)
    argv = trial_argv(spec, common, str(out))
    sys.argv = ["training.train", *argv]  # so that the run's command.sh is the equivalent command
    t = time.time()
    run_dir = T.train(T.parse_args(argv))
    record = json.loads((Path(run_dir) / "run.json").read_text())
    metrics = {"final_distance_m": record["final_mean_distance_m"], "best_eval_return": record["best_mean_reward"],
               "final_eval_return": record["final_mean_reward"], "timesteps": record["timesteps_done"],
               "wall_s": round(time.time() - t, 1), "run_dir": str(run_dir)}
    from ray import tune
    tune.report(metrics)
    return metrics


def trial_name(spec: dict[str, Any]) -> str:
    parts = [f"s{spec['seed']}"] + [f"{k.split('.')[-1]}={v}" for k, v in spec["overrides"].items()]
    name = "_".join(parts)
    return "".join(c if c.isalnum() or c in "=._-" else "-" for c in name)[:120]


def summarize(trials: list[dict[str, Any]], results: list[dict[str, Any] | None]) -> tuple[list[dict], dict]:
    """Rows of the results table, and the best value combination (highest mean best
    evaluation return over its seeds, among trials that finished)."""
    rows = []
    for spec, r in zip(trials, results):
        row = {"trial": trial_name(spec), "seed": spec["seed"],
               "values": ", ".join(f"{k}={v}" for k, v in spec["overrides"].items()) or "(config)",
               "status": "done" if r else "failed"}
        for f in ("final_distance_m", "best_eval_return", "final_eval_return", "timesteps", "wall_s"):
            row[f] = None if not r else r.get(f)
        rows.append(row)
    groups: dict[str, list[float]] = {}
    overrides: dict[str, dict] = {}
    for spec, row in zip(trials, rows):
        if row["best_eval_return"] is not None:
            groups.setdefault(row["values"], []).append(float(row["best_eval_return"]))
            overrides[row["values"]] = spec["overrides"]
    if not groups:
        return rows, {}
    best = max(groups, key=lambda k: statistics.mean(groups[k]))
    return rows, {"values": best, "overrides": overrides[best], "mean_best_eval_return": statistics.mean(groups[best]),
                  "seeds": len(groups[best])}


def markdown(rows: list[dict[str, Any]]) -> str:
    def fmt(v, spec):
        return "-" if v is None else format(v, spec)
    lines = ["| trial | seed | values | final distance (m) | best eval return | wall (s) | status |",
             "|---|---:|---|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['trial']} | {r['seed']} | {r['values']} | {fmt(r['final_distance_m'], '.2f')} | "
                     f"{fmt(r['best_eval_return'], '.1f')} | {fmt(r['wall_s'], '.1f')} | {r['status']} |")
    return "\n".join(lines) + "\n"


def sweep(args: argparse.Namespace) -> tuple[Path, int]:
    """Run the sweep ``args`` describe; return the output folder and how many trials failed."""
    import yaml

    from . import train as T

    config = Path(args.config).resolve()
    if not config.is_file():
        raise ValueError(f"--config {args.config!r} does not exist")
    with open(config) as fh:
        algo = (yaml.safe_load(fh) or {}).get("algo", args.algo)
    if args.algo is not None and args.algo != algo:
        raise ValueError(f"--algo {args.algo!r} but {args.config!r} is for {algo!r}")
    if algo is None:
        raise ValueError(f"{args.config!r} has no algo key: give --algo")
    trials = trial_grid(args.seeds, args.set)
    # every trial's config is checked here, before Ray starts
    for spec in trials:
        sets = list(args.base_set) + [_assignment(k, v) for k, v in spec["overrides"].items()]
        cfg = T.apply_overrides(T.load_config(algo, config), args.env_kwargs, sets)
        T.check_config(algo, cfg)
        T.check_env_kwargs(T.resolve_backend(cfg.get("env_kwargs") or {}))
    if args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    common = {"algo": algo, "config": str(config), "timesteps": args.timesteps, "sets": list(args.base_set),
              "env_kwargs": list(args.env_kwargs), "out": str(out)}

    import ray
    from ray import tune

    if args.address is None:
        path = os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
        runtime_env = {"env_vars": {"PYTHONPATH": path}}
        ray.init(num_cpus=args.num_cpus, runtime_env=runtime_env, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    else:
        runtime_env = {} if args.no_upload else {
            "working_dir": str(ROOT), "excludes": [".git", "runs", "sweeps", ".ci-venv", "**/__pycache__",
                                                   "training/policies", "docs"]}
        ray.init(address=args.address, runtime_env=runtime_env, log_to_driver=False)
    try:
        trainable = tune.with_resources(run_trial, {"cpu": args.cpus_per_trial})
        tuner = tune.Tuner(
            trainable,
            param_space={"trial": tune.grid_search(trials), "common": common},
            tune_config=tune.TuneConfig(max_concurrent_trials=args.max_concurrent,
                                        trial_dirname_creator=lambda t: trial_name(t.config["trial"])),
            run_config=tune.RunConfig(name=out.name, storage_path=str(out / "ray"), verbose=0,
                                      failure_config=tune.FailureConfig(fail_fast=False)))
        grid = tuner.fit()
        by_name: dict[str, dict] = {}
        for result in grid:
            if result.error is None and result.metrics:
                by_name[trial_name(result.config["trial"])] = result.metrics
            elif result.error is not None:
                print(f"trial {trial_name(result.config['trial'])} failed: {result.error}", file=sys.stderr)
    finally:
        ray.shutdown()
    results = [by_name.get(trial_name(spec)) for spec in trials]
    rows, best = summarize(trials, results)
    table = markdown(rows)
    if best:
        table_end = (f"\nbest: {best['values']} (mean best eval return {best['mean_best_eval_return']:.1f} "
                     f"over {best['seeds']} seed(s))\n")
    else:
        table_end = "\nno trial finished\n"
    atomic_write_text(out / "results.md", table + table_end)
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=RESULT_FIELDS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "results.csv", buf.getvalue())
    record = {"algo": algo, "config": str(config), "timesteps": args.timesteps, "trials": rows,
              "best": best}
    atomic_write_text(out / "results.json", json.dumps(record, indent=2) + "\n")
    if best:
        sets = list(args.base_set) + [_assignment(k, v) for k, v in best["overrides"].items()]
        best_cfg = T.apply_overrides(T.load_config(algo, config), args.env_kwargs, sets)
        atomic_write_text(out / "best_config.yaml", f"# best of the sweep in {out.name}: {best['values']}\n"
                          + yaml.safe_dump(T._plain(best_cfg), sort_keys=False))
    print(table)
    if best:
        print(f"best: {best['values']}; config in {out / 'best_config.yaml'}")
    return out, sum(r["status"] != "done" for r in rows)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.sweep", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", required=True, help="training config YAML (its algo key gives the algorithm)")
    p.add_argument("--algo", default=None, choices=("ppo", "sac", "td3"), help="needed only if the config has no algo")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="one trial per seed and value combination")
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=V1,V2",
                   help="a swept config key and its values")
    p.add_argument("--base-set", nargs="+", action="extend", default=[], metavar="KEY=V",
                   help="config overrides for every trial (as training.train --set)")
    p.add_argument("--env-kwargs", nargs="+", action="extend", default=[], metavar="K=V",
                   help="gym.make kwargs for every trial")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="env steps per trial")
    p.add_argument("--out", default="sweeps/sweep", help="output folder (tables, best config, run folders)")
    p.add_argument("--address", default=None, help="Ray cluster address; none: start Ray on this machine")
    p.add_argument("--no-upload", action="store_true", help="with --address: the nodes have the project installed")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (none: all)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs Ray reserves for each trial")
    p.add_argument("--max-concurrent", type=int, default=None, help="trials at once (none: as the CPUs allow)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from biped_env.util.extras import require
    for module in ("yaml", "torch", "stable_baselines3"):
        require(module, "python -m training.sweep")
    try:
        import ray.tune  # noqa: F401
    except ImportError:
        print('python -m training.sweep needs Ray Tune, in the ray extra: pip install "biped-env[train,ray]"',
              file=sys.stderr)
        return 2
    try:
        out, failed = sweep(args)
    except ValueError as exc:
        print(f"python -m training.sweep: error: {exc}", file=sys.stderr)
        return 2
    if failed:
        print(f"python -m training.sweep: {failed} trial(s) failed (their errors above; the table in {out} "
              f"has the others)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
