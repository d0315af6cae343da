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
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import datetime as _dt
import inspect
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from biped_env.tool.policies import SB3Policy, load_sb3, run_config_path
from biped_env.util.atomic import atomic_path, atomic_savefig, atomic_write_bytes, atomic_write_text

try:
    import yaml
except ImportError:  # the train extra is missing: main() says which before doing anything
    yaml = None

ENV_ID = "biped_env/FiveLinkBiped-v0"
ALGOS = ("ppo", "sac", "td3")
VEC_ENVS = ("dummy", "subproc", "native")
CONFIG_DIR = Path(__file__).resolve().parent / "configs"

#: ``policy_kwargs.activation_fn`` names -> torch module class names (looked up in torch.nn).
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU",
               "gelu": "GELU", "silu": "SiLU"}
#: ``policy_kwargs.optimizer_class`` names -> torch.optim class names.
OPTIMIZERS = {"adam": "Adam", "adamw": "AdamW", "rmsprop": "RMSprop"}

#: Top-level keys of a config file, with their meaning (checked: an unknown key is an error).
CONFIG_KEYS = {
    "algo": "ppo, sac or td3 (must match --algo)",
    "env_kwargs": "keyword arguments of gym.make; backend: auto picks 'compiled' when it exists",
    "max_episode_steps": "episode length of the training envs (env steps of st = 10 ms)",
    "forward_speed_target": "m/s, or null: the forward reward peaks at this torso speed (TargetSpeedReward)",
    "n_envs": "number of training envs",
    "vec_env": "dummy (one process), subproc (one process per env) or native (the compiled vector env)",
    "normalize": "VecNormalize kwargs (norm_obs, norm_reward, clip_obs, clip_reward), or null for none",
    "policy": "SB3 policy name, e.g. MlpPolicy",
    "policy_kwargs": "net_arch (list or dict of lists), activation_fn (a name), log_std_init, ...",
    "hyperparams": "the algorithm's constructor arguments; a schedule is {schedule: linear, initial, final}",
    "action_noise": "TD3/SAC exploration noise: {type: normal|ornstein_uhlenbeck, sigma}, or null",
    "eval": "freq (env steps), episodes, max_episode_steps, deterministic",
    "checkpoint": "freq (env steps) of checkpoints, 0 for none",
    "mirror_coef": "PPO only: weight of the mirror loss pulling the policy towards left-right "
                   "equivariance (training.symmetry.MirrorPPO); 0 or null for plain PPO",
    "residual": "null, or {policy: pd, scale: 0.3, preset: null}: the agent learns a bounded "
                "correction added to the PD controller's action (training.residual.ResidualPD)",
}
#: The keys of ``residual`` (checked).
RESIDUAL_KEYS = ("policy", "scale", "preset")
#: The keys of the mappings under ``eval`` and ``checkpoint`` (checked likewise).
EVAL_KEYS = ("freq", "episodes", "max_episode_steps", "deterministic")
CHECKPOINT_KEYS = ("freq",)
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs_keys")


def _need_yaml() -> None:
    if yaml is None:
        from biped_env.util.extras import MissingExtra
        raise MissingExtra("yaml", "training")


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# Config: load, override, resolve
# --------------------------------------------------------------------------------------
def parse_assignment(text: str) -> tuple[str, Any]:
    """``"key=value"`` -> (key, value), the value read by ``yaml.safe_load`` (never eval)."""
    _need_yaml()
    if "=" not in text:
        raise ValueError(f"expected key=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ValueError(f"empty key in {text!r}")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot read the value of {key!r} as YAML ({raw!r}): {exc}") from None
    return key, value


