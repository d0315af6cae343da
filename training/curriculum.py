"""A terrain curriculum: each training env's terrain difficulty follows how far its last
episode walked (config key ``curriculum``; the envs need a ``terrain`` in ``env_kwargs`` and
the native vector env, whose :meth:`set_difficulty` takes one level per env).

The rule is legged_gym's, in distances: an env whose episode walked at least ``up`` metres
gets a harder world next (its level rises by ``step``), one that walked less than ``down``
metres an easier one (its level falls by ``step``), levels kept in [0, 1]; in between it
stays. Every env starts at ``start``. So each env keeps itself near the edge of what the
policy can do, and the spread of the levels shows how far the policy has come
(``curriculum/difficulty_mean`` and ``curriculum/difficulty_max`` in the training log).

A push curriculum (config key ``push_curriculum``; the envs need ``pushes`` in
``env_kwargs``) follows the same rule with each env's push level (the native vector env's
:meth:`set_push_level`, a factor in [0, 1] on the push spec's impulses): by default an
episode that walked 6 m (in 10 s training episodes: it did not fall) raises its env's
pushes, any other lowers them (``push_curriculum/level_mean``, ``..._max`` in the log).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

#: The keys of ``curriculum`` and their defaults: 10 s training episodes, so 6 m is a steady
#: 0.6 m/s walk and 2 m a fall within the first seconds.
DEFAULTS = {"up": 6.0, "down": 2.0, "step": 0.05, "start": 0.0}
#: The defaults of ``push_curriculum``: a fall lowers the pushes whatever the distance (a
#: push fells a walk a few metres on, which the terrain's rule would leave in between).
PUSH_DEFAULTS = {"up": 6.0, "down": 6.0, "step": 0.05, "start": 0.0}


def check_curriculum(spec: Any, key: str = "curriculum",
                     defaults: dict[str, float] = DEFAULTS) -> dict[str, float] | None:
    """``curriculum`` (or the config key ``key`` with its ``defaults``) of a config (None:
    no curriculum) with its defaults filled in."""
    from biped_env.util.checks import finite_number, known_fields

    if spec is None:
        return None
    known_fields(key, spec, defaults, kind="a mapping or null")
    out = {k: finite_number(f"{key}.{k}", spec.get(k, v)) for k, v in defaults.items()}
    if not out["down"] <= out["up"]:
        raise ValueError(f"{key}: down ({out['down']}) must be at most up ({out['up']})")
    if not 0.0 < out["step"] <= 1.0:
        raise ValueError(f"{key}.step must lie in (0, 1], got {out['step']}")
    if not 0.0 <= out["start"] <= 1.0:
        raise ValueError(f"{key}.start must lie in [0, 1], got {out['start']}")
    return out


def next_levels(levels: np.ndarray, ended: np.ndarray, distances: np.ndarray, up: float, down: float,
                step: float) -> np.ndarray:
    """The levels after the episodes of the envs ``ended`` walked ``distances`` (m)."""
    out = levels.copy()
    out[ended & (distances >= up)] += step
    out[ended & (distances < down)] -= step
    return np.clip(out, 0.0, 1.0)


class LevelCurriculum(BaseCallback):
    """Sets each env's level from its last episode's distance (:func:`next_levels`): the
    episode's final ``x_position`` in VecMonitor's episode info (every episode starts at
    x = 0), through the vector env's method ``setter``; logs ``<log>_mean`` and
    ``<log>_max``. ``spec``: the config key ``key``'s fields (``up``, ``down``, ``step``,
    ``start``; missing ones from ``defaults``), checked by :func:`check_curriculum`. The
    training envs need the ``env_kwargs`` key ``world`` (``needs`` says what it must give)
    and the native vector env, which sets ``sets`` per env (:func:`training.config.check_config`)."""

    setter = ""
    log = ""
    key = "curriculum"
    defaults = DEFAULTS
    world = ""
    needs = ""
    sets = ""

    @classmethod
    def check(cls, spec: Any) -> dict[str, float] | None:
        """The config key's value (None: no such curriculum) with the defaults filled in."""
        return check_curriculum(spec, cls.key, cls.defaults)

    def __init__(self, n_envs: int, verbose: int = 0, **spec: float):
        super().__init__(verbose)
        cfg = self.check(spec)
        self.up, self.down, self.step_size = cfg["up"], cfg["down"], cfg["step"]
        self.levels = np.full(int(n_envs), cfg["start"])

    def _on_training_start(self) -> None:
        self.training_env.env_method(self.setter, self.levels.copy())

    def _on_step(self) -> bool:
        dones = np.asarray(self.locals["dones"], dtype=bool)
        if not dones.any():
            return True
        infos = self.locals["infos"]
        distances = np.zeros(self.levels.size)
        for i in np.flatnonzero(dones):
            ep = infos[i].get("episode") or {}
            distances[i] = float(ep.get("x_position", 0.0))
        new = next_levels(self.levels, dones, distances, self.up, self.down, self.step_size)
        if not np.array_equal(new, self.levels):
            self.levels = new
            self.training_env.env_method(self.setter, new.copy())
        self.logger.record(f"{self.log}_mean", float(self.levels.mean()))
        self.logger.record(f"{self.log}_max", float(self.levels.max()))
        return True


class TerrainCurriculum(LevelCurriculum):
    """Each env's terrain difficulty (``set_difficulty``) from its last episode's distance
    (config key ``curriculum``, :data:`DEFAULTS`)."""

    setter = "set_difficulty"
    log = "curriculum/difficulty"
    world = "terrain"
    needs = "a terrain (env_kwargs.terrain, e.g. {family: mixed}) whose difficulty it can set"
    sets = "one difficulty"


class PushCurriculum(LevelCurriculum):
    """Each env's push level (``set_push_level``) from its last episode's distance (config
    key ``push_curriculum``, :data:`PUSH_DEFAULTS`)."""

    setter = "set_push_level"
    log = "push_curriculum/level"
    key = "push_curriculum"
    defaults = PUSH_DEFAULTS
    world = "pushes"
    needs = "pushes (env_kwargs.pushes, e.g. {impulse: [0, 15]}) whose size it can set"
    sets = "one push level"


#: The curricula a config can ask for, each by its key.
CURRICULA = (TerrainCurriculum, PushCurriculum)


def check_push_curriculum(spec: Any) -> dict[str, float] | None:
    """``push_curriculum`` of a config (None: none) with :data:`PUSH_DEFAULTS` filled in."""
    return PushCurriculum.check(spec)
