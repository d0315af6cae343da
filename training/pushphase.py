"""Where in the gait a push fells a walk: each push of a suite scenario's episodes, the gait
phase it began in, and whether the walk fell before the next push.

    python -m training.pushphase --policy RUN/best_model.zip [--scenario push_back_15]
        [--episodes 200] [--seed 1000] [--json out.json]

The episodes are the scenario's (``baselines.suite.STANDARD``) of 20 s, stepped together in
one vector env with the policy's deterministic actions. A push's phase is read from the
touch sensors at its first step: double support, flight, or single support, with the time
since the stance foot's touchdown (its last 0 -> 1 of the sensor). The table gives the
share of the pushes after which the walk fell, by phase: the single-push survival that the
suite's episodes (4 to 6 pushes each) multiply.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

#: The bins of time since the stance foot's touchdown (s) in single support.
BINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.6, np.inf)
SECONDS = 20.0


def push_phases(policy: Any, scenario: str = "push_back_15", episodes: int = 200,
                seed: int = 1000, seconds: float = SECONDS) -> list[dict[str, Any]]:
    """One record per push of ``episodes`` episodes of ``scenario``: its env and first
    step, the touch sensors ``s_L``, ``s_R`` at that step, the steps since each foot's last
    touchdown (``since_L``, ``since_R``; the episode's start where it has had none),
    ``fell`` (the walk fell before the env's next push) and ``fell_after`` (steps from the
    push to the fall, None where it lived)."""
    import gymnasium as gym

    import biped_env
    from baselines.suite import STANDARD
    from biped_env.tool.policies import policy_env_kwargs

    if scenario not in STANDARD:
        raise ValueError(f"unknown scenario {scenario!r}; the standard suite has {sorted(STANDARD)}")
    kw = {**policy_env_kwargs(policy), **STANDARD[scenario]}
    if "pushes" not in kw:
        raise ValueError(f"scenario {scenario!r} has no pushes")
    n = int(episodes)
    env = gym.make_vec(biped_env.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                       max_episode_steps=int(round(seconds / 0.01)), **kw)
    u = env.unwrapped
    obs, info = env.reset(seed=[seed + e for e in range(n)])
    drop_x0 = getattr(getattr(policy, "observation_space", None), "shape", (16,)) == (15,)
    touch = np.stack([info["s_L"], info["s_R"]], axis=1) > 0.5
    last_td = np.zeros((n, 2), dtype=np.int64)
    pushing = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    fall = np.full(n, -1, dtype=np.int64)
    pushes: list[tuple[int, int, bool, bool, int, int]] = []
    state, start = None, np.ones(n, dtype=bool)
    for k in range(u.max_episode_steps or 0):
        o = obs[:, 1:] if drop_x0 else obs
        action, state = policy.predict(o, state=state, episode_start=start, deterministic=True)
        start = np.zeros(n, dtype=bool)
        obs, _, terminated, truncated, info = env.step(np.asarray(action, np.float32).reshape(n, 4))
        force = np.asarray(info["push"]).reshape(n, -1)
        now = np.any(force != 0.0, axis=1) & ~done
        for e in np.flatnonzero(now & ~pushing).tolist():
            pushes.append((e, k, bool(touch[e, 0]), bool(touch[e, 1]),
                           int(k - last_td[e, 0]), int(k - last_td[e, 1])))
        c = np.stack([info["s_L"], info["s_R"]], axis=1) > 0.5
        last_td[c & ~touch] = k
        touch, pushing = c, now
        ended = ~done & (terminated | truncated)
        fall[ended & terminated] = k
        done |= ended
        if done.all():
            break
    env.close()
    nxt: dict[tuple[int, int], int] = {}
    by_env: dict[int, list[int]] = {}
    for e, k, *_ in pushes:
        by_env.setdefault(e, []).append(k)
    for e, ks in by_env.items():
        for a, b in zip(ks, ks[1:] + [None]):
            nxt[(e, a)] = b
    out = []
    for e, k, sl, sr, tl, tr in pushes:
        later = nxt[(e, k)]
        fell = bool(fall[e] >= k and (later is None or fall[e] < later))
        out.append({"env": e, "step": k, "s_L": sl, "s_R": sr, "since_L": tl, "since_R": tr,
                    "fell": fell, "fell_after": int(fall[e] - k) if fell else None})
    return out


def phase_table(records: list[dict[str, Any]], st: float = 0.01) -> list[tuple[str, int, float]]:
    """(phase, pushes, share fallen) rows: all pushes, double support, flight, single
    support, and single support by the time since the stance foot's touchdown (:data:`BINS`)."""
    def row(label, sub):
        return (label, len(sub), float(np.mean([r["fell"] for r in sub])) if sub else float("nan"))
    rows = [row("all", records),
            row("double support", [r for r in records if r["s_L"] and r["s_R"]]),
            row("flight", [r for r in records if not r["s_L"] and not r["s_R"]])]
    single = [r for r in records if r["s_L"] != r["s_R"]]
    rows.append(row("single support", single))
    since = np.array([(r["since_L"] if r["s_L"] else r["since_R"]) * st for r in single])
    for lo, hi in zip(BINS, BINS[1:]):
        sub = [r for r, t in zip(single, since) if lo <= t + 1e-9 < hi]
        label = f"  {lo:.1f} s and more after touchdown" if np.isinf(hi) else \
            f"  {lo:.1f} to {hi:.1f} s after touchdown"
        rows.append(row(label, sub))
    return rows


def markdown(rows: list[tuple[str, int, float]], title: str) -> str:
    lines = [f"{title}", "", "| phase at the push | pushes | fell |", "|---|---:|---:|"]
    for label, count, share in rows:
        lines.append(f"| {label} | {count} | {'-' if not count else f'{100 * share:.1f} %'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.pushphase", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", required=True, help="pd, cr, MODEL.npz or RUN/best_model.zip")
    ap.add_argument("--scenario", default="push_back_15", help="a push scenario of the standard suite")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1000, help="reset seed of the first episode")
    ap.add_argument("--json", default=None, help="where to write the pushes' records")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    from biped_env.tool.policies import load_policy
    records = push_phases(load_policy(args.policy), args.scenario, args.episodes, args.seed)
    print(markdown(phase_table(records), f"{args.scenario}, {args.policy}, {args.episodes} episodes "
                                         f"from seed {args.seed}"))
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
