"""Train PPO, SAC or TD3 on ``biped_env/FiveLinkBiped-v0`` with stable-baselines3.

    python -m training.train --algo sac --timesteps 300000 --seed 0
    python -m training.train --algo ppo --timesteps 2000000 --seed 1 \\
        --env-kwargs forward_reward_weight=2.0 --set hyperparams.gamma=0.98

The script reads top to bottom: command line -> resolved config -> vector envs (SB3's
DummyVecEnv or SubprocVecEnv over ``gym.make``, VecMonitor, VecNormalize) -> model ->
callbacks (evaluation keeping the best model, checkpoints) -> ``learn`` -> saved files.

Hyperparameters live in one YAML file per algorithm (``training/configs/<algo>.yaml``) with
structured values only: ``activation_fn`` is a name looked up in :data:`ACTIVATIONS`,
``net_arch`` a list or a dict of lists, a schedule a mapping
``{schedule: linear, initial: 3.0e-4, final: 0.0}``. Nothing from a config is ever ``eval``-ed.

A run folder (``--run-dir``, default ``runs/<algo>_s<seed>_<time>``) holds:

- ``config.yaml``: the resolved config (file + overrides + the backend actually used);
- ``command.sh``: the command line that made the run; ``run.json``: seed, package versions,
  machine, timesteps and wall time;
- ``best_model.zip`` + ``best_model_vecnormalize.pkl`` (the best evaluation so far),
  ``final_model.zip`` + ``final_model_vecnormalize.pkl``, ``checkpoints/``;
- ``curve.csv`` and ``curve.png`` (the evaluation curve: return, episode length, distance),
  ``evaluations.npz`` (SB3's EvalCallback log), ``monitor.csv`` (training episodes),
  ``progress.csv`` and TensorBoard events (``tensorboard --logdir runs``).

:func:`load_policy` turns a saved model (with its VecNormalize statistics and config found
beside it) back into an object with SB3's ``predict`` that takes the env's full observation,
so that the evaluation tool scores it like the PD and clustered-regression controllers (the
loader of every tool, :mod:`biped_env.tool.policies`).

This module is the command line and the training run; the parts it puts together are
modules of their own, their public names importable from here too: :mod:`training.config`
(read, override, check and build the config), :mod:`training.envs` (the vector envs),
:mod:`training.callbacks` (evaluation and best-model saving), :mod:`training.records` (the
curve, the monitor file, the machine record) and :mod:`training.loading` (a saved model back
as a policy).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any

from biped_env.util.atomic import atomic_path, atomic_write_text

# The public names of the run's parts, importable from here as before.
from .callbacks import _callbacks
from .config import (ACTIVATIONS, ALGOS, CHECKPOINT_KEYS, CONFIG_DIR, CONFIG_KEYS, EVAL_KEYS, NORMALIZE_KEYS,
                     OPTIMIZERS, RESIDUAL_KEYS, algo_class, apply_overrides, build_action_noise,
                     build_hyperparams, build_policy_kwargs, check_config, check_env_kwargs, eval_settings,
                     fast_tanh_setting,
                     load_config, make_schedule, policy_and_normalizer, parse_assignment, resolve_backend, yaml)
from .envs import ENV_ID, VEC_ENVS, TargetSpeedReward, _make_env_fn, make_vec_env, target_speed_reward
from .loading import LearnedPolicy, load_policy
from .records import (CURVE_FIELDS, _plain, machine_info, plot_curve, read_curve, read_monitor,
                      source_digest, write_curve_row)


@dataclass
class Args:
    """Command line of ``python -m training.train`` (each field is an option)."""

    algo: str = field(default="ppo", metadata={"help": "algorithm", "choices": ALGOS})
    timesteps: int = field(default=100_000, metadata={"help": "total env steps to train for"})
    seed: int = field(default=0, metadata={"help": "seed of torch, numpy, the envs' resets and the evaluation env"})
    config: str | None = field(default=None, metadata={
        "help": "YAML config; none: training/configs/<algo>.yaml"})
    env_kwargs: list[str] = field(default_factory=list, metadata={
        "help": "gym.make kwargs as k=v (v read as a YAML value: 2.0, true, [0.9, 2.0]); override the config's"})
    set: list[str] = field(default_factory=list, metadata={
        "help": "config overrides as dotted.key=value, e.g. hyperparams.gamma=0.98 n_envs=4"})
    run_dir: str | None = field(default=None, metadata={
        "help": "run folder; none: runs/<algo>_s<seed>_<YYYYmmdd-HHMMSS>"})
    overwrite: bool = field(default=False, metadata={
        "help": "replace an existing run folder (its files are deleted first); without it an "
                "existing folder is refused"})
    torch_threads: int | None = field(default=None, metadata={
        "help": "torch CPU threads (torch.set_num_threads); none: the thread rule below"})
    env_threads: int | None = field(default=None, metadata={
        "help": "threads of the native vector env (vec_env: native); none: the thread rule below"})
    init_from: str | None = field(default=None, metadata={
        "help": "a saved model .zip of the same algorithm and spaces to start from: its network "
                "parameters and, where the config normalizes, the VecNormalize statistics beside it "
                "(fine-tuning, e.g. a flat-ground policy in varied worlds); none: a fresh network"})
    device: str = field(default="cpu", metadata={"help": "torch device"})
    progress_bar: bool = field(default=True, metadata={"help": "show SB3's progress bar"})
    verbose: int = field(default=1, metadata={"help": "0: quiet, 1: evaluation lines, 2: also SB3's log tables"})


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in the options' help; the epilog (the thread rule) as written."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Build the argparse parser from :class:`Args` (fields and help) and parse ``argv``."""
    from .threads import THREAD_RULE
    parser = argparse.ArgumentParser(prog="python -m training.train", description=__doc__.split("\n\n")[0],
                                     formatter_class=_HelpFormatter, epilog=THREAD_RULE)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        meta = dict(f.metadata)
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=meta["help"])
        elif f.type in ("list[str]",):
            parser.add_argument(flag, nargs="+", action="extend", default=default, metavar="K=V",
                                help=meta["help"])
        else:
            kind = {"int": int, "int | None": int, "str": str, "str | None": str}[f.type]
            parser.add_argument(flag, type=kind, default=default, choices=meta.get("choices"), help=meta["help"])
    ns = parser.parse_args(argv)
    return Args(**vars(ns))


