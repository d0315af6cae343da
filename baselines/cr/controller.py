"""The report's Clustered regression control block (3.3, B.3) with SB3's ``predict``."""

from __future__ import annotations

import copy
from os import PathLike
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
from biped_env.envs.env import DEFAULT_MAX_TORQUE  # moment of a full action (N m), the env's default
from biped_env.util.checks import finite_array

from .._switch import LEFT_SWINGS, SwitchDetector, moments_to_left_swings, to_left_swings
from .files import load_model
from .model import (DEFAULT_H1, DEFAULT_MODEL_FILE, DEFAULT_SIGMA2, INPUT_SIZE, STATE_SIZE, DataProp,
                    LocalModel, as_dataprop, as_local_model)

class ClusteredRegressionController:
    """The report's Clustered regression control block (3.3, B.3) with SB3's ``predict``.

    Per sample: detect the switch, switch the state to the "left leg swings" frame, drop x0
    and standardize (preprocess); every local model gives an estimate y_i = Cy0_i + B_i
    (u - Cu0_i) and a cost J_i = (u - Cu0_i)^T H1 (u - Cu0_i); the estimate is
    sum_i w_i y_i with w_i proportional to exp(-(J_i - min_j J_j) / (2 sigma2)) (the shift by
    the smallest cost changes nothing but keeps the weights from underflowing far from
    every cluster); restore the mean and variance (postprocess) and switch the moments back.

    Arguments
    ---------
    model, dataprop:
        A taught model (a sequence of :class:`LocalModel` or of dicts with Table 3.2's
        fields) and its :class:`DataProp`; or ``model`` a path to a ``.npz`` / ``.mat`` file
        and ``dataprop`` None; both None: the shipped ``baselines/pdmodel.npz``.
    sigma2:
        Averaging width (crcparams.m: 0.05), in the units of the cost (standardized
        inputs squared).
    H1:
        Cost weight (15, 15); None: crcparams.m's ``diag([1]*6 + [0]*7 + [1, 1])``.
    initswitch:
        Switch signal at the start of an episode (1: the left leg swings first).
    robot:
        Link lengths for the switch detection (an object or dict with ``l``); None:
        bipedparams' robot.
    max_torque:
        Moment (N m) of a full action; must equal the env's ``max_torque``.

    ``predict`` returns the normalized action ``moments / max_torque`` clipped to [-1, 1],
    exactly the saturation the env applies (it clips actions to its action space); no
    other limit is added. :meth:`moments` gives the moments in N m before that clip.

    Memory: the switch detector's, one row per env (see :class:`SwitchDetector`). ``predict``
    takes it in ``state`` and returns it, so vector envs and SB3's ``evaluate_policy`` work;
    with ``state`` None it uses (and updates) the controller's own memory, reset by
    ``episode_start`` or :meth:`reset`.
    """

    #: The additional-parameter file a tool offers by default (the shipped taught model).
    default_extra_file = DEFAULT_MODEL_FILE

    def __init__(self, model: Sequence[LocalModel | Mapping[str, Any]] | str | PathLike | None = None,
                 dataprop: DataProp | Mapping[str, Any] | None = None,
                 sigma2: float = DEFAULT_SIGMA2, H1: np.ndarray | None = None, *,
                 initswitch: int = LEFT_SWINGS, robot: Any = None,
                 max_torque: float = DEFAULT_MAX_TORQUE):
        if model is None or isinstance(model, (str, PathLike)):
            if dataprop is not None:
                raise ValueError("dataprop given without a model: give both, or a model file alone")
            model, dataprop = load_model(DEFAULT_MODEL_FILE if model is None else model)
        elif dataprop is None:
            raise ValueError("a model needs its dataprop (the teaching data's means and variances)")
        if isinstance(model, (LocalModel, Mapping)):
            model = [model]
        models = [as_local_model(m, f"model[{i}]") for i, m in enumerate(model)]
        if not models:
            raise ValueError("model must hold at least one local model")
        self.model = models
        self.dataprop = as_dataprop(dataprop)
        if isinstance(sigma2, bool) or not np.isfinite(sigma2) or sigma2 <= 0:
            raise ValueError(f"sigma2 must be a positive number, got {sigma2!r}")
        self.sigma2 = float(sigma2)
        H1 = DEFAULT_H1 if H1 is None else H1
        self.H1 = finite_array("H1", H1, (INPUT_SIZE, INPUT_SIZE))
        if isinstance(max_torque, bool) or not (np.isfinite(max_torque) and max_torque > 0):
            raise ValueError(f"max_torque must be a positive number (N m), got {max_torque!r}")
        self.max_torque = float(max_torque)
        self._detector = SwitchDetector(1, initswitch, robot)
        self.initswitch = self._detector.initswitch
        # stacked for a vectorized evaluation over models and envs
        self._Cu0 = np.stack([m.Cu0 for m in models])            # (Nop, 15)
        self._Cy0 = np.stack([m.Cy0 for m in models])            # (Nop, 4)
        self._B = np.stack([m.gain() for m in models])           # (Nop, 4, 15)
        self._in_scale = np.sqrt(self.dataprop.inputvariance)
        self._out_scale = np.sqrt(self.dataprop.outputvariance)

    @property
    def Nop(self) -> int:
        """Number of local models."""
        return len(self.model)

    @property
    def description(self) -> str:
        """One line naming the controller and its settings (recorded with simulation data)."""
        return (f"clustered regression (Nop {self.Nop}, n <= {max(m.n for m in self.model)}, "
                f"sigma2 {self.sigma2:g})")

    # -- the regression, in standardized units -------------------------------------------
    def regress(self, u: np.ndarray) -> np.ndarray:
        """The clustered-regression estimate y (E, 4) at standardized inputs u (E, 15)."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        d = u[:, None, :] - self._Cu0[None]                              # (E, Nop, 15)
        local = self._Cy0[None] + np.einsum("kij,ekj->eki", self._B, d)  # (E, Nop, 4)
        cost = np.einsum("ekj,jl,ekl->ek", d, self.H1, d)                 # (E, Nop)
        logw = -(cost - cost.min(axis=1, keepdims=True)) / (2.0 * self.sigma2)
        w = np.exp(logw)
        w /= w.sum(axis=1, keepdims=True)
        return np.einsum("ek,eki->ei", w, local)

    def moments_at(self, obs: np.ndarray, switch: np.ndarray) -> np.ndarray:
        """Moments (E, 4) (N m) at observations (E, 16) with a given switch signal (E,)."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        left = to_left_swings(obs, switch)
        u = (left[:, 1:] - self.dataprop.inputmean) / self._in_scale
        y = self.regress(u) * self._out_scale + self.dataprop.outputmean
        return moments_to_left_swings(y, switch)

    def replay(self, state: np.ndarray) -> np.ndarray:
        """Moments (T, 4) (N m) the controller gives along recorded states (T, 16), row 0
        an episode's first sample (open loop: the states are not affected)."""
        state = np.asarray(state, dtype=np.float64)
        det = self._new_detector(1)
        switch = np.array([det.step(row[None])[0] for row in state])
        return self.moments_at(state, switch)

    def _new_detector(self, n_envs: int) -> SwitchDetector:
        det = copy.copy(self._detector)
        det.memory = det.fresh(n_envs)
        return det

    @classmethod
    def from_env(cls, env: Any, model: Any = None, dataprop: Any = None, **kwargs: Any
                 ) -> ClusteredRegressionController:
        """A controller for ``env`` (a FiveLinkBiped env, wrapped or not): its robot and
        ``max_torque``."""
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        return cls(model, dataprop, robot=base.params.robot, max_torque=base.max_torque, **kwargs)

    # -- direct API -------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode (the controller's own memory)."""
        self._detector.memory = self._detector.fresh(1)

    def moments(self, obs: np.ndarray) -> np.ndarray:
        """Moments (4,) (N m) for one observation (16,) or (15,) (x0 left out), advancing the
        controller's own memory by one sample."""
        obs = self._check_obs(obs)
        if obs.shape[0] != 1:
            raise ValueError(f"moments takes one observation, got {obs.shape[0]}; use predict")
        if self._detector.memory.shape[0] != 1:
            self._detector.memory = self._detector.fresh(1)
        switch = self._detector.step(obs)
        return self.moments_at(obs, switch)[0]

    @property
    def memory(self) -> np.ndarray:
        """A copy of the controller's own switch memory (n_envs, 3)."""
        return self._detector.memory.copy()

    def _check_obs(self, observation: Any) -> np.ndarray:
        try:
            obs = np.asarray(observation, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise ValueError("observation must be numeric") from None
        if obs.ndim not in (1, 2) or obs.shape[-1] not in (STATE_SIZE, STATE_SIZE - 1):
            raise ValueError(f"observation must have shape (16,) or (n_envs, 16) ([q, qd, s_L, s_R]; "
                             f"15 without x0), got {obs.shape}")
        obs = np.atleast_2d(obs)
        if obs.shape[1] == STATE_SIZE - 1:  # x0 left out: the controller never uses it
            obs = np.concatenate([np.zeros((obs.shape[0], 1)), obs], axis=1)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation must be finite")
        return obs

    # -- SB3 interface ----------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """SB3-style ``predict``: observation (16,) or (n_envs, 16) -> (action, state).

        ``action``: float32 (4,) or (n_envs, 4), ``moments / max_torque`` clipped to [-1, 1]
        as the env clips. ``state``: the switch memory (n_envs, 3) returned by the last
        call, or None for the controller's own. ``episode_start`` (n_envs,) bool: envs whose
        memory starts over. ``deterministic`` is ignored (the controller is deterministic).
        """
        single = np.ndim(observation) == 1
        obs = self._check_obs(observation)
        E = obs.shape[0]
        size = SwitchDetector.MEMORY_SIZE
        if state is None:
            det = self._detector
            if det.memory.shape[0] != E:
                det.memory = det.fresh(E)
        else:
            mem = np.array(state, dtype=np.float64)
            if mem.shape != (E, size):
                raise ValueError(f"state must be the memory the last predict returned, shape "
                                 f"({E}, {size}), got {mem.shape}")
            det = self._new_detector(E)
            det.memory = mem
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.size == 1:
                starts = np.repeat(starts, E)
            if starts.shape != (E,):
                raise ValueError(f"episode_start must have {E} entries, got shape {np.shape(episode_start)}")
            det.reset(starts)
        switch = det.step(obs)
        action = np.clip(self.moments_at(obs, switch) / self.max_torque, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), det.memory.copy()
