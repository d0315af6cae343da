"""Compare learned gaits with the PD and clustered-regression reference policies.

    python -m training.compare --policy pd --policy cr --policy training/policies/sac_walk.zip \\
        [--episodes 10 --seconds 20 --seed 0 --groundp FILE] --out reports/compare

Every policy is scored by the rollout evaluation tool (:mod:`baselines.evaluate`, its gait
metrics from :mod:`baselines.metrics`) on the same env: ``--episodes`` episodes of
``--seconds`` from the report's initial state with the env's reset noise, reset seeds
``seed, seed + 1, ...``. A policy is named as in every tool
(:func:`biped_env.tool.policies.load_policy`): ``pd``, ``pd-PRESET``, ``cr``, a taught model
``.npz``/``.mat``, ``module:Class``, or a model ``.zip`` (one saved by :mod:`training.train`
loads with its run's config and VecNormalize statistics); give it a label with
``LABEL=SPEC``. The report folder receives:

- ``results.md``: the Markdown table (mean +- std over episodes; ``survived`` counts the
  episodes that lasted the whole ``--seconds``; the last column says whether the gait meets
  the learned gaits' flat-ground criteria, :data:`baselines.metrics.WALK_BOUNDS`, or which
  bounds it misses: PD, the reference, misses the speed of 0.5 m/s by a little);
- ``results.json``: every figure, per episode and summarized, and the command;
- ``bars.png``: distance, speed and cost of transport;
- ``phase_portraits.png``: joint angle against joint rate (betaL, betaR, gammaL, gammaR)
  over the first episode of each policy;
- ``stick_figures.png``: a stick-figure strip of each gait (first episode,
  from :func:`biped_env.physics.dynamics.link_points`);
- with ``--suite standard``: ``suite.md``, ``suite.json`` and ``suite.png`` (the heat map of
  success rates), the robustness suite of :mod:`baselines.suite` run for every policy
  (``--suite-episodes`` episodes per scenario, 20 by default), its table and picture also in
  ``results.md``, with each policy's total success over the suite and over its moderate
  scenarios (:data:`baselines.suite.MODERATE`).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
from biped_env.tool.backend import resolve_backend
from biped_env.tool.policies import load_policy, policy_env_kwargs
from biped_env.util.atomic import atomic_savefig, atomic_write_text

#: Columns of the Markdown table: (metric key of baselines.metrics, header, format).
COLUMNS = (("distance", "distance (m)", "{:.2f}"), ("speed", "speed (m/s)", "{:.3f}"),
           ("step_length", "step length (m)", "{:.3f}"), ("cadence", "cadence (steps/min)", "{:.0f}"),
           ("length_asymmetry", "L/R length asym.", "{:.3f}"),
           ("period_asymmetry", "L/R period asym.", "{:.3f}"), ("alternation", "alternation", "{:.2f}"),
           ("cost_of_transport", "cost of transport", "{:.3f}"),
           ("peak_moment", "peak moment (N m)", "{:.1f}"), ("rms_moment", "RMS moment (N m)", "{:.1f}"),
           ("saturated_fraction", "saturated", "{:.3f}"))
JOINTS = ("betaL", "betaR", "gammaL", "gammaR")


def parse_policy_spec(text: str) -> tuple[str, str]:
    """``"LABEL=SPEC"`` or ``"SPEC"`` -> (label, spec); a zip's default label is its run
    folder and file name."""
    label, sep, spec = text.partition("=")
    if sep and "/" not in label:
        if not label or not spec:
            raise ValueError(f"--policy {text!r}: expected LABEL=SPEC with both non-empty")
        return label, spec
    if text.endswith(".zip"):
        p = Path(text)
        return f"{p.parent.name}/{p.name}", text
    return text, text


def compare(policies: Sequence[tuple[str, str]], episodes: int = 10, seconds: float = 20.0, seed: int = 0,
            groundp: Mapping[str, Any] | None = None, backend: str = "auto") -> dict[str, Any]:
    """Score each (label, spec) policy with :func:`baselines.evaluate.evaluate` on one env.

    Returns ``{"results": {label: evaluate's dict + survived}, "rollouts": {label: the first
    episode's baselines.evaluate.Rollout}, "params": the env's BipedParams}``.
    """
    from baselines import evaluate

    if not policies:
        raise ValueError("give at least one --policy")
    labels = [label for label, _ in policies]
    if len(set(labels)) != len(labels):
        raise ValueError(f"policy labels must differ, got {labels}; name them with LABEL=SPEC")
    env = evaluate.make_env(seconds, groundp, backend=resolve_backend(backend))
    base = env.unwrapped
    results, rollouts = {}, {}
    for label, spec in policies:
        policy = load_policy(spec, env)
        kept = policy_env_kwargs(policy)
        # a policy trained with other env settings (what it observes) runs in its own env
        penv = evaluate.make_env(seconds, groundp, backend=resolve_backend(backend), **kept) \
            if kept else env
        res = evaluate.evaluate(policy, penv, episodes, seed)
        res["spec"] = spec
        res["survived"] = evaluate.survivors(res, seconds, base.params.st)
        res["episodes_run"] = episodes
        res["walk"] = evaluate.walk_verdict(res, seconds, base.params.st)
        results[label] = res
        # The first episode again, for the plots (policy and env are deterministic for a seed).
        rollouts[label] = evaluate.rollout(policy, penv, seed=seed)
        res["equivariance_residual"] = equivariance(policy, rollouts[label])
        if penv is not env:
            penv.close()
    env.close()
    return {"results": results, "rollouts": rollouts, "params": base.params}


def equivariance(policy: Any, ro: Any) -> float | None:
    """How far a stateless learned policy is from left-right equivariant over the states of
    its rollout ``ro``: :func:`training.symmetry.equivariance_residual` (mean
    |pi(mirror(o)) - mirror(pi(o))| in action units), with a gait clock
    :func:`training.symmetry.clock_equivariance_residual` (the mirror half a stride on);
    None for a policy with memory (PD, CR, a residual on PD), whose action is not a
    function of the observation alone."""
    from biped_env.tool.clock import ClockPolicy
    from biped_env.tool.policies import SB3Policy
    from training.symmetry import clock_equivariance_residual, equivariance_residual

    obs = np.concatenate([ro.q, ro.qd, ro.touch], axis=1)[:-1]
    if isinstance(policy, ClockPolicy) and type(policy.learned) is SB3Policy:
        return clock_equivariance_residual(lambda o: policy.learned.predict(o, deterministic=True)[0], obs,
                                           np.arange(len(obs)), policy.st, policy.period)
    if type(policy) is not SB3Policy:
        return None
    return equivariance_residual(lambda o: policy.predict(o, deterministic=True)[0], obs)


def _cell(mean: float, std: float, fmt: str) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    if std is None or (isinstance(std, float) and (math.isnan(std) or std == 0.0)):
        return fmt.format(mean)
    return f"{fmt.format(mean)} ± {fmt.format(std)}"


def markdown_table(results: Mapping[str, Mapping[str, Any]], seconds: float) -> str:
    """One row per policy: survived episodes, time, then :data:`COLUMNS` (mean ± std)."""
    head = ["policy", f"survived {seconds:g} s", "time (s)"] + [h for _, h, _ in COLUMNS] + \
        ["equivariance residual", "flat-ground criteria (baselines.metrics.WALK_BOUNDS)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for label, r in results.items():
        m, s = r["mean"], r["std"]
        row = [f"`{label}`", f"{r['survived']}/{r['episodes_run']}", _cell(m["time"], s["time"], "{:.1f}")]
        row += [_cell(m.get(k, math.nan), s.get(k, math.nan), fmt) for k, _, fmt in COLUMNS]
        eq = r.get("equivariance_residual")
        row.append("-" if eq is None else f"{eq:.3f}")
        fails = r.get("walk")
        row.append("-" if fails is None else "met" if not fails else "not met: " + "; ".join(fails))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Plots (matplotlib, Agg)
# --------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_bars(results: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    """Distance, speed and cost of transport per policy (mean, error bar = std)."""
    plt = _plt()
    labels = list(results)
    fig, axes = plt.subplots(1, 3, figsize=(4 + 1.6 * len(labels) * 3 / 2, 3.6))
    for ax, (key, title) in zip(axes, (("distance", "distance (m)"), ("speed", "mean speed (m/s)"),
                                       ("cost_of_transport", "cost of transport (-)"))):
        mean = [results[l]["mean"].get(key, math.nan) for l in labels]
        std = [results[l]["std"].get(key, math.nan) for l in labels]
        x = np.arange(len(labels))
        ax.bar(x, np.nan_to_num(mean), yerr=np.nan_to_num(std), color=[f"C{i}" for i in x], capsize=3)
        ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def plot_phase_portraits(rollouts: Mapping[str, Any], path: Path, skip_s: float = 2.0) -> None:
    """Joint angle against its rate for [betaL, betaR, gammaL, gammaR], after ``skip_s`` of
    start-up (the whole run if it is shorter)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    for i, (label, ro) in enumerate(rollouts.items()):
        k0 = int(round(skip_s / ro.st))
        k0 = k0 if ro.q.shape[0] > k0 + 10 else 0
        for j, ax in enumerate(axes):
            ax.plot(ro.q[k0:, 3 + j], ro.qd[k0:, 3 + j], lw=0.7, color=f"C{i}", label=label, alpha=0.8)
    for j, ax in enumerate(axes):
        ax.set_xlabel(f"{JOINTS[j]} (rad)")
        ax.set_ylabel(f"d{JOINTS[j]}/dt (rad/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"joint phase portraits (first episode, after {skip_s:g} s of start-up where it is "
                 f"longer)", fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def plot_stick_figures(rollouts: Mapping[str, Any], params: Any, path: Path, t0: float = 4.0,
                       window_s: float = 2.0, every_s: float = 0.1) -> None:
    """A strip of stick figures per policy: the robot every ``every_s`` over ``window_s``
    from ``t0`` (earlier if the run is shorter), drawn at its true x over the ground."""
    from biped_env import dynamics

    plt = _plt()
    gx, gy = np.asarray(params.groundp.ground)[:, 0], np.asarray(params.groundp.ground)[:, 1]
    frames = {}
    for label, ro in rollouts.items():
        T = ro.q.shape[0]
        k_every = max(int(round(every_s / ro.st)), 1)
        k_win = int(round(window_s / ro.st))
        k0 = min(int(round(t0 / ro.st)), max(T - 1 - k_win, 0))
        ks = list(range(k0, min(k0 + k_win, T - 1) + 1, k_every))
        frames[label] = (ks, [dynamics.link_points(ro.q[k], params.robot) for k in ks], ro.st)
    # One row per policy, all at the same scale (metres per inch) so the gaits compare.
    spans = {l: (min(p[:, 0].min() for p in pts) - 0.3, max(p[:, 0].max() for p in pts) + 0.3)
             for l, (_, pts, _) in frames.items()}
    width = max(hi - lo for lo, hi in spans.values())
    fig, axes = plt.subplots(len(frames), 1, figsize=(1.1 * width + 1.0, 2.6 * len(frames)), squeeze=False)
    for ax, (label, (ks, pts, st)) in zip(axes[:, 0], frames.items()):
        for j, p in enumerate(pts):
            shade = 0.25 + 0.75 * j / max(len(pts) - 1, 1)
            c = (0.1, 0.2 + 0.5 * (1 - shade), 0.8 * shade)  # later frames darker blue
            ax.plot(p[[0, 2], 0], p[[0, 2], 1], color=c, lw=2.0)                # torso
            ax.plot(p[[2, 3, 4], 0], p[[2, 3, 4], 1], color=c, lw=1.2)          # left leg
            ax.plot(p[[2, 5, 6], 0], p[[2, 5, 6], 1], color=c, lw=1.2, ls="--")  # right leg
        lo, hi = spans[label]
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * width, mid + 0.5 * width
        sel = (gx >= lo - 0.2) & (gx <= hi + 0.2)
        ax.plot(gx[sel], gy[sel], color="0.3", lw=1)
        ax.set_xlim(lo, hi)
        ax.set_ylim(min(gy[sel].min() if sel.any() else 0.0, 0.0) - 0.1, 2.0)
        ax.set_aspect("equal")
        ax.set_title(f"{label}: t = {ks[0] * st:.1f} to {ks[-1] * st:.1f} s, every {every_s:g} s "
                     f"(solid: left leg, dashed: right)", fontsize=9)
        ax.set_xlabel("x (m)")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
def run_suite(policies: Sequence[tuple[str, str]], suite: str, episodes: int,
              backend: str = "auto") -> dict[str, Any]:
    """The robustness suite ``suite`` for each (label, spec) policy
    (:func:`baselines.suite.run_suite`), with each policy's ``totals``: the mean success
    rate over all scenarios (``all``) and over the moderate ones (``moderate``), and the
    lowest success rate of a moderate scenario (``moderate_worst``)."""
    from baselines import evaluate
    from baselines import suite as S

    env = evaluate.make_env(S.SECONDS, backend=resolve_backend(backend))
    loaded = {label: load_policy(spec, env) for label, spec in policies}
    env.close()
    out = S.run_suite(loaded, suite, episodes, S.print_progress)
    out["totals"] = {name: S.totals(res) for name, res in out["results"].items()}
    return out


def suite_totals_table(out: Mapping[str, Any]) -> str:
    """Each policy's total success over the suite and over its moderate scenarios."""
    lines = ["| policy | success, all scenarios | success, moderate scenarios | worst moderate scenario | wall (s) |",
             "|---|---:|---:|---:|---:|"]
    for name, t in out["totals"].items():
        lines.append(f"| `{name}` | {100 * t['all']:.1f} % | {100 * t['moderate']:.1f} % | "
                     f"{100 * t['moderate_worst']:.0f} % ({t['moderate_worst_scenario']}) | "
                     f"{out['wall_s'][name]:.0f} |")
    return "\n".join(lines)


def write_report(out: Path, comparison: Mapping[str, Any], seconds: float, command: str,
                 config: Mapping[str, Any], suite: Mapping[str, Any] | None = None) -> str:
    """Write results.md, results.json and the plots into ``out`` (and the suite's files when
    ``suite`` is given, :func:`run_suite`'s result); return the table."""
    from baselines import suite as S
    from baselines.evaluate import _jsonable

    out.mkdir(parents=True, exist_ok=True)
    results = comparison["results"]
    table = markdown_table(results, seconds)
    md = ["# Gait comparison", "", f"`{command}`", "", table, "",
          "Mean ± std over episodes; cost of transport = sum |M · joint rate| dt / (m g distance); "
          "equivariance residual: mean |pi(mirror(o)) - mirror(pi(o))| (action units) over the first "
          "episode's states, for the policies without memory.",
          "", "![bars](bars.png)", "", "![phase portraits](phase_portraits.png)", "",
          "![stick figures](stick_figures.png)", ""]
    if suite is not None:
        suite_table = S.markdown_table(suite)
        md += [f"## The {suite['suite']} robustness suite (version {suite['version']}, "
               f"{suite['episodes']} episodes a scenario)", "",
               "An episode succeeds when it has not fallen at 20 s and has walked at least "
               f"{S.MIN_DISTANCE:g} m; the moderate scenarios: {', '.join(S.MODERATE)}.", "",
               suite_totals_table(suite), "", suite_table, "", "![suite](suite.png)", ""]
        S.write_files(str(out), suite, suite_totals_table(suite) + "\n\n" + suite_table + "\n")
    atomic_write_text(out / "results.md", "\n".join(md))
    atomic_write_text(out / "results.json", json.dumps(_jsonable({"command": command, "config": dict(config),
                                                                  "results": results}), indent=2, allow_nan=False))
    plot_bars(results, out / "bars.png")
    plot_phase_portraits(comparison["rollouts"], out / "phase_portraits.png")
    plot_stick_figures(comparison["rollouts"], comparison["params"], out / "stick_figures.png")
    return table


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append", required=True, metavar="[LABEL=]SPEC",
                    help="pd, pd-PRESET, cr, MODEL.npz, module:Class or RUN/best_model.zip; repeat to compare")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per policy (reset seeds seed, seed + 1, ...)")
    ap.add_argument("--seconds", type=float, default=20.0, help="episode length (s)")
    ap.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    ap.add_argument("--groundp", type=str, default=None, help="TOML file with the ground's fields")
    ap.add_argument("--backend", type=str, default="auto", help="simulator backend; auto: the env's (compiled)")
    ap.add_argument("--suite", type=str, default=None,
                    help="also run this robustness suite (baselines.suite: 'standard') for every policy")
    ap.add_argument("--suite-episodes", type=int, default=20, help="episodes per suite scenario")
    ap.add_argument("--out", type=str, required=True, help="report folder")
    args = ap.parse_args(argv)
    command = shlex.join(["python", "-m", "training.compare", *(sys.argv[1:] if argv is None else argv)])
    from baselines.suite import SUITES
    if args.suite is not None and args.suite not in SUITES:
        ap.error(f"--suite: unknown suite {args.suite!r}; one of {sorted(SUITES)}")
    if args.suite_episodes < 1:
        ap.error(f"--suite-episodes must be >= 1, got {args.suite_episodes}")
    from biped_env.util.extras import require
    require("matplotlib", "drawing the comparison's plots")  # before any episode is run
    try:
        from biped_env.envs.warmup import warm_up
        warm_up(resolve_backend(args.backend))  # a cold compile said, and done first
        from baselines.evaluate import load_groundp
        groundp = load_groundp(args.groundp) if args.groundp else None
        specs = [parse_policy_spec(p) for p in args.policy]
        comparison = compare(specs, args.episodes, args.seconds, args.seed, groundp, args.backend)
        suite = None if args.suite is None else run_suite(specs, args.suite, args.suite_episodes,
                                                          args.backend)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = write_report(Path(args.out), comparison, args.seconds, command,
                         {**vars(args), "backend_used": resolve_backend(args.backend)}, suite)
    if suite is not None:
        print(suite_totals_table(suite))
    print(table)
    print(f"report: {args.out}/results.md")
    return 0


if __name__ == "__main__":
    from biped_env.util.extras import run_main
    raise SystemExit(run_main("python -m training.compare", main))