def _check_init_from(path: str | None, normalized: bool) -> Path | None:
    """``--init-from``: the model must be a file, and where the config normalizes, its
    VecNormalize statistics must be beside it; returns their path (None without them)."""
    if path is None:
        return None
    from biped_env.tool.policies import vecnormalize_path
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--init-from: no model file {path!r}")
    stats = vecnormalize_path(p)
    if normalized and stats is None:
        raise ValueError(f"--init-from: the config normalizes observations, but no VecNormalize "
                         f"statistics are beside {path!r} (<stem>_vecnormalize.pkl)")
    return stats if normalized else None


def apply_fast_tanh(model: Any, cfg: dict[str, Any]) -> int:
    """The config's ``fast_tanh`` (true unless set false): every ``nn.Tanh`` of the model's
    policy becomes :class:`training.activations.FastTanh` (what SB3 saves is unchanged);
    returns how many."""
    if not fast_tanh_setting(cfg):
        return 0
    from .activations import use_fast_tanh
    return use_fast_tanh(model.policy)


def _start_from(model: Any, venv: Any, path: Path, stats: Path | None, device: str) -> None:
    """Load the network parameters of the model at ``path`` into ``model`` and the observation
    and return statistics at ``stats`` into ``venv`` (a VecNormalize, when ``stats``)."""
    import numpy as np
    from biped_env.tool.clock import CLOCK_SIZE
    from biped_env.tool.policies import _load_normalizer

    added = 0
    try:
        model.set_parameters(str(path), exact_match=True, device=device)
    except (ValueError, RuntimeError, KeyError) as exc:
        added = _start_with_a_clock(model, path, device)
        if not added:
            raise ValueError(f"--init-from {str(path)!r}: its networks do not fit this config's "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0][:300]})") from None
    if stats is not None:
        old = _load_normalizer(stats)
        shape = (venv.obs_rms.mean.shape[0] - added,)
        if getattr(old, "obs_rms", None) is None or old.obs_rms.mean.shape != shape:
            raise ValueError(f"--init-from: {str(stats)!r} holds no observation statistics of shape {shape}")
        if added:
            # the clock's sin and cos over a whole stride: mean 0, variance 1/2
            old.obs_rms.mean = np.concatenate([old.obs_rms.mean, np.zeros(CLOCK_SIZE)])
            old.obs_rms.var = np.concatenate([old.obs_rms.var, np.full(CLOCK_SIZE, 0.5)])
        venv.obs_rms = old.obs_rms
        if getattr(old, "ret_rms", None) is not None:
            venv.ret_rms = old.ret_rms


