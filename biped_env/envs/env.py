"""Gymnasium environment of the seed report's five-link biped."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any
from collections.abc import Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dataclasses import replace

from biped_env.envs import rules
from biped_env.physics import stepping
from biped_env.physics import dynamics
from biped_env.envs import terrain as _terrain
from biped_env.envs import worlds
from biped_env.physics.params import BipedParams, _frozen, load_toml, make_params, to_dict
from biped_env.physics.simulator import SimState, Simulator

DEFAULT_MAX_TORQUE = 50.0
#: Largest magnitude of a reward weight, of ``healthy_reward`` and of ``max_torque``: keeps
#: every reward finite.
MAX_WEIGHT = 1e9
#: Largest ``reset_noise_scale``.
MAX_RESET_NOISE = 1e3
#: Largest rendered ``width`` and ``height`` (pixels).
MAX_IMAGE_SIZE = 8192


@dataclass(frozen=True)
class EnvConfig:
    """The env's settings apart from the model's parameters: the action's scale, the reward,
    when an episode ends, the reset noise and the observation (see
    :class:`FiveLinkBipedEnv` for each). The one place of their defaults; checked on
    construction (``ValueError`` naming the field): the weights, ``healthy_reward`` and
    ``max_torque`` are real numbers of magnitude at most :data:`MAX_WEIGHT` (``max_torque``
    positive), ``reset_noise_scale`` in [0, :data:`MAX_RESET_NOISE`], the ranges two
    numbers (low < high, either may be infinite), and ``terminate_when_unhealthy``,
    ``exclude_current_positions_from_observation`` and ``height_above_ground`` real bools
    (True/False, not 'no' or 0)."""

    max_torque: float = DEFAULT_MAX_TORQUE
    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 1e-3
    healthy_reward: float = 1.0
    terminate_when_unhealthy: bool = True
    healthy_z_range: tuple[float, float] = (0.9, 2.0)
    healthy_angle_range: tuple[float, float] = (-1.0, 1.0)
    reset_noise_scale: float = 5e-3
    exclude_current_positions_from_observation: bool = False
    height_above_ground: bool = False

    def __post_init__(self):
        for f in ("max_torque", "forward_reward_weight", "ctrl_cost_weight", "healthy_reward",
                  "reset_noise_scale"):
            v = getattr(self, f)
            if isinstance(v, (bool, np.bool_, str, bytes)):
                raise ValueError(f"{f} must be a number, got {v!r}")
            try:
                v = float(v)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"{f} must be a finite number, got {v!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"{f} must be finite, got {v}")
            if abs(v) > MAX_WEIGHT:
                raise ValueError(f"{f} must lie within +-{MAX_WEIGHT:g}, got {v}")
            object.__setattr__(self, f, v)
        if self.reset_noise_scale > MAX_RESET_NOISE:
            raise ValueError(f"reset_noise_scale must be at most {MAX_RESET_NOISE:g}, got "
                             f"{self.reset_noise_scale}")
        if self.max_torque <= 0:
            raise ValueError(f"max_torque must be a finite positive number, got {self.max_torque}")
        if self.reset_noise_scale < 0:
            raise ValueError(f"reset_noise_scale must be a finite non-negative number, "
                             f"got {self.reset_noise_scale}")
        for f in ("healthy_z_range", "healthy_angle_range"):
            rng = getattr(self, f)
            try:
                if isinstance(rng, (str, bytes)) or any(isinstance(v, (bool, np.bool_, str, bytes))
                                                        for v in rng):
                    raise TypeError
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError, OverflowError):
                raise ValueError(f"{f} must be (low, high) with low < high, got {rng!r}") from None
            if not lo < hi:
                raise ValueError(f"{f} must be (low, high) with low < high, got {rng!r}")
            object.__setattr__(self, f, (lo, hi))
        for f in ("terminate_when_unhealthy", "exclude_current_positions_from_observation",
                  "height_above_ground"):
            v = getattr(self, f)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"{f} must be True or False, got {v!r}")
            object.__setattr__(self, f, bool(v))

    @property
    def obs_size(self) -> int:
        """Length of the observation: 16, or 15 without x0."""
        return 15 if self.exclude_current_positions_from_observation else 16


_D = EnvConfig  # the defaults of the env's keyword arguments are EnvConfig's
_ONE = np.ones(1, dtype=np.bool_)
#: The sensors' slice of the compiled step's result row (biped_env.envs.compiled.RES_SL to
#: RES_FRY); the unpacking in :meth:`FiveLinkBipedEnv._step_compiled` follows that layout.
_RES_SENSORS = slice(8, 14)


class ParamsView:
    """Read-only views of ``self.params`` (:class:`biped_env.physics.params.BipedParams`) that the
    single and the vector env share."""

    params: BipedParams

    @property
    def robot(self):
        """The robot dimensions (:class:`biped_env.physics.params.Robot`)."""
        return self.params.robot

    @property
    def st(self) -> float:
        """Sample time (s)."""
        return self.params.st

    @property
    def dt(self) -> float:
        """Time between two observations (s): ``st``."""
        return self.params.st


class FiveLinkBipedEnv(ParamsView, gym.Env):
    r"""
    ## Description
    A planar five-link walking robot (torso, two thighs, two shanks, knees, point feet) with
    the exact Lagrangian dynamics of the seed report ("Simulation tool of a biped walking
    robot model", ch. 2 and Appendix A): seven degrees of freedom
    ``q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]``, links that are point masses, a
    piecewise-linear ground with spring-damper normal forces and static/kinetic friction at
    the tips, and a spring-damper knee-angle limiter. The hip and knee moments are held for
    the sample time ``st`` (zero-order hold); inside it the model is integrated in substeps
    of ``sim_dt``, each cut into shorter pieces where a contact or limiter branch switches
    or the estimated energy error of a piece is above a tolerance (see
    :mod:`biped_env.physics.integrator`). The goal is to walk forward (+x).

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: the moments ``[ML1, MR1, ML2, MR2] = max_torque * action``
    (N m), left hip, right hip, left knee, right knee. A hip moment acts on that thigh's
    angle relative to the torso, a knee moment on the knee angle. Values outside [-1, 1] are
    clipped and ``info["action_clipped"]`` says so; a non-finite action or one of the wrong
    shape raises ``ValueError`` and leaves the env as it was.

    ## Observation Space
    ``Box(-inf, inf, (16,), float64)``, the report's output (3.1) ``[q, qd, s_L, s_R]``:

    | index | observation                                   | unit  |
    |-------|-----------------------------------------------|-------|
    | 0     | x0, torso centre of mass x                    | m     |
    | 1     | y0, torso centre of mass height               | m     |
    | 2     | alpha, torso lean from vertical (+ forward)   | rad   |
    | 3     | betaL, left thigh angle to the torso          | rad   |
    | 4     | betaR, right thigh angle to the torso         | rad   |
    | 5     | gammaL, left knee angle (+ bent)              | rad   |
    | 6     | gammaR, right knee angle                      | rad   |
    | 7-13  | time derivatives of 0-6                       | m/s, rad/s |
    | 14    | s_L, left tip touch sensor (1 in contact)     | -     |
    | 15    | s_R, right tip touch sensor                   | -     |

    With ``exclude_current_positions_from_observation=True`` index 0 is left out (15 values).
    With ``height_above_ground=True`` the y0 entry is the torso's height above the ground
    under it, ``y0 - ground(x0)``, the quantity the health rule checks, instead of its world
    coordinate: the same on the default flat ground at height 0, but on a slope or steps
    the world height drifts as the robot walks (15 m down a 3 deg slope lowers it by
    0.8 m), out of any range a policy saw in training. A policy meant for varied terrain
    should observe the height above the ground.

    ## Rewards
    As Walker2d-v5: ``reward = reward_forward + reward_ctrl + reward_survive`` with
    - ``reward_forward = forward_reward_weight * dx0/dt``, the torso's mean x speed over the step;
    - ``reward_ctrl = -ctrl_cost_weight * sum(action**2)`` (the clipped, normalized action);
    - ``reward_survive = healthy_reward`` while healthy, else 0.
    ``info`` holds each term; their sum is the reward exactly.

    ## Info
    Besides the reward terms: ``x_position``, ``z_distance_from_origin``, ``x_velocity``,
    ``tip_forces`` [FLx, FLy, FRx, FRy] (N), ``s_L``, ``s_R``, ``gcstate``,
    ``action_clipped``, ``diverged``, and an energy diagnostic: ``energy``, the mechanical
    energy T + V after the step (J, V zero at y = 0), and ``work_moments``, the work of the
    held moments over the step (J, exactly ``sum(M * change of [betaL, betaR, gammaL,
    gammaR])``); the energy change minus that work is the work of the ground contact and the
    knee limiter (their springs store energy, their dampers and friction dissipate it).
    ``substeps``: the integrator's substep solves in the step (5 at the least, more where
    the error control and the branch switches cut substeps into pieces).

    ## Starting State
    The report's initial state (bipedparams.m: a double support with the left leg behind,
    walking at 0.49 m/s) plus noise uniform in ``[-reset_noise_scale, reset_noise_scale]``
    on every coordinate and speed, drawn from ``self.np_random``; the contact memory is
    ``initstate.gcstate``. ``reset(options={"initstate": {...}, "groundp": {...}})`` starts
    from a given state (without noise) and/or on a given ground, for that episode.

    ## Varied worlds
    With ``terrain`` (:mod:`biped_env.envs.terrain`: a family ``flat``, ``slope``, ``rough``,
    ``steps``, ``stairs`` or ``mixed`` with a ``difficulty`` in [0, 1] or explicit ranges),
    ``randomize`` (:mod:`biped_env.envs.worlds`: ``mass``, ``friction``, ``ground_stiffness``,
    ``motor_strength``, ``latency``, ``obs_noise``) and ``pushes`` (``interval``,
    ``impulse``, ``duration``, ``direction``) each reset draws a new world from
    ``self.np_random`` (one call, before the reset noise) and returns its records in
    ``info["terrain"]``, ``info["randomization"]``, ``info["pushes"]``: plain dicts that
    ``reset(options={"terrain": ..., "randomization": ..., "pushes": ...})`` replays bit
    for bit (any of them; the generator advances as it would have, so that
    ``reset(seed=s, options=<the records of reset(seed=s)>)`` repeats that episode). The
    robot starts on a level patch up to x = 1 m; the terrain follows. A latency of k steps
    gives the motors the action of k steps before (zero moments before the first), a motor
    strength scales each moment, the observation noise is added to the returned
    observation only (the health check and the reward see the true state), and a push is a
    horizontal force on the torso's centre of mass (a generalized force on x0, y0, a term
    of b in either backend); ``info["push"]`` is that force [Fx, Fy] (N) during the step.

    ## Episode End
    Termination (when ``terminate_when_unhealthy``) once the robot is unhealthy: the torso's
    height above the ground under it (``y0 - ground(x0)``; y0 itself on the default flat
    ground) is outside ``healthy_z_range``, the torso angle alpha outside
    ``healthy_angle_range``, the hip or a knee is at or below the ground, or the state is
    non-finite or diverging. A diverged step always terminates, sets ``info["diverged"]``
    and returns the last finite observation. Truncation: ``max_episode_steps`` of the
    registration (1000 steps, 10 s).

    ## Arguments
    | argument | default | meaning |
    |---|---|---|
    | ``robot`` | bipedparams | dict(l, r, m): link lengths, centre-of-mass distances, masses |
    | ``initstate`` | bipedparams | dict(coordinates, speeds, gcstate) |
    | ``knees`` | bipedparams | dict(kk, bk, min, max): knee limiter |
    | ``groundp`` | bipedparams | dict(ground, ky, by, kx, bx, mus, muk): ground |
    | ``g`` | 9.81 | gravity (m/s^2) |
    | ``st`` | 0.01 | sample time (s): the hold of the moments, and the env step |
    | ``sim_dt`` | 0.002 | integrator substep (s); ``st`` a whole multiple of it |
    | ``params_file`` | None | a TOML parameter file laid out as bipedparams.toml, applied first |
    | ``max_torque`` | 50.0 | moment of a full action (N m) |
    | ``forward_reward_weight`` | 1.0 | weight of the forward speed |
    | ``ctrl_cost_weight`` | 1e-3 | weight of the control cost |
    | ``healthy_reward`` | 1.0 | reward per healthy step |
    | ``terminate_when_unhealthy`` | True | end the episode once unhealthy |
    | ``healthy_z_range`` | (0.9, 2.0) | healthy torso heights above the ground under it, y0 - ground(x0) (m) |
    | ``healthy_angle_range`` | (-1.0, 1.0) | healthy torso angles alpha (rad) |
    | ``reset_noise_scale`` | 5e-3 | half-width of the uniform reset noise |
    | ``exclude_current_positions_from_observation`` | False | leave x0 out of the observation |
    | ``height_above_ground`` | False | observe y0 - ground(x0) in place of y0 |
    | ``backend`` | "compiled" | simulator backend: "compiled" (numba) or "reference" (numpy), equal to 1e-12 per step (:class:`biped_env.physics.simulator.Simulator`) |
    | ``render_mode`` | None | "rgb_array" or "human" |
    | ``width``, ``height`` | 480, 360 | rendered image size (pixels): whole numbers from 16 to 8192 |
    | ``terrain`` | None | a terrain family or spec drawn per episode (None: the ``groundp`` ground) |
    | ``randomize`` | None | domain randomization drawn per episode |
    | ``pushes`` | None | random pushes on the torso |

    Partial dicts override only the fields they name; bad values raise ``ValueError`` (the
    rules: :func:`biped_env.physics.params.make_params` for the model, :class:`EnvConfig` for the
    settings). An env pickles and deep-copies at any time; a renderer is not copied but
    made again on the copy's first ``render()``.

    ## Version History
    - v0: first release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, robot: Mapping | None = None, initstate: Mapping | None = None,
                 knees: Mapping | None = None, groundp: Mapping | None = None,
                 g: float | None = None, st: float | None = None, sim_dt: float | None = None,
                 params_file: str | None = None,
                 max_torque: float = _D.max_torque,
                 forward_reward_weight: float = _D.forward_reward_weight,
                 ctrl_cost_weight: float = _D.ctrl_cost_weight,
                 healthy_reward: float = _D.healthy_reward,
                 terminate_when_unhealthy: bool = _D.terminate_when_unhealthy,
                 healthy_z_range: tuple[float, float] = _D.healthy_z_range,
                 healthy_angle_range: tuple[float, float] = _D.healthy_angle_range,
                 reset_noise_scale: float = _D.reset_noise_scale,
                 exclude_current_positions_from_observation: bool =
                 _D.exclude_current_positions_from_observation,
                 height_above_ground: bool = _D.height_above_ground,
                 backend: str = "compiled",
                 render_mode: str | None = None,
                 width: int = 480, height: int = 360,
                 terrain: str | Mapping | None = None,
                 randomize: Mapping | None = None,
                 pushes: Mapping | None = None):
        base = load_toml(params_file) if params_file is not None else None
        self._base_params = make_params(robot, initstate, knees, groundp, g, st, sim_dt, base=base)
        self.config = EnvConfig(max_torque, forward_reward_weight, ctrl_cost_weight,
                                healthy_reward, terminate_when_unhealthy, healthy_z_range,
                                healthy_angle_range, reset_noise_scale,
                                exclude_current_positions_from_observation, height_above_ground)
        # the per-episode worlds (biped_env.envs.terrain, biped_env.envs.worlds): specs checked here
        self.terrain_spec = None if terrain is None else _terrain.parse_spec(terrain)
        self.randomize_spec = worlds.parse_randomize(randomize, self.config.obs_size)
        self.push_spec = worlds.parse_pushes(pushes, self._base_params.st)
        self._world: dict[str, Any] = {}
        self._motor = np.ones(4)
        self._queue: list[np.ndarray] = []
        self._latency = 0
        self._noise: tuple[int, np.ndarray] | None = None
        self._pusher: worlds.PushSchedule | None = None
        self._k = 0   # steps since the reset
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) \
                    or not 16 <= v <= MAX_IMAGE_SIZE:
                raise ValueError(f"{name} must be a whole number of pixels from 16 to "
                                 f"{MAX_IMAGE_SIZE}, got {v!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if backend not in ("compiled", "reference"):
            raise ValueError(f"backend must be 'compiled' or 'reference', got {backend!r}")
        self._backend = backend
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self._base_params.st))}

        self.observation_space = spaces.Box(-np.inf, np.inf, (self.config.obs_size,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        # the state: x = [q, qd, gcstate] (18,), t; the sensors [s_L, s_R, tip forces (4)]
        self._x = np.zeros(18)
        self._action = np.zeros(4)   # the compiled step's action buffer
        self._t = 0.0
        self._sens = np.zeros(6)
        self._set_params(self._base_params)
        init = self.params.initstate
        self._set_x(init.coordinates, init.speeds, init.gcstate, 0.0)
        self._renderer = None

    # -- parameters ---------------------------------------------------------------------
    def _set_params(self, params: BipedParams) -> None:
        self.params = params
        self._sim = Simulator(params, self._backend)
        if self._backend == "compiled":
            from biped_env.envs import compiled as _kernel
            p, cfg, ground = self._sim.kernel_args
            self._kargs = (p, cfg, ground, _kernel.make_envcfg(self.config, params.st,
                                                               self._motor))
            self._res = np.zeros(_kernel.NRES)
            self._work, self._iwork = _kernel.make_work()
            self._batch_args = (p[None, :], cfg[None, :], ground[None, :, :],
                                np.zeros(1, dtype=np.int64), self._kargs[3][None, :])
            self._env_step = None   # bound at the first step (the vector env never steps it)
        self._y0 = float(params.initstate.coordinates[1])

    def _bind_step(self):
        """The compiled step's function for the types of this env's arrays, which
        :meth:`_step_compiled` calls without numba's type dispatch (with arrays of exactly
        these types: :func:`biped_env.physics.compiled.jit.bound`); kept until the
        parameters change."""
        from biped_env.envs import compiled as K
        from biped_env.physics.compiled.jit import bound
        self._env_step = bound(K.env_step, self._x, np.zeros(4), *self._kargs,
                               np.empty(self.config.obs_size), self._res, self._work,
                               self._iwork)
        return self._env_step

    @property
    def backend(self) -> str:
        """The simulator backend in use ("compiled" or "reference")."""
        return self._backend

    @property
    def max_torque(self) -> float:
        """Moment (N m) of a normalized action of 1."""
        return self.config.max_torque

    # -- state --------------------------------------------------------------------------
    def _set_x(self, q, qd, gcstate, t: float) -> None:
        x = self._x
        x[0:7], x[7:14], x[14:18] = q, qd, gcstate
        self._t = float(t)
        if self._backend == "compiled":
            # the vector env's reset call on one row: the env compiles no entry point more
            from biped_env.envs import compiled as K
            res = self._res[None, :]
            K.reset_batch(x[None, :], _ONE, *self._batch_args,
                          np.empty((1, self.config.obs_size)), res, self._work[None, :],
                          self._iwork[None, :])
            self._sens[:] = self._res[K.RES_SL:K.RES_FRY + 1]
        else:
            touch, force = self._sim.sensors(self._state)
            self._sens[0:2], self._sens[2:6] = touch, force

    @property
    def _state(self) -> SimState:
        x = self._x
        return SimState(x[0:7].copy(), x[7:14].copy(), x[14:18].copy(), self._t)

    def get_state(self) -> dict[str, Any]:
        """The report's Save state with the contact memory: dict(coordinates, speeds, gcstate, t)."""
        return self._state.as_dict()

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Resume from a dict as :meth:`get_state` returns (``t`` optional, default 0).

        The rules of :meth:`biped_env.physics.simulator.SimState.from_mapping`: the keys coordinates,
        speeds, gcstate and t only; finite numbers of the right shapes; the sliding flags
        ``gcstate[1]``, ``gcstate[3]`` 0 or 1. ``ValueError`` otherwise, the env unchanged."""
        s = SimState.from_mapping(state)
        self._set_x(s.coordinates, s.speeds, s.gcstate, s.t)

    def _get_obs(self) -> np.ndarray:
        obs = np.empty(self.config.obs_size)
        c = self.config
        rules.observation(self._x[0:7], self._x[7:14], self._sens[0:2],
                          c.exclude_current_positions_from_observation, c.height_above_ground,
                          self._sim.ground_table, obs)
        return obs

    # -- health -------------------------------------------------------------------------
    @property
    def is_healthy(self) -> bool:
        """The health rule (:func:`biped_env.envs.rules.is_healthy`) at the current state."""
        q = self._x[0:7]
        c = self.config
        points = dynamics.link_points(q, self.params.robot)
        return bool(rules.is_healthy(q, points, self._sim.ground_table, *c.healthy_z_range,
                                       *c.healthy_angle_range))

    # -- gym API ------------------------------------------------------------------------
    @staticmethod
    def _as_action(action: Any) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"action must be 4 numbers, got {action!r}") from None
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got shape {a.shape}")
        return a

    def _check_action(self, action: Any) -> tuple[np.ndarray, bool]:
        a = self._as_action(action)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        clipped = np.clip(a, -1.0, 1.0)
        return clipped, bool(np.any(clipped != a))

    def step(self, action):
        force = None
        if self._latency or self._pusher is not None:
            a = self._as_action(action)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"action must be finite, got {a.tolist()}")
            # the motors get the action of ``latency`` steps before (zero moments until then)
            self._queue.append(a.copy())   # the caller may reuse its array
            action = self._queue.pop(0) if len(self._queue) > self._latency else np.zeros(4)
            if self._pusher is not None:
                force = self._pusher.at(self._k)
                self._sim.set_push(force, 0.0)
        if self._backend == "compiled":
            obs, reward, terminated, info = self._step_compiled(action)
        else:
            obs, reward, terminated, info = self._step_reference(action)
        self._k += 1
        if force is not None:
            info["push"] = np.array([force, 0.0])
        self._add_noise(obs)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def _add_noise(self, obs: np.ndarray) -> None:
        """The observation noise of the episode's randomization, for the ``self._k``-th
        observation since the reset (:func:`biped_env.envs.worldgen.add_noise`)."""
        if self._noise is None:
            return
        from biped_env.envs import worldgen as _worldgen
        seed, std = self._noise
        _worldgen.add_noise(obs[None, :], np.zeros(1, dtype=np.int64),
                            np.array([seed], dtype=np.uint64), np.array([self._k], dtype=np.int64),
                            std[None, :])

    def _step_compiled(self, action):
        """The whole step in one compiled call (:func:`biped_env.envs.compiled.env_step`): the
        same operations as :meth:`_step_reference`, on the compiled simulator."""
        # the action in the env's own buffer: float64, aligned and C-contiguous, as the bound
        # function takes (an array of 4 floats is cast into it directly; anything else goes
        # through _as_action's checks first)
        a = self._action
        if type(action) is np.ndarray and action.shape == (4,) and action.dtype.kind == "f":
            a[...] = action
        else:
            a[...] = self._as_action(action)
        x, res = self._x, self._res
        obs = np.empty(self.config.obs_size)
        (self._env_step or self._bind_step())(x, a, *self._kargs, obs, res, self._work, self._iwork)
        (reward, r_fwd, r_ctrl, r_surv, x_velocity, _, diverged, terminated, s_l, s_r, _, _, _,
         _, bad, clipped, energy, work, solves) = res.tolist()
        if bad:
            raise ValueError(f"action must be finite, got {a.tolist()}")
        if not diverged:
            self._t += self.params.st
        sens = self._sens
        sens[:] = res[_RES_SENSORS]
        info = {
            "x_position": x.item(0),
            "z_distance_from_origin": x.item(1) - self._y0,
            "x_velocity": x_velocity,
            "reward_forward": r_fwd,
            "reward_ctrl": r_ctrl,
            "reward_survive": r_surv,
            "tip_forces": sens[2:6].copy(),
            "s_L": s_l, "s_R": s_r,
            "gcstate": x[14:18].copy(),
            "action_clipped": clipped != 0.0,
            "diverged": diverged != 0.0,
            "energy": energy,
            "work_moments": work,
            "substeps": int(solves),
        }
        return obs, reward, terminated != 0.0, info

    def _step_reference(self, action):
        """The step in plain Python on the reference simulator: the slow, obvious path that
        the compiled one is tested against."""
        action, clipped = self._check_action(action)
        c = self.config
        before = self._state
        moments = c.max_torque * action * self._motor
        counts: dict[str, int] = {}
        with np.errstate(all="ignore"):   # a diverging step is reported, not warned of
            new = self._sim.step(before, moments, counts)
        diverged = stepping.is_diverged(new.coordinates, new.speeds)
        work = 0.0
        if diverged:
            new = before  # keep the last finite state; the episode ends here
            x_velocity = 0.0
        else:
            x_velocity = (new.coordinates[0] - before.coordinates[0]) / self.params.st
            work = stepping.moment_work(moments, before.coordinates, new.coordinates)
        self._set_x(new.coordinates, new.speeds, new.gcstate, new.t)
        healthy = (not diverged) and self.is_healthy
        reward, r_fwd, r_ctrl, r_surv = rules.reward_terms(
            x_velocity, action, healthy, c.forward_reward_weight, c.ctrl_cost_weight,
            c.healthy_reward)
        terminated = diverged or ((not healthy) and c.terminate_when_unhealthy)
        info = {
            "x_position": float(new.coordinates[0]),
            "z_distance_from_origin": float(new.coordinates[1]) - self._y0,
            "x_velocity": float(x_velocity),
            # Python floats, as the compiled step gives (the backends' infos of one type)
            "reward_forward": float(r_fwd), "reward_ctrl": float(r_ctrl), "reward_survive": float(r_surv),
            "tip_forces": self._sens[2:6].copy(),
            "s_L": float(self._sens[0]), "s_R": float(self._sens[1]),
            "gcstate": new.gcstate.copy(),
            "action_clipped": bool(clipped),
            "diverged": bool(diverged),
            "energy": dynamics.energy(new.coordinates, new.speeds, self.params.robot, self.params.g),
            "work_moments": float(work),
            "substeps": int(counts.get("solves", 0)),
        }
        return self._get_obs(), float(reward), bool(terminated), info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Gymnasium's reset; ``seed`` None or a whole number >= 0 (``ValueError`` otherwise),
        ``options`` as the class docstring says (Starting State)."""
        if seed is not None and (isinstance(seed, (bool, np.bool_))
                                 or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be None or a whole number >= 0, got {seed!r}")
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
        super().reset(seed=None if seed is None else int(seed))
        options = dict(options or {})
        unknown = set(options) - {"initstate", "groundp", "terrain", "randomization", "pushes"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; use initstate, "
                             f"groundp, terrain, randomization, pushes")
        if "groundp" in options and "terrain" in options:
            raise ValueError("reset options: give either groundp or terrain, not both")
        params = self._base_params
        if "groundp" in options or "initstate" in options:
            base = to_dict(params)
            params = make_params(initstate=options.get("initstate"), groundp=options.get("groundp"),
                                 base=base)
        # the reset noise first, then the world: the same seed gives the same start in every
        # world (and whether the world is drawn or replayed from records)
        init = params.initstate
        if "initstate" in options:
            q, qd = init.coordinates.copy(), init.speeds.copy()
        else:
            s = self.config.reset_noise_scale
            q = init.coordinates + self.np_random.uniform(-s, s, 7)
            qd = init.speeds + self.np_random.uniform(-s, s, 7)
        world = draw_world(self.np_random, self.terrain_spec, self.randomize_spec,
                           self.push_spec, options, self.config.obs_size, params.st,
                           skip_terrain="groundp" in options)
        motor = np.ones(4)
        if world:
            drawn = None if "terrain" in options else self.terrain_spec
            params, motor, self._latency, self._noise = apply_world(params, world, drawn)
        else:
            self._latency, self._noise = 0, None
        self._world = world
        self._queue = []
        self._k = 0
        self._pusher = None
        if "pushes" in world:
            self._pusher = worlds.PushSchedule(world["pushes"], params.st)
        if params is not self.params or not np.array_equal(motor, self._motor):
            self._motor = motor
            self._set_params(params)
        self._sim.set_push(0.0, 0.0)   # a push of the last episode ends with it
        self._set_x(q, qd, init.gcstate, 0.0)
        info = {"x_position": float(q[0]), "s_L": float(self._sens[0]),
                "s_R": float(self._sens[1]), "gcstate": self._x[14:18].copy(), **world}
        obs = self._get_obs()
        self._add_noise(obs)
        if self._renderer is not None:
            self._renderer.reset(self.params)  # new ground, camera jumps to the new start
        if self.render_mode == "human":
            self.render()
        return obs, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from biped_env.envs import rendering  # optional extra: imported only when rendering
        if self._renderer is None:
            self._renderer = rendering.Renderer(self.params, self.width, self.height, self.render_mode,
                                                fps=self.metadata["render_fps"])
        return self._renderer.render(self._x[0:7].copy(), self._sens[0:2].copy(), t=self._t)

    def __getstate__(self) -> dict[str, Any]:
        # the renderer (fonts, a window) is not copied: a copy or an unpickled env makes its
        # own on its first render
        state = dict(self.__dict__)
        state["_renderer"] = None
        state["_env_step"] = None   # compiled code: bound again at the copy's first step
        return state

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def draw_world(rng: np.random.Generator, terrain_spec, randomize_spec, push_spec,
               options: Mapping[str, Any], obs_size: int, st: float,
               skip_terrain: bool = False) -> dict[str, Any]:
    """The world of an episode as records ``{"terrain", "randomization", "pushes"}`` (the
    keys that are on): drawn from ``rng`` in one call (:func:`biped_env.envs.worlds.world_columns`),
    each replaced by the record of ``options`` where given there (checked). The one function
    by which the single and the vector env draw, so that they draw alike."""
    k = worlds.world_draws(terrain_spec, randomize_spec, push_spec)
    world: dict[str, Any] = {}
    if k:
        # a spec draws also where an option replaces its draw, so that the generator
        # advances alike: reset(seed=s, options=<the records of reset(seed=s)>) repeats it
        world = worlds.record_of(worlds.world_columns(rng.random(k)[None, :], [terrain_spec],
                                                      randomize_spec, push_spec), 0)
    if skip_terrain:
        world.pop("terrain", None)
    if "terrain" in options:
        world["terrain"] = _terrain.check_record(options["terrain"])[0]
    if "randomization" in options:
        world["randomization"] = worlds.check_randomization(options["randomization"], obs_size)
    if "pushes" in options:
        world["pushes"] = worlds.check_pushes(options["pushes"], st)
    return world


def apply_world(params: BipedParams, world: Mapping[str, Any], terrain_spec=None):
    """``(params, motor strengths (4,), latency, noise)`` of an episode's world: the
    parameters with its terrain's ground and its randomized masses and ground constants;
    ``noise`` is None or ``(seed, std (obs_size,))``. ``terrain_spec``: the spec the
    terrain record was drawn from, where it was (else the record is read)."""
    if "terrain" in world:
        if terrain_spec is not None:
            spec, seed = terrain_spec, world["terrain"]["seed"]
        else:
            _, spec, seed = _terrain.check_record(world["terrain"])
        ground = _frozen(_terrain.build_table(spec, seed)[0:2])
        params = replace(params, groundp=replace(params.groundp, ground=ground))
    motor = np.ones(4)
    latency, noise = 0, None
    rec = world.get("randomization")
    if rec:
        params = worlds.randomized_params(params, rec)
        if "motor_strength" in rec:
            motor = np.array(rec["motor_strength"], dtype=np.float64)
        latency = rec.get("latency", 0)
        if "obs_noise" in rec:
            noise = (rec["noise_seed"], np.array(rec["obs_noise"], dtype=np.float64))
    return params, motor, latency, noise
