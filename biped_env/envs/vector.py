"""A native vector env of the five-link biped: N envs stepped in one compiled, parallel call."""

from __future__ import annotations

from typing import Any
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from biped_env.envs import compiled as _kernel
from biped_env.physics.compiled import layout as _layout
from biped_env.envs import worldgen as _worldgen
from biped_env.envs import terrain as _terrain
from biped_env.envs import worlds
from biped_env.envs.env import FiveLinkBipedEnv, ParamsView, apply_world, draw_world

#: The per-episode world records a reset info and the reset options may hold.
WORLD_KEYS = ("terrain", "randomization", "pushes")

#: Below this many envs one thread steps them all (starting threads costs more).
PARALLEL_FROM = 8
#: Envs per chunk of the parallel loop's dynamic schedule.
PARALLEL_CHUNK = 4


def _per_env(method: str, name: str, values: Any, n: int) -> np.ndarray:
    """``values`` as n floats, one per env; ValueError naming ``method`` and ``name`` where
    they are not n real numbers."""
    try:
        v = np.asarray(values, dtype=np.float64)
        ok = np.asarray(values).dtype.kind in "iuf"
    except (TypeError, ValueError):
        ok = False
    if not ok or v.shape != (n,):
        raise ValueError(f"{method}: {name} must be {n} numbers, one per env, got {values!r}")
    return v


def _levels(method: str, what: str, values: Any, n: int) -> np.ndarray:
    """``values`` as n levels in [0, 1], one per env; ValueError naming ``method`` and the
    first bad env."""
    v = _per_env(method, "values", values, n)
    bad = np.flatnonzero(~(np.isfinite(v) & (v >= 0.0) & (v <= 1.0)))
    if bad.size:
        raise ValueError(f"{what} must lie in [0, 1]; env {int(bad[0])} got {v[bad[0]]}")
    return v


