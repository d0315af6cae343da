"""A native vector env of the five-link biped: N envs stepped in one compiled, parallel call."""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _kernel
from .env import FiveLinkBipedEnv, ParamsView

#: Below this many envs one thread steps them all (starting threads costs more).
PARALLEL_FROM = 8
#: Envs per chunk of the parallel loop's dynamic schedule.
PARALLEL_CHUNK = 4


class FiveLinkBipedVectorEnv(ParamsView, VectorEnv):
    r"""
    ``num_envs`` copies of :class:`biped_env.env.FiveLinkBipedEnv` stepped together by the
    compiled kernel (:mod:`biped_env._kernel`), in one thread by default, in parallel across
    cores with ``num_threads`` above 1 (or None) and ``num_envs >= PARALLEL_FROM``. Made by
    ``gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

    Each env gives the same observations, rewards, terminations, truncations and infos as a
    ``gym.make("biped_env/FiveLinkBiped-v0", backend="compiled")`` env in a
    ``gymnasium.vector.SyncVectorEnv`` with the same seeds and actions: the same kernel does
    the physics and the same functions (:mod:`biped_env._shared`) the health check, the
    reward and the observation; the reset noise comes from each env's own generator,
    seeded ``seed + i`` by ``reset(seed=seed)``.

    ## Arguments
    Every argument of :class:`biped_env.env.FiveLinkBipedEnv` (checked by it), and

    | argument | default | meaning |
    |---|---|---|
    | ``num_envs`` | 1 | number of envs |
    | ``max_episode_steps`` | None | truncate each episode after this many steps (``make_vec`` passes the registration's 1000) |
    | ``autoreset_mode`` | ``AutoresetMode.NEXT_STEP`` | Gymnasium 1.x autoreset: ``NEXT_STEP``, ``SAME_STEP`` or ``DISABLED`` (or their names) |
    | ``num_threads`` | 1 | threads of the kernel: 1 steps the envs in one thread; more (or None: numba's default, all cores) in parallel. 1 by default because it was measured never slower than ``SyncVectorEnv`` (2 cores, idle and busy, N = 16 and 256; ``python -m training.threads``), where numba's OpenMP threads spin while other threads or processes want the cores and then fall below it |

    ``backend`` must be ``"compiled"`` (the default here); ``render_mode`` may be None or
    ``"rgb_array"`` (:meth:`render` returns one frame per env).

    ## Autoreset
    As Gymnasium's ``SyncVectorEnv``: with ``NEXT_STEP`` an env that ended is reset by the
    next ``step`` (its action ignored, reward 0); with ``SAME_STEP`` at once, the last
    observation and info in ``info["final_obs"]``, ``info["final_info"]``; with ``DISABLED``
    the caller resets it (``reset(options={"reset_mask": ...})``) before the next step.

    ## Reset options
    ``reset(options={"initstate": {...}})`` starts the envs that reset (all, or those of
    ``options["reset_mask"]``) from a given state without noise, for that episode, as the
    single env does; a different ground per episode (``"groundp"``) is not available here:
    pass ``groundp`` when making the env.
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 num_threads: int | None = 1, **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive whole number, got {num_envs!r}")
        if max_episode_steps is not None and (isinstance(max_episode_steps, bool)
                                              or int(max_episode_steps) != max_episode_steps
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be None or a positive whole number, "
                             f"got {max_episode_steps!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        import numba
        if num_threads is not None and (isinstance(num_threads, bool) or int(num_threads) != num_threads
                                        or not 1 <= num_threads <= numba.config.NUMBA_NUM_THREADS):
            raise ValueError(f"num_threads must be None or a whole number in [1, "
                             f"{numba.config.NUMBA_NUM_THREADS}], got {num_threads!r}")
        backend = kwargs.pop("backend", "compiled")
        if backend != "compiled":
            raise ValueError(f"the vector env runs the compiled kernel only, got backend={backend!r}; "
                             "use vectorization_mode='sync' for the reference backend")
        render_mode = kwargs.get("render_mode")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array' for the vector env, got {render_mode!r}")
        # The single env checks every argument and holds the parameters, spaces and weights.
        self._single = FiveLinkBipedEnv(backend="compiled", **kwargs)
        single = self._single
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.autoreset_mode = mode
        self.render_mode = render_mode
        # only the render mode this env draws ("human" is the single env's alone)
        self.metadata = {**single.metadata, "render_modes": ["rgb_array"], "autoreset_mode": mode}
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.params = single.params
        self.max_torque = single.max_torque
        self._p, self._cfg, self._ground = single._sim.kernel_args
        self._envcfg = _kernel.make_envcfg(single.config, self.params.st)
        self._obs_size = self.single_observation_space.shape[0]

        n = self.num_envs
        init = self.params.initstate
        self._X = np.tile(np.concatenate([init.coordinates, init.speeds, init.gcstate]), (n, 1))
        self._t = np.zeros(n)
        self._y_start = np.full(n, float(init.coordinates[1]))  # per episode (z_distance)
        self._obs = np.zeros((n, self._obs_size))
        self._res = np.zeros((n, _kernel.NRES))
        # one row of work per numba thread (see _kernel.make_work)
        self._work, self._iwork = _kernel.make_work(numba.config.NUMBA_NUM_THREADS)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._ended = np.zeros(n, dtype=np.bool_)   # DISABLED mode: ended, not yet reset
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._renderers: list[Any] = [None] * n
        self.num_threads = None if num_threads is None else int(num_threads)
        self._parallel = self.num_envs >= PARALLEL_FROM and self.num_threads != 1

    # -- configuration ------------------------------------------------------------------
    @property
    def config(self):
        """The env settings (:class:`biped_env.env.EnvConfig`), those of every env here."""
        return self._single.config

    def env_np_random(self, i: int) -> np.random.Generator:
        """The reset-noise generator of env ``i`` (made from OS entropy if never seeded)."""
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    # -- state --------------------------------------------------------------------------
    def get_state(self, i: int) -> dict[str, Any]:
        """Env ``i``'s state as ``FiveLinkBipedEnv.get_state`` gives it."""
        x = self._X[i]
        return {"coordinates": x[0:7].copy(), "speeds": x[7:14].copy(),
                "gcstate": x[14:18].copy(), "t": float(self._t[i])}

    def _reset_many(self, mask: np.ndarray, seeds: Sequence[int | None] | None,
                    initstate: Any | None) -> dict[str, Any]:
        """Reset the envs of ``mask`` (bool (N,)) as ``FiveLinkBipedEnv.reset`` does: each
        draws its noise from its own generator (``seeds[i]`` reseeds it), then one compiled
        call computes their sensors and observations. Returns their reset infos in the
        vector layout (each key's values and its ``_key`` mask)."""
        idx = np.flatnonzero(mask)
        X = self._X
        if seeds is not None:
            for i in idx.tolist():
                if seeds[i] is not None:
                    self._rngs[i], _ = seeding.np_random(seeds[i])
        if initstate is not None:
            init = initstate
            X[idx, 0:7], X[idx, 7:14] = init.coordinates, init.speeds
        else:
            init = self.params.initstate
            s = self.config.reset_noise_scale
            start = np.concatenate([init.coordinates, init.speeds])
            # the single env draws uniform(-s, s, 7) coordinates, then 7 speeds: the same 14
            # numbers, which numpy makes as -s + (s - -s) * random(), as here
            u = np.empty((idx.shape[0], 14))
            for j, i in enumerate(idx.tolist()):
                self.env_np_random(i).random(out=u[j])
            X[idx, 0:14] = start + (-s + (s - -s) * u)
        X[idx, 14:18] = init.gcstate
        self._t[idx] = 0.0
        self._y_start[idx] = float(init.coordinates[1])
        self._elapsed[idx] = 0
        self._autoreset[idx] = False
        self._ended[idx] = False
        res = self._res
        _kernel.reset_batch(X, mask, self._p, self._cfg, self._ground, self._envcfg, self._obs,
                            res, self._work, self._iwork)
        for i in idx.tolist():
            if self._renderers[i] is not None:
                self._renderers[i].reset(self.params)
        B = np.empty((self.num_envs, 7))
        B[:, 0] = X[:, 0]
        B[:, 1:3] = res[:, _kernel.RES_SL:_kernel.RES_SR + 1]
        B[:, 3:7] = X[:, 14:18]
        return _masked_block(B, _RESET_INFO, {}, mask)

    # -- gym API ------------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None):
        """Reset all envs, or those of ``options["reset_mask"]`` (a bool array (N,)).

        ``seed``: None (keep each env's generator), a whole number >= 0 (env i gets
        ``seed + i``) or a sequence of one seed (a whole number >= 0, or None) per env;
        anything else (a negative or fractional seed, a bool, a wrong count) raises
        ``ValueError``."""
        n = self.num_envs

        def whole(s: Any) -> bool:
            return (isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_))
                    and s >= 0)

        if seed is None:
            seeds: list[int | None] = [None] * n
        elif whole(seed):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            if isinstance(seed, (str, bytes)) or not hasattr(seed, "__len__"):
                raise ValueError(f"seed must be None, a whole number >= 0 or one per env, "
                                 f"got {seed!r}")
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: give one per env ({n}), got {len(seeds)}")
            bad = [s for s in seeds if s is not None and not whole(s)]
            if bad:
                raise ValueError(f"seed: each env's seed must be None or a whole number >= 0, "
                                 f"got {bad[0]!r}")
            seeds = [None if s is None else int(s) for s in seeds]
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        else:
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one env")
        unknown = set(options) - {"initstate", "groundp"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; use initstate, reset_mask")
        if "groundp" in options:
            raise ValueError("reset option 'groundp' is not available in the vector env (one ground "
                             "for all envs): pass groundp when making it")
        initstate = None
        if "initstate" in options:
            from .params import make_params, to_dict
            initstate = make_params(initstate=options["initstate"], base=to_dict(self.params)).initstate
        infos = self._reset_many(mask, seeds, initstate)
        return self._obs.copy(), infos

    def _check_actions(self, actions: Any) -> np.ndarray:
        """The actions as float64 (N, 4); the kernel clips them (and says where it did)."""
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"actions must be a ({self.num_envs}, 4) array of numbers") from None
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
            raise ValueError(f"actions must be finite; env(s) {bad.tolist()} are not")
        return a

    def step(self, actions: Any):
        actions = self._check_actions(actions)
        n = self.num_envs
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(f"env(s) {np.flatnonzero(self._ended).tolist()} ended: reset them with "
                             "reset(options={'reset_mask': ...}) before stepping (autoreset DISABLED)")
        resetting = self._autoreset.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP \
            else np.zeros(n, dtype=np.bool_)
        active = ~resetting
        reset_infos = self._reset_many(resetting, None, None) if resetting.any() else {}
        obs = self._obs
        res = self._res
        args = (self._X, actions, active, self._p, self._cfg, self._ground, self._envcfg, obs, res,
                self._work, self._iwork, self._t, self._elapsed)
        if not self._parallel:
            _kernel.env_step_batch(*args)
        else:
            import numba
            before = numba.get_num_threads() if self.num_threads is not None else None
            if before is not None:
                numba.set_num_threads(self.num_threads)
            try:
                # envs that fall or slide cost several times a walking one: hand them out
                # in small chunks rather than one equal share per thread
                with numba.parallel_chunksize(PARALLEL_CHUNK):
                    _kernel.env_step_batch_parallel(*args)
            finally:
                if before is not None:
                    numba.set_num_threads(before)

        # the kernel advanced the step counts and times (a diverged step keeps its time) and
        # gave the envs that were reset reward 0, not terminated
        rewards = res[:, _kernel.RES_REWARD].copy()
        terminated = res[:, _kernel.RES_TERMINATED] != 0.0
        truncated = np.zeros(n, dtype=np.bool_)
        if self.max_episode_steps is not None:
            truncated = active & (self._elapsed >= self.max_episode_steps)

        step_info = self._step_info()
        ended = terminated | truncated
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"] = _masked_block(*step_info, ended)
            infos["_final_info"] = ended.copy()
            reset_infos = self._reset_many(ended, None, None)
            stepped = active & ~ended
        else:
            stepped = active
        infos.update(_masked_block(*step_info, stepped))
        _merge_info(infos, reset_infos)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif self.autoreset_mode == AutoresetMode.DISABLED:
            self._ended = ended
        return obs.copy(), rewards, terminated, truncated, infos

    def _step_info(self) -> tuple[np.ndarray, tuple, dict[str, np.ndarray]]:
        """The single env's step info as a float block, its layout (:data:`_STEP_INFO`) and
        its bool flags, values of inactive envs unused (see :func:`_masked_block`)."""
        X, res, K = self._X, self._res, _kernel
        B = np.empty((self.num_envs, _INFO_COLUMNS))
        B[:, 0] = X[:, 0]
        B[:, 1] = X[:, 1] - self._y_start
        B[:, 2] = res[:, K.RES_X_VELOCITY]
        B[:, 3:6] = res[:, K.RES_FORWARD:K.RES_SURVIVE + 1]
        B[:, 6:10] = res[:, K.RES_FLX:K.RES_FRY + 1]
        B[:, 10:12] = res[:, K.RES_SL:K.RES_SR + 1]
        B[:, 12:16] = X[:, 14:18]
        B[:, 16] = res[:, K.RES_ENERGY]
        B[:, 17] = res[:, K.RES_WORK]
        flags = {"action_clipped": res[:, K.RES_CLIPPED] != 0.0,
                 "diverged": res[:, K.RES_DIVERGED] != 0.0,
                 "substeps": res[:, K.RES_SOLVES].astype(np.int64)}
        return B, _STEP_INFO, flags

    def render(self):
        """One rgb frame (uint8 H x W x 3) per env, in ``"rgb_array"`` mode; else None."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from . import rendering  # optional extra: imported only when rendering
        frames = []
        for i in range(self.num_envs):
            if self._renderers[i] is None:
                self._renderers[i] = rendering.Renderer(
                    self.params, self._single.width, self._single.height, self.render_mode,
                    fps=self.metadata["render_fps"])
            frames.append(self._renderers[i].render(
                self._X[i, 0:7], self._res[i, _kernel.RES_SL:_kernel.RES_SR + 1].copy(), t=self._t[i]))
        return tuple(frames)

    def __getstate__(self) -> dict[str, Any]:
        # renderers are not copied: a copy or an unpickled env makes its own when it renders
        state = dict(self.__dict__)
        state["_renderers"] = [None] * self.num_envs
        return state

    def close_extras(self, **kwargs: Any) -> None:
        # also called from __del__ after a construction that failed part way: only what exists
        for r in getattr(self, "_renderers", None) or ():
            if r is not None:
                r.close()
        if hasattr(self, "_renderers"):
            self._renderers = [None] * self.num_envs
        if getattr(self, "_single", None) is not None:
            self._single.close()


#: The float keys of the step info and of the reset info: name, first column and end
#: column (None: one column) in the blocks of :meth:`FiveLinkBipedVectorEnv._step_info` and
#: :meth:`FiveLinkBipedVectorEnv._reset_many`.
_STEP_INFO = (("x_position", 0, None), ("z_distance_from_origin", 1, None),
              ("x_velocity", 2, None), ("reward_forward", 3, None), ("reward_ctrl", 4, None),
              ("reward_survive", 5, None), ("tip_forces", 6, 10), ("s_L", 10, None),
              ("s_R", 11, None), ("gcstate", 12, 16), ("energy", 16, None),
              ("work_moments", 17, None))
_RESET_INFO = (("x_position", 0, None), ("s_L", 1, None), ("s_R", 2, None), ("gcstate", 3, 7))
_INFO_COLUMNS = 18


def _masked_block(B: np.ndarray, layout: tuple, flags: dict[str, np.ndarray],
                  mask: np.ndarray) -> dict[str, np.ndarray]:
    """Gymnasium's vector info layout of an info given as a float block ``B`` (columns as
    ``layout``) and ``flags`` (bool or int arrays): each key's values (zero or False where
    ``mask`` is False) and its
    ``_key`` mask. The block is copied (and zeroed) once where the mask is not full, and
    each float key is a view of its columns; ``B`` and ``flags`` are not changed."""
    out: dict[str, np.ndarray] = {}
    if not mask.any():
        return out
    if not mask.all():
        B = B.copy()
        B[~mask] = 0
        flags = {key: np.where(mask, value, 0).astype(value.dtype) for key, value in flags.items()}
    for key, a, b in layout:
        out[key], out[f"_{key}"] = (B[:, a] if b is None else B[:, a:b]), mask.copy()
    for key, value in flags.items():
        out[key], out[f"_{key}"] = value, mask.copy()
    return out


def _merge_info(infos: dict[str, Any], more: dict[str, Any]) -> None:
    """Merge the vector-layout ``more`` into ``infos``: where its ``_key`` mask is set, its
    values replace those of ``infos``."""
    for key, value in more.items():
        if key.startswith("_"):
            continue
        mask = more[f"_{key}"]
        if key not in infos:
            infos[key], infos[f"_{key}"] = value, mask
        else:
            infos[key][mask] = value[mask]
            infos[f"_{key}"] = infos[f"_{key}"] | mask
