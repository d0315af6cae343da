"""Policy names: the one loader behind ``biped-sim --controller``, ``python -m
baselines.evaluate --policy`` and ``python -m training.compare --policy``.

:func:`load_policy` turns a name into an object with SB3's ``predict(observation, state,
episode_start, deterministic) -> (action, state)``, built for an env. A name is, tried in
this order:

- a path ending in ``.zip``: an SB3 model (:func:`load_sb3`, below);
- a path ending in ``.npz`` or ``.mat``: a taught clustered-regression model, given to the
  ``cr`` controller;
- ``pd-PRESET``: the ``pd`` controller with the preset PRESET of pdparams.toml (``pd-teach``);
- a name of the entry-point group ``biped_env.controllers`` (``pd``, ``cr``): the
  controllers are found through it, so that this package never imports them itself;
- ``module:attribute``: a class or factory importable from ``module``.

A controller class is built with ``cls.from_env(env[, extra])`` where it has ``from_env``
and an env is given (the controller takes the env's robot, ``st`` and ``max_torque``), else
``cls([extra])``; ``extra`` is an additional-parameter file (pdparams.toml for ``pd``, a
model for ``cr``).

SB3 models (:func:`load_sb3`). Only load files you trust: the zip and the statistics are
pickles.

- The algorithm: the one a training run's ``config.yaml`` names (``algo``), where the model
  belongs to a run (:func:`run_config_path`: ``config.yaml`` beside the zip, or in the
  folder above it for a zip in ``checkpoints/``); otherwise PPO, SAC, TD3, A2C and DDPG are
  tried in turn.
- The VecNormalize statistics, one rule (:func:`vecnormalize_path`): the first file of
  ``<stem>_vecnormalize.pkl`` (a run's best and final models), ``<prefix>_vecnormalize_
  <N>_steps.pkl`` for a checkpoint ``<prefix>_<N>_steps.zip``, ``vecnormalize.pkl`` and
  ``<stem>.pkl`` beside the zip. A run whose config normalizes (``normalize`` not null)
  must have them.
- The observation: the env's 16 values, less x0 where the model was trained without it
  (an observation space of 15), normalized by the statistics (:class:`SB3Policy`).
- A residual run (``residual: {policy: NAME, scale, preset}`` in its config, as
  ``training.train`` writes it): the model's correction is added to the action of the
  controller NAME (with its preset) found by this same loader, scaled by ``scale`` and
  limited to [-1, 1] (:class:`ResidualPolicy`). This is the hook through which training's
  residual policies load without this package importing training.
- A run with a gait clock (``clock: {period, ...}``): the model takes the observation with
  the clock's two values (:mod:`biped_env.tool.clock`), which :class:`ClockPolicy` appends
  from the steps since the episode began (its state).
"""

from __future__ import annotations

import importlib
import math
import pickle
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

#: Entry-point group of the named controllers (``pyproject.toml``).
CONTROLLER_GROUP = "biped_env.controllers"
#: SB3 algorithms tried, in order, for a zip that no run's config describes.
SB3_ALGOS = ("PPO", "SAC", "TD3", "A2C", "DDPG")
#: A run config's ``algo`` -> the SB3 class that loads its models.
RUN_ALGOS = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}
#: Files of a taught clustered-regression model.
CR_MODEL_SUFFIXES = (".npz", ".mat")
#: Default bound of a residual correction, in action units (a run config's residual.scale).
DEFAULT_RESIDUAL_SCALE = 0.3


# -- named controllers ------------------------------------------------------------------------
def controller_names() -> dict[str, Any]:
    """The installed named controllers: entry points of the group :data:`CONTROLLER_GROUP`."""
    return {ep.name: ep for ep in entry_points(group=CONTROLLER_GROUP)}


def _named(name: str) -> Any:
    eps = controller_names()
    if name not in eps:
        raise ValueError(f"unknown policy {name!r}: no controller named {name!r} is installed "
                         f"(entry-point group {CONTROLLER_GROUP}: {sorted(eps) or 'none'}); install "
                         f"the project with `pip install -e .`, or give module:Class or a model file")
    try:
        return eps[name].load()
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"controller {name!r} ({eps[name].value}) cannot be loaded: {exc}") from None


