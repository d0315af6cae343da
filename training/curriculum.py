"""A terrain curriculum: each training env's terrain difficulty follows how far its last
episode walked (config key ``curriculum``; the envs need a ``terrain`` in ``env_kwargs`` and
the native vector env, whose :meth:`set_difficulty` takes one level per env).

The rule is legged_gym's, in distances: an env whose episode walked at least ``up`` metres
gets a harder world next (its level rises by ``step``), one that walked less than ``down``
metres an easier one (its level falls by ``step``), levels kept in [0, 1]; in between it
stays. Every env starts at ``start``. So each env keeps itself near the edge of what the
policy can do, and the spread of the levels shows how far the policy has come
(``curriculum/difficulty_mean`` and ``curriculum/difficulty_max`` in the training log).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

#: The keys of ``curriculum`` and their defaults: 10 s training episodes, so 6 m is a steady
#: 0.6 m/s walk and 2 m a fall within the first seconds.
DEFAULTS = {"up": 6.0, "down": 2.0, "step": 0.05, "start": 0.0}


def check_curriculum(spec: Any) -> dict[str, float] | None:
    """``curriculum`` of a config (None: no curriculum) with its defaults filled in."""
    from biped_env.util.checks import finite_number, known_fields

    if spec is None:
        return None
    known_fields("curriculum", spec, DEFAULTS, kind="a mapping or null")
    out = {k: finite_number(f"curriculum.{k}", spec.get(k, v)) for k, v in DEFAULTS.items()}
    if not out["down"] <= out["up"]:
        raise ValueError(f"curriculum: down ({out['down']}) must be at most up ({out['up']})")
    if not 0.0 < out["step"] <= 1.0:
        raise ValueError(f"curriculum.step must lie in (0, 1], got {out['step']}")
    if not 0.0 <= out["start"] <= 1.0:
        raise ValueError(f"curriculum.start must lie in [0, 1], got {out['start']}")
    return out


def next_levels(levels: np.ndarray, ended: np.ndarray, distances: np.ndarray, up: float, down: float,
                step: float) -> np.ndarray:
    """The levels after the episodes of the envs ``ended`` walked ``distances`` (m)."""
    out = levels.copy()
    out[ended & (distances >= up)] += step
    out[ended & (distances < down)] -= step
    return np.clip(out, 0.0, 1.0)


class TerrainCurriculum(BaseCallback):
    """Sets each env's terrain difficulty from its last episode's distance: the episode's
    final ``x_position`` in VecMonitor's episode info (every episode starts at x = 0)."""

    def __init__(self, n_envs: int, up: float = DEFAULTS["up"], down: float = DEFAULTS["down"],
                 step: float = DEFAULTS["step"], start: float = DEFAULTS["start"], verbose: int = 0):
        super().__init__(verbose)
        cfg = check_curriculum({"up": up, "down": down, "step": step, "start": start})
        self.up, self.down, self.step_size = cfg["up"], cfg["down"], cfg["step"]
        self.levels = np.full(int(n_envs), cfg["start"])

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_difficulty", self.levels.copy())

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
            self.training_env.env_method("set_difficulty", new.copy())
        self.logger.record("curriculum/difficulty_mean", float(self.levels.mean()))
        self.logger.record("curriculum/difficulty_max", float(self.levels.max()))
        return True
