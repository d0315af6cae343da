"""The one loop of a policy on the env: every tool's rollout runs through :class:`Episode`.

:class:`Episode` is a policy with SB3's ``predict(observation, state, episode_start,
deterministic) -> (action, state)`` acting on a FiveLinkBiped env, one sample at a time:
the observation it is given (less x0 for a policy whose observation space has 15 values),
its memory carried from call to call and reset at the first one, its action checked (4
finite values) and stepped, the moments it applies (``max_torque`` times the action clipped
to [-1, 1], what the env applies), and the end of the episode (a fall, a divergence, a time
limit). The tools record what they need of it:

- :class:`SimulationRun` and :func:`simulate`: the report's simulation data
  (:class:`biped_env.tool.simdata.SimulationData`), all at once or a chunk of steps at a
  time (the simulator window, :mod:`biped_env.tool.gui`);
- ``baselines.evaluate.rollout``: the gait of an episode, for its metrics (and through it
  ``training.compare``); ``baselines.tune_pd.run``: the tuning objective's rollouts.

(The robustness suite, ``baselines.suite``, steps many episodes at once in the vector env.)
"""

from __future__ import annotations

import time
from typing import Any, Protocol
from collections.abc import Callable, Mapping

import numpy as np

from biped_env.physics.simulator import SimState, Simulator
from biped_env.util.checks import known_fields
from biped_env.util.extras import progress_bar
from biped_env.tool.simdata import SimulationData, _as_float, _split_initstate

#: The records of a varied world (a run's ``meta["world"]``).
WORLD_RECORDS = ("terrain", "randomization", "pushes")