def _build(spec: str, factory: Any, env: Any, extra: str | None, **kwargs: Any) -> Any:
    args = () if extra is None else (extra,)
    try:
        if env is not None and hasattr(factory, "from_env"):
            return factory.from_env(env, *args, **kwargs)
        return factory(*args, **kwargs)
    except ValueError as exc:
        raise ValueError(f"cannot build the policy {spec!r}: {exc}") from None


def load_policy(spec: str, env: Any = None, extra: str | None = None, device: str = "cpu") -> Any:
    """The policy named by ``spec`` (see the module docstring), built for ``env`` (a
    FiveLinkBiped env, or None: the controllers' defaults); ``extra``: an additional-parameter
    file for a named controller. ``ValueError`` naming what is wrong; a missing optional
    module (stable-baselines3 for a zip) raises :class:`biped_env.util.extras.MissingExtra`."""
    spec = str(spec)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix == ".zip":
        if extra is not None:
            raise ValueError("an additional-parameter file (--extra) does not apply to an SB3 model")
        return load_sb3(path, env, device=device)
    if suffix in CR_MODEL_SUFFIXES:
        if not path.is_file():
            raise ValueError(f"{path}: no such model file")
        if extra is not None:
            raise ValueError("give a taught model either as the policy FILE or as cr with the "
                             "additional-parameter file FILE, not both")
        return _build(spec, _named("cr"), env, str(path))
    names = controller_names()
    if spec.startswith("pd-") and spec not in names:
        return _build(spec, _named("pd"), env, extra, preset=spec[3:])
    if spec in names or (":" not in spec and not path.exists()):
        return _build(spec, _named(spec), env, extra)
    if ":" in spec:
        mod_name, attr = spec.split(":", 1)
        try:
            factory = getattr(importlib.import_module(mod_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"policy {spec!r} cannot be imported: {exc}") from None
        return _build(spec, factory, env, extra)
    raise ValueError(f"{spec}: not a policy; give a name ({', '.join(sorted(names))}), pd-PRESET, "
                     f"module:Class, an SB3 .zip or a taught model .npz/.mat")


# -- SB3 models and their run folders ---------------------------------------------------------
def vecnormalize_path(model_path: str | Path) -> Path | None:
    """The VecNormalize statistics of an SB3 model (see the module docstring), or None."""
    model_path = Path(model_path)
    stem = model_path.stem
    candidates = [model_path.with_name(f"{stem}_vecnormalize.pkl")]
    if stem.endswith("_steps") and "_" in stem:
        prefix, rest = stem.split("_", 1)
        candidates.append(model_path.with_name(f"{prefix}_vecnormalize_{rest}.pkl"))
    candidates += [model_path.with_name("vecnormalize.pkl"), model_path.with_suffix(".pkl")]
    return next((c for c in candidates if c.is_file()), None)


def run_config_path(model_path: str | Path) -> Path | None:
    """The ``config.yaml`` of the training run a model belongs to (beside it, or above a
    checkpoint folder), or None."""
    model_path = Path(model_path)
    for c in (model_path.with_name("config.yaml"), model_path.parent.parent / "config.yaml"):
        if c.is_file():
            return c
    return None


def run_config(model_path: str | Path) -> dict[str, Any] | None:
    """The run config of a model (:func:`run_config_path`) as a dict, or None without one."""
    path = run_config_path(model_path)
    if path is None:
        return None
    from biped_env.util.extras import require
    yaml = require("yaml", "a training run's config.yaml")
    try:
        with open(path) as fh:
            cfg = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the run's config: {exc}") from None
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: a run's config must be a YAML mapping, got {type(cfg).__name__}")
    return cfg


#: The env settings of a training run that a run of its policy must keep: the moment of a
#: full action, and what the policy observes.
RUN_ENV_KEYS = ("max_torque", "height_above_ground")


def _kept_env_kwargs(cfg: dict[str, Any] | None) -> dict[str, Any]:
    kw = (cfg or {}).get("env_kwargs") or {}
    if not isinstance(kw, dict):
        return {}
    out = {key: kw[key] for key in RUN_ENV_KEYS if key in kw}   # the env checks each value
    if "max_torque" in out:
        out["max_torque"] = float(out["max_torque"])
    return out


def run_env_kwargs(spec: str | Path) -> dict[str, Any]:
    """The env settings a policy was trained with that a run of it should keep
    (:data:`RUN_ENV_KEYS`, from a training run's config, for an SB3 model); {} otherwise."""
    if Path(spec).suffix.lower() != ".zip":
        return {}
    return _kept_env_kwargs(run_config(spec))


def policy_env_kwargs(policy: Any) -> dict[str, Any]:
    """The env settings ``policy`` must be run with (its ``env_kwargs``: a loaded SB3 model's
    :func:`run_env_kwargs`, also through a clock or a residual); {} for the controllers."""
    return dict(getattr(policy, "env_kwargs", None) or {})


class SB3Policy:
    """An SB3 model as a policy on the env's full 16-value observation.

    Observations lose x0 where the model was trained without it (an observation space of
    15, or 15 + ``extra`` where the model takes ``extra`` values after the env's, as a
    clock's: ``exclude_x0``) and go through the VecNormalize statistics ``obs_normalizer`` if
    given (without updating them). ``name``: ``algo:file``; ``description``: that and the
    statistics' file, for a run's record.
    """

    def __init__(self, model: Any, obs_normalizer: Any = None, name: str = "sb3",
                 description: str | None = None, extra: int = 0):
        shape = tuple(getattr(getattr(model, "observation_space", None), "shape", None) or (16 + extra,))
        if shape not in ((15 + extra,), (16 + extra,)):
            raise ValueError(f"the model's observation space has shape {shape}; this env gives 16 "
                             f"values (15 without x0)" + (f", here with {extra} more" if extra else ""))
        self.model = model
        self.obs_normalizer = obs_normalizer
        self.n_obs = shape[0]
        self.exclude_x0 = self.n_obs == 15 + extra
        self.name = name
        self.description = description or name
        #: the env settings to run it with (:func:`policy_env_kwargs`); set by :func:`load_sb3`
        self.env_kwargs: dict[str, Any] = {}

    def _prepare(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float64)
        if self.exclude_x0 and obs.shape[-1] == self.n_obs + 1:
            obs = obs[..., 1:]
        if obs.shape[-1] != self.n_obs:
            raise ValueError(f"observation has {obs.shape[-1]} values; this policy takes {self.n_obs}"
                             f"{' (or the full 16 with x0, which it drops)' if self.exclude_x0 else ''}")
        if self.obs_normalizer is not None:
            obs = self.obs_normalizer.normalize_obs(obs)
        return obs

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalized action(s) in [-1, 1]^4 for observation(s) of shape (16,) or (n, 16)
        (or 15 without x0); ``state`` is passed through (the MLP policies keep none)."""
        return self.model.predict(self._prepare(observation), state, episode_start, deterministic)


def _load_normalizer(path: Path) -> Any:
    with open(path, "rb") as fh:
        normalizer = pickle.load(fh)  # statistics only: no venv is attached
    if not callable(getattr(normalizer, "normalize_obs", None)):
        raise ValueError(f"{path}: not VecNormalize statistics (a {type(normalizer).__name__})")
    normalizer.training = False
    return normalizer


def _run_env(cfg: dict[str, Any]) -> Any:
    """An env (reference backend) of a training run's ``env_kwargs``: its robot, ``st`` and
    ``max_torque`` as training had them."""
    from biped_env.envs.env import FiveLinkBipedEnv
    run_kw = {k: v for k, v in (cfg.get("env_kwargs") or {}).items() if k != "backend"}
    return FiveLinkBipedEnv(backend="reference", **run_kw)


def load_sb3(path: str | Path, env: Any = None, device: str = "cpu") -> Any:
    """An SB3 model ``.zip`` as a policy: its algorithm, VecNormalize statistics and, for a
    residual run, the controller under it, found as the module docstring says. ``env``: the
    env the residual's controller is built for (None: the controller's defaults)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such model file")
    from biped_env.util.extras import require
    sb3 = require("stable_baselines3", "an SB3 model")
    cfg = run_config(path)
    if cfg is None:
        algos = SB3_ALGOS
    else:
        algo = cfg.get("algo")
        if algo not in RUN_ALGOS:
            raise ValueError(f"{run_config_path(path)}: algo must be one of {tuple(RUN_ALGOS)}, got {algo!r}")
        algos = (RUN_ALGOS[algo],)
    errors = []
    for name in algos:
        try:
            model = getattr(sb3, name).load(str(path), device=device)
            break
        except Exception as exc:  # a zip of another algorithm: SB3 raises various errors
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    else:
        raise ValueError(f"{path}: not loadable as an SB3 model of {', '.join(algos)}:\n  " + "\n  ".join(errors))
    vn = vecnormalize_path(path)
    if vn is None and cfg is not None and cfg.get("normalize") is not None:
        raise ValueError(f"the config of {str(path)!r} uses VecNormalize but no statistics were found "
                         f"beside it (expected {path.stem}_vecnormalize.pkl)")
    algo_name = type(model).__name__
    clock = None if cfg is None else cfg.get("clock")
    if clock is not None and not (isinstance(clock, dict) and "period" in clock):
        raise ValueError(f"{run_config_path(path)}: clock must be a mapping with a period, got {clock!r}")
    from biped_env.tool.clock import CLOCK_SIZE, ClockPolicy
    learned = SB3Policy(model, None if vn is None else _load_normalizer(vn),
                        name=f"{algo_name.lower()}:{path.name}",
                        description=f"{algo_name}:{path.name}" + (f" + {vn.name}" if vn else ""),
                        extra=0 if clock is None else CLOCK_SIZE)
    learned.env_kwargs = _kept_env_kwargs(cfg)
    if clock is not None:
        # the clock of the run's own env step (st), as training counted it
        learned = ClockPolicy(learned, _run_env(cfg).params.st, clock["period"],
                              name=f"clock-{learned.name}")
    residual = None if cfg is None else cfg.get("residual")
    if residual is None:
        return learned
    if not isinstance(residual, dict):
        raise ValueError(f"{run_config_path(path)}: residual must be a mapping, got {residual!r}")
    if clock is not None:
        raise ValueError(f"{run_config_path(path)}: a residual policy with a clock is not supported")
    base_name = str(residual.get("policy", "pd"))
    preset = residual.get("preset")
    if env is None:
        # the base controller of the run's own envs (their robot and max_torque), as training
        # built it, not the controllers' defaults
        env = _run_env(cfg)
    base = load_policy(base_name if preset is None else f"{base_name}-{preset}", env)
    return ResidualPolicy(learned, base, scale=residual.get("scale", DEFAULT_RESIDUAL_SCALE),
                          name=f"residual-{base_name}:{learned.name}")