def load_config(algo: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Read a YAML config (default: the shipped one of ``algo``) and check its keys."""
    _need_yaml()
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    path = Path(path) if path is not None else CONFIG_DIR / f"{algo}.yaml"
    if not path.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    with open(path) as fh:
        cfg = yaml.safe_load(fh) or {}
    if not isinstance(cfg, dict):
        raise ValueError(f"config {str(path)!r} must be a YAML mapping, got {type(cfg).__name__}")
    unknown = set(cfg) - set(CONFIG_KEYS)
    if unknown:
        raise ValueError(f"config {str(path)!r}: unknown key(s) {sorted(unknown)}; known: {sorted(CONFIG_KEYS)}")
    if cfg.get("algo", algo) != algo:
        raise ValueError(f"config {str(path)!r} is for algo {cfg['algo']!r}, not {algo!r}")
    cfg["algo"] = algo
    return cfg


def apply_overrides(cfg: dict[str, Any], env_kwargs: Sequence[str], sets: Sequence[str]) -> dict[str, Any]:
    """A copy of ``cfg`` with ``--env-kwargs k=v`` and ``--set a.b=v`` applied."""
    cfg = copy.deepcopy(cfg)
    for text in env_kwargs:
        key, value = parse_assignment(text)
        cfg.setdefault("env_kwargs", {})[key] = value
    for text in sets:
        key, value = parse_assignment(text)
        parts = key.split(".")
        if parts[0] not in CONFIG_KEYS:
            raise ValueError(f"--set {key}: unknown config key {parts[0]!r}; known: {sorted(CONFIG_KEYS)}")
        node = cfg
        for p in parts[:-1]:
            if node.get(p) is None:
                node[p] = {}
            if not isinstance(node[p], dict):
                raise ValueError(f"--set {key}: {p!r} is not a mapping in the config")
            node = node[p]
        node[parts[-1]] = value
    return cfg


def resolve_backend(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``env_kwargs`` with ``backend`` resolved (``auto`` or none: the env's
    default; :func:`biped_env.tool.backend.resolve_backend`)."""
    from biped_env.tool.backend import resolve_backend as resolve

    return {**env_kwargs, "backend": resolve(env_kwargs.get("backend"))}


def check_env_kwargs(env_kwargs: Mapping[str, Any]) -> None:
    """Raise ValueError for a key that ``FiveLinkBipedEnv`` does not take."""
    from biped_env.envs.env import FiveLinkBipedEnv

    known = set(inspect.signature(FiveLinkBipedEnv.__init__).parameters) - {"self"}
    unknown = set(env_kwargs) - known
    if unknown:
        raise ValueError(f"env_kwargs: unknown key(s) {sorted(unknown)}; FiveLinkBipedEnv takes {sorted(known)}")


def make_schedule(value: Any, name: str) -> Any:
    """A number stays a number; ``{schedule: linear, initial, final}`` becomes SB3's LinearSchedule."""
    if not isinstance(value, Mapping):
        return value
    from stable_baselines3.common.utils import LinearSchedule

    kind = value.get("schedule")
    if kind == "linear":
        # SB3 calls it with progress_remaining going from 1 to 0 over training.
        return LinearSchedule(float(value["initial"]), float(value.get("final", 0.0)), 1.0)
    if kind == "constant":
        return float(value["initial"])
    raise ValueError(f"{name}: schedule must be 'linear' or 'constant', got {kind!r}")


def build_policy_kwargs(pk: Mapping[str, Any] | None) -> dict[str, Any]:
    """Map the config's structured policy_kwargs to SB3's (names -> torch classes)."""
    import torch

    out = dict(pk or {})
    if "activation_fn" in out:
        name = out["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(f"policy_kwargs.activation_fn must be one of {sorted(ACTIVATIONS)}, got {name!r}")
        out["activation_fn"] = getattr(torch.nn, ACTIVATIONS[name])
    if "optimizer_class" in out:
        name = out["optimizer_class"]
        if name not in OPTIMIZERS:
            raise ValueError(f"policy_kwargs.optimizer_class must be one of {sorted(OPTIMIZERS)}, got {name!r}")
        out["optimizer_class"] = getattr(torch.optim, OPTIMIZERS[name])
    arch = out.get("net_arch")
    if arch is not None and not isinstance(arch, (list, dict)):
        raise ValueError(f"policy_kwargs.net_arch must be a list of layer sizes or a dict of lists, got {arch!r}")
    return out


def algo_class(algo: str) -> Any:
    """The SB3 class of ``algo``."""
    import stable_baselines3 as sb3
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


def check_config(algo: str, cfg: Mapping[str, Any]) -> None:
    """Raise ValueError, naming the valid names, for an unknown hyperparameter (one the
    algorithm's constructor does not take) or an unknown key under eval, checkpoint or
    normalize; called before the run folder is made."""
    takes = set(inspect.signature(algo_class(algo).__init__).parameters) - {"self"}
    settable = sorted(takes - {"env", "policy", "policy_kwargs", "seed", "device", "tensorboard_log",
                               "verbose", "_init_setup_model", "action_noise"})
    unknown = sorted(set(cfg.get("hyperparams") or {}) - takes)
    if unknown:
        raise ValueError(f"hyperparams: unknown key(s) {unknown} for {algo.upper()}; valid: {settable}")
    mirror = cfg.get("mirror_coef")
    if mirror is not None:
        if isinstance(mirror, bool) or not isinstance(mirror, (int, float)) or not mirror >= 0 \
                or mirror == float("inf"):
            raise ValueError(f"mirror_coef must be a finite number >= 0 or null, got {mirror!r}")
        if mirror > 0 and algo != "ppo":
            raise ValueError(f"mirror_coef: the mirror loss is built into PPO's update; {algo.upper()} "
                             f"takes none (set it to 0 or null)")
    residual = cfg.get("residual")
    if residual is not None:
        if not isinstance(residual, Mapping) or residual.get("policy") != "pd":
            raise ValueError(f"residual must be null or a mapping with policy: pd (and scale, preset), "
                             f"got {residual!r}")
    for key, valid in (("eval", EVAL_KEYS), ("checkpoint", CHECKPOINT_KEYS), ("normalize", NORMALIZE_KEYS),
                       ("residual", RESIDUAL_KEYS)):
        value = cfg.get(key)
        if value is None:
            continue
        if not isinstance(value, Mapping):
            raise ValueError(f"{key} must be a mapping of {list(valid)}, got {value!r}")
        unknown = sorted(set(value) - set(valid))
        if unknown:
            raise ValueError(f"{key}: unknown key(s) {unknown}; valid: {list(valid)}")


def build_hyperparams(algo: str, hp: Mapping[str, Any] | None) -> dict[str, Any]:
    """The algorithm's constructor kwargs, with schedules and SB3's tuple arguments built."""
    out = {}
    for key, value in dict(hp or {}).items():
        if key in ("learning_rate", "clip_range", "clip_range_vf"):
            value = make_schedule(value, f"hyperparams.{key}")
        elif key == "train_freq" and isinstance(value, list):
            value = tuple(value)  # e.g. [1, episode]
        out[key] = value
    for forbidden in ("env", "policy", "policy_kwargs", "seed", "device", "tensorboard_log", "verbose"):
        if forbidden in out:
            raise ValueError(f"hyperparams.{forbidden}: set it elsewhere (command line or its own config key)")
    return out


def build_action_noise(spec: Mapping[str, Any] | None, n_actions: int):
    """SB3 action noise from ``{type: normal|ornstein_uhlenbeck, sigma}``, or None."""
    if spec is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kinds = {"normal": NormalActionNoise, "ornstein_uhlenbeck": OrnsteinUhlenbeckActionNoise}
    kind = spec.get("type")
    if kind not in kinds:
        raise ValueError(f"action_noise.type must be one of {sorted(kinds)}, got {kind!r}")
    sigma = float(spec["sigma"])
    return kinds[kind](mean=np.zeros(n_actions), sigma=sigma * np.ones(n_actions))


# --------------------------------------------------------------------------------------
# Envs
# --------------------------------------------------------------------------------------
def target_speed_reward(reward: float, info: Mapping[str, Any], target: float) -> tuple[float, float]:
    """The env's reward with its forward term ``w * vx`` replaced by
    ``w * (target - |vx - target|)``: the same below the target speed, falling as fast
    above it, so the forward reward peaks at ``target``.

    reward: the env's reward; info: its step info (``reward_forward``, ``x_velocity`` m/s);
    target: m/s. Returns (new reward, the new forward term). With it a policy gains nothing
    by going faster than ``target`` (left alone, PPO finds running gaits of 3 to 6 m/s).
    """
    vx, fwd = float(info["x_velocity"]), float(info["reward_forward"])
    weight = fwd / vx if vx != 0.0 else 0.0
    shaped = weight * (target - abs(vx - target))
    return reward - fwd + shaped, shaped


def _make_env_fn(env_kwargs: dict[str, Any], max_episode_steps: int,
                 forward_speed_target: float | None = None) -> Callable[[], Any]:
    def thunk():
        import biped_env  # noqa: F401  (registers the env in a fresh worker process)

        env = gym.make(ENV_ID, max_episode_steps=max_episode_steps, **env_kwargs)
        if forward_speed_target is not None:
            env = TargetSpeedReward(env, forward_speed_target)
        return env
    return thunk


class TargetSpeedReward(gym.Wrapper):
    """The env's reward with the forward term peaking at ``target`` m/s
    (:func:`target_speed_reward`); ``info["reward_forward_target"]`` holds the paid term."""

    def __init__(self, env: gym.Env, target: float):
        super().__init__(env)
        if not (np.isfinite(target) and target > 0):
            raise ValueError(f"forward_speed_target must be a positive speed (m/s), got {target}")
        self.target = float(target)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward, info["reward_forward_target"] = target_speed_reward(reward, info, self.target)
        return obs, reward, terminated, truncated, info


def make_vec_env(env_kwargs: dict[str, Any], n_envs: int, max_episode_steps: int, kind: str = "dummy",
                 monitor_file: str | None = None, forward_speed_target: float | None = None,
                 env_threads: int = 1):
    """SB3 vector env of ``n_envs`` copies of ``gym.make(ENV_ID, **env_kwargs)`` (with
    :class:`TargetSpeedReward` when ``forward_speed_target`` is given), with VecMonitor:
    ``kind`` dummy (DummyVecEnv), subproc (SubprocVecEnv) or native
    (:class:`training.native.NativeVecEnv`, ``env_threads`` threads; the same transitions
    as dummy). The public :func:`training.make_vec_env` makes the native one alone."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if kind not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {kind!r}")
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    if kind == "native":
        from .native import NativeVecEnv
        venv = NativeVecEnv(n_envs, max_episode_steps=max_episode_steps, forward_speed_target=forward_speed_target,
                            num_threads=env_threads, **env_kwargs)
        return VecMonitor(venv, filename=monitor_file, info_keywords=("x_position",))
    fns = [_make_env_fn(env_kwargs, max_episode_steps, forward_speed_target) for _ in range(n_envs)]
    venv = SubprocVecEnv(fns) if kind == "subproc" and n_envs > 1 else DummyVecEnv(fns)
    return VecMonitor(venv, filename=monitor_file, info_keywords=("x_position",))


# --------------------------------------------------------------------------------------
# Callbacks
# --------------------------------------------------------------------------------------
def _callbacks():
    """The callback classes (defined lazily: SB3 is imported only when training)."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class SaveVecNormalize(BaseCallback):
        """On a new best evaluation, save the VecNormalize statistics beside ``best_model.zip``."""

        def __init__(self, path: str):
            super().__init__()
            self.path = path

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                with atomic_path(self.path) as tmp:
                    vn.save(str(tmp))
            return True

    class GaitEvalCallback(EvalCallback):
        """EvalCallback that also records how far each evaluation episode walked (x0, m) and
        writes the evaluation curve (``curve.csv``, ``curve.png``) after every evaluation."""

        def __init__(self, *a, curve_path: str, start_time: float, **kw):
            super().__init__(*a, **kw)
            self.curve_path = curve_path
            self.start_time = start_time
            self._distances: list[float] = []
            self.best_timesteps: int | None = None  # env steps of the best evaluation so far
            self.last_row: dict[str, Any] | None = None  # the last evaluation's curve row

        def _log_success_callback(self, locals_, globals_):
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                self._distances.append(float(locals_["info"]["x_position"]))

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self._distances = []
                best_before = self.best_mean_reward
            keep_going = super()._on_step()
            if due:
                if self.best_mean_reward > best_before:
                    self.best_timesteps = self.num_timesteps
                lengths = self.evaluations_length[-1]
                self.last_row = row = {"timesteps": self.num_timesteps,
                       "mean_reward": float(np.mean(self.evaluations_results[-1])),
                       "std_reward": float(np.std(self.evaluations_results[-1])),
                       "mean_ep_length": float(np.mean(lengths)),
                       "min_ep_length": int(np.min(lengths)),
                       "mean_distance_m": float(np.mean(self._distances)) if self._distances else float("nan"),
                       "wall_s": round(time.time() - self.start_time, 1)}
                self.logger.record("eval/mean_distance_m", row["mean_distance_m"])
                write_curve_row(self.curve_path, row)
            return keep_going

        def evaluate_now(self) -> dict[str, Any]:
            """Evaluate at the current step, as a scheduled evaluation does (curve row, best
            model, evaluations.npz), unless the last evaluation was at this step; returns the
            curve row of the evaluation at the current step."""
            done = self.evaluations_timesteps[-1] if self.evaluations_timesteps else None
            if done != self.num_timesteps:
                freq, self.eval_freq = self.eval_freq, 1  # due now
                try:
                    self._on_step()
                finally:
                    self.eval_freq = freq
            return self.last_row

    return SaveVecNormalize, GaitEvalCallback


CURVE_FIELDS = ("timesteps", "mean_reward", "std_reward", "mean_ep_length", "min_ep_length",
                "mean_distance_m", "wall_s")


def write_curve_row(path: str, row: Mapping[str, Any]) -> None:
    """Add ``row`` to the curve file, rewriting it atomically (a kill never leaves half a row)."""
    import io
    old = Path(path).read_bytes() if os.path.exists(path) else b""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS)
    if not old:
        w.writeheader()
    w.writerow(row)
    atomic_write_bytes(path, old + buf.getvalue().encode())


def read_curve(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """``curve.csv`` -> dict of columns (float arrays)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in CURVE_FIELDS}


def read_monitor(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """VecMonitor's ``monitor.csv`` -> ``steps`` (env steps at each episode's end, all envs
    together), ``r`` (episode return), ``l`` (length)."""
    with open(path, newline="") as fh:
        first = fh.readline()
        if not first.startswith("#"):
            fh.seek(0)
        rows = list(csv.DictReader(fh))
    r = np.array([float(x["r"]) for x in rows])
    length = np.array([float(x["l"]) for x in rows])
    return {"steps": np.cumsum(length), "r": r, "l": length}


def plot_curve(curve_csv: str | os.PathLike, out_png: str | os.PathLike, title: str = "",
               monitor_csv: str | os.PathLike | None = None) -> None:
    """Plot the training curve: training episode return (running mean of 100 episodes, from
    ``monitor_csv`` if given), evaluation return (+- std), episode length, distance walked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = read_curve(curve_csv)
    panels = 4 if monitor_csv is not None and os.path.exists(monitor_csv) else 3
    fig, axes = plt.subplots(1, panels, figsize=(4 * panels, 3.4))
    if panels == 4:
        m = read_monitor(monitor_csv)
        k = min(100, max(len(m["r"]), 1))
        smooth = np.convolve(m["r"], np.ones(k) / k, mode="valid") if len(m["r"]) >= k else m["r"]
        axes[0].plot(m["steps"], m["r"], ",", color="0.6", alpha=0.5)
        axes[0].plot(m["steps"][len(m["steps"]) - len(smooth):], smooth, color="C0")
        axes[0].set_ylabel("training episode return (10 s)")
        axes = axes[1:]
    t = c["timesteps"]
    axes[0].plot(t, c["mean_reward"], "o-", ms=3)
    axes[0].fill_between(t, c["mean_reward"] - c["std_reward"], c["mean_reward"] + c["std_reward"], alpha=0.25)
    axes[0].set_ylabel("evaluation return (20 s)")
    axes[1].plot(t, c["mean_ep_length"], "o-", ms=3, label="mean")
    axes[1].plot(t, c["min_ep_length"], ".-", ms=3, label="min")
    axes[1].set_ylabel("evaluation episode length (10 ms steps)", fontsize=9)
    axes[1].legend(fontsize=8)
    axes[2].plot(t, c["mean_distance_m"], "o-", ms=3)
    axes[2].set_ylabel("evaluation distance walked (m)")
    for ax in fig.axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, out_png, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# Run record
# --------------------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    """Python, platform, CPU and package versions, for the run record."""
    import importlib.metadata as md

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("biped-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch", "PyYAML"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip() or None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "biped_env",
                                "baselines", "training"], cwd=root, capture_output=True, text=True,
                               timeout=10).stdout.split("\n")
        dirty = [line[3:] for line in dirty if line.strip()]
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return {"python": platform.python_version(), "platform": platform.platform(), "cpu": cpu,
            "cpu_count": os.cpu_count(), "git_commit": commit, "git_modified": dirty,
            "source_sha256": source_digest(root), "versions": versions}


