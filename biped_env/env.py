"""Gymnasium environment of the seed report's five-link biped."""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import dynamics
from .params import BipedParams, load_toml, make_params, to_dict
from .simulator import SimState, Simulator, is_diverged

DEFAULT_MAX_TORQUE = 50.0


class FiveLinkBipedEnv(gym.Env):
    r"""
    ## Description
    A planar five-link walking robot (torso, two thighs, two shanks, knees, point feet) with
    the exact Lagrangian dynamics of the seed report ("Simulation tool of a biped walking
    robot model", ch. 2 and Appendix A): seven degrees of freedom
    ``q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]``, links that are point masses, a
    piecewise-linear ground with spring-damper normal forces and static/kinetic friction at
    the tips, and a spring-damper knee-angle limiter. The hip and knee moments are held for
    the sample time ``st`` (zero-order hold); inside it the model is integrated in fixed
    substeps of ``sim_dt`` (see :mod:`biped_env.integrator`). The goal is to walk forward (+x).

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

    ## Rewards
    As Walker2d-v5: ``reward = reward_forward + reward_ctrl + reward_survive`` with
    - ``reward_forward = forward_reward_weight * dx0/dt``, the torso's mean x speed over the step;
    - ``reward_ctrl = -ctrl_cost_weight * sum(action**2)`` (the clipped, normalized action);
    - ``reward_survive = healthy_reward`` while healthy, else 0.
    ``info`` holds each term; their sum is the reward exactly.

    ## Starting State
    The report's initial state (bipedparams.m: a double support with the left leg behind,
    walking at 0.49 m/s) plus noise uniform in ``[-reset_noise_scale, reset_noise_scale]``
    on every coordinate and speed, drawn from ``self.np_random``; the contact memory is
    ``initstate.gcstate``. ``reset(options={"initstate": {...}, "groundp": {...}})`` starts
    from a given state (without noise) and/or on a given ground, for that episode.

    ## Episode End
    Termination (when ``terminate_when_unhealthy``) once the robot is unhealthy: the torso
    height y0 is outside ``healthy_z_range``, the torso angle alpha outside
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
    | ``sim_dt`` | 0.001 | integrator substep (s); ``st`` a whole multiple of it |
    | ``params_file`` | None | a TOML parameter file laid out as bipedparams.toml, applied first |
    | ``max_torque`` | 50.0 | moment of a full action (N m) |
    | ``forward_reward_weight`` | 1.0 | weight of the forward speed |
    | ``ctrl_cost_weight`` | 1e-3 | weight of the control cost |
    | ``healthy_reward`` | 1.0 | reward per healthy step |
    | ``terminate_when_unhealthy`` | True | end the episode once unhealthy |
    | ``healthy_z_range`` | (0.9, 2.0) | healthy torso heights y0 (m) |
    | ``healthy_angle_range`` | (-1.0, 1.0) | healthy torso angles alpha (rad) |
    | ``reset_noise_scale`` | 5e-3 | half-width of the uniform reset noise |
    | ``exclude_current_positions_from_observation`` | False | leave x0 out of the observation |
    | ``backend`` | "compiled" | simulator backend: "compiled" (numba) or "reference" (numpy), equal to 1e-12 per step (:class:`biped_env.simulator.Simulator`) |
    | ``render_mode`` | None | "rgb_array" or "human" |
    | ``width``, ``height`` | 480, 360 | rendered image size (pixels) |

    Partial dicts override only the fields they name; bad values raise ``ValueError``.

    ## Version History
    - v0: first release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, robot: Mapping | None = None, initstate: Mapping | None = None,
                 knees: Mapping | None = None, groundp: Mapping | None = None,
                 g: float | None = None, st: float | None = None, sim_dt: float | None = None,
                 params_file: str | None = None,
                 max_torque: float = DEFAULT_MAX_TORQUE,
                 forward_reward_weight: float = 1.0,
                 ctrl_cost_weight: float = 1e-3,
                 healthy_reward: float = 1.0,
                 terminate_when_unhealthy: bool = True,
                 healthy_z_range: tuple[float, float] = (0.9, 2.0),
                 healthy_angle_range: tuple[float, float] = (-1.0, 1.0),
                 reset_noise_scale: float = 5e-3,
                 exclude_current_positions_from_observation: bool = False,
                 backend: str = "compiled",
                 render_mode: str | None = None,
                 width: int = 480, height: int = 360):
        base = load_toml(params_file) if params_file is not None else None
        self._base_params = make_params(robot, initstate, knees, groundp, g, st, sim_dt, base=base)
        for name, v in (("max_torque", max_torque), ("reset_noise_scale", reset_noise_scale)):
            if not (np.isfinite(v) and v >= 0) or (name == "max_torque" and v == 0):
                raise ValueError(f"{name} must be a finite {'positive' if name == 'max_torque' else 'non-negative'} number, got {v}")
        for name, rng in (("healthy_z_range", healthy_z_range), ("healthy_angle_range", healthy_angle_range)):
            if len(rng) != 2 or not rng[0] < rng[1]:
                raise ValueError(f"{name} must be (low, high) with low < high, got {rng}")
        if int(width) < 16 or int(height) < 16:
            raise ValueError(f"width and height must be at least 16 pixels, got {width} x {height}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.max_torque = float(max_torque)
        self._forward_reward_weight = float(forward_reward_weight)
        self._ctrl_cost_weight = float(ctrl_cost_weight)
        self._healthy_reward = float(healthy_reward)
        self._terminate_when_unhealthy = bool(terminate_when_unhealthy)
        self._healthy_z_range = tuple(map(float, healthy_z_range))
        self._healthy_angle_range = tuple(map(float, healthy_angle_range))
        self._reset_noise_scale = float(reset_noise_scale)
        self._exclude_x0 = bool(exclude_current_positions_from_observation)
        self._backend = backend
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self._base_params.st))}

        self._set_params(self._base_params)
        obs_size = 15 if self._exclude_x0 else 16
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_size,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        init = self.params.initstate
        self._state = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy(), 0.0)
        self._touch, self._tipforce = self._sim.sensors(self._state)
        self._renderer = None

    # -- parameters ---------------------------------------------------------------------
    def _set_params(self, params: BipedParams) -> None:
        self.params = params
        self._sim = Simulator(params, self._backend)

    @property
    def backend(self) -> str:
        """The simulator backend in use ("compiled" or "reference")."""
        return self._backend

    @property
    def robot(self):
        """The robot dimensions (:class:`biped_env.params.Robot`)."""
        return self.params.robot

    @property
    def st(self) -> float:
        """Sample time (s)."""
        return self.params.st

    @property
    def dt(self) -> float:
        return self.params.st

    # -- state --------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The report's Save state with the contact memory: dict(coordinates, speeds, gcstate, t)."""
        return self._state.as_dict()

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Resume from a dict as :meth:`get_state` returns (``t`` optional, default 0)."""
        self._state = SimState.from_mapping(state)
        self._touch, self._tipforce = self._sim.sensors(self._state)

    def _get_obs(self) -> np.ndarray:
        s = self._state
        obs = np.concatenate([s.coordinates, s.speeds, self._touch])
        return obs[1:] if self._exclude_x0 else obs

    # -- health -------------------------------------------------------------------------
    def _joint_below_ground(self, q: np.ndarray) -> bool:
        pts = dynamics.link_points(q, self.params.robot)
        for idx in (2, 3, 5):  # hip, left knee, right knee
            x, y = pts[idx]
            if y <= self._sim.ground_height(x):
                return True
        return False

    @property
    def is_healthy(self) -> bool:
        q = self._state.coordinates
        zlo, zhi = self._healthy_z_range
        alo, ahi = self._healthy_angle_range
        return bool(zlo < q[1] < zhi and alo < q[2] < ahi and not self._joint_below_ground(q))

    # -- gym API ------------------------------------------------------------------------
    def _check_action(self, action: Any) -> tuple[np.ndarray, bool]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be 4 numbers, got {action!r}") from None
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        clipped = np.clip(a, -1.0, 1.0)
        return clipped, bool(np.any(clipped != a))

    def _get_rew(self, x_velocity: float, action: np.ndarray, healthy: bool):
        reward_forward = self._forward_reward_weight * x_velocity
        reward_ctrl = -self._ctrl_cost_weight * float(np.sum(np.square(action)))
        reward_survive = self._healthy_reward if healthy else 0.0
        reward = reward_forward + reward_ctrl + reward_survive
        return reward, {"reward_forward": reward_forward, "reward_ctrl": reward_ctrl,
                        "reward_survive": reward_survive}

    def step(self, action):
        action, clipped = self._check_action(action)
        before = self._state
        new = self._sim.step(before, self.max_torque * action)
        diverged = is_diverged(new.coordinates, new.speeds)
        if diverged:
            new = before  # keep the last finite state; the episode ends here
            x_velocity = 0.0
        else:
            x_velocity = (new.coordinates[0] - before.coordinates[0]) / self.params.st
        self._state = new
        self._touch, self._tipforce = self._sim.sensors(new)
        healthy = (not diverged) and self.is_healthy
        reward, reward_info = self._get_rew(x_velocity, action, healthy)
        terminated = diverged or ((not healthy) and self._terminate_when_unhealthy)
        info = {
            "x_position": float(new.coordinates[0]),
            "z_distance_from_origin": float(new.coordinates[1] - self.params.initstate.coordinates[1]),
            "x_velocity": float(x_velocity),
            **reward_info,
            "tip_forces": self._tipforce.copy(),
            "s_L": float(self._touch[0]), "s_R": float(self._touch[1]),
            "gcstate": new.gcstate.copy(),
            "action_clipped": clipped,
            "diverged": diverged,
        }
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), bool(terminated), False, info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"initstate", "groundp"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; use initstate, groundp")
        params = self._base_params
        if "groundp" in options or "initstate" in options:
            base = to_dict(params)
            params = make_params(initstate=options.get("initstate"), groundp=options.get("groundp"),
                                 base=base)
        if params is not self.params:
            self._set_params(params)
        init = params.initstate
        if "initstate" in options:
            q, qd = init.coordinates.copy(), init.speeds.copy()
        else:
            s = self._reset_noise_scale
            q = init.coordinates + self.np_random.uniform(-s, s, 7)
            qd = init.speeds + self.np_random.uniform(-s, s, 7)
        self._state = SimState(q, qd, init.gcstate.copy(), 0.0)
        self._touch, self._tipforce = self._sim.sensors(self._state)
        info = {"x_position": float(q[0]), "s_L": float(self._touch[0]),
                "s_R": float(self._touch[1]), "gcstate": self._state.gcstate.copy()}
        if self._renderer is not None:
            self._renderer.reset(self.params)  # new ground, camera jumps to the new start
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from . import rendering  # optional extra: imported only when rendering
        if self._renderer is None:
            self._renderer = rendering.Renderer(self.params, self.width, self.height, self.render_mode,
                                                fps=self.metadata["render_fps"])
        return self._renderer.render(self._state.coordinates, self._touch, t=self._state.t)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
