"""The standard robustness suite: a fixed, versioned, seeded list of varied worlds.

``python -m baselines.evaluate --suite standard --policy pd --policy cr [--episodes 20]
[--json out.json] [--out DIR]`` runs every scenario of :data:`STANDARD` for each policy:
``--episodes`` episodes of :data:`SECONDS` s from the report's initial state with the
env's default reset noise (episode e reset with seed :data:`SEED` + e), all episodes of a
scenario stepped together in one vector env, the policy predicting for all of them in one
call. An episode **succeeds** when it has not fallen at 20 s and its torso has walked at
least :data:`MIN_DISTANCE` (2 m). Per scenario and policy: the success rate, the mean
distance walked (m, all episodes, up to a fall) and the mean cost of transport of the
successful episodes (sum over the joints of |moment x joint rate| dt over m g distance,
the moments as the motors apply them; NaN where none succeeded).

``--suite pushes`` runs the push ladder (:data:`PUSHES`) the same way: the standard
suite's pushes from 1 to 15 N s each way, to find the largest push a policy walks through.

Changing a scenario changes :data:`VERSION` (adding one to the push ladder changes none).
"""

from __future__ import annotations

import json
import math
import time
from typing import Any
from collections.abc import Mapping

import numpy as np

#: The suite's version: bump it with any change to the scenarios or the rules.
VERSION = 1
SECONDS = 20.0
MIN_DISTANCE = 2.0
SEED = 0

_OBS_NOISE = [0.01] * 7 + [0.05] * 7 + [0.0, 0.0]   # rad (and m) / rad/s (and m/s); not the sensors


def _push(direction: str, impulse: float) -> dict[str, Any]:
    return {"pushes": {"interval": (3.0, 5.0), "impulse": (impulse, impulse), "duration": 0.1,
                       "direction": direction}}


#: The standard scenarios: name -> the env's keyword arguments.
STANDARD: dict[str, dict[str, Any]] = {
    "flat": {},
    "slope_up_3": {"terrain": {"family": "slope", "degrees": 3.0}},
    "slope_down_3": {"terrain": {"family": "slope", "degrees": -3.0}},
    "slope_up_6": {"terrain": {"family": "slope", "degrees": 6.0}},
    "slope_down_6": {"terrain": {"family": "slope", "degrees": -6.0}},
    "rough_1cm": {"terrain": {"family": "rough", "amplitude": 0.01}},
    "rough_2cm": {"terrain": {"family": "rough", "amplitude": 0.02}},
    "rough_3cm": {"terrain": {"family": "rough", "amplitude": 0.03}},
    "steps_up_2cm": {"terrain": {"family": "steps", "height": 0.02}},
    "steps_down_2cm": {"terrain": {"family": "steps", "height": -0.02}},
    "steps_up_4cm": {"terrain": {"family": "steps", "height": 0.04}},
    "steps_down_4cm": {"terrain": {"family": "steps", "height": -0.04}},
    "push_fwd_15": _push("forward", 15.0),
    "push_back_15": _push("backward", 15.0),
    "push_fwd_30": _push("forward", 30.0),
    "push_back_30": _push("backward", 30.0),
    "friction_low": {"randomize": {"friction": 0.5}},          # mus 0.6, muk 0.3
    "friction_very_low": {"randomize": {"friction": 1.0 / 3.0}},   # mus 0.4, muk 0.2
    "mass_plus_15": {"randomize": {"mass": (1.15, 1.15)}},
    "mass_minus_15": {"randomize": {"mass": (0.85, 0.85)}},
    "weak_motors": {"randomize": {"motor_strength": 0.7}},
    "latency_1": {"randomize": {"latency": 1}},
    "latency_2": {"randomize": {"latency": 2}},
    "obs_noise": {"randomize": {"obs_noise": _OBS_NOISE}},
}
#: The impulses (N s) of the push ladder, :data:`PUSHES` (10 and 12 N s were added later: the
#: other rungs are as they were, so their earlier results still compare).
PUSH_LADDER = (1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 12.0, 15.0)
#: The push ladder (``--suite pushes``): the standard suite's pushes (every 3 to 5 s for
#: 0.1 s on the torso's centre of mass) from 1 to 15 N s forward and backward, to find the
#: largest push a policy walks through; its 15 N s scenarios are the standard ones.
PUSHES: dict[str, dict[str, Any]] = {
    f"push_{short}_{i:g}": _push(direction, i)
    for short, direction in (("fwd", "forward"), ("back", "backward")) for i in PUSH_LADDER}