# -- residual policies ------------------------------------------------------------------------
def check_residual_scale(scale: Any) -> float:
    """The bound of a residual correction: a number in (0, 2], or ``ValueError``."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) \
            or not 0 < scale <= 2:
        raise ValueError(f"scale must be a number in (0, 2], got {scale!r}")
    return float(scale)


class ResidualPolicy:
    """A learned correction on a controller, as a policy of the env itself (SB3's
    ``predict``): the action is ``base``'s plus ``scale`` times ``learned``'s, limited to
    [-1, 1] (as ``training.residual.ResidualPD`` applies it in training). ``base``,
    ``learned``: policies with ``predict``; the state that ``predict`` takes and returns is
    ``base``'s memory."""

    def __init__(self, learned: Any, base: Any, scale: float = DEFAULT_RESIDUAL_SCALE,
                 name: str | None = None):
        self.scale = check_residual_scale(scale)
        self.learned = learned
        self.base = base
        self.name = self.description = name or f"residual:{getattr(learned, 'name', 'learned')}"

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The learned part's (:func:`policy_env_kwargs`)."""
        return policy_env_kwargs(self.learned)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        base_action, memory = self.base.predict(observation, state, episode_start)
        correction, _ = self.learned.predict(observation, None, episode_start, deterministic)
        total = np.clip(base_action + self.scale * np.asarray(correction, dtype=np.float64), -1.0, 1.0)
        return total.astype(np.float32), memory


__all__ = ["load_policy", "load_sb3", "controller_names", "vecnormalize_path", "run_config_path",
           "run_config", "run_env_kwargs", "policy_env_kwargs", "RUN_ENV_KEYS", "SB3Policy",
           "ResidualPolicy", "check_residual_scale", "CONTROLLER_GROUP", "SB3_ALGOS", "DEFAULT_RESIDUAL_SCALE"]