def _start_with_a_clock(model: Any, path: Path, device: str) -> int:
    """Where ``model`` takes a gait clock (:mod:`training.clock`) and the saved model at
    ``path`` is the same network without one: load its parameters with zero weights for
    the clock's inputs (the policy starts as the saved one, blind to the clock), a fresh
    optimizer; return the number of inputs added (0: the networks do not fit so)."""
    from biped_env.tool.clock import CLOCK_SIZE
    from stable_baselines3.common.save_util import load_from_zip_file

    n = model.observation_space.shape[0]
    if not getattr(model.policy, "share_features_extractor", True) or n not in (17, 18):
        return 0
    try:
        _, params, _ = load_from_zip_file(str(path), device=device)
    except Exception:  # not an SB3 zip: the caller says the networks do not fit
        return 0
    saved = (params or {}).get("policy") or {}
    state = model.policy.state_dict()
    grown = {}
    for key, value in state.items():
        old = saved.get(key)
        if old is None:
            return 0
        if old.shape == value.shape:
            grown[key] = old
        elif old.ndim == 2 and old.shape[0] == value.shape[0] and old.shape[1] + CLOCK_SIZE == value.shape[1] \
                and value.shape[1] == n:
            grown[key] = _with_zero_inputs(old, CLOCK_SIZE)
        else:
            return 0
    if set(saved) - set(state):
        return 0
    model.policy.load_state_dict(grown)
    return CLOCK_SIZE


def _with_zero_inputs(weight: Any, extra: int) -> Any:
    """A first layer's weight (out, in) with ``extra`` zero input columns appended."""
    import torch
    return torch.cat([weight, weight.new_zeros((weight.shape[0], extra))], dim=1)


def wrap_envs(cfg: dict[str, Any], venv: Any, training: bool = True, seed: int | None = None) -> Any:
    """``venv`` (an SB3 VecEnv of the biped, below any VecNormalize) with the config's
    ``phase_pushes`` (one :class:`training.phasepush.PhasePushes` per spec, innermost, the
    draws of spec i from ``seed + i``; the evaluation env's push nothing), ``reward_terms``
    (:class:`training.reward.GaitReward`), ``residual``
    (:class:`training.residual.ResidualPD`, above it, so that the terms see the moments
    applied) and ``clock`` (:class:`training.clock.GaitClock`, outermost: only the agent
    sees the clock), both with the config's ``push_grace`` (:mod:`training.grace`), and the
    window's ``push_grace_floor`` (:class:`training.grace.GraceFloor`, above the terms), as
    the training and evaluation envs get them; ``training=False`` (the
    evaluation env) pays the clock's and the energy term's final weights from the start (no
    ``clock.ramp``, no ``reward_terms.energy_ramp``)."""
    from .grace import GraceFloor, check_floor, check_grace
    from .ramp import initial_weight
    from .reward import WEIGHTS, GaitReward, check_terms
    from .phasepush import PhasePushes, check_phase_pushes_key
    for i, spec in enumerate(check_phase_pushes_key(cfg.get("phase_pushes"))):
        venv = PhasePushes(venv, spec, seed=None if seed is None else seed + i, active=training)
    terms = check_terms(cfg.get("reward_terms"))
    grace = check_grace(cfg.get("push_grace"))
    ramp = terms["energy_ramp"]
    if any(terms[k] for k in WEIGHTS) or initial_weight(ramp) > 0:
        venv = GaitReward(venv, **{**terms, "energy_ramp": ramp if training else None}, push_grace=grace)
    floor = check_floor(cfg.get("push_grace_floor"))
    if floor is not None:
        venv = GraceFloor(venv, grace, floor)
    residual = cfg.get("residual")
    if residual is not None:
        from .residual import DEFAULT_SCALE, ResidualPD
        venv = ResidualPD(venv, scale=float(residual.get("scale", DEFAULT_SCALE)),
                          pd_preset=residual.get("preset"))
    from .clock import GaitClock, check_clock
    clock = check_clock(cfg.get("clock"))
    if clock is not None:
        venv = GaitClock(venv, **{**clock, "ramp": clock["ramp"] if training else None}, push_grace=grace)
    return venv