class Policy(Protocol):
    """Anything with SB3's ``predict``: PD, CR, a trained SB3 model."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


def check_policy(policy: Any) -> None:
    """``ValueError`` unless ``policy`` has a ``predict`` method."""
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(f"policy must have a predict(observation, state, episode_start, deterministic) "
                         f"method, got {type(policy).__name__}")


class Episode:
    """``policy`` acting on ``env`` (a FiveLinkBiped env, wrapped or not) from the
    observation ``obs`` its reset gave. :meth:`step` takes one sample; ``obs``, ``steps``,
    ``terminated``, ``truncated`` and ``diverged`` say where the episode stands."""

    def __init__(self, policy: Policy, env: Any, obs: np.ndarray):
        check_policy(policy)
        self.policy, self.env, self.obs = policy, env, obs
        self.max_torque = env.unwrapped.max_torque
        space = getattr(policy, "observation_space", None)
        self.drop_x0 = tuple(getattr(space, "shape", None) or ()) == (15,)
        self.memory: Any = None
        self.steps = 0
        self.terminated = self.truncated = self.diverged = False

    @property
    def done(self) -> bool:
        """The episode has ended: a fall or a divergence (terminated) or a time limit."""
        return self.terminated or self.truncated

    def act(self) -> tuple[np.ndarray, np.ndarray]:
        """The policy's action (4,) for the current observation, as it gave it (float64),
        and the moments (N m) it applies; advances the policy's memory. ``ValueError`` for
        an action that is not 4 finite values."""
        obs = self.obs[1:] if self.drop_x0 else self.obs
        action, self.memory = self.policy.predict(obs, state=self.memory,
                                                  episode_start=np.array([self.steps == 0]),
                                                  deterministic=True)
        a = np.asarray(action, dtype=np.float64)
        if a.size != 4:
            raise ValueError(f"the policy returned an action of shape {a.shape}; the env takes 4 values "
                             f"(normalized moments [ML1, MR1, ML2, MR2])")
        a = a.reshape(4)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"the policy returned a non-finite action {a.tolist()}")
        return a, self.max_torque * np.clip(a, -1.0, 1.0)

    def step(self) -> tuple[np.ndarray, float, dict[str, Any]]:
        """One sample: the policy acts and the env steps (the new observation in ``obs``);
        returns (the moments applied (N m), the reward, the step's info)."""
        action, moments = self.act()
        self.obs, reward, terminated, truncated, info = self.env.step(action)  # float64, as recorded
        self.steps += 1
        self.terminated, self.truncated = bool(terminated), bool(truncated)
        self.diverged = bool(info.get("diverged", False))
        return moments, reward, info


def _describe(policy: Any) -> str:
    name = getattr(policy, "description", None)
    return str(name) if name else f"{type(policy).__module__}.{type(policy).__qualname__}"


class SimulationRun:
    """A simulation of ``policy`` for ``seconds`` (s), recorded as the report's data: all at
    once (:func:`simulate`) or a chunk of steps at a time (:meth:`advance`), so that a
    window can simulate between its events. Arguments as :func:`simulate` takes them.
    """

    def __init__(self, policy: Policy, seconds: float, *, seed: int | None = None,
                 world: Mapping[str, Any] | None = None, **env_kwargs: Any):
        from biped_env.envs.env import FiveLinkBipedEnv

        seconds = _as_float("seconds", seconds)
        if seconds < 0:
            raise ValueError(f"seconds must be >= 0, got {seconds}")
        check_policy(policy)
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative whole number or None, got {seed!r}")
            seed = int(seed)
        world = dict(world or {})
        known_fields("world", world, WORLD_RECORDS, noun="record")
        self.policy, self.seconds, self.seed = policy, seconds, seed
        ini, self.t0 = _split_initstate(env_kwargs.pop("initstate", None))
        self.env = FiveLinkBipedEnv(initstate=ini, **env_kwargs)
        try:
            base = self.env.unwrapped
            self.st, self.max_torque = base.st, base.max_torque
            if seed is None:
                obs, info = self.env.reset(options={"initstate": {}, **world})
            else:
                obs, info = self.env.reset(seed=seed, options=world or None)
            self.records = {k: info[k] for k in WORLD_RECORDS if k in info}
            base.set_state({**base.get_state(), "t": self.t0})
            self.n_steps = int(round(seconds / self.st))
            s0 = base.get_state()
            touch, forces = Simulator(base.params).sensors(SimState.from_mapping(s0))
        except BaseException:
            self.env.close()
            raise
        self.episode = Episode(policy, self.env, obs)
        self.stopped = False
        self.wall = 0.0  # seconds spent in advance (the simulation's time used)
        self._rows: dict[str, list] = {"state": [], "gcstate": [], "tip_forces": []}
        self._controls: list[np.ndarray] = []
        self._record(s0, touch, forces)
        self._result: SimulationData | None = None

    def _record(self, s: Mapping[str, Any], touch: np.ndarray, forces: np.ndarray) -> None:
        self._rows["state"].append(np.concatenate([s["coordinates"], s["speeds"], touch]))
        self._rows["gcstate"].append(np.array(s["gcstate"], dtype=np.float64))
        self._rows["tip_forces"].append(np.asarray(forces, dtype=np.float64))

    steps = property(lambda self: self.episode.steps, doc="Steps taken so far.")
    terminated = property(lambda self: self.episode.terminated, doc="The env terminated the run.")
    diverged = property(lambda self: self.episode.diverged, doc="The last step diverged.")

    @property
    def done(self) -> bool:
        """Finished: all steps taken, a fall, a divergence or :meth:`stop`."""
        return self.stopped or self.episode.done or self.steps >= self.n_steps

    @property
    def fraction(self) -> float:
        """Share of the steps taken (1 when done)."""
        return 1.0 if self.done or self.n_steps == 0 else self.steps / self.n_steps

    @property
    def simulated(self) -> float:
        """Seconds simulated so far."""
        return (len(self._rows["state"]) - 1) * self.st

    def advance(self, max_steps: int | None = None, budget_s: float | None = None,
                on_step: Callable[[int], Any] | None = None) -> int:
        """Take up to ``max_steps`` steps (None: to the end), or as many as fit in
        ``budget_s`` seconds of wall time; ``on_step(1)`` after each (a progress bar's
        update). Returns the steps taken."""
        base = self.env.unwrapped
        ep = self.episode
        taken = 0
        wall = time.perf_counter()
        while not self.done and (max_steps is None or taken < max_steps):
            moments, _, info = ep.step()
            self._controls.append(moments)
            taken += 1
            if on_step is not None:
                on_step(1)
            if ep.diverged:
                break
            self._record(base.get_state(), np.array([info["s_L"], info["s_R"]]), info["tip_forces"])
            if budget_s is not None and taken % 10 == 0 and time.perf_counter() - wall >= budget_s:
                break
        self.wall += time.perf_counter() - wall
        return taken

    def stop(self) -> None:
        """End the run here; :meth:`result` holds what was simulated."""
        self.stopped = True

    def result(self) -> SimulationData:
        """The record (once done; the env is closed then)."""
        if not self.done:
            raise ValueError("the simulation is still running")
        if self._result is None:
            T = len(self._rows["state"])
            controls = self._controls[:T]
            if len(controls) < T:  # the controller's answer to the last state, never applied
                controls.append(self.episode.act()[1])
            meta = {"controller": _describe(self.policy), "max_torque": self.max_torque,
                    "seconds": self.seconds, "terminated": self.terminated, "diverged": self.diverged,
                    "seed": self.seed, "backend": self.env.unwrapped.backend, "wall_time_s": self.wall}
            if self.stopped:
                meta["stopped"] = True
            if self.records:
                meta["world"] = self.records
            self._result = SimulationData.of_run(
                self.env.unwrapped.params, state=self._rows["state"], controls=controls,
                gcstate=self._rows["gcstate"], t=self.t0 + self.st * np.arange(T),
                tip_forces=self._rows["tip_forces"], meta=meta)
            self.env.close()
        return self._result

    def close(self) -> None:
        """Close the env (a run given up before it is done)."""
        self.env.close()


def simulate(policy: Policy, seconds: float, *, seed: int | None = None, progress: bool = False,
             world: Mapping[str, Any] | None = None, **env_kwargs: Any) -> SimulationData:
    """Simulate ``policy`` on ``biped_env/FiveLinkBiped-v0`` for ``seconds`` (s) and record it.

    ``policy``: anything with SB3's ``predict(observation, state, episode_start,
    deterministic) -> (action, state)`` returning the env's normalized action; a policy with
    memory resets it where ``episode_start`` is true (the first call of the run).
    ``env_kwargs``: the env's arguments (robot, initstate, knees, groundp, g, st, sim_dt,
    params_file, max_torque, backend, ...). ``initstate`` may carry ``t``, the time the
    record starts at (a state file's time, when resuming).

    The run starts exactly at ``initstate`` (the report's initial state by default), without
    the env's reset noise, unless ``seed`` is given: then the env resets with that seed and
    its ``reset_noise_scale``. It stops after ``round(seconds / st)`` steps, or where the env
    terminates (a fall, unless ``terminate_when_unhealthy=False``; a diverging state always).
    ``progress`` shows a tqdm progress bar when tqdm is installed and stderr is a terminal.

    Varied worlds: ``terrain``, ``randomize`` and ``pushes`` (the env's arguments) draw the
    run's world; ``world`` (the records ``{"terrain", "randomization", "pushes"}``, any of
    them, as a run's ``meta["world"]`` holds them) replays one bit for bit. The run's
    records are in ``meta["world"]``; ``groundp`` and ``robot`` hold its ground and masses.

    Returns T = steps + 1 rows (fewer after a fall); row 0 is the initial state.
    """
    run = SimulationRun(policy, seconds, seed=seed, world=world, **env_kwargs)
    try:
        bar = progress_bar(run.n_steps, progress, "step", "simulating")
        try:
            run.advance(on_step=None if bar is None else bar.update)
        finally:
            if bar is not None:
                bar.close()
        return run.result()
    finally:
        run.close()


__all__ = ["Episode", "SimulationRun", "simulate", "check_policy", "Policy"]
