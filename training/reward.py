"""Reward terms for a natural gait, added to the env's reward by a VecEnv wrapper
(:class:`GaitReward`, config key ``reward_terms``).

The env's reward (Walker2d-v5's: forward speed, a survive bonus, a small cost on the
squared action) pays for distance and says nothing about how it is covered; left alone PPO
finds a fast shuffle. The terms here, each with a weight (0 switches it off):

- ``energy``: the mechanical power of the joint moments, ``sum_i |M_i w_i|`` (W), the
  moments M (N m) as commanded (the action times ``max_torque``) and w the rates of the
  relative angles they act on (rad/s) at the end of the step, over the body weight
  ``m g`` (N): a speed (m/s), so that a weight of 1 costs a gait of cost of transport c at
  speed v as much as ``c v``, in the units of the forward term ``w_f v``. It is the power
  that :func:`baselines.metrics.cost_of_transport` integrates.
- ``action_rate``: ``sum_i (a_i - a'_i)^2`` with a and a' this step's and the previous
  step's actions (in [-1, 1]); zero on an episode's first step. It damps the bang-bang
  chatter that the 10 ms hold turns into shaking.
- ``air_time``: paid at each touchdown of a foot (its touch sensor s_L or s_R goes from 0 to
  1), ``min(t_air, 2 T) - T`` with t_air the time (s) the foot was off the ground and T the
  weight ``air_time_target`` (s, 0.4 by default): a short shuffling step costs, a long swing
  earns, up to T (so that holding a foot up does not pay without bound). legged_gym's
  feet-air-time term, bounded; it sets the cadence, which the energy term leaves to drift
  high (short quick steps).
- ``posture``: ``(alpha - posture_target)^2``, the torso's angle from the vertical (rad,
  positive leaning forward) at the end of the step, less ``posture_target`` (rad, 0 by
  default: upright), squared. On a slope down the walks lean back further and
  further until the health rule ends the episode (``training/README.md``, "What is left");
  this term asks for the torso's lean everywhere. The mirror leaves alpha as it is, so the
  term is symmetric. Of the walks from scratch, those that hold the torso upright or
  leaning back pay three to four times the hip power of those that lean forward as PD's
  gait does (about 0.19 rad; ``training/README.md``, "The torso's lean and the cost of transport").

``energy_ramp: [start, end]`` or ``[start, end, initial]`` (env steps of training,
:mod:`training.ramp`) brings the energy term in gradually: its weight is ``initial`` (0 by
default) up to ``start``, rises to ``energy`` at ``end``. A run from scratch first finds a
walk with the term light and then makes it cheap; only the training env ramps (the
evaluation scores with the final weight).

Each term's value (already weighted; the energy, action-rate and posture terms are never
positive) is in the step's info as ``reward_energy``, ``reward_action_rate``,
``reward_air_time`` and ``reward_posture``.
The wrapper sits below VecNormalize, on the envs' own rewards and observations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from .infos import set_info_column

#: The terms and their default weights (0: off).
TERMS = {"energy": 0.0, "action_rate": 0.0, "air_time": 0.0, "air_time_target": 0.4, "posture": 0.0,
         "posture_target": 0.0, "energy_ramp": None}
#: The keys of TERMS that are weights (the rest are the terms' parameters).
WEIGHTS = ("energy", "action_rate", "air_time", "posture")


def check_terms(spec: Any) -> dict[str, Any]:
    """``reward_terms`` of a config (None: all off) as weights (and the energy's ramp);
    ``ValueError`` naming the key."""
    from biped_env.util.checks import finite_number, known_fields

    from .ramp import check_ramp

    if spec is None:
        return dict(TERMS)
    known_fields("reward_terms", spec, TERMS, kind="a mapping of weights or null")
    out = dict(TERMS)
    out["energy_ramp"] = check_ramp("reward_terms.energy_ramp", spec.get("energy_ramp"))
    for k, v in spec.items():
        if k == "energy_ramp":
            continue
        w = finite_number(f"reward_terms.{k}", v)
        if k == "posture_target":
            if not abs(w) < 1.0:
                raise ValueError(f"reward_terms.posture_target must be a lean (rad) in (-1, 1), "
                                 f"inside the health rule's bound on the torso, got {w}")
        elif k not in WEIGHTS:
            if not w > 0:
                raise ValueError(f"reward_terms.{k} must be > 0 (s), got {w}")
        elif w < 0:
            raise ValueError(f"reward_terms.{k} must be >= 0 (a term's weight), got {w}")
        out[k] = w
    return out


class GaitReward(VecEnvWrapper):
    """The env's reward minus the weighted gait terms of this module.

    ``venv``: SB3 VecEnv of the biped (its observation [q (without x0 where the env excludes
    it), qd, s_L, s_R]); ``energy``, ``action_rate``, ``air_time``: the weights,
    ``air_time_target`` (s) the air time's T, ``posture`` the posture term's weight and
    ``posture_target`` (rad) the torso's lean it asks for, ``energy_ramp`` the energy weight's ramp
    (:attr:`current_energy` is the weight paid now); ``max_torque`` (N m) and
    ``body_weight`` (N, m g) of the envs' robot and ``st`` (s, the env step) read from the
    env when None; ``push_grace`` (s): none of the terms is paid in a push's grace window
    (:mod:`training.grace`).
    """

    def __init__(self, venv, energy: float = 0.0, action_rate: float = 0.0, air_time: float = 0.0,
                 air_time_target: float = TERMS["air_time_target"], posture: float = 0.0,
                 posture_target: float = TERMS["posture_target"], max_torque: float | None = None,
                 body_weight: float | None = None, st: float | None = None, energy_ramp: Any = None,
                 push_grace: float = 0.0):
        super().__init__(venv)
        weights = check_terms({"energy": energy, "action_rate": action_rate, "air_time": air_time,
                               "air_time_target": air_time_target, "posture": posture,
                               "posture_target": posture_target, "energy_ramp": energy_ramp})
        self.energy_ramp = weights["energy_ramp"]
        self.env_steps = 0   # env steps taken, summed over the envs (the ramp's clock)
        self.energy, self.action_rate = weights["energy"], weights["action_rate"]
        self.air_time, self.air_time_target = weights["air_time"], weights["air_time_target"]
        self.posture, self.posture_target = weights["posture"], weights["posture_target"]
        n = self.observation_space.shape[0]
        if n not in (15, 16):
            raise ValueError(f"GaitReward: expected the biped's 15 or 16 observations, got {n}")
        # the joint rates qd[3:7] (betaL, betaR, gammaL, gammaR), after q (6 or 7) in the observation
        self._rates = slice(n - 2 - 4, n - 2)
        # the torso angle alpha = q[2]: index 2 with x0 in the observation, 1 without
        self._alpha = n - 14
        if max_torque is None:
            max_torque = float(venv.get_attr("config")[0].max_torque)
        if body_weight is None or st is None:
            params = venv.get_attr("params")[0]
            body_weight = float(params.robot.total_mass * params.g) if body_weight is None else body_weight
            st = float(params.st) if st is None else st
        self.max_torque, self.body_weight, self.st = float(max_torque), float(body_weight), float(st)
        from .grace import PushWindow
        self._window = PushWindow(self.num_envs, push_grace, self.st)
        # per env and foot (L, R): on the ground at the last observation, and the time off it
        self._touch = np.ones((self.num_envs, 2), dtype=bool)
        self._air = np.zeros((self.num_envs, 2))
        self._last = np.zeros((self.num_envs, 4))
        self._fresh = np.ones(self.num_envs, dtype=bool)
        self._actions = np.zeros((self.num_envs, 4))

    @property
    def current_energy(self) -> float:
        """The energy term's weight now (``energy`` at the end of its ramp)."""
        from .ramp import ramped
        return ramped(self.energy, self.env_steps, self.energy_ramp)

    def reset(self):
        self._fresh[:] = True
        self._window.reset()
        obs = self.venv.reset()
        self._touch = np.asarray(obs, dtype=np.float64)[:, -2:] > 0.5
        self._air[:] = 0.0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 4), -1.0, 1.0)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        a = self._actions
        rewards = np.asarray(rewards, dtype=np.float64).copy()
        # the rates at the end of the step: for an env that just ended, those of its last
        # observation (SB3 keeps it in the info), not of the new episode's first one
        end = np.asarray(obs, dtype=np.float64).copy()
        done = np.asarray(dones, dtype=bool)
        for i in np.flatnonzero(done):
            term = infos[i].get("terminal_observation")
            if term is not None:
                end[i] = np.asarray(term, dtype=np.float64)
        rates = end[:, self._rates]
        power = np.sum(np.abs(a * self.max_torque * rates), axis=1)
        energy = -self.current_energy * power / self.body_weight
        rate = -self.action_rate * np.where(self._fresh, 0.0, np.sum((a - self._last) ** 2, axis=1))
        # the air time: a foot off the ground at the start of the step was off for all of it
        touch = end[:, -2:] > 0.5
        self._air += np.where(self._touch, 0.0, self.st)
        down = touch & ~self._touch
        target = self.air_time_target
        air = self.air_time * np.sum(np.where(down, np.minimum(self._air, 2 * target) - target, 0.0), axis=1)
        self._air[touch] = 0.0
        self._touch = touch
        posture = -self.posture * (end[:, self._alpha] - self.posture_target) ** 2
        grace = self._window.step(infos, done)
        if grace.any():
            energy, rate, air, posture = (np.where(grace, 0.0, t) for t in (energy, rate, air, posture))
        rewards += energy + rate + air + posture
        set_info_column(infos, "reward_energy", energy)
        set_info_column(infos, "reward_action_rate", rate)
        set_info_column(infos, "reward_air_time", air)
        set_info_column(infos, "reward_posture", posture)
        self._last = a.copy()
        self._fresh = done.copy()
        self.env_steps += self.num_envs
        # an env that ended starts its new episode from its reset observation
        for i in np.flatnonzero(done):
            self._touch[i] = np.asarray(obs[i], dtype=np.float64)[-2:] > 0.5
            self._air[i] = 0.0
        return obs, rewards.astype(np.float32), dones, infos
