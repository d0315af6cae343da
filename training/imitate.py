"""A policy taught the recoveries that a search found: behaviour cloning of demonstrations
(:func:`training.recovery.demonstration`) into a trained model, before PPO goes on from it.

``python -m training.imitate --model RUN/best_model.zip --demos back.npz --out DIR``

Why: the search of :mod:`training.recovery` finds, for a walk that a push fells, corrections
of its actions over 0.7 s after the push that let it walk on, often large (a hip's moment
moved by 0.7 of its bound in the first 50 ms) and alike from seed to seed; PPO's own
exploration, a small deviation around the policy's mean, does not try them, so the
recovery's return never reaches the gradient. Taught to the policy first, the recoveries
are in its own rollouts, where PPO can keep and refine them.

The policy's mean is fitted, by Adam on the mean square error, to each demonstration's
applied actions over its corrected steps and to the original policy's own mean on every
other step that the demonstrations and ``--own`` walked (before the push and after the
corrections; where the policy acts alone, the target is what it did, so the walk itself
stays as it was). ``--own-weight`` weighs the second part against the first. The value
function, the standard deviation and the observation statistics are left as they were.

Written to ``--out``: ``best_model.zip`` (the taught model), the original's statistics as
``best_model_vecnormalize.pkl`` and its run's ``config.yaml`` (so that every tool and
``--init-from`` load it as a model of that run), and ``imitate.json`` (the command, the
demonstrations and the losses before and after).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The fields of one demonstration (:func:`training.recovery.demonstration`).
FIELDS = ("obs", "step", "own", "action")


def save_demos(path: str | Path, demos: Sequence[dict[str, np.ndarray]], policy: str, scenario: str) -> None:
    """Write demonstrations to one compressed ``.npz``: their fields concatenated, ``episode`` (the
    index of each row's demonstration), per demonstration ``push_step``, ``seed`` and the
    ``corrected`` steps' count, and the ``policy`` and ``scenario`` they come from."""
    from biped_env.util.atomic import atomic_write

    demos = list(demos)
    out: dict[str, Any] = {"policy": np.array(policy), "scenario": np.array(scenario)}
    if demos:
        for key in FIELDS:
            out[key] = np.concatenate([np.asarray(d[key]) for d in demos])
        out["episode"] = np.concatenate([np.full(len(d["step"]), i) for i, d in enumerate(demos)])
    else:
        out.update(obs=np.zeros((0, 16)), step=np.zeros(0, np.int64), own=np.zeros((0, 4)),
                   action=np.zeros((0, 4)), episode=np.zeros(0, np.int64))
    out["push_step"] = np.array([int(d["push_step"]) for d in demos], dtype=np.int64)
    out["seed"] = np.array([int(d["seed"]) for d in demos], dtype=np.int64)
    atomic_write(path, lambda fh: np.savez_compressed(fh, **out))


def load_demos(paths: Sequence[str | Path]) -> dict[str, np.ndarray]:
    """The rows of one or more demonstration files (:func:`save_demos`), with ``corrected``
    (bool: the applied action differs from the policy's own) and ``episode`` numbered across
    the files; ValueError naming a file that is not one."""
    parts = []
    offset = 0
    from biped_env.util.npz import read_npz

    for p in paths:
        try:
            z = read_npz(p)
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from exc
        missing = [k for k in (*FIELDS, "episode") if k not in z]
        if missing:
            raise ValueError(f"{p}: not a demonstrations file (missing {missing})")
        part = {k: z[k] for k in (*FIELDS, "episode")}
        if part["obs"].ndim != 2 or part["action"].shape != (len(part["obs"]), 4):
            raise ValueError(f"{p}: obs and action must be (n, k) and (n, 4)")
        part["episode"] = part["episode"] + offset
        offset += int(part["episode"].max()) + 1 if len(part["episode"]) else 0
        parts.append(part)
    out = {k: np.concatenate([q[k] for q in parts]) for k in (*FIELDS, "episode")}
    out["corrected"] = np.any(out["action"] != out["own"], axis=1)
    return out


def policy_parts(policy: Any) -> tuple[Any, Any, Any]:
    """The SB3 model under a loaded policy (:func:`biped_env.tool.policies.load_sb3`), the
    :class:`biped_env.tool.policies.SB3Policy` around it, and its clock (None without)."""
    from biped_env.tool.clock import ClockPolicy
    from biped_env.tool.policies import SB3Policy

    clock = policy if isinstance(policy, ClockPolicy) else None
    learned = clock.learned if clock is not None else policy
    if not isinstance(learned, SB3Policy):
        raise ValueError(f"imitate needs a trained SB3 model (a .zip of a run), got {type(learned).__name__}")
    return learned.model, learned, clock


def network_inputs(policy: Any, obs: np.ndarray, step: np.ndarray) -> np.ndarray:
    """What the model's network sees for env observations ``obs`` (n, 16) at ``step`` steps
    after their episodes' resets: the clock's features where the policy has a clock, then
    x0 dropped and the statistics applied as the policy's ``predict`` does."""
    from biped_env.tool.clock import with_clock

    _, learned, clock = policy_parts(policy)
    x = np.asarray(obs, dtype=np.float64)
    if clock is not None:
        x = with_clock(x, np.asarray(step, dtype=np.int64), clock.st, clock.period)
    return learned._prepare(x)


def action_means(model: Any, inputs: Any) -> Any:
    """The mean action (torch, before clipping to the bound) of ``model``'s policy for
    network inputs (torch)."""
    return model.policy.get_distribution(inputs).distribution.mean


def imitate(policy: Any, demos: dict[str, np.ndarray], own: dict[str, np.ndarray] | None = None,
            epochs: int = 300, lr: float = 3e-4, own_weight: float = 1.0, batch: int = 4096,
            seed: int = 0) -> dict[str, Any]:
    """Fit the policy's mean in place as the module docstring says; returns the losses
    (corrected steps, own steps) before and after."""
    import torch

    if epochs < 0:
        raise ValueError(f"epochs must be >= 0, got {epochs}")
    if not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be positive, got {lr}")
    if not (np.isfinite(own_weight) and own_weight >= 0):
        raise ValueError(f"own_weight must be >= 0, got {own_weight}")
    if not demos["corrected"].any():
        raise ValueError("the demonstrations have no corrected steps")
    model, _, _ = policy_parts(policy)
    rows = {k: [demos[k]] for k in ("obs", "step")}
    if own is not None:
        rows["obs"].append(own["obs"])
        rows["step"].append(own["step"])
    x = torch.as_tensor(network_inputs(policy, np.concatenate(rows["obs"]), np.concatenate(rows["step"])),
                        dtype=torch.float32)
    corrected = torch.as_tensor(np.concatenate([demos["corrected"],
                                                np.zeros(len(x) - len(demos["corrected"]), bool)]))
    with torch.no_grad():
        target = action_means(model, x).clone()
    target[corrected] = torch.as_tensor(demos["action"][demos["corrected"]], dtype=torch.float32)
    params = [p for name, p in model.policy.named_parameters() if "log_std" not in name]
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)

    def losses() -> tuple[float, float]:
        with torch.no_grad():
            err = ((action_means(model, x) - target) ** 2).mean(dim=1)
        return float(err[corrected].mean()), float(err[~corrected].mean()) if (~corrected).any() else 0.0

    before = losses()
    model.policy.train()
    for _ in range(int(epochs)):
        order = torch.randperm(len(x), generator=gen)
        for i in range(0, len(x), batch):
            idx = order[i:i + batch]
            err = ((action_means(model, x[idx]) - target[idx]) ** 2).mean(dim=1)
            c = corrected[idx]
            loss = err[c].sum() / max(int(c.sum()), 1) * (len(idx) / len(x)) \
                + own_weight * err[~c].sum() / max(int((~c).sum()), 1) * (len(idx) / len(x))
            opt.zero_grad()
            loss.backward()
            opt.step()
    model.policy.eval()
    after = losses()
    return {"corrected_steps": int(corrected.sum()), "own_steps": int((~corrected).sum()),
            "loss_before": {"corrected": before[0], "own": before[1]},
            "loss_after": {"corrected": after[0], "own": after[1]}}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m training.imitate", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, type=Path, help="the trained model (.zip, in its run folder)")
    ap.add_argument("--demos", required=True, type=Path, nargs="+",
                    help="demonstrations (python -m training.recovery --demos)")
    ap.add_argument("--own", type=Path, nargs="*", default=[],
                    help="more demonstrations whose every step counts as the policy's own")
    ap.add_argument("--out", required=True, type=Path, help="folder of the taught model")
    ap.add_argument("--epochs", type=int, default=300, help="passes over the steps")
    ap.add_argument("--lr", type=float, default=3e-4, help="Adam's learning rate")
    ap.add_argument("--own-weight", type=float, default=1.0,
                    help="weight of the own steps' loss against the corrected steps'")
    ap.add_argument("--overwrite", action="store_true", help="write into an --out that exists")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from biped_env.util.extras import require
    for module in ("torch", "stable_baselines3"):
        require(module, "training")
    from biped_env.tool.policies import load_policy, run_config_path, vecnormalize_path
    t0 = time.time()
    try:
        if args.out.exists() and not args.overwrite:
            raise ValueError(f"--out {args.out} exists (pass --overwrite to write into it)")
        if args.model.is_file() and run_config_path(args.model) is None:
            raise ValueError(f"no config.yaml beside {str(args.model)!r}: the taught model is written "
                             f"as a model of that run")
        policy = load_policy(str(args.model))
        model, _, _ = policy_parts(policy)
        demos = load_demos(args.demos)
        own = None
        if args.own:
            own = load_demos(args.own)
        record = imitate(policy, demos, own, epochs=args.epochs, lr=args.lr, own_weight=args.own_weight)
    except ValueError as exc:
        print(f"python -m training.imitate: error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(str(args.out / "best_model.zip"))
    stats = vecnormalize_path(args.model)
    if stats is not None:
        shutil.copy(stats, args.out / "best_model_vecnormalize.pkl")
    shutil.copy(run_config_path(args.model), args.out / "config.yaml")
    record.update({"command": "python -m training.imitate " + " ".join(sys.argv[1:] if argv is None else argv),
                   "model": str(args.model), "demos": [str(p) for p in args.demos],
                   "own": [str(p) for p in args.own], "epochs": args.epochs, "lr": args.lr,
                   "own_weight": args.own_weight, "wall_s": time.time() - t0})
    (args.out / "imitate.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record["loss_before"]), "->", json.dumps(record["loss_after"]),
          f"({record['corrected_steps']} corrected, {record['own_steps']} own steps, {record['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
