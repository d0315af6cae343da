"""Rollout evaluation of biped policies with gait metrics.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) ->
(action, state)`` is rolled out on ``biped_env/FiveLinkBiped-v0`` and scored with
:mod:`baselines.metrics`. Policies are named as every tool names them
(:func:`biped_env.tool.policies.load_policy`): ``pd``, ``pd-PRESET`` (a preset of
pdparams.toml, e.g. ``pd-teach``), ``cr``, a taught clustered-regression model
``.npz``/``.mat``, ``module:Class``, or an SB3 model ``.zip`` with its VecNormalize
statistics (and its run's config, for a model that :mod:`training.train` saved).

Command line (the metrics of each policy are printed as a table and written to --json):

    python -m baselines.evaluate --policy pd [--seconds 20 --episodes 10 --seed 0
        --groundp FILE --noise 0.005 --sim-dt 0.001 --healthy-z-range LOW HIGH --json out.json]

The standard robustness suite (:mod:`baselines.suite`): a fixed list of varied worlds
(slopes, rough ground, steps, pushes, friction, mass, motors, latency, noise), each
``--episodes`` episodes of 20 s through the vector env, scored by success rate, distance
and cost of transport; a Markdown table on stdout, ``--json`` the figures, ``--out DIR``
the table, the JSON and a heat map (``suite.md``, ``suite.json``, ``suite.png``):

    python -m baselines.evaluate --suite standard --policy pd --policy cr [--episodes 20
        --json out.json --out DIR]

``--groundp FILE`` is a TOML file with the ground's fields (as bipedparams.toml's [groundp]
table, at the top level or under [groundp]), e.g. ``ground = {builder = "slope", degrees = 2}``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from biped_env.tool.backend import resolve_backend
from biped_env.tool.policies import load_policy  # noqa: F401  (every tool's loader, by its old name here)
from biped_env.util.atomic import atomic_write_text

from . import metrics

ENV_ID = "biped_env/FiveLinkBiped-v0"

# Metrics shown in the table, with their units.
TABLE = (("time", "s"), ("distance", "m"), ("speed", "m/s"), ("step_length", "m"),
         ("step_period", "s"), ("cadence", "steps/min"), ("length_asymmetry", "-"),
         ("period_asymmetry", "-"), ("alternation", "-"), ("cost_of_transport", "-"),
         ("peak_moment", "N m"), ("rms_moment", "N m"), ("saturated_fraction", "-"))


@dataclass
class Rollout:
    """One episode: ``q`` (T + 1, 7), ``qd`` (T + 1, 7), ``touch`` (T + 1, 2) at each sample,
    ``moments`` (T, 4) (N m, as applied: max_torque times the clipped action), ``rewards``
    (T,), ``terminated``; st (s)."""
    q: np.ndarray
    qd: np.ndarray
    touch: np.ndarray
    moments: np.ndarray
    rewards: np.ndarray
    terminated: bool
    st: float


def rollout(policy: Any, env: gym.Env, seed: int | None = None,
            options: Mapping[str, Any] | None = None) -> Rollout:
    """Run one episode of ``policy`` on ``env`` (a FiveLinkBiped env with the full 16-value
    observation) until it terminates or is truncated, through the loop of every tool
    (:class:`biped_env.tool.rollout.Episode`: a policy whose observation space has 15
    values gets the observation without x0)."""
    from biped_env.tool.rollout import Episode

    obs, info = env.reset(seed=seed, options=dict(options) if options else None)
    if obs.shape != (16,):
        raise ValueError("rollout needs the env's full observation (exclude_current_positions_"
                         "from_observation=False)")
    ep = Episode(policy, env, obs)
    qs, qds, touch, moments, rewards = [obs[:7]], [obs[7:14]], [obs[14:16]], [], []
    while not ep.done:
        m, r, _ = ep.step()
        qs.append(ep.obs[:7])
        qds.append(ep.obs[7:14])
        touch.append(ep.obs[14:16])
        moments.append(m)
        rewards.append(r)
    return Rollout(np.array(qs), np.array(qds), np.array(touch), np.array(moments).reshape(-1, 4),
                   np.array(rewards), ep.terminated, float(env.unwrapped.params.st))


def rollout_metrics(ro: Rollout, params: Any, max_torque: float) -> dict[str, float]:
    """Gait metrics of a rollout (:func:`baselines.metrics.gait_metrics`) on a robot with
    ``params`` (:class:`biped_env.physics.params.BipedParams`)."""
    from biped_env import dynamics
    T = ro.moments.shape[0]
    tips = np.array([dynamics.tip_positions(q, params.robot) for q in ro.q[:T]]).reshape(T, 4)
    tip_x = tips[:, [0, 2]]
    # joint angles [betaL, betaR, gammaL, gammaR]: the mean rate over each hold
    rates = np.diff(ro.q[:, 3:7], axis=0) / ro.st
    out = metrics.gait_metrics(ro.q[:, 0], ro.touch[:T], tip_x, ro.moments, rates, ro.st,
                               params.robot.total_mass, params.g, max_torque)
    out["terminated"] = ro.terminated
    out["return"] = float(np.sum(ro.rewards))
    return out


def load_groundp(path: str | Path) -> dict[str, Any]:
    """The ground fields of a TOML file (top level or its [groundp] table)."""
    from biped_env.physics.params import load_toml
    d = load_toml(path)
    return dict(d["groundp"]) if "groundp" in d else d


def make_env(seconds: float, groundp: Mapping[str, Any] | None = None,
             noise: float | None = None, sim_dt: float | None = None,
             backend: str | None = None, **kwargs: Any) -> gym.Env:
    """A FiveLinkBiped env that truncates after ``seconds``."""
    import biped_env  # noqa: F401  (registers the env)
    from biped_env.physics.params import make_params
    st = kwargs.get("st") or make_params().st
    kw: dict[str, Any] = dict(kwargs)
    if groundp is not None:
        kw["groundp"] = dict(groundp)
    if noise is not None:
        kw["reset_noise_scale"] = noise
    if sim_dt is not None:
        kw["sim_dt"] = sim_dt
    if backend is not None:
        kw["backend"] = backend
    steps = int(round(seconds / st))
    if steps < 1:
        raise ValueError(f"seconds must cover at least one sample time ({st} s), got {seconds}")
    return gym.make(ENV_ID, max_episode_steps=steps, **kw)


def evaluate(policy: Any | Callable[[gym.Env], Any], env: gym.Env, episodes: int = 10,
             seed: int = 0, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Metrics of ``episodes`` rollouts (seeds seed, seed + 1, ...): ``episodes`` (a list of
    metric dicts), ``mean`` and ``std`` over them, ``wall_s``."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    base = env.unwrapped
    per = []
    t0 = time.perf_counter()
    for i in range(episodes):
        ro = rollout(policy, env, seed=seed + i, options=options)
        per.append(rollout_metrics(ro, base.params, base.max_torque))
    keys = [k for k, v in per[0].items() if isinstance(v, (int, float, bool))]
    mean = {k: float(np.nanmean([p[k] for p in per])) if not all(
        isinstance(p[k], float) and math.isnan(p[k]) for p in per) else math.nan for k in keys}
    std = {k: float(np.nanstd([p[k] for p in per])) if not math.isnan(mean[k]) else math.nan
           for k in keys}
    mean["fell"] = float(np.mean([p["terminated"] for p in per]))
    return {"episodes": per, "mean": mean, "std": std, "wall_s": time.perf_counter() - t0}


def survivors(result: Mapping[str, Any], seconds: float, st: float) -> int:
    """How many episodes of :func:`evaluate`'s ``result`` lasted ``seconds`` (samples of
    ``st``) without falling."""
    steps = int(round(seconds / st))
    return int(sum(1 for ep in result["episodes"] if not ep["terminated"] and round(ep["time"] / st) >= steps))


def walk_verdict(result: Mapping[str, Any], seconds: float, st: float) -> list[str]:
    """The bounds of a walk (:data:`baselines.metrics.WALK_BOUNDS`) that the episodes of
    :func:`evaluate`'s ``result``, of ``seconds`` each, miss
    (:func:`baselines.metrics.walk_failures`); empty: a walk."""
    unmeasured = sum(1 for ep in result["episodes"]
                     if any(metrics.is_unmeasured(ep.get(k)) for k in metrics.WALK_BOUNDS))
    return metrics.walk_failures(result["mean"], survivors(result, seconds, st), len(result["episodes"]),
                                 unmeasured)


def format_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A text table: one row per metric, one column per policy (mean +- std over episodes)."""
    names = list(results)
    rows = [["metric", "unit"] + names]
    for key, unit in TABLE + (("fell", "-"),):
        row = [key, unit]
        for n in names:
            m, s = results[n]["mean"].get(key, math.nan), results[n]["std"].get(key, math.nan)
            if s is None or (isinstance(s, float) and (math.isnan(s) or s == 0.0)):
                row.append(f"{m:.4g}")
            else:
                row.append(f"{m:.4g} +- {s:.2g}")
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows)