SUITES = {"standard": STANDARD, "pushes": PUSHES}
#: The standard suite's moderate scenarios: the worlds a walking policy should handle
#: (its success there is the first thing to compare); the others are the hard ones.
MODERATE = ("flat", "slope_up_3", "slope_down_3", "rough_1cm", "rough_2cm", "steps_up_2cm",
            "steps_down_2cm", "push_fwd_15", "push_back_15", "friction_low", "mass_plus_15",
            "mass_minus_15", "weak_motors", "latency_1", "obs_noise")


#: Threads of the vector env's kernel: one, which on a 2-core machine that other jobs keep
#: busy ran the suite's 20 envs 6 times faster than numba's threads (2.9 against 18.8 ms a
#: step of PD on flat ground); None: numba's default.
NUM_THREADS = 1


def run_scenario(policy: Any, kwargs: Mapping[str, Any], episodes: int,
                 seconds: float = SECONDS, seed: int = SEED,
                 num_threads: int | None = NUM_THREADS) -> dict[str, Any]:
    """``episodes`` episodes of ``policy`` in the world ``kwargs``, stepped together in one
    vector env; returns the per-episode ``success``, ``fell``, ``distance`` and
    ``cost_of_transport`` lists and the scenario's ``success_rate``, ``distance`` and
    ``cost_of_transport``."""
    import gymnasium as gym

    import biped_env  # noqa: F401  (registers the env)
    from biped_env.envs import compiled as _kernel

    from biped_env.tool.policies import policy_env_kwargs

    # the settings the policy was trained with (what it observes, its moment scale), then
    # the scenario's world
    kwargs = {**policy_env_kwargs(policy), **kwargs}
    steps = int(round(seconds / 0.01))
    env = gym.make_vec(biped_env.ENV_ID, num_envs=episodes, vectorization_mode="vector_entry_point",
                       max_episode_steps=steps, num_threads=num_threads, **kwargs)
    u = env.unwrapped
    if abs(u.params.st * steps - seconds) > 1e-9:
        raise ValueError(f"seconds ({seconds}) must be a whole number of steps of {u.params.st} s")
    n = episodes
    obs, _ = env.reset(seed=[seed + e for e in range(n)])
    drop_x0 = getattr(getattr(policy, "observation_space", None), "shape", (16,)) == (15,)
    x_start = u._X[:, 0].copy()
    mass = u._P[:, 6] + 2 * u._P[:, 7] + 2 * u._P[:, 8]
    g = u.params.g
    work = np.zeros(n)
    done = np.zeros(n, dtype=np.bool_)
    fell = np.zeros(n, dtype=np.bool_)
    distance = np.zeros(n)
    state = None
    start = np.ones(n, dtype=np.bool_)
    motor = u._ENVCFG[:, _kernel.ENV_MOTOR:_kernel.ENV_MOTOR + 4]
    for _ in range(steps):
        o = obs[:, 1:] if drop_x0 else obs
        action, state = policy.predict(o, state=state, episode_start=start, deterministic=True)
        start = np.zeros(n, dtype=np.bool_)
        before = u._X[:, 3:7].copy()
        obs, _, terminated, truncated, _ = env.step(np.asarray(action, dtype=np.float32).reshape(n, 4))
        moments = u.max_torque * np.clip(u._applied, -1.0, 1.0) * motor
        live = ~done
        work[live] += np.sum(np.abs(moments * (u._X[:, 3:7] - before)), axis=1)[live]
        ended = live & (terminated | truncated)
        distance[ended] = u._X[ended, 0] - x_start[ended]
        fell |= ended & terminated
        done |= ended
        if done.all():
            break
    env.close()
    success = ~fell & (distance >= MIN_DISTANCE)
    with np.errstate(invalid="ignore", divide="ignore"):
        cot = np.where(distance > 0, work / (mass * g * np.maximum(distance, 1e-300)), np.nan)
    return {"success": success.tolist(), "fell": fell.tolist(), "distance_each": distance.tolist(),
            "cost_of_transport_each": cot.tolist(),
            "success_rate": float(np.mean(success)), "distance": float(np.mean(distance)),
            "cost_of_transport": float(np.mean(cot[success])) if success.any() else math.nan}