def apply_exploration(model: Any, cfg: dict[str, Any], n_envs: int) -> None:
    """The config's ``exploration`` (:mod:`training.exploration`): the policy's standard
    deviation set, and the rollout's draws made an AR(1) process per env."""
    from .exploration import ColoredNoise, check_exploration, set_policy_std
    spec = check_exploration(cfg.get("exploration"))
    if spec is None:
        return
    if spec["std"] is not None:
        set_policy_std(model.policy, spec["std"])
    if spec["correlation"] > 0.0:
        model.exploration_noise = ColoredNoise(n_envs, model.action_space.shape[0], spec["correlation"])


def model_class(algo: str, cfg: dict[str, Any], hyperparams: dict[str, Any]) -> type:
    """The SB3 class that trains ``algo`` with the config ``cfg``: SAC, TD3, PPO with the
    fast rollout (:class:`training.rollout.FastRolloutPPO`, SB3's transitions), or
    :class:`training.symmetry.MirrorPPO` where ``mirror_coef`` or ``bound_coef`` is set
    (which it then adds to ``hyperparams``, 0 for the one unset)."""
    if cfg.get("mirror_coef") or cfg.get("bound_coef"):
        from .symmetry import MirrorPPO
        hyperparams["mirror_coef"] = float(cfg.get("mirror_coef") or 0.0)
        hyperparams["bound_coef"] = float(cfg.get("bound_coef") or 0.0)
        return MirrorPPO
    if algo == "ppo":
        from .rollout import FastRolloutPPO
        return FastRolloutPPO
    return algo_class(algo)


def resolve_config(args: Args) -> tuple[dict[str, Any], dict[str, Any]]:
    """The config a run of ``args`` trains with (the file, ``--env-kwargs`` and ``--set``
    applied, the backend resolved, the evaluation settings filled in) and its SB3
    hyperparameters, everything checked (ValueError naming what is wrong); writes nothing."""
    cfg = apply_overrides(load_config(args.algo, args.config), args.env_kwargs, args.set)
    cfg["env_kwargs"] = resolve_backend(cfg.get("env_kwargs") or {})
    check_env_kwargs(cfg["env_kwargs"])
    cfg["eval"] = eval_settings(cfg.get("eval"))
    if args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    check_config(args.algo, cfg)
    hyperparams = build_hyperparams(args.algo, cfg.get("hyperparams"))
    build_policy_kwargs(cfg.get("policy_kwargs"))
    build_action_noise(cfg.get("action_noise"), 4)
    if cfg.get("vec_env", "dummy") not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {cfg.get('vec_env')!r}")
    if cfg.get("vec_env") == "native" and cfg["env_kwargs"]["backend"] != "compiled":
        raise ValueError(f"vec_env native needs the compiled backend, got {cfg['env_kwargs']['backend']!r}")
    return cfg, hyperparams


def claim_run_dir(run_dir: Path, overwrite: bool, keep: bool = False,
                  choices: str = "or --overwrite to replace it") -> None:
    """Make ``run_dir`` the run's empty folder: an existing folder that is not empty is
    refused (ValueError naming ``choices``, the options that would take it), or with
    ``overwrite`` deleted first, so that two runs' files never mix; ``keep``: an existing
    folder is taken as it is (a run that goes on)."""
    if not keep and run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        if not overwrite or not run_dir.is_dir():
            raise ValueError(f"run folder {str(run_dir)!r} exists and is not empty; give another "
                             f"--run-dir, {choices}")
        import shutil
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)


def run_command(prog: str, torch_threads: int | None, env_threads: int | None, work: Any) -> int:
    """The start and end of a training command line: the thread rule applied before torch
    is imported (OpenMP reads its wait policy when it loads), the training extra required,
    then ``work()`` (which returns the run folder); exit status 2, with the reason, for a
    ValueError (a bad config, plan or thread count), before anything is written."""
    from .threads import apply_thread_plan
    try:
        apply_thread_plan(torch_threads, env_threads)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    from biped_env.util.extras import require
    for module in ("yaml", "torch", "stable_baselines3"):
        require(module, "training")
    try:
        run_dir = work()
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"run folder: {run_dir}")
    return 0