def _jsonable(o: Any) -> Any:
    """Plain JSON values: NaN and inf become null (JSON has neither)."""
    if isinstance(o, Mapping):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, (np.integer, np.bool_)):
        return o.item()
    return o


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append", required=True,
                    help="pd, pd-PRESET, cr, MODEL.npz, module:Class or path/to/model.zip; repeat to compare")
    ap.add_argument("--seconds", type=float, default=20.0, help="episode length (s)")
    ap.add_argument("--episodes", type=int, default=None,
                    help="episodes per policy (default 10), or per scenario with --suite (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first episode's reset noise")
    ap.add_argument("--groundp", type=str, default=None, help="TOML file with the ground's fields")
    ap.add_argument("--noise", type=float, default=None,
                    help="reset_noise_scale (default: the env's); 0 starts from the report's initial state")
    ap.add_argument("--sim-dt", type=float, default=None, help="integrator substep (s)")
    ap.add_argument("--backend", type=str, default="auto",
                    help="simulator backend; auto: the env's (compiled)")
    ap.add_argument("--healthy-z-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                    help="the env's healthy torso heights y0 (m); they are absolute, so on a long "
                         "slope widen them (e.g. -100 100): falls still end an episode through "
                         "the hip/knee and torso-angle rules")
    ap.add_argument("--json", type=str, default=None, help="write the results here")
    ap.add_argument("--suite", type=str, default=None,
                    help="run a robustness suite instead of one world: standard, or pushes (the "
                         "push ladder, 1 to 15 N s each way)")
    ap.add_argument("--out", type=str, default=None,
                    help="with --suite: write suite.md, suite.json and suite.png here")
    args = ap.parse_args(argv)
    if args.suite is not None:
        return _main_suite(args, ap)
    if args.episodes is None:
        args.episodes = 10
    try:
        from biped_env.envs.warmup import warm_up
        warm_up(resolve_backend(args.backend))  # a cold compile said, and done first
        groundp = load_groundp(args.groundp) if args.groundp else None
        extra = {} if args.healthy_z_range is None else {"healthy_z_range": tuple(args.healthy_z_range)}
        env = make_env(args.seconds, groundp, args.noise, args.sim_dt, resolve_backend(args.backend),
                       **extra)
        results = {}
        for spec in args.policy:
            policy = load_policy(spec, env)
            results[spec] = evaluate(policy, env, args.episodes, args.seed)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_table(results))
    if args.json:
        out = {"config": {**vars(args), "command": "python -m baselines.evaluate " + " ".join(
            sys.argv[1:] if argv is None else argv)}, "results": results}
        atomic_write_text(args.json, json.dumps(_jsonable(out), indent=2, allow_nan=False))
    return 0


def _main_suite(args: argparse.Namespace, ap: argparse.ArgumentParser) -> int:
    from . import suite as S
    if args.suite not in S.SUITES:
        ap.error(f"--suite: unknown suite {args.suite!r}; one of {sorted(S.SUITES)}")
    if args.episodes is None:
        args.episodes = 20
    try:
        from biped_env.envs.warmup import warm_up
        warm_up("compiled")
        env = make_env(S.SECONDS)
        policies = {spec: load_policy(spec, env) for spec in args.policy}
        out = S.run_suite(policies, args.suite, args.episodes, S.print_progress)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = out.pop("wall_s")
    table = S.markdown_table(out)
    print(table)
    for name, w in wall.items():
        print(f"{name}: {w:.1f} s", file=sys.stderr)
    if args.json:
        atomic_write_text(args.json, json.dumps(_jsonable(out), indent=2, allow_nan=False))
    if args.out:
        S.write_files(args.out, out, table + "\n\n" + "".join(
            f"{name}: {w:.1f} s wall\n" for name, w in wall.items()))
    return 0


if __name__ == "__main__":
    from biped_env.util.extras import run_main
    raise SystemExit(run_main("python -m baselines.evaluate", main))
