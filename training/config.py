"""The training config: read a YAML config (``training/configs/<algo>.yaml``), apply the
command line's overrides, check every key and build what SB3 takes from it (schedules,
policy kwargs with torch classes, action noise). Nothing from a config is ever ``eval``-ed."""

from __future__ import annotations

import copy
import inspect
import os
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np

from biped_env.util.checks import known_fields

try:
    import yaml
except ImportError:  # the train extra is missing: main() says which before doing anything
    yaml = None

ALGOS = ("ppo", "sac", "td3")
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
    "policy": "SB3 policy name, e.g. MlpPolicy; or EquivariantMlpPolicy (PPO): MlpPolicy made exactly "
              "left-right equivariant, normalized by mirror-symmetric statistics (training.symmetry)",
    "policy_kwargs": "net_arch (list or dict of lists), activation_fn (a name), log_std_init, ...",
    "hyperparams": "the algorithm's constructor arguments; a schedule is {schedule: linear, initial, final}",
    "action_noise": "TD3/SAC exploration noise: {type: normal|ornstein_uhlenbeck, sigma}, or null",
    "eval": "freq (env steps), episodes, max_episode_steps, deterministic, n_envs (envs run side "
            "by side, in the training's kind of vector env; null: one per episode), best_from (env "
            "steps: evaluations before it do not compete for the best model; a run's last one always does)",
    "checkpoint": "freq (env steps) of checkpoints, 0 for none",
    "mirror_coef": "PPO only: weight of the mirror loss pulling the policy towards left-right "
                   "equivariance (training.symmetry.MirrorPPO); 0 or null for plain PPO",
    "bound_coef": "PPO only: weight of the bound loss, the squared distance of the policy's mean "
                  "action outside [-1, 1] (training.symmetry.MirrorPPO.bound_loss); 0 or null for none",
    "residual": "null, or {policy: pd, scale: 0.3, preset: null}: the agent learns a bounded "
                "correction added to the PD controller's action (training.residual.ResidualPD)",
    "reward_terms": "null, or {energy, action_rate, air_time, air_time_target, posture, posture_target, "
                    "energy_ramp}: "
                    "weights of the gait terms added to the reward (training.reward.GaitReward; 0 "
                    "switches a term off), the air time's target swing (s) and the energy weight's "
                    "ramp [start, end(, initial)] (env steps; training.ramp)",
    "clock": "null, or {period: 1.0, weight: 1.0, band: 0.1, ramp: null}: a gait clock, the stride's "
             "phase in the observation and a reward for each foot's contact in its half of the stride "
             "(training.clock.GaitClock); ramp [start, end(, initial)] (env steps; training.ramp) "
             "brings the reward in from initial (0) at start to weight at end",
    "curriculum": "null, or {up, down, step, start}: each env's terrain difficulty rises by step after "
                  "an episode of >= up metres, falls after one of < down (training.curriculum; needs "
                  "env_kwargs.terrain and vec_env: native)",
    "push_grace": "null, or seconds: from a push's first step to this long after its last, the gait "
                  "terms (reward_terms) and the clock's contact term are not paid (training.grace; "
                  "needs env_kwargs.pushes)",
    "push_grace_floor": "null, or a reward per step: in a push's grace window (push_grace) a step pays "
                        "at least this (training.grace.GraceFloor; 0: living through the window never "
                        "costs more than a fall)",
    "fast_tanh": "true (the default) or false: the networks' tanh layers computed by NumPy "
                 "(training.activations.FastTanh; the same function to 1.4 ulp, 12 times faster on "
                 "the CPU); false keeps torch's own",
    "exploration": "PPO only: null, or {std, correlation}: the policy's standard deviation set at the "
                   "start (after --init-from; null keeps it) and the lag-1 correlation in [0, 1) of "
                   "the rollout's Gaussian draws per env (0: white noise; training.exploration)",
    "phase_pushes": "null, {event, impulse, direction, delay, gap, share} or a list of them: training "
                    "envs are also pushed just after a foot's lift-off or touchdown, the gait phases "
                    "where the walks fell after pushes (training.phasepush; needs env_kwargs.pushes "
                    "and vec_env: native)",
    "push_curriculum": "null, or {up, down, step, start} (defaults 6, 6, 0.05, 0): each env's push level, a "
                       "factor in [0, 1] on env_kwargs.pushes' impulses, rises by step after an "
                       "episode of >= up metres, falls after one of < down (training.curriculum; "
                       "needs env_kwargs.pushes and vec_env: native)",
}
#: The keys of ``residual`` (checked).
RESIDUAL_KEYS = ("policy", "scale", "preset")
#: The keys of the mappings under ``eval`` and ``checkpoint`` (checked likewise).
EVAL_KEYS = ("freq", "episodes", "max_episode_steps", "deterministic", "n_envs", "best_from")
#: What a run's ``eval`` takes where its config is silent (``n_envs`` None: one env per episode).
EVAL_DEFAULTS = {"freq": 10_000, "episodes": 5, "max_episode_steps": 2000, "deterministic": True,
                 "n_envs": None, "best_from": 0}
