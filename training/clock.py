"""A gait clock for training (config key ``clock``): the observation gains the phase of a
prescribed stride, and the reward pays each foot for being on the ground in its half of the
stride and off it in the other half.

Why: the mirror loss makes a policy equivariant, not its gait; an equivariant policy can
still settle on an asymmetric cycle, one leg always leading with short quick steps (the
seed table in training/README.md). With the clock the mirror loss compares a state with
its mirror *half a stride later* (:func:`biped_env.tool.clock.clock_mirror`), so the second
half of an equivariant policy's stride mirrors the first: both steps alike. The clock's
period sets the cadence (two steps per period), and the contact term (the periodic reward
of Siekmann et al., 2021, on the touch sensors) ties the gait to the clock.

:class:`GaitClock` (an SB3 ``VecEnvWrapper`` below VecNormalize, above the gait terms and a
residual) appends ``[sin 2 pi phi, cos 2 pi phi]`` (:mod:`biped_env.tool.clock`) to every
observation, ``terminal_observation`` included, and adds

    r_clock = weight * (c_L(phi) (2 s_L - 1) + c_R(phi) (2 s_R - 1)) / 2

with phi the phase of the step's new observation, s_L, s_R its touch sensors, and the
desired contact c_L = +1 (on the ground) for phi in [band/2, 1/2 - band/2), -1 (in the
air) for phi in [1/2 + band/2, 1 - band/2), 0 in the two bands of width ``band`` around the
switches (double support or a late foot cost nothing there); c_R(phi) = c_L(phi + 1/2).
The term lies in [-weight, weight]; ``info["reward_clock"]`` holds it.

``ramp: [start, end]`` (env steps of training, summed over the envs; ``[start, end,
initial]`` starts from ``initial``; :mod:`training.ramp`) brings the term in gradually: its
weight is 0 up to ``start`` env steps, rises linearly to ``weight`` at ``end`` and stays
there (the clock is in the observation throughout). Why: from scratch, the
full term from the first step kept runs standing (a stand in double support is paid
nothing and risks nothing, a step out of turn costs); with the term off until a gait
exists, the run first learns to step and the term then ties the steps to the clock (a fixed
ramp came too early for two seeds of five: training/README.md, "A walk from scratch with
the clock ramped in"). Only the training env ramps; the evaluation scores with the full
weight (``wrap_envs(..., training=False)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from biped_env.tool.clock import CLOCK_SIZE, check_period, clock_phase, with_clock
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from .infos import set_info_column
from .ramp import check_ramp, ramped

#: The keys of the config's ``clock`` mapping and their defaults (period: s per stride,
#: two steps; 1.0 s is 120 steps a minute, inside the 60 to 150 of a walk of this size).
CLOCK_DEFAULTS = {"period": 1.0, "weight": 1.0, "band": 0.1, "ramp": None}


def check_clock(spec: Any) -> dict[str, float] | None:
    """The config's ``clock`` (None: no clock) with defaults filled in; ``ValueError``
    naming what is wrong."""
    from biped_env.util.checks import finite_number, known_fields

    if spec is None:
        return None
    known_fields("clock", spec, CLOCK_DEFAULTS, kind="a mapping or null")
    out = dict(CLOCK_DEFAULTS)
    out.update({k: finite_number(f"clock.{k}", v) for k, v in spec.items() if k != "ramp"})
    out["ramp"] = check_ramp("clock.ramp", spec.get("ramp"))
    check_period(out["period"])
    if out["weight"] < 0:
        raise ValueError(f"clock.weight must be >= 0, got {out['weight']}")
    if not 0 <= out["band"] < 0.5:
        raise ValueError(f"clock.band must be in [0, 0.5) (a fraction of the stride), got {out['band']}")
    return out


def desired_contact(phase: np.ndarray, band: float) -> np.ndarray:
    """c_L, c_R of the module docstring for phases ``phase`` (shape ``phase.shape + (2,)``)."""
    phase = np.asarray(phase, dtype=np.float64)
    h = band / 2

    def left(p):
        return np.where((p >= h) & (p < 0.5 - h), 1.0, np.where((p >= 0.5 + h) & (p < 1.0 - h), -1.0, 0.0))

    return np.stack([left(phase), left(np.mod(phase + 0.5, 1.0))], axis=-1)


class GaitClock(VecEnvWrapper):
    """``venv`` (an SB3 VecEnv of the biped: observations of 16 values, or 15 without x0,
    ending with s_L, s_R) with the clock of the module docstring; ``period`` (s), ``weight``,
    ``band``, ``ramp`` as there; ``st`` (s, the env step) read from the env when None. The
    weight paid at a step is :attr:`current_weight`; ``push_grace`` (s): the term is not
    paid in a push's grace window (:mod:`training.grace`)."""

    def __init__(self, venv, period: float = CLOCK_DEFAULTS["period"], weight: float = CLOCK_DEFAULTS["weight"],
                 band: float = CLOCK_DEFAULTS["band"], st: float | None = None,
                 ramp: tuple[float, ...] | None = None, push_grace: float = 0.0):
        spec = check_clock({"period": period, "weight": weight, "band": band, "ramp": ramp})
        space = venv.observation_space
        if not isinstance(space, spaces.Box) or space.shape not in ((16,), (15,)):
            raise ValueError(f"GaitClock needs the biped's observations (16 values, or 15 without x0), "
                             f"got {space}")
        low = np.concatenate([space.low, -np.ones(CLOCK_SIZE)]).astype(space.dtype)
        high = np.concatenate([space.high, np.ones(CLOCK_SIZE)]).astype(space.dtype)
        super().__init__(venv, observation_space=spaces.Box(low, high, dtype=space.dtype))
        self.period, self.weight, self.band = spec["period"], spec["weight"], spec["band"]
        self.ramp = spec["ramp"]
        self.env_steps = 0   # env steps taken, summed over the envs (the ramp's clock)
        self.st = float(venv.get_attr("params", [0])[0].st) if st is None else float(st)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)  # env steps since each env's reset
        from .grace import PushWindow
        self._window = PushWindow(self.num_envs, push_grace, self.st)

    @property
    def current_weight(self) -> float:
        """The contact term's weight now: ``weight`` times the ramp's share."""
        return ramped(self.weight, self.env_steps, self.ramp)

    def _augment(self, obs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        return with_clock(obs, steps, self.st, self.period).astype(self.observation_space.dtype)

    def reset(self):
        self.steps[:] = 0
        self._window.reset()
        return self._augment(self.venv.reset(), self.steps)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        done = np.asarray(dones, dtype=bool)
        after = self.steps + 1                     # the step count of the step's end
        # the touch sensors at the step's end: an env that ended has them in its last observation
        end = np.asarray(obs, dtype=np.float64)[:, -2:].copy()
        for i in np.flatnonzero(done):
            last = infos[i].get("terminal_observation")
            if last is not None:
                end[i] = np.asarray(last, dtype=np.float64)[-2:]
                infos[i]["terminal_observation"] = self._augment(last, after[i])
        want = desired_contact(clock_phase(after, self.st, self.period), self.band)
        paid = self.current_weight * 0.5 * np.sum(want * (2.0 * (end > 0.5) - 1.0), axis=1)
        paid = np.where(self._window.step(infos, done), 0.0, paid)
        set_info_column(infos, "reward_clock", paid)
        self.steps = np.where(done, 0, after)
        self.env_steps += self.num_envs
        rewards = (np.asarray(rewards, dtype=np.float64) + paid).astype(np.float32)
        return self._augment(obs, self.steps), rewards, dones, infos


__all__ = ["GaitClock", "CLOCK_DEFAULTS", "check_clock", "desired_contact"]