def run_suite(policies: Mapping[str, Any], suite: str = "standard", episodes: int = 20,
              progress=None, num_threads: int | None = NUM_THREADS,
              seconds: float | None = None) -> dict[str, Any]:
    """The suite for each policy (name -> policy): the JSON layout
    ``{"suite", "version", "episodes", "results": {policy: {scenario: {"success_rate",
    "distance", "cost_of_transport"}}}}``, and ``wall_s`` per policy beside it."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; one of {sorted(SUITES)}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    results: dict[str, dict[str, Any]] = {}
    wall: dict[str, float] = {}
    for name, policy in policies.items():
        t0 = time.perf_counter()
        results[name] = {}
        for scen, kwargs in SUITES[suite].items():
            r = run_scenario(policy, kwargs, episodes, SECONDS if seconds is None else seconds,
                             num_threads=num_threads)
            results[name][scen] = {k: r[k] for k in ("success_rate", "distance",
                                                     "cost_of_transport")}
            if progress is not None:
                progress(name, scen, results[name][scen])
        wall[name] = time.perf_counter() - t0
    return {"suite": suite, "version": VERSION, "episodes": episodes, "results": results,
            "wall_s": wall}


def totals(results: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """One policy's suite results (scenario -> ``success_rate``, ...) summed up: the mean
    success rate over all its scenarios (``all``), over the :data:`MODERATE` ones it has
    (``moderate``), and the moderate scenario of lowest success (``moderate_worst``,
    ``moderate_worst_scenario``; NaN and None where it has none of them)."""
    rates = {s: float(r["success_rate"]) for s, r in results.items()}
    if not rates:
        raise ValueError("totals need at least one scenario")
    moderate = {s: v for s, v in rates.items() if s in MODERATE}
    worst = min(moderate, key=moderate.get) if moderate else None
    return {"all": float(np.mean(list(rates.values()))),
            "moderate": float(np.mean(list(moderate.values()))) if moderate else math.nan,
            "moderate_worst": moderate[worst] if worst else math.nan,
            "moderate_worst_scenario": worst}


def markdown_table(out: Mapping[str, Any]) -> str:
    """The suite as a Markdown table: a row per scenario, per policy the success rate, the
    mean distance (m) and the cost of transport."""
    names = list(out["results"])
    head = "| scenario | " + " | ".join(f"{n} success | {n} distance (m) | {n} CoT"
                                        for n in names) + " |"
    sep = "|---|" + "---:|---:|---:|" * len(names)
    rows = [head, sep]
    scenarios = list(next(iter(out["results"].values())))
    for s in scenarios:
        cells = []
        for n in names:
            r = out["results"][n][s]
            cot = r["cost_of_transport"]
            cells += [f"{100 * r['success_rate']:.0f} %", f"{r['distance']:.2f}",
                      "-" if cot is None or (isinstance(cot, float) and math.isnan(cot))
                      else f"{cot:.2f}"]
        rows.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def print_progress(name: str, scen: str, r: Mapping[str, Any]) -> None:
    """One line on standard error per scenario run (``run_suite``'s ``progress``)."""
    import sys
    print(f"suite: {name:>10} {scen:<18} success {100 * r['success_rate']:5.1f} %  distance "
          f"{r['distance']:6.2f} m", file=sys.stderr, flush=True)


def write_files(folder: str, out: Mapping[str, Any], markdown: str) -> None:
    """``suite.json`` (``out``), ``suite.md`` (``markdown``) and ``suite.png`` (the heat map)
    into ``folder`` (made where missing)."""
    from pathlib import Path

    from biped_env.util.atomic import atomic_write_text
    from baselines.evaluate import _jsonable

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_text(str(d / "suite.json"), json.dumps(_jsonable(out), indent=2, allow_nan=False))
    atomic_write_text(str(d / "suite.md"), markdown)
    heat_map(out, str(d / "suite.png"))


def heat_map(out: Mapping[str, Any], path: str) -> None:
    """A picture of the success rates: scenarios down, policies across."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(out["results"])
    scenarios = list(next(iter(out["results"].values())))
    rates = np.array([[out["results"][n][s]["success_rate"] for n in names] for s in scenarios])
    fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(names), 0.32 * len(scenarios) + 1.2))
    im = ax.imshow(rates, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
    ax.set_xticks(range(len(names)), names)
    ax.set_yticks(range(len(scenarios)), scenarios)
    for i in range(len(scenarios)):
        for j in range(len(names)):
            ax.text(j, i, f"{100 * rates[i, j]:.0f}", ha="center", va="center", fontsize=8)
    ax.set_title(f"{out['suite']} suite v{out['version']}: success rate (%), "
                 f"{out['episodes']} episodes", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.05)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