class FiveLinkBipedVectorEnv(ParamsView, VectorEnv):
    r"""
    ``num_envs`` copies of :class:`biped_env.envs.env.FiveLinkBipedEnv` stepped together by the
    compiled kernel (:mod:`biped_env.physics.compiled.kernel`), in one thread by default, in parallel across
    cores with ``num_threads`` above 1 (or None) and ``num_envs >= PARALLEL_FROM``. Made by
    ``gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

    Each env gives the same observations, rewards, terminations, truncations and infos as a
    ``gym.make("biped_env/FiveLinkBiped-v0", backend="compiled")`` env in a
    ``gymnasium.vector.SyncVectorEnv`` with the same seeds and actions: the same kernel does
    the physics and the same functions (:mod:`biped_env.envs.rules`) the health check, the
    reward and the observation; the reset noise comes from each env's own generator,
    seeded ``seed + i`` by ``reset(seed=seed)``.

    ## Arguments
    Every argument of :class:`biped_env.envs.env.FiveLinkBipedEnv` (checked by it), and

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
    pass ``groundp`` when making the env, or a ``terrain``.

    ## Varied worlds
    With ``terrain``, ``randomize`` or ``pushes`` (the single env's arguments) every env
    draws its own world at each of its resets from its own generator, as a single env
    would: its ground (one table per env, :func:`biped_env.envs.terrain.build_tables`), its
    parameters (one row per env of the kernel's parameter arrays), its latency, noise and
    pushes. The reset info holds each env's records under ``"terrain"``,
    ``"randomization"``, ``"pushes"`` in Gymnasium's vector layout (per-key arrays and
    ``_key`` masks; :func:`biped_env.envs.worlds.vector_records` turns them back into one dict
    per env), and ``reset(options={"terrain": [...], "randomization": [...], "pushes":
    [...], "reset_mask": ...})`` replays them: a list of one record (or None: drawn) per
    env. :meth:`set_difficulty` sets each env's terrain difficulty from its next episode,
    :meth:`set_push_level` each env's factor on the push spec's impulses.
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
        # per-env parameters (one row each) and grounds (a stack, GIDX the row of each env)
        self._P = np.tile(self._p, (n, 1))
        self._CFG = np.tile(self._cfg, (n, 1))
        self._ENVCFG = np.tile(self._envcfg, (n, 1))
        self._tspec = single.terrain_spec
        if self._tspec is not None:
            self._grounds = np.empty((n, 5, _terrain.point_count(self._tspec.length)))
            self._gidx = np.arange(n, dtype=np.int64)
            # level ground of the terrain's length until each env's first reset draws its own
            level = _terrain.parse_spec({"family": "flat", "length": self._tspec.length})
            _terrain.build_tables(self._grounds, self._gidx, [level] * n, [0] * n)
        else:
            self._grounds = self._ground[None, :, :]
            self._gidx = np.zeros(n, dtype=np.int64)
        self._tspecs = [self._tspec] * n
        # each env's records: a dict, or (columns, row) of worlds.world_columns until asked
        self._worlds: list[Any] = [{} for _ in range(n)]
        self._varied = (self._tspec is not None or single.randomize_spec is not None
                        or single.push_spec is not None)
        self._latency = np.zeros(n, dtype=np.int64)
        self._abuf: np.ndarray | None = None     # (n, MAX_LATENCY + 1, 4) ring of actions
        self._noise_seed = np.zeros(n, dtype=np.uint64)
        self._noise_std = np.zeros((n, self._obs_size))
        self._noise_on = np.zeros(n, dtype=np.bool_)
        # each env's PushSchedule, or (columns, row) until its first push has ended
        self._pushers: list[Any] = [None] * n
        self._push_on = np.zeros(n, dtype=np.bool_)
        self._push_begin = np.zeros(n, dtype=np.int64)
        self._push_end = np.zeros(n, dtype=np.int64)
        self._push_force = np.zeros(n)
        self._push_level = np.ones(n)   # each env's factor on the push spec's impulses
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
        """The env settings (:class:`biped_env.envs.env.EnvConfig`), those of every env here."""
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

    def set_difficulty(self, values: Any) -> None:
        """Each env's terrain difficulty (N values in [0, 1]), used from its next episode
        (explicit ranges of the terrain spec stay as they are)."""
        if self._tspec is None:
            raise ValueError("set_difficulty: this env has no terrain (make it with terrain=...)")
        v = _levels("set_difficulty", "terrain.difficulty", values, self.num_envs)
        made: dict[float, Any] = {}
        for i, d in enumerate(v.tolist()):
            if d not in made:
                made[d] = self._tspec.with_difficulty(d)
            self._tspecs[i] = made[d]

    def set_push_level(self, values: Any) -> None:
        """Each env's push level (N values in [0, 1]): the factor on the push spec's
        impulses from its next episode on (its push record holds the impulses it got, so a
        record replays as drawn). All start at 1, the spec itself."""
        if self._single.push_spec is None:
            raise ValueError("set_push_level: this env has no pushes (make it with pushes=...)")
        self._push_level[:] = _levels("set_push_level", "push level", values, self.num_envs)

    def push_now(self, impulses: Any) -> None:
        """Pushes on demand, for curricula that choose when to push (e.g. at a gait phase):
        env i is pushed along x with ``impulses[i]`` N s (signed; 0: not pushed) from its
        next step on, over the push spec's ``duration``, as a scheduled push of that impulse
        would be. While it acts it takes the place of the env's scheduled pushes; after it the
        schedule goes on where it stands (a scheduled push that began meanwhile acts for its
        remaining steps; one that ended meanwhile is skipped). ``info["push"]`` reports it as
        any push; the episode's push record does not hold it, so such an episode replays by
        stepping it again with the same calls, not from its record. An env that resets at
        its next step (autoreset) starts its new episode without it."""
        spec = self._single.push_spec
        if spec is None:
            raise ValueError("push_now: this env has no pushes (make it with pushes=...)")
        v = _per_env("push_now", "impulses (N s)", impulses, self.num_envs)
        bad = np.flatnonzero(~np.isfinite(v) | (np.abs(v) > worlds.MAX_IMPULSE))
        if bad.size:
            raise ValueError(f"push_now: an impulse must be finite and within "
                             f"+-{worlds.MAX_IMPULSE} N s; env {int(bad[0])} got {v[bad[0]]}")
        idx = np.flatnonzero(v != 0.0)
        off = idx[~self._push_on[idx]]
        if off.size:
            raise ValueError(f"push_now: env {int(off[0])}'s episode has no pushes (its reset "
                             "record gave none), so it cannot report one")
        steps = worlds.steps_of("pushes.duration", spec["duration"], self.params.st)
        k = self._elapsed[idx]
        self._push_begin[idx] = k
        self._push_end[idx] = k + steps
        self._push_force[idx] = v[idx] / (steps * self.params.st)

    @property
    def push_levels(self) -> np.ndarray | None:
        """Each env's push level (None without pushes)."""
        return None if self._single.push_spec is None else self._push_level.copy()

    @property
    def difficulties(self) -> np.ndarray | None:
        """Each env's terrain difficulty (None without a terrain)."""
        if self._tspec is None:
            return None
        return np.array([s.difficulty for s in self._tspecs])

    def _draw_worlds(self, idx: np.ndarray, options: dict[str, list]):
        """Draw the worlds of the envs ``idx`` (each from its own generator, in one call, as
        the single env; :func:`biped_env.envs.worlds.world_columns` for all of them at once), or
        take them from ``options`` (one list per key), and load them into the kernel's
        per-env arrays. Returns what :meth:`_merge` puts into the infos."""
        single = self._single
        rspec, pspec = single.randomize_spec, single.push_spec
        k = worlds.world_draws(self._tspec, rspec, pspec)
        m = idx.shape[0]
        U = np.empty((m, k))
        if k:
            for j, i in enumerate(idx.tolist()):
                self.env_np_random(i).random(out=U[j])
        tspecs = [self._tspecs[i] for i in idx.tolist()] if self._tspec is not None else [None]
        cols = worlds.world_columns(U, tspecs, rspec, pspec) if k else {}
        if "pushes" in cols:
            cols["pushes"]["impulse"] = cols["pushes"]["impulse"] * self._push_level[idx, None]
        for j, i in enumerate(idx.tolist()):
            self._worlds[i] = (cols, j)
        self._base_rows(idx)
        self._load_randomization(idx, cols.get("randomization"))
        if "terrain" in cols:
            _terrain.build_tables(self._grounds, idx, tspecs, cols["terrain"]["seed"].tolist())
        if "pushes" in cols:
            self._load_pushes(idx, cols["pushes"])
        # envs whose records come from the options: one by one
        special = [i for i in idx.tolist() if any(v[i] is not None for v in options.values())]
        items = []
        for i in special:
            world = self.world(i)
            for key, v in options.items():
                if v[i] is not None:
                    world[key] = draw_world(None, None, None, None, {key: v[i]},
                                            self._obs_size, self.params.st)[key]
            self._worlds[i] = world
            one = np.array([i], dtype=np.int64)
            self._base_rows(one)
            w = {key: {f: (np.asarray(v)[None] if isinstance(v, np.ndarray) else
                           (np.array([v]) if not isinstance(v, str) else [v]))
                       for f, v in rec.items()} for key, rec in world.items()}
            self._load_randomization(one, w.get("randomization"))
            if "terrain" in world:
                _, spec, seed = _terrain.check_record(world["terrain"])
                _terrain.build_tables(self._grounds, one, [spec], [seed])
            if "pushes" in world:
                self._load_pushes(one, w["pushes"])
            items.append((i, world))
        keep = np.array([i not in set(special) for i in idx.tolist()], dtype=np.bool_) \
            if special else np.ones(m, dtype=np.bool_)
        return cols, idx, keep, items

    def _base_rows(self, idx: np.ndarray) -> None:
        """The envs ``idx`` back to the parameters they were made with: no randomization,
        latency, noise or push (their grounds are the drawers' business)."""
        self._P[idx] = self._p
        self._CFG[idx] = self._cfg
        self._ENVCFG[idx] = self._envcfg
        self._latency[idx] = 0
        self._noise_on[idx] = False
        self._push_on[idx] = False

    def world(self, i: int) -> dict[str, Any]:
        """Env ``i``'s records of its episode (``{"terrain", "randomization", "pushes"}``, the
        keys that are on), as a single env's reset info holds them."""
        w = self._worlds[i]
        if isinstance(w, tuple):
            w = worlds.record_of(*w)
            self._worlds[i] = w
        return {key: dict(rec) for key, rec in w.items()}

    def _load_randomization(self, idx: np.ndarray, rc: dict | None) -> None:
        """The randomized parameters of the envs ``idx`` (columns of one row each) into
        their rows of P, CFG and ENVCFG, their latency and noise."""
        if not rc:
            return
        K = _kernel
        gp = self.params.groundp
        if "mass" in rc:
            self._P[idx, 6:9] = self.params.robot.m * rc["mass"]
        if "friction" in rc:
            f = rc["friction"]
            self._CFG[idx, _layout.CFG_MUS] = gp.mus * f
            self._CFG[idx, _layout.CFG_MUK] = gp.muk * f
        if "ground_stiffness" in rc:
            g = rc["ground_stiffness"]
            self._CFG[idx, _layout.CFG_KY] = gp.ky * g
            self._CFG[idx, _layout.CFG_BY] = gp.by * g
            self._CFG[idx, _layout.CFG_KX] = gp.kx * g
            self._CFG[idx, _layout.CFG_BX] = gp.bx * g
        if "motor_strength" in rc:
            self._ENVCFG[idx, K.ENV_MOTOR:K.ENV_MOTOR + 4] = rc["motor_strength"]
        if "latency" in rc:
            self._latency[idx] = rc["latency"]
            if self._abuf is None and np.any(rc["latency"]):
                self._abuf = np.zeros((self.num_envs, worlds.MAX_LATENCY + 1, 4))
        if "obs_noise" in rc:
            self._noise_on[idx] = True
            self._noise_seed[idx] = rc["noise_seed"]
            self._noise_std[idx] = rc["obs_noise"]

    def _load_pushes(self, idx: np.ndarray, pc: dict) -> None:
        """The first pushes of the envs ``idx`` (columns of one row each); each env's
        :class:`biped_env.envs.worlds.PushSchedule` is made when its first push has ended."""
        begin, end, force = worlds.first_pushes(pc, self.params.st)
        self._push_begin[idx], self._push_end[idx], self._push_force[idx] = begin, end, force
        for j, i in enumerate(idx.tolist()):
            self._pushers[i] = (pc, j)
        self._push_on[idx] = True

    def _check_world_options(self, options: dict[str, Any]) -> dict[str, list]:
        """The world records of the reset options, one list (N entries) per key."""
        n = self.num_envs
        out = {}
        for key in WORLD_KEYS:
            if key not in options:
                continue
            v = options[key]
            if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__len__") or len(v) != n:
                raise ValueError(f"reset option {key!r}: give a list of one record (or None) per "
                                 f"env ({n})")
            v = list(v)
            for i, r in enumerate(v):
                if r is None:
                    continue
                if key == "terrain":
                    if self._tspec is None:
                        raise ValueError("reset option 'terrain': this vector env has no terrain "
                                         "tables (make it with terrain=...)")
                    length = _terrain.check_record(r)[0]["length"]
                    if _terrain.point_count(length) != self._grounds.shape[2]:
                        raise ValueError(f"terrain record.length of env {i} ({length} m) must be "
                                         f"that of the env's terrain ({self._tspec.length} m)")
                elif key == "randomization":
                    worlds.check_randomization(r, self._obs_size)
                else:
                    worlds.check_pushes(r, self.params.st)
            out[key] = v
        return out

    def _params_of(self, i: int):
        """Env ``i``'s parameters this episode (its ground and randomized values)."""
        world = self.world(i)
        return apply_world(self.params, world)[0] if world else self.params

    def _reset_many(self, mask: np.ndarray, seeds: Sequence[int | None] | None,
                    initstate: Any | None, world_options: dict[str, list] | None = None
                    ) -> dict[str, Any]:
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
        # the reset noise first, then the worlds, as the single env draws them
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
        new_worlds = None
        if self._varied or world_options:
            new_worlds = self._draw_worlds(idx, world_options or {})
        else:
            # no world this episode: a record given in an earlier reset's options ends
            self._base_rows(idx)
            for i in idx.tolist():
                self._worlds[i] = {}
        X[idx, 14:18] = init.gcstate
        self._t[idx] = 0.0
        self._y_start[idx] = float(init.coordinates[1])
        self._elapsed[idx] = 0
        self._autoreset[idx] = False
        self._ended[idx] = False
        res = self._res
        _kernel.reset_batch(X, mask, self._P, self._CFG, self._grounds, self._gidx, self._ENVCFG,
                            self._obs, res, self._work, self._iwork)
        if self._noise_on[idx].any():
            self._add_noise(idx)
        for i in idx.tolist():
            if self._renderers[i] is not None:
                self._renderers[i].reset(self._params_of(i))
        B = np.empty((self.num_envs, 7))
        B[:, 0] = X[:, 0]
        B[:, 1:3] = res[:, _kernel.RES_SL:_kernel.RES_SR + 1]
        B[:, 3:7] = X[:, 14:18]
        out = _masked_block(B, _RESET_INFO, {}, mask)
        if new_worlds is not None:
            out[_WORLDS] = new_worlds
        return out

    def _add_noise(self, idx: np.ndarray) -> None:
        """The observation noise of the envs ``idx`` that have it, for their observation
        number ``elapsed`` of the episode (as the single env)."""
        rows = idx[self._noise_on[idx]].astype(np.int64)
        if rows.size:
            _worldgen.add_noise(self._obs, rows, self._noise_seed, self._elapsed, self._noise_std)

    def _merge(self, infos: dict[str, Any], more: dict[str, Any]) -> None:
        """:func:`_merge_info`, and the world records of ``more`` added as Gymnasium's
        vector envs add a dict info of one env."""
        new = more.pop(_WORLDS, None)
        _merge_info(infos, more)
        if new is not None:
            cols, idx, keep, items = new
            if cols and keep.any():
                worlds.add_columns(infos, cols if keep.all() else _rows(cols, keep),
                                   idx[keep], self.num_envs)
            _add_records(infos, [(i, w) for i, w in items if w], self.num_envs)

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
        unknown = set(options) - {"initstate", "groundp", *WORLD_KEYS}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; use initstate, "
                             f"reset_mask, terrain, randomization, pushes")
        if "groundp" in options:
            raise ValueError("reset option 'groundp' is not available in the vector env (one ground "
                             "for all envs): pass groundp when making it")
        initstate = None
        if "initstate" in options:
            from biped_env.physics.params import make_params, to_dict
            initstate = make_params(initstate=options["initstate"], base=to_dict(self.params)).initstate
        world_options = self._check_world_options(options)
        for key, records in world_options.items():
            outside = [i for i, r in enumerate(records) if r is not None and not mask[i]]
            if outside:
                raise ValueError(f"reset option {key!r}: env {outside[0]} has a record but is not "
                                 f"in reset_mask (give None for the envs that do not reset)")
        more = self._reset_many(mask, seeds, initstate, world_options)
        infos: dict[str, Any] = {}
        self._merge(infos, more)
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
        if self._abuf is not None and self._latency.any():
            actions = self._delayed(actions, active)
        if self._push_on.any():
            self._set_pushes(active)
        self._applied = actions   # what reaches the motors (the kernel clips it)
        args = (self._X, actions, active, self._P, self._CFG, self._grounds, self._gidx,
                self._ENVCFG, obs, res, self._work, self._iwork, self._t, self._elapsed)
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

        if self._noise_on.any():
            self._add_noise(np.flatnonzero(active))
        step_info = self._step_info()
        pushed = self._push_on & active     # the envs whose episodes have pushes: info["push"]
        ended = terminated | truncated
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"] = _masked_block(*step_info, ended)
            _add_push(infos["final_info"], step_info[0], ended & pushed)
            infos["_final_info"] = ended.copy()
            reset_infos = self._reset_many(ended, None, None)
            stepped = active & ~ended
        else:
            stepped = active
        infos.update(_masked_block(*step_info, stepped))
        _add_push(infos, step_info[0], stepped & pushed)
        self._merge(infos, reset_infos)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        elif self.autoreset_mode == AutoresetMode.DISABLED:
            self._ended = ended
        return obs.copy(), rewards, terminated, truncated, infos

    def _delayed(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """The actions that reach the motors: each env's of ``latency`` steps before
        (zero before its first), as the single env's queue
        (:func:`biped_env.envs.worldgen.delay_actions`)."""
        out = np.empty_like(actions)
        _worldgen.delay_actions(self._abuf, actions, active, self._elapsed, self._latency, out)
        return out

    def _set_pushes(self, active: np.ndarray) -> None:
        """The push force of each env during this step (its step ``elapsed`` of the
        episode), into its ``CFG`` row."""
        k = self._elapsed
        on = active & self._push_on
        for i in np.flatnonzero(on & (k >= self._push_end)).tolist():
            sched = self._pushers[i]
            if isinstance(sched, tuple):
                pc, j = sched
                sched = worlds.PushSchedule(
                    {"interval": pc["interval"][j], "impulse": pc["impulse"][j],
                     "duration": float(pc["duration"][j]), "direction": pc["direction"][j],
                     "seed": int(pc["seed"][j])}, self.params.st)
                self._pushers[i] = sched
            sched.at(int(k[i]))
            self._push_begin[i], self._push_end[i] = sched.begin, sched.end
            self._push_force[i] = sched.force
        force = np.where(on & (k >= self._push_begin), self._push_force, 0.0)
        self._CFG[:, _layout.CFG_PUSH_X] = force

    def _step_info(self) -> tuple[np.ndarray, tuple, dict[str, np.ndarray]]:
        """The single env's step info as a float block, its layout (:data:`_STEP_INFO`) and
        its bool flags, values of inactive envs unused (see :func:`_masked_block`)."""
        X, res, K = self._X, self._res, _kernel
        B = np.empty((self.num_envs, _INFO_COLUMNS))
        B[:, 18] = self._CFG[:, _layout.CFG_PUSH_X]
        B[:, 19] = self._CFG[:, _layout.CFG_PUSH_Y]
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
        from biped_env.envs import rendering  # optional extra: imported only when rendering
        frames = []
        for i in range(self.num_envs):
            if self._renderers[i] is None:
                self._renderers[i] = rendering.Renderer(
                    self._params_of(i), self._single.width, self._single.height, self.render_mode,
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
_INFO_COLUMNS = 20   # and the push force [Fx, Fy] in columns 18, 19
#: The key under which :meth:`FiveLinkBipedVectorEnv._reset_many` hands on the new worlds.
_WORLDS = "__worlds__"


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


def _add_records(infos: dict[str, Any], items: list, n: int) -> None:
    """Add the dicts ``items`` = [(env, dict), ...] (at most one per env, keys not yet in
    ``infos``) to ``infos`` as Gymnasium's ``VectorEnv._add_info`` adds one env's dict info
    (the same arrays, dtypes and ``_key`` masks, nested dicts recursively), all at once."""
    if not items:
        return
    keys: dict[str, list] = {}
    for i, d in items:
        for key, value in d.items():
            keys.setdefault(key, []).append((i, value))
    for key, values in keys.items():
        mask = infos.get(f"_{key}")
        if mask is None:
            mask = np.zeros(n, dtype=np.bool_)
        first = values[0][1]
        if isinstance(first, dict):
            sub = infos.get(key, {})
            _add_records(sub, values, n)
            array = sub
        else:
            array = infos.get(key)
            if array is None:
                if type(first) in (int, float, bool) or issubclass(type(first), np.number):
                    array = np.zeros(n, dtype=type(first))
                elif isinstance(first, np.ndarray):
                    array = np.zeros((n, *first.shape), dtype=first.dtype)
                else:
                    array = np.full(n, fill_value=None, dtype=object)
            for i, value in values:
                array[i] = value
        for i, _ in values:
            mask[i] = True
        infos[key], infos[f"_{key}"] = array, mask


def _rows(cols: dict, keep: np.ndarray) -> dict:
    """The rows ``keep`` (bool) of world columns."""
    return {key: {f: ([v for v, k in zip(c, keep) if k] if isinstance(c, list) else c[keep])
                  for f, c in fields.items()} for key, fields in cols.items()}


def _add_push(infos: dict[str, Any], B: np.ndarray, mask: np.ndarray) -> None:
    """``info["push"]``, the push force [Fx, Fy] (N) of the step (columns 18, 19 of the step
    block ``B``), for the envs of ``mask``: those whose episodes have pushes."""
    if mask.any():
        infos["push"] = np.where(mask[:, None], B[:, 18:20], 0.0)
        infos["_push"] = mask.copy()