def source_digest(root: Path) -> dict[str, str]:
    """SHA-256 of the Python sources of biped_env, baselines and training (the code a run
    depends on, committed or not): equal digests mean the same simulator and scripts."""
    import hashlib

    out = {}
    for pkg in ("biped_env", "baselines", "training"):
        h = hashlib.sha256()
        for f in sorted((root / pkg).glob("*.py")):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
        out[pkg] = h.hexdigest()[:16]
    return out


def _plain(obj: Any) -> Any:
    """Config values as plain YAML types (tuples -> lists)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------
def train(args: Args) -> Path:
    """Train one model as ``args`` say; return the run folder."""
    t_start = time.time()

    # 1. Resolved config: the file, the command-line overrides, the backend that exists.
    cfg = apply_overrides(load_config(args.algo, args.config), args.env_kwargs, args.set)
    cfg["env_kwargs"] = resolve_backend(cfg.get("env_kwargs") or {})
    check_env_kwargs(cfg["env_kwargs"])
    env_kwargs = cfg["env_kwargs"]
    n_envs = int(cfg.get("n_envs", 1))
    max_steps = int(cfg.get("max_episode_steps", 1000))
    ev = {"freq": 10_000, "episodes": 5, "max_episode_steps": 2000, "deterministic": True, **(cfg.get("eval") or {})}
    cfg["eval"] = ev
    ckpt_freq = int((cfg.get("checkpoint") or {}).get("freq", 0))
    if args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    # Everything the config says is checked before a file is written.
    check_config(args.algo, cfg)
    hyperparams = build_hyperparams(args.algo, cfg.get("hyperparams"))
    build_policy_kwargs(cfg.get("policy_kwargs"))
    build_action_noise(cfg.get("action_noise"), 4)
    if cfg.get("vec_env", "dummy") not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {cfg.get('vec_env')!r}")
    if cfg.get("vec_env") == "native" and env_kwargs["backend"] != "compiled":
        raise ValueError(f"vec_env native needs the compiled backend, got {env_kwargs['backend']!r}")
    # (main applies the rule before torch is imported; from Python, call
    # training.threads.apply_thread_plan before importing torch for the wait policy)
    from .threads import apply_thread_plan
    torch_threads, env_threads = apply_thread_plan(args.torch_threads, args.env_threads)

    # 2. Run folder and its record.
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or f"runs/{args.algo}_s{args.seed}_{stamp}")
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        if not args.overwrite or not run_dir.is_dir():
            raise ValueError(f"run folder {str(run_dir)!r} exists and is not empty; give another "
                             f"--run-dir, or --overwrite to replace it")
        import shutil
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(_plain(cfg), sort_keys=False))
    command = shlex.join([Path(sys.executable).name, "-m", "training.train", *sys.argv[1:]])
    atomic_write_text(run_dir / "command.sh", command + "\n")
    record = {"algo": args.algo, "seed": args.seed, "timesteps_requested": args.timesteps,
              "torch_threads": torch_threads, "env_threads": env_threads, "device": args.device, "started": stamp,
              "command": command, **machine_info()}
    atomic_write_text(run_dir / "run.json", json.dumps(record, indent=2) + "\n")

    import torch
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import CheckpointCallback, CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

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
    eval_venv = make_vec_env(env_kwargs, 1, int(ev["max_episode_steps"]), "dummy", forward_speed_target=target)
    residual = cfg.get("residual")
    if residual is not None:
        from .residual import DEFAULT_SCALE, ResidualPD
        rkw = {"scale": float(residual.get("scale", DEFAULT_SCALE)), "pd_preset": residual.get("preset")}
        venv, eval_venv = ResidualPD(venv, **rkw), ResidualPD(eval_venv, **rkw)
    norm = cfg.get("normalize")
    if norm is not None:
        norm = {"gamma": hyperparams.get("gamma", 0.99), **norm}
        venv = VecNormalize(venv, **norm)
        eval_venv = VecNormalize(eval_venv, **{**norm, "norm_reward": False}, training=False)
    eval_venv.seed(args.seed + 10_000)

    # 4. Model.
    algo_cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[args.algo]
    if cfg.get("mirror_coef"):
        from .symmetry import MirrorPPO
        algo_cls = MirrorPPO
        hyperparams["mirror_coef"] = float(cfg["mirror_coef"])
    noise = build_action_noise(cfg.get("action_noise"), venv.action_space.shape[0])
    if noise is not None:
        hyperparams["action_noise"] = noise
    model = algo_cls(cfg.get("policy", "MlpPolicy"), venv, seed=args.seed, device=args.device,
                     policy_kwargs=build_policy_kwargs(cfg.get("policy_kwargs")),
                     verbose=1 if args.verbose >= 2 else 0, **hyperparams)
    formats = ["csv", "tensorboard"] + (["stdout"] if args.verbose >= 2 else [])
    model.set_logger(configure(str(run_dir), formats))

    # 5. Callbacks: evaluation keeping the best model (and its normalization), checkpoints.
    SaveVecNormalize, GaitEvalCallback = _callbacks()
    callbacks = [GaitEvalCallback(
        eval_venv, n_eval_episodes=int(ev["episodes"]), eval_freq=max(int(ev["freq"]) // n_envs, 1),
        deterministic=bool(ev["deterministic"]), best_model_save_path=str(run_dir),
        log_path=str(run_dir), verbose=1 if args.verbose >= 1 else 0,
        callback_on_new_best=SaveVecNormalize(str(run_dir / "best_model_vecnormalize.pkl")),
        curve_path=str(run_dir / "curve.csv"), start_time=t_start)]
    if ckpt_freq > 0:
        callbacks.append(CheckpointCallback(max(ckpt_freq // n_envs, 1), str(run_dir / "checkpoints"),
                                            name_prefix="model", save_vecnormalize=True))

    # 6. Learn; a final evaluation (unless the last one was at the last step), so that every
    #    run, however short, has its evaluation, its best model and its curve; then the final
    #    model and the record.
    model.learn(total_timesteps=args.timesteps, callback=CallbackList(callbacks), progress_bar=args.progress_bar)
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


# --------------------------------------------------------------------------------------
# Loading a trained policy for evaluation
# --------------------------------------------------------------------------------------
#: A trained model as a policy of the env (the one SB3 policy of every tool).
LearnedPolicy = SB3Policy


def load_policy(path: str | os.PathLike, device: str = "cpu") -> Any:
    """Load a model saved by :func:`train` (a ``.zip``) with its run's config and
    VecNormalize statistics (in a checkpoint folder, the run folder above):
    :func:`biped_env.tool.policies.load_sb3`, for a model that belongs to a run. A
    residual run gives a :class:`biped_env.tool.policies.ResidualPolicy` with PD under it.
    Only load files you trust: SB3 zips and the statistics are pickles."""
    model_path = Path(path)
    if model_path.is_file() and run_config_path(model_path) is None:
        raise ValueError(f"no config.yaml beside {str(model_path)!r}: it says the algorithm and observation")
    return load_sb3(model_path, device=device)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.train``: exit status 2, with the reason, for a bad config or a
    missing extra, before anything is written."""
    args = parse_args(argv)
    from .threads import apply_thread_plan
    try:
        # before torch is imported: OpenMP reads its wait policy when it loads
        apply_thread_plan(args.torch_threads, args.env_threads)
    except ValueError as exc:
        print(f"python -m training.train: error: {exc}", file=sys.stderr)
        return 2
    from biped_env.util.extras import require
    for module in ("yaml", "torch", "stable_baselines3"):
        require(module, "training")
    try:
        run_dir = train(args)
    except ValueError as exc:
        print(f"python -m training.train: error: {exc}", file=sys.stderr)
        return 2
    print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    from biped_env.util.extras import run_main
    sys.exit(run_main("python -m training.train", main))
