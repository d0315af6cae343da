"""SB3's ``VecEnv`` over the native vector env (``biped_env.envs.vector.FiveLinkBipedVectorEnv``).

    from training import make_vec_env
    venv = make_vec_env(64, seed=0, forward_speed_target=1.3)   # then VecNormalize, PPO, ...

:class:`NativeVecEnv` steps all its envs in one compiled call and gives what SB3's
``DummyVecEnv`` of ``gym.make`` envs gives with the same seeds and actions, transition for
transition (``tests/training/test_training.py`` checks it): observations, rewards (float32, as
DummyVecEnv stores them), dones, and one info per env with the single env's keys (a mapping
that reads the step's columns: :mod:`training.infos`; a dict in every use SB3 makes of it),
``TimeLimit.truncated`` and, where an episode ended, ``terminal_observation`` (the env is
then already reset, as SB3 expects). ``seed``, ``set_options``, ``render`` (``"rgb_array"``),
``get_attr``, ``set_attr`` and ``env_method`` work as SB3 defines them, with one difference:
the envs share one vector env, so an attribute or method is the vector env's (one value
for every index) and ``set_attr`` / ``env_method`` act on all envs at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .infos import StepColumns

ENV_ID = "biped_env/FiveLinkBiped-v0"


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` biped envs stepped by the native vector env.

    num_envs: how many envs; max_episode_steps: truncation (as ``gym.make``'s);
    forward_speed_target: m/s or None, the reward of :class:`training.train.TargetSpeedReward`
    (``info["reward_forward_target"]`` holds the paid term); num_threads: the vector
    env's threads (see :mod:`training.threads`); info_keys: the step-info keys given per
    env (None: all of the single env's; fewer make a step cheaper);
    render_mode: None or ``"rgb_array"``; env_kwargs: ``FiveLinkBipedEnv``'s arguments.
    """

    def __init__(self, num_envs: int, max_episode_steps: int = 1000,
                 forward_speed_target: float | None = None, num_threads: int | None = 1,
                 info_keys: Sequence[str] | None = None, render_mode: str | None = None,
                 **env_kwargs: Any):
        from gymnasium.vector import AutoresetMode

        import biped_env  # noqa: F401  (registers the env, also in a fresh worker)

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"n_envs must be a positive whole number, got {num_envs!r}")
        if forward_speed_target is not None:
            target = float(forward_speed_target)
            if not (np.isfinite(target) and target > 0):
                raise ValueError(f"forward_speed_target must be a positive speed (m/s), got "
                                 f"{forward_speed_target!r}")
            forward_speed_target = target
        env_kwargs = dict(env_kwargs)
        from biped_env.tool.backend import resolve_backend
        if resolve_backend(env_kwargs.get("backend")) != "compiled":
            raise ValueError(f"vec_env native runs the compiled backend only, got backend="
                             f"{env_kwargs['backend']!r}; use vec_env dummy for the reference backend")
        env_kwargs.pop("backend", None)
        self.venv = gym.make_vec(ENV_ID, num_envs=int(num_envs), vectorization_mode="vector_entry_point",
                                 max_episode_steps=int(max_episode_steps),
                                 autoreset_mode=AutoresetMode.SAME_STEP, num_threads=num_threads,
                                 render_mode=render_mode, **env_kwargs)
        self.forward_speed_target = forward_speed_target
        if info_keys is not None and (isinstance(info_keys, str) or not all(isinstance(k, str) for k in info_keys)):
            raise ValueError(f"info_keys must be None or a sequence of key names, got {info_keys!r}")
        # None: every key of the vector env's step info (checked against it at each step)
        self.info_keys = None if info_keys is None else tuple(info_keys)
        super().__init__(int(num_envs), self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata = {**self.metadata, "render_fps": self.venv.metadata.get("render_fps")}
        self._actions: np.ndarray | None = None
        # the last step's infos (training.infos), released at the next step: SB3's wrappers
        # write their columns in the step they get it, so they are over by then
        self._infos_step: StepColumns | None = None

    # -- stepping --------------------------------------------------------------------
    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options
        if any(options):
            if any(o != options[0] for o in options):
                raise ValueError("the native vector env takes one set of reset options for all "
                                 "envs; set_options(dict) gives every env the same")
            obs, info = self.venv.reset(seed=seeds, options=dict(options[0]))
        else:
            obs, info = self.venv.reset(seed=seeds)
        reset_info = _per_env(info, self.num_envs, None)
        self.reset_infos = [reset_info[i] for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        n = self.num_envs
        dones = terminated | truncated
        ended = np.flatnonzero(dones)
        step_info = info
        available = _info_keys(info)
        if ended.size:
            # the envs that ended were reset at once: their step info is in final_info,
            # their reset info (which SB3 keeps apart) in the keys' values
            final = info["final_info"]
            # the keys of the step: those of the ended envs' final infos, and those set for an
            # env that goes on (the reset-only keys, such as the worlds' records, are set only
            # for the envs that ended)
            going_on = ~dones
            available = list(dict.fromkeys(_info_keys(final) + [
                k for k in available if f"_{k}" in info and _set_for_any(info[f"_{k}"], going_on, ended.size)]))
        keys = tuple(available) if self.info_keys is None else self.info_keys
        if self.info_keys is not None:
            unknown = sorted(set(keys) - set(available))
            if unknown:
                raise ValueError(f"info_keys: unknown key(s) {unknown}; the step info has {available}")
        if ended.size:
            step_info = {}
            for key in dict.fromkeys(keys + ("x_velocity", "reward_forward")):
                values = np.array(info[key], copy=True) if key in info else np.zeros_like(final[key])
                if key in final:
                    values[ended] = final[key][ended]
                step_info[key] = values
            reset_info = _per_env(info, n, ended)
            for i in ended.tolist():
                self.reset_infos[i] = reset_info[i]
        if self.forward_speed_target is not None:
            rewards, paid = _target_speed(rewards, step_info["x_velocity"], step_info["reward_forward"],
                                          self.forward_speed_target)
            step_info = {**step_info, "reward_forward_target": paid}
            keys = keys + ("reward_forward_target",)
        # one view per env onto the step's columns (training.infos), copied: the vector env
        # may write its info arrays again at the next step
        columns = {key: np.array(step_info[key], copy=True) for key in keys if key in step_info}
        columns["TimeLimit.truncated"] = truncated & ~terminated
        if self._infos_step is not None:
            self._infos_step.release()
        self._infos_step = StepColumns(columns, n)
        infos = list(self._infos_step.views)
        if ended.size:
            final_obs = info["final_obs"]
            for i in ended.tolist():
                infos[i]["terminal_observation"] = final_obs[i]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # -- rendering ------------------------------------------------------------------
    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            raise ValueError(f"render needs render_mode='rgb_array' when making the env, got "
                             f"{self.render_mode!r}")
        return list(self.venv.render())

    # -- attributes and methods -----------------------------------------------------
    def _check_all(self, what: str, indices) -> list[int]:
        idx = list(self._get_indices(indices))
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError(f"{what}: the envs of the native vector env share one object, so "
                             f"it acts on all of them: pass indices=None, not {indices!r}")
        return idx

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The vector env's attribute, once per index (``render_mode`` is this adapter's)."""
        idx = list(self._get_indices(indices))
        value = self.__dict__["render_mode"] if attr_name == "render_mode" and \
            "render_mode" in self.__dict__ else getattr(self.venv, attr_name)
        return [value] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set the vector env's attribute (for all envs: ``indices`` must be all)."""
        self._check_all("set_attr", indices)
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call the vector env's method once (for all envs: ``indices`` must be all);
        its result is returned once per index."""
        idx = self._check_all("env_method", indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(idx)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

def _info_keys(info: dict[str, Any]) -> list[str]:
    """The keys of a vector-layout info, without the ``_key`` masks and the final entries."""
    return [k for k in info if not k.startswith("_") and k not in ("final_obs", "final_info")]


def _set_for_any(mask: np.ndarray, going_on: np.ndarray, n_ended: int) -> bool:
    """Whether ``mask`` is set for an env that goes on (``np.any(mask & going_on)``), counted
    first: set for more envs than ended is set for one that goes on."""
    return np.count_nonzero(mask) > n_ended or bool(np.any(mask & going_on))


def _target_speed(rewards: np.ndarray, vx: np.ndarray, fwd: np.ndarray, target: float):
    """:func:`training.train.target_speed_reward` for arrays, the same arithmetic in the same
    order (so the same float64 results)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = np.where(vx != 0.0, fwd / np.where(vx != 0.0, vx, 1.0), 0.0)
    shaped = weight * (target - np.abs(vx - target))
    return rewards - fwd + shaped, shaped


def _per_env(info: dict[str, Any], n: int, rows: np.ndarray | None) -> dict[int, dict[str, Any]]:
    """env -> dict of the vector-layout ``info`` holding the keys whose ``_key`` mask is set
    for it, for the envs ``rows`` (None: all ``n``); no dict is made for the others. A 1-d
    numeric column's entries become Python numbers (``.item()``'s), read for all the rows
    at once (``tolist``); a row of a 2-d one a copy; a nested info env i's dict of it."""
    wanted = np.arange(n) if rows is None else np.asarray(rows)
    order = wanted.tolist()
    out: dict[int, dict[str, Any]] = {i: {} for i in order}
    keys = set(_info_keys(info))
    for key, col in info.items():
        if key not in keys or f"_{key}" not in info:
            continue
        mask = np.asarray(info[f"_{key}"])[wanted].tolist()
        if isinstance(col, np.ndarray) and col.ndim == 1 and col.dtype != object:
            for i, m, v in zip(order, mask, col[wanted].tolist()):
                if m:
                    out[i][key] = v
            continue
        for i, m in zip(order, mask):
            if m:
                if isinstance(col, dict):
                    # a nested vector info (the worlds' records): env i's dict of it
                    out[i][key] = _per_env(col, n, np.array([i]))[i]
                    continue
                v = col[i]
                out[i][key] = v.copy() if isinstance(v, np.ndarray) else v.item() if hasattr(v, "item") else v
    return out


def make_vec_env(n_envs: int, seed: int | None = None, *, max_episode_steps: int = 1000,
                 forward_speed_target: float | None = None, num_threads: int | None = 1,
                 info_keys: Sequence[str] | None = None, render_mode: str | None = None,
                 **env_kwargs: Any):
    """A :class:`NativeVecEnv` of ``n_envs`` envs (``gym.make`` arguments in ``env_kwargs``),
    seeded: its first ``reset()`` seeds env i with ``seed + i``, as SB3's ``make_vec_env``
    and ``VecEnv.seed`` do. See :class:`NativeVecEnv` for the other arguments."""
    venv = NativeVecEnv(n_envs, max_episode_steps=max_episode_steps, forward_speed_target=forward_speed_target,
               num_threads=num_threads, info_keys=info_keys, render_mode=render_mode, **env_kwargs)
    if seed is not None:
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be None or a whole number >= 0, got {seed!r}")
        venv.seed(int(seed))
    return venv