CHECKPOINT_KEYS = ("freq",)
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs_keys")


def _need_yaml() -> None:
    if yaml is None:
        from biped_env.util.extras import MissingExtra
        raise MissingExtra("yaml", "training")


_LOADER = None


def _yaml_load(stream: Any) -> Any:
    """``yaml.safe_load`` that also reads ``3e-4`` and ``1E5`` as numbers (YAML 1.2 floats),
    where PyYAML's YAML 1.1 rules need a dot (``3.0e-4``) and give the string '3e-4'."""
    global _LOADER
    if _LOADER is None:
        import re

        class Loader(yaml.SafeLoader):
            pass

        Loader.add_implicit_resolver("tag:yaml.org,2002:float",
                                     re.compile(r"^[-+]?[0-9]+(?:\.[0-9]*)?[eE][-+]?[0-9]+$"),
                                     list("-+0123456789"))
        _LOADER = Loader
    return yaml.load(stream, Loader=_LOADER)  # noqa: S506 (a SafeLoader)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"key=value"`` -> (key, value), the value read as safe YAML (never eval), ``3e-4``
    a number."""
    _need_yaml()
    if "=" not in text:
        raise ValueError(f"expected key=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ValueError(f"empty key in {text!r}")
    try:
        value = _yaml_load(raw) if raw.strip() else None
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
        cfg = _yaml_load(fh) or {}
    known_fields(f"config {str(path)!r}", cfg, sorted(CONFIG_KEYS), kind="a YAML mapping")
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


#: The config's name of :class:`training.symmetry.EquivariantPolicy`.
EQUIVARIANT_POLICY = "EquivariantMlpPolicy"


def policy_and_normalizer(cfg: Mapping[str, Any]) -> tuple[Any, type]:
    """The policy argument of the SB3 model (a name, or :class:`training.symmetry.
    EquivariantPolicy`) and the VecNormalize class for the config's ``policy``: the
    equivariant policy needs :class:`training.symmetry.MirrorVecNormalize`."""
    from stable_baselines3.common.vec_env import VecNormalize

    name = cfg.get("policy", "MlpPolicy")
    if name == EQUIVARIANT_POLICY:
        from .symmetry import EquivariantPolicy, MirrorVecNormalize
        return EquivariantPolicy, MirrorVecNormalize
    return name, VecNormalize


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
    from .symmetry import loss_coefficient
    for key, what in (("mirror_coef", "the mirror loss"), ("bound_coef", "the bound loss")):
        if cfg.get(key) is None:
            continue
        if loss_coefficient(key, cfg[key]) > 0 and algo != "ppo":
            raise ValueError(f"{key}: {what} is built into PPO's update; {algo.upper()} "
                             f"takes none (set it to 0 or null)")
    mirror = cfg.get("mirror_coef")
    if cfg.get("policy") == EQUIVARIANT_POLICY:
        if algo != "ppo":
            raise ValueError(f"policy: {EQUIVARIANT_POLICY} is an actor-critic policy for PPO, not "
                             f"{algo.upper()}")
        if mirror:
            raise ValueError(f"mirror_coef: {EQUIVARIANT_POLICY} is equivariant by construction, its "
                             f"mirror loss is zero (set mirror_coef to 0 or null)")
    residual = cfg.get("residual")
    if residual is not None:
        if not isinstance(residual, Mapping) or residual.get("policy") != "pd":
            raise ValueError(f"residual must be null or a mapping with policy: pd (and scale, preset), "
                             f"got {residual!r}")
    from .clock import check_clock
    from .curriculum import CURRICULA
    from .reward import check_terms
    check_terms(cfg.get("reward_terms"))
    if check_clock(cfg.get("clock")) is not None and residual is not None:
        raise ValueError("clock: a residual policy with a clock is not supported (set one of them to null)")
    from .grace import check_floor, check_grace
    if check_grace(cfg.get("push_grace")) > 0 and not (cfg.get("env_kwargs") or {}).get("pushes"):
        raise ValueError("push_grace: the training envs have no pushes (set env_kwargs.pushes, or "
                         "push_grace to null)")
    if check_floor(cfg.get("push_grace_floor")) is not None and check_grace(cfg.get("push_grace")) <= 0:
        raise ValueError("push_grace_floor: needs a grace window (set push_grace to seconds > 0, or "
                         "push_grace_floor to null)")
    from .phasepush import check_phase_pushes_key
    if check_phase_pushes_key(cfg.get("phase_pushes")):
        if not (cfg.get("env_kwargs") or {}).get("pushes"):
            raise ValueError("phase_pushes: the training envs need pushes (env_kwargs.pushes, e.g. "
                             "{impulse: [5, 18]}), which report every push in info['push']")
        if cfg.get("vec_env", "dummy") != "native":
            raise ValueError("phase_pushes: needs vec_env: native (its vector env pushes on demand)")
    for curriculum in CURRICULA:
        if curriculum.check(cfg.get(curriculum.key)) is None:
            continue
        if not (cfg.get("env_kwargs") or {}).get(curriculum.world):
            raise ValueError(f"{curriculum.key}: the training envs need {curriculum.needs}")
        if cfg.get("vec_env", "dummy") != "native":
            raise ValueError(f"{curriculum.key}: needs vec_env: native (its vector env sets "
                             f"{curriculum.sets} per env)")
    for key, valid in (("eval", EVAL_KEYS), ("checkpoint", CHECKPOINT_KEYS), ("normalize", NORMALIZE_KEYS),
                       ("residual", RESIDUAL_KEYS)):
        value = cfg.get(key)
        if value is None:
            continue
        known_fields(key, value, valid, kind=f"a mapping of {list(valid)}")
    eval_settings(cfg.get("eval"))
    fast_tanh_setting(cfg)
    from .exploration import check_exploration
    if check_exploration(cfg.get("exploration")) is not None and algo != "ppo":
        raise ValueError(f"exploration: PPO's Gaussian exploration; {algo.upper()} has its own "
                         f"(action_noise, or set exploration to null)")


def fast_tanh_setting(cfg: Mapping[str, Any]) -> bool:
    """The config's ``fast_tanh``: true where it is absent or null; ValueError for a value
    that is not true, false or null."""
    value = cfg.get("fast_tanh")
    if value is None:
        return True
    if not isinstance(value, bool):
        raise ValueError(f"fast_tanh must be true or false, got {value!r}")
    return value


def eval_settings(ev: Mapping[str, Any] | None) -> dict[str, Any]:
    """The evaluation's settings: :data:`EVAL_DEFAULTS` updated by the config's ``eval``, with
    ``n_envs`` resolved (None: one env per episode). Raises ValueError for a count that is
    not a whole number >= 1, for more envs than episodes (an env with no episode to run), or
    for a ``best_from`` that is not a whole number >= 0."""
    out = {**EVAL_DEFAULTS, **dict(ev or {})}
    for key in ("freq", "episodes", "max_episode_steps"):
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"eval.{key} must be a whole number >= 1, got {v!r}")
    v = out["best_from"]
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"eval.best_from must be a whole number of env steps >= 0, got {v!r}")
    n = out["n_envs"]
    if n is None:
        n = out["episodes"]
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= out["episodes"]:
        raise ValueError(f"eval.n_envs must be null or a whole number from 1 to eval.episodes "
                         f"({out['episodes']}), got {out['n_envs']!r}")
    out["n_envs"] = int(n)
    return out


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
