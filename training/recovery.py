"""Is a push survivable, and what does surviving it take? A search over action corrections
on top of a policy, from the first step of a suite scenario's first push.

``python -m training.recovery --policy MODEL.zip --scenario push_back_15 --seeds 0 1 2``

For each reset seed, ``--envs`` copies of one episode (the same world, the same push: every
env is reset with that seed, so all are bit-identical until the corrections begin) run the
policy deterministically up to the push; from its first step, for ``--blocks`` blocks of
``--block-steps`` env steps, each env adds its own correction (one 4-vector per block,
clipped with the action to the bound) to the policy's action, and after them the policy
walks on alone for ``--after`` steps, which end before the next push (the suite's pushes
come 3 to 5 s apart). The cross-entropy method searches the corrections: each round draws
them from a Gaussian, keeps the tenth that lived longest after the push, and moves the
Gaussian to them. A correction that lets the policy live to the end says the push is
survivable from that state with that policy taking over, and the corrections say how far
from the policy's own actions the recovery lies.

Printed per seed: the push's step, how long the policy alone lives after it, the first round
in which a correction lived to the end, the share that did at the last round, and the mean
correction (the search's Gaussian) over the first block and over all blocks, per joint;
``--json`` writes them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


class PushRollouts:
    """``num_envs`` copies of the episode of reset seed ``seed`` in ``scenario`` (a name of
    :data:`baselines.suite.STANDARD` or :data:`baselines.suite.PUSHES`) under ``policy``, run
    with a correction of shape (num_envs, blocks, 4) added from the first push on
    (:meth:`run`)."""

    def __init__(self, policy: Any, scenario: str, num_envs: int, blocks: int, block_steps: int,
                 after: int):
        import gymnasium as gym

        import biped_env
        from baselines.suite import NUM_THREADS, PUSHES, STANDARD
        from biped_env.tool.policies import policy_env_kwargs

        scenarios = {**STANDARD, **PUSHES}
        if scenario not in scenarios:
            raise ValueError(f"unknown scenario {scenario!r}; pushes: "
                             f"{sorted(k for k in scenarios if 'pushes' in scenarios[k])}")
        if "pushes" not in scenarios[scenario]:
            raise ValueError(f"scenario {scenario!r} has no pushes")
        for name, v in (("num_envs", num_envs), ("blocks", blocks), ("block_steps", block_steps)):
            if int(v) < 1:
                raise ValueError(f"{name} must be >= 1, got {v}")
        if int(after) < 0:
            raise ValueError(f"after must be >= 0, got {after}")
        self.policy = policy
        self.n, self.blocks, self.block_steps, self.after = int(num_envs), int(blocks), int(block_steps), int(after)
        self.horizon = self.blocks * self.block_steps + self.after
        kwargs = {**policy_env_kwargs(policy), **scenarios[scenario]}
        # the kernel on one thread, as the suite runs it (baselines.suite.NUM_THREADS)
        self.env = gym.make_vec(biped_env.ENV_ID, num_envs=self.n, vectorization_mode="vector_entry_point",
                                max_episode_steps=100_000, num_threads=NUM_THREADS, **kwargs)

    def close(self) -> None:
        self.env.close()

    def run(self, seed: int, correction: np.ndarray, record: int | None = None) -> tuple[np.ndarray, int]:
        """Steps each env lived after the push began (at most :attr:`horizon`), and the
        push's first step. ``record``: an env whose steps are kept in :attr:`recorded`
        (:func:`demonstration`'s fields, every step of the episode up to its end or the
        horizon's)."""
        from baselines.suite import SEED
        from biped_env.envs.worlds import PushSchedule

        correction = np.asarray(correction, dtype=np.float64)
        if correction.shape != (self.n, self.blocks, 4):
            raise ValueError(f"correction must have shape {(self.n, self.blocks, 4)}, got {correction.shape}")
        env, u = self.env, self.env.unwrapped
        obs, _ = env.reset(seed=[SEED + int(seed)] * self.n)
        begin = PushSchedule(u.world(0)["pushes"], u.params.st).begin   # the first push's step
        state, start = None, np.ones(self.n, dtype=bool)
        alive = np.ones(self.n, dtype=bool)
        life = np.zeros(self.n, dtype=np.int64)
        low, high = env.single_action_space.low, env.single_action_space.high
        rows: dict[str, list] = {"obs": [], "step": [], "own": [], "action": []}
        for t in range(begin + self.horizon):
            own, state = self.policy.predict(obs, state=state, episode_start=start, deterministic=True)
            start[:] = False
            k = t - begin
            a = own
            if 0 <= k < self.blocks * self.block_steps:
                a = np.clip(own + correction[:, k // self.block_steps], low, high).astype(np.float32)
            if record is not None and (k < 0 or alive[record]):
                rows["obs"].append(obs[record].copy())
                rows["step"].append(t)
                rows["own"].append(own[record].copy())
                rows["action"].append(np.array(a[record]))
            obs, _, term, trunc, _ = env.step(a)
            if k >= 0:
                alive &= ~(term | trunc)
                life += alive
        if record is not None:
            self.recorded = {key: np.array(v) for key, v in rows.items()}
            self.recorded["push_step"] = np.array(begin)
        return life, begin


def search(rollouts: PushRollouts, seed: int, rounds: int, sigma: float, rng: np.random.Generator,
           log=None) -> dict[str, Any]:
    """The cross-entropy search of the module docstring for one seed; its record."""
    if int(rounds) < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    n, shape = rollouts.n, (rollouts.blocks, 4)
    mu, sd = np.zeros(shape), np.full(shape, float(sigma))
    first, share, best, alone, survivor = None, 0.0, 0, None, None
    elite_n = max(n // 10, 2)
    for r in range(1, int(rounds) + 1):
        d = mu + sd * rng.standard_normal((n, *shape))
        d[0] = mu
        life, begin = rollouts.run(seed, d)
        if alone is None:
            alone = int(life[0])   # round 1's first draw is no correction: the policy alone
        whole = life == rollouts.horizon
        share = float(whole.mean())
        best = max(best, int(life.max()))
        if first is None and whole.any():
            first = r
        if whole.any():
            # the survivor of the smallest correction (mean square), the demonstration's
            j = int(np.flatnonzero(whole)[np.argmin(np.mean(d[whole] ** 2, axis=(1, 2)))])
            survivor = d[j].copy()
        elite = np.argsort(-life, kind="stable")[:elite_n]
        mu = d[elite].mean(axis=0)
        sd = 0.8 * d[elite].std(axis=0) + 0.2 * sd
        if log is not None:
            log(f"  seed {seed} round {r}: longest {int(life.max())} of {rollouts.horizon} steps, "
                f"{int(whole.sum())}/{n} to the end")
        if share > 0.5:
            break
    return {"seed": int(seed), "push_step": begin, "alone_steps": alone, "horizon": rollouts.horizon,
            "first_round_survived": first, "rounds": r, "share_survived_last_round": share,
            "longest_steps": best, "mean_correction_first_block": mu[0].tolist(),
            "mean_abs_correction": np.abs(mu).mean(axis=0).tolist(), "mean_correction": mu.tolist(),
            "survivor": None if survivor is None else survivor.tolist()}


def demonstration(rollouts: PushRollouts, seed: int, correction: np.ndarray) -> dict[str, np.ndarray] | None:
    """The episode of ``seed`` with ``correction`` (blocks, 4) from the push on, as a
    demonstration for :mod:`training.imitate`: per step from the reset up to the horizon's
    end, ``obs`` (the env's observation the policy saw), ``step`` (steps since the reset),
    ``own`` (the policy's action) and ``action`` (what was applied: its own, plus the
    correction over the corrected blocks), and ``push_step``; None where the episode does
    not live to the end (every copy runs the same correction, so all are that episode)."""
    d = np.broadcast_to(np.asarray(correction, dtype=np.float64), (rollouts.n, rollouts.blocks, 4))
    life, _ = rollouts.run(seed, np.ascontiguousarray(d), record=0)
    if life[0] != rollouts.horizon:
        return None
    return rollouts.recorded


def demo_corrections(record: dict[str, Any], mode: str = "survivor") -> list[np.ndarray]:
    """The corrections to try, in turn, for the demonstration of a search's ``record``
    (:func:`search`): none where the policy lived to the end alone (its own episode);
    else with ``mode`` "mean" the search's last mean, then the surviving draw of the
    smallest correction; with "survivor" that draw alone; nothing where none survived."""
    if mode not in ("survivor", "mean"):
        raise ValueError(f"mode must be 'survivor' or 'mean', got {mode!r}")
    mean = np.asarray(record["mean_correction"], dtype=np.float64)
    if record["alone_steps"] == record["horizon"]:
        return [np.zeros(mean.shape)]
    if record["survivor"] is None:
        return []
    survivor = np.asarray(record["survivor"], dtype=np.float64)
    return [mean, survivor] if mode == "mean" else [survivor]


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m training.recovery", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True,
                    help="a trained model (.zip, in its run folder) or a controller (pd, cr)")
    ap.add_argument("--scenario", default="push_back_15", help="a suite scenario with pushes")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="reset seeds (suite seeds)")
    ap.add_argument("--envs", type=int, default=256, help="corrections tried side by side")
    ap.add_argument("--rounds", type=int, default=10, help="rounds of the search (at most)")
    ap.add_argument("--blocks", type=int, default=14, help="blocks of corrections")
    ap.add_argument("--block-steps", type=int, default=5, help="env steps per block (10 ms each)")
    ap.add_argument("--after", type=int, default=250, help="steps the policy walks alone after them")
    ap.add_argument("--sigma", type=float, default=0.6, help="the first round's spread (action units)")
    ap.add_argument("--search-seed", type=int, default=0,
                    help="seed of the search's draws (one generator for all --seeds, in their order)")
    ap.add_argument("--json", type=Path, help="write the records here")
    ap.add_argument("--demos", type=Path,
                    help="write the episodes of each seed's smallest surviving correction here (.npz), "
                         "demonstrations for python -m training.imitate")
    ap.add_argument("--demo-correction", choices=("survivor", "mean"), default="survivor",
                    help="the correction of a demonstration where the policy alone falls: the "
                         "surviving draw of the smallest correction, or the search's last mean "
                         "where it survives (else that draw); none where the policy lives on alone")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    # training's thread rule (one torch thread), applied before torch is imported; the kernel
    # runs on one thread too (PushRollouts)
    from .threads import apply_thread_plan
    torch_threads, _ = apply_thread_plan(None, None)
    from biped_env.util.extras import require
    for module in ("torch", "stable_baselines3"):
        require(module, "training")
    import torch
    torch.set_num_threads(torch_threads)
    from biped_env.tool.policies import load_policy
    try:
        if args.rounds < 1:
            raise ValueError(f"--rounds must be >= 1, got {args.rounds}")
        if args.search_seed < 0:
            raise ValueError(f"--search-seed must be >= 0, got {args.search_seed}")
        policy = load_policy(args.policy)
        rollouts = PushRollouts(policy, args.scenario, args.envs, args.blocks, args.block_steps, args.after)
    except ValueError as exc:
        print(f"python -m training.recovery: error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.search_seed)
    records = []
    t0 = time.time()
    demos: list[dict[str, np.ndarray]] = []
    try:
        for seed in args.seeds:
            records.append(search(rollouts, seed, args.rounds, args.sigma, rng, log=print))
            if args.demos is not None:
                for correction in demo_corrections(records[-1], args.demo_correction):
                    demo = demonstration(rollouts, seed, correction)
                    if demo is not None:
                        demos.append({**demo, "seed": np.array(seed)})
                        break
    finally:
        rollouts.close()
    if args.demos is not None:
        from .imitate import save_demos
        save_demos(args.demos, demos, policy=str(args.policy), scenario=args.scenario)
        print(f"{len(demos)} demonstrations of {len(args.seeds)} seeds in {args.demos}")
    print(f"\n{args.scenario}, {args.policy} ({time.time() - t0:.0f} s)")
    print("| seed | push at step | policy alone lives (steps) | first round to the end | share to the end, last round "
          "| mean correction, first block | mean abs. correction |")
    print("|---:|---:|---:|---:|---:|---|---|")
    for r in records:
        fmt = " ".join(f"{v:+.2f}" for v in r["mean_correction_first_block"])
        mac = " ".join(f"{v:.2f}" for v in r["mean_abs_correction"])
        print(f"| {r['seed']} | {r['push_step']} | {r['alone_steps']} of {r['horizon']} | "
              f"{r['first_round_survived'] or '-'} | {100 * r['share_survived_last_round']:.0f} % | {fmt} | {mac} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"policy": str(args.policy), "scenario": args.scenario,
                                         "args": {k: v for k, v in vars(args).items() if k != "json"},
                                         "records": records}, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