def train(args: Args, command: str | None = None) -> Path:
    """Train one model as ``args`` say; return the run folder. ``command``: the command line
    recorded in ``command.sh`` and ``run.json`` (none: this process's own)."""
    t_start = time.time()

    # 1. Resolved config: the file, the command-line overrides, the backend that exists;
    #    everything it says checked before a file is written.
    cfg, hyperparams = resolve_config(args)
    env_kwargs = cfg["env_kwargs"]
    n_envs = int(cfg.get("n_envs", 1))
    max_steps = int(cfg.get("max_episode_steps", 1000))
    ev = cfg["eval"]
    ckpt_freq = int((cfg.get("checkpoint") or {}).get("freq", 0))
    init_stats = _check_init_from(args.init_from, cfg.get("normalize") is not None)
    # (main applies the rule before torch is imported; from Python, call
    # training.threads.apply_thread_plan before importing torch for the wait policy)
    from .threads import apply_thread_plan
    torch_threads, env_threads = apply_thread_plan(args.torch_threads, args.env_threads)

    # 2. Run folder and its record.
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or f"runs/{args.algo}_s{args.seed}_{stamp}")
    claim_run_dir(run_dir, args.overwrite)
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(_plain(cfg), sort_keys=False))
    if command is None:
        command = shlex.join([Path(sys.executable).name, "-m", "training.train", *sys.argv[1:]])
    atomic_write_text(run_dir / "command.sh", command + "\n")
    record = {"algo": args.algo, "seed": args.seed, "timesteps_requested": args.timesteps,
              "init_from": None if args.init_from is None else str(Path(args.init_from).resolve()),
              "torch_threads": torch_threads, "env_threads": env_threads, "device": args.device, "started": stamp,
              "command": command, **machine_info()}
    atomic_write_text(run_dir / "run.json", json.dumps(record, indent=2) + "\n")

    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback, CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(torch_threads)
    set_random_seed(args.seed)

    # 3. Training and evaluation envs (the evaluation env shares the normalization statistics);
    #    a cold compile of the simulator is said, and done, first.
    from biped_env.envs.warmup import warm_up
    warm_up(env_kwargs["backend"], log=print if args.verbose >= 1 else None)
    target = cfg.get("forward_speed_target")
    target = None if target is None else float(target)
    venv = make_vec_env(env_kwargs, n_envs, max_steps, cfg.get("vec_env", "dummy"),
                        monitor_file=str(run_dir / "monitor.csv"), forward_speed_target=target,
                        env_threads=env_threads)
    # the evaluation's episodes side by side (one env each by default), in the native vector env
    # where the training uses it
    eval_kind = "native" if cfg.get("vec_env") == "native" else "dummy"
    eval_venv = make_vec_env(env_kwargs, ev["n_envs"], int(ev["max_episode_steps"]), eval_kind,
                             forward_speed_target=target)
    venv, eval_venv = wrap_envs(cfg, venv, seed=args.seed), wrap_envs(cfg, eval_venv, training=False)
    policy, normalizer = policy_and_normalizer(cfg)
    norm = cfg.get("normalize")
    if norm is not None:
        norm = {"gamma": hyperparams.get("gamma", 0.99), **norm}
        venv = normalizer(venv, **norm)
        eval_venv = normalizer(eval_venv, **{**norm, "norm_reward": False}, training=False)
    eval_venv.seed(args.seed + 10_000)

    # 4. Model.
    algo_cls = model_class(args.algo, cfg, hyperparams)
    noise = build_action_noise(cfg.get("action_noise"), venv.action_space.shape[0])
    if noise is not None:
        hyperparams["action_noise"] = noise
    model = algo_cls(policy, venv, seed=args.seed, device=args.device,
                     policy_kwargs=build_policy_kwargs(cfg.get("policy_kwargs")),
                     verbose=1 if args.verbose >= 2 else 0, **hyperparams)
    if args.init_from is not None:
        _start_from(model, venv, Path(args.init_from), init_stats, args.device)
    apply_fast_tanh(model, cfg)
    apply_exploration(model, cfg, n_envs)
    formats = ["csv", "tensorboard"] + (["stdout"] if args.verbose >= 2 else [])
    model.set_logger(configure(str(run_dir), formats))

    # 5. Callbacks: evaluation keeping the best model (and its normalization), checkpoints.
    SaveVecNormalize, GaitEvalCallback = _callbacks()
    callbacks = [GaitEvalCallback(
        eval_venv, n_eval_episodes=int(ev["episodes"]), eval_freq=max(int(ev["freq"]) // n_envs, 1),
        deterministic=bool(ev["deterministic"]), best_model_save_path=str(run_dir),
        log_path=str(run_dir), verbose=1 if args.verbose >= 1 else 0,
        callback_on_new_best=SaveVecNormalize(str(run_dir / "best_model_vecnormalize.pkl")),
        curve_path=str(run_dir / "curve.csv"), start_time=t_start, best_from=int(ev["best_from"]),
        run_steps=args.timesteps)]
    from .curriculum import CURRICULA
    for curriculum in CURRICULA:   # each checks its config key
        if cfg.get(curriculum.key) is not None:
            callbacks.append(curriculum(n_envs, **cfg[curriculum.key]))
    if ckpt_freq > 0:
        callbacks.append(CheckpointCallback(max(ckpt_freq // n_envs, 1), str(run_dir / "checkpoints"),
                                            name_prefix="model", save_vecnormalize=True))

    # 6. Learn; a final evaluation (unless the last one was at the last step), so that every
    #    run, however short, has its evaluation, its best model and its curve; then the final
    #    model and the record.
    from .heap import frozen_setup
    with frozen_setup():   # the set-up's objects out of the full collections (training.heap)
        model.learn(total_timesteps=args.timesteps, callback=CallbackList(callbacks),
                    progress_bar=args.progress_bar)
    final_eval = callbacks[0].evaluate_now()
    with atomic_path(run_dir / "final_model.zip") as tmp:  # SB3 adds .zip to a bare name
        model.save(tmp)
    if model.get_vec_normalize_env() is not None:
        with atomic_path(run_dir / "final_model_vecnormalize.pkl") as tmp:
            model.get_vec_normalize_env().save(str(tmp))
    if (run_dir / "curve.csv").exists():
        plot_curve(run_dir / "curve.csv", run_dir / "curve.png",
                   title=f"{args.algo.upper()} seed {args.seed}, {env_kwargs['backend']} backend",
                   monitor_csv=run_dir / "monitor.csv")
    record.update(timesteps_done=int(model.num_timesteps), wall_s=round(time.time() - t_start, 1),
                  best_mean_reward=float(callbacks[0].best_mean_reward),
                  best_model_timesteps=callbacks[0].best_timesteps,
                  final_mean_reward=final_eval["mean_reward"], final_mean_distance_m=final_eval["mean_distance_m"],
                  evaluations=len(callbacks[0].evaluations_timesteps))
    atomic_write_text(run_dir / "run.json", json.dumps(record, indent=2) + "\n")
    venv.close()
    eval_venv.close()
    return run_dir


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.train``: exit status 2, with the reason, for a bad config or a
    missing extra, before anything is written."""
    args = parse_args(argv)
    return run_command("python -m training.train", args.torch_threads, args.env_threads, lambda: train(args))



__all__ = ["Args", "parse_args", "resolve_config", "claim_run_dir", "run_command", "train", "main", "wrap_envs",
           "model_class", "apply_fast_tanh",
           "apply_exploration",
           # config
           "ACTIVATIONS", "ALGOS", "CHECKPOINT_KEYS", "CONFIG_DIR", "CONFIG_KEYS", "EVAL_KEYS", "NORMALIZE_KEYS",
           "OPTIMIZERS", "RESIDUAL_KEYS", "algo_class", "apply_overrides", "build_action_noise",
           "build_hyperparams", "build_policy_kwargs", "check_config", "check_env_kwargs", "load_config",
           "policy_and_normalizer",
           "make_schedule", "parse_assignment", "resolve_backend",
           # envs
           "ENV_ID", "VEC_ENVS", "TargetSpeedReward", "make_vec_env", "target_speed_reward", "_make_env_fn",
           # loading
           "LearnedPolicy", "load_policy",
           # records
           "CURVE_FIELDS", "machine_info", "plot_curve", "read_curve", "read_monitor", "source_digest",
           "write_curve_row", "_plain"]

if __name__ == "__main__":
    from biped_env.util.extras import run_main
    sys.exit(run_main("python -m training.train", main))
