"""The env step, compiled: one call per step of the single env (:func:`env_step`) or of a
batch of envs (:func:`env_step_batch`, :func:`env_step_batch_parallel`), and the sensors and
observations after a reset (:func:`reset_batch`): the simulator step of
:mod:`biped_env.physics.compiled`, then divergence, sensors, health, reward and observation
by the rules of :mod:`biped_env.envs.rules`, as the single env computes them on its
reference backend.

Layouts (float64 unless said otherwise): ``envcfg`` (:data:`NENV`,) an env's settings at the
``ENV_*`` indices (:func:`make_envcfg`); ``res`` (:data:`NRES`,) a step's results at the
``RES_*`` indices; the work arrays (:func:`make_work`) extend the simulator step's. The batch
entry points take one row per env of ``P`` (N, 10), ``CFG`` (N, NCFG) and ``ENVCFG``
(N, NENV), and the grounds as a stack ``GROUNDS`` (G, 5, L) of tables of one length with
``GIDX`` (N,) int64, the table of each env (all 0 where the envs share one). Cached as the
simulator's entry points are (:mod:`biped_env.physics.compiled.kernel`), by a hash of this
module and everything it imports.
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, prange

from biped_env.envs import rules
from biped_env.physics import stepping
from biped_env.physics.compiled import jit
from biped_env.physics.compiled.advance import advance, end_branches, sense
from biped_env.physics.compiled.cache import cached, source_files, sources_hash
from biped_env.physics.compiled.evaluate import energy_terms, link_points
from biped_env.physics.compiled.jit import as_tuple10, njit, unmanaged
from biped_env.physics.compiled.layout import IW_SOLVES, NIWORK_STEP, NMODES, NWORK_STEP, offsets

jit.register(rules)

#: Env-level settings of :func:`env_step` (``envcfg``); ``ENV_MOTOR`` is the first of four
#: motor strengths, the factors on the moments [ML1, MR1, ML2, MR2] (1 unless randomized).
(ENV_MAX_TORQUE, ENV_FORWARD_W, ENV_CTRL_W, ENV_HEALTHY_REWARD, ENV_TERMINATE, ENV_Z_LOW,
 ENV_Z_HIGH, ENV_ANGLE_LOW, ENV_ANGLE_HIGH, ENV_EXCLUDE_X0, ENV_ST, ENV_ABOVE_GROUND,
 ENV_MOTOR) = range(13)
NENV = ENV_MOTOR + 4

#: Layout of :func:`env_step`'s result row (``res``, float64): reward and its terms, the
#: torso's mean x speed, flags (0 or 1), touch sensors and tip forces.
#: ``RES_BAD_ACTION``: the action was not finite, and nothing was done; ``RES_CLIPPED``: the
#: action was clipped to [-1, 1]; ``RES_ENERGY``: the mechanical energy after the step (J);
#: ``RES_WORK``: the work of the moments over the step (J); ``RES_SOLVES``: the substep
#: solves the step took.
(RES_REWARD, RES_FORWARD, RES_CTRL, RES_SURVIVE, RES_X_VELOCITY, RES_HEALTHY, RES_DIVERGED,
 RES_TERMINATED, RES_SL, RES_SR, RES_FLX, RES_FLY, RES_FRX, RES_FRY, RES_BAD_ACTION,
 RES_CLIPPED, RES_ENERGY, RES_WORK, RES_SOLVES) = range(19)
NRES = RES_SOLVES + 1


def make_envcfg(config, st: float, motor_strength=(1.0, 1.0, 1.0, 1.0)) -> np.ndarray:
    """The ``envcfg`` vector of an env's settings (:class:`biped_env.envs.env.EnvConfig`), its
    sample time ``st`` (s) and the motor strengths (4,)."""
    c = np.zeros(NENV)
    c[ENV_MAX_TORQUE] = config.max_torque
    c[ENV_FORWARD_W] = config.forward_reward_weight
    c[ENV_CTRL_W] = config.ctrl_cost_weight
    c[ENV_HEALTHY_REWARD] = config.healthy_reward
    c[ENV_TERMINATE] = float(config.terminate_when_unhealthy)
    c[ENV_Z_LOW], c[ENV_Z_HIGH] = config.healthy_z_range
    c[ENV_ANGLE_LOW], c[ENV_ANGLE_HIGH] = config.healthy_angle_range
    c[ENV_EXCLUDE_X0] = float(config.exclude_current_positions_from_observation)
    c[ENV_ST] = st
    c[ENV_ABOVE_GROUND] = float(config.height_above_ground)
    c[ENV_MOTOR:ENV_MOTOR + 4] = motor_strength
    return c



#: Work of one env step (:func:`_env_step`): the step's, then the state before the step
#: (18), the clipped action (4), the moments (4), the sensors (6) and their scratch (tip
#: velocities 8, forces 4, knee moments 2, tangents 4), the energy's two terms (2), 2 spare,
#: the link points (14) and the sensors' tip Jacobian (28); integers: branches and segment
#: hints.
(E_BEFORE, E_ACTION, E_MOMENTS, E_SENS, E_TV, E_FORCE, E_KNEE, E_SEGT, E_ENERGY, E_SPARE,
 E_POINTS, E_J, NWORK) = offsets(NWORK_STEP, 18, 4, 4, 6, 8, 4, 2, 4, 2, 2, 14, 28)
(IE_MODES, IE_HINTS, NIWORK) = offsets(NIWORK_STEP, NMODES, 2)


def make_work(rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Work arrays of :func:`env_step` (``(NWORK,)``, ``(NIWORK,)`` int64), or ``rows``
    of them (``(rows, NWORK)``, ``(rows, NIWORK)``) for the batch entry points, which use
    row k in numba's thread k (so ``rows`` = ``numba.config.NUMBA_NUM_THREADS``; the
    one-thread batch and :func:`reset_batch` use row 0). Nothing in them lives from one
    call to the next."""
    if rows is None:
        return np.zeros(NWORK), np.zeros(NIWORK, dtype=np.int64)
    return np.zeros((rows, NWORK)), np.zeros((rows, NIWORK), dtype=np.int64)



# -- one env step: simulator, divergence, sensors, health, reward, observation -----------
@njit(inline="always")
def _env_work(work, iwork):
    """The env step's views of its work arrays after the simulator step's part (layout
    :data:`NWORK`): ``(before, action, moments, sens, tv, force, knee, segt, points, J,
    modes, hints, energy)``; ``energy`` (2,) takes two of the sensors' spare places."""
    before = work[E_BEFORE:E_ACTION]
    action = work[E_ACTION:E_MOMENTS]
    moments = work[E_MOMENTS:E_SENS]
    sens = work[E_SENS:E_TV]
    tv, force = work[E_TV:E_FORCE], work[E_FORCE:E_KNEE]
    knee, segt = work[E_KNEE:E_SEGT], work[E_SEGT:E_ENERGY]
    points = work[E_POINTS:E_J].reshape((7, 2))
    J = work[E_J:NWORK].reshape((4, 7))
    energy = work[E_ENERGY:E_SPARE]
    modes = iwork[IE_MODES:IE_HINTS]
    hints = iwork[IE_HINTS:NIWORK]
    return before, action, moments, sens, tv, force, knee, segt, points, J, modes, hints, energy


@njit
def _env_step(x, action_in, p, cfg, ground, envcfg, obs, res, work_in, iwork_in):
    """One step of the env, as ``FiveLinkBipedEnv.step`` does it on the reference backend.

    ``x`` (18,) is advanced in place (left as it was if the step diverged); ``action_in``
    (4,) is the normalized action: if any value is not finite, ``res[RES_BAD_ACTION]`` is set
    and nothing else is done; else it is clipped to [-1, 1] (``res[RES_CLIPPED]`` says if
    it was). ``obs`` (16,) or (15,) and ``res`` (:data:`NRES`,) receive the observation and
    the results (see ``RES_*``); ``work_in``, ``iwork_in``: see :func:`make_work`. No
    allocations.
    """
    work, iwork = unmanaged(work_in), unmanaged(iwork_in)
    (before, action, moments, sens, tv, force, knee, segt, points, J, modes,
     hints, energy) = _env_work(work, iwork)
    for i in range(NRES):
        res[i] = 0.0
    clipped = False
    for i in range(4):
        a = action_in[i]
        if not math.isfinite(a):
            res[RES_BAD_ACTION] = 1.0
            return
        if a > 1.0:
            a = 1.0
            clipped = True
        elif a < -1.0:
            a = -1.0
            clipped = True
        action[i] = a
        moments[i] = envcfg[ENV_MAX_TORQUE] * a * envcfg[ENV_MOTOR + i]
    for i in range(18):
        before[i] = x[i]
    known = advance(x, moments, p, cfg, ground, work, iwork)
    q, qd = x[0:7], x[7:14]
    diverged = stepping.is_diverged(q, qd)
    res[RES_SOLVES] = float(iwork[IW_SOLVES])
    if diverged:
        for i in range(18):
            x[i] = before[i]
        x_velocity = 0.0
    else:
        x_velocity = (x[0] - before[0]) / envcfg[ENV_ST]
        res[RES_WORK] = stepping.moment_work(moments, before, x)
    energy_terms(q, qd, p, energy)
    res[RES_ENERGY] = energy[0] + energy[1]
    if known and not diverged:
        # the sensors as the step's last piece decided them at this state
        m_end, f_end = end_branches(work, iwork)
        sens[0] = float(m_end[2])
        sens[1] = float(m_end[5])
        for i in range(4):
            sens[2 + i] = f_end[i]
    else:
        sense(x, as_tuple10(p), cfg, ground, sens, J, tv, force, knee, segt, modes, hints)
    healthy = False
    if not diverged:
        link_points(q, p, points)
        healthy = rules.is_healthy(q, points, ground, envcfg[ENV_Z_LOW], envcfg[ENV_Z_HIGH],
                                     envcfg[ENV_ANGLE_LOW], envcfg[ENV_ANGLE_HIGH])
    reward, r_fwd, r_ctrl, r_surv = rules.reward_terms(
        x_velocity, action, healthy, envcfg[ENV_FORWARD_W], envcfg[ENV_CTRL_W],
        envcfg[ENV_HEALTHY_REWARD])
    terminated = diverged or ((not healthy) and envcfg[ENV_TERMINATE] != 0.0)
    rules.observation(q, qd, sens[0:2], envcfg[ENV_EXCLUDE_X0] != 0.0,
                      envcfg[ENV_ABOVE_GROUND] != 0.0, ground, obs)
    res[RES_REWARD] = reward
    res[RES_FORWARD] = r_fwd
    res[RES_CTRL] = r_ctrl
    res[RES_SURVIVE] = r_surv
    res[RES_X_VELOCITY] = x_velocity
    res[RES_HEALTHY] = 1.0 if healthy else 0.0
    res[RES_DIVERGED] = 1.0 if diverged else 0.0
    res[RES_TERMINATED] = 1.0 if terminated else 0.0
    res[RES_CLIPPED] = 1.0 if clipped else 0.0
    for i in range(6):
        res[RES_SL + i] = sens[i]


@njit
def _env_reset(x, p, cfg, ground, envcfg, obs, res, work_in, iwork_in):
    """The sensors (into ``res[RES_SL:RES_FRY + 1]``) and the observation at a reset state
    ``x``, as the env's reset computes them; no allocations."""
    work, iwork = unmanaged(work_in), unmanaged(iwork_in)
    _, _, _, sens, tv, force, knee, segt, _, J, modes, hints, _ = _env_work(work, iwork)
    sense(x, as_tuple10(p), cfg, ground, sens, J, tv, force, knee, segt, modes, hints)
    for i in range(6):
        res[RES_SL + i] = sens[i]
    rules.observation(x[0:7], x[7:14], sens[0:2], envcfg[ENV_EXCLUDE_X0] != 0.0,
                      envcfg[ENV_ABOVE_GROUND] != 0.0, ground, obs)


@njit(inline="always")
def _batch_row(i, k, X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
               iwork, T, elapsed):
    """Row ``i`` of the batch entry points, on the work row ``k`` (the thread's), with its
    own parameters ``P[i]``, ``CFG[i]``, ``ENVCFG[i]`` and ground ``GROUNDS[GIDX[i]]``. The
    rows are taken from unmanaged views: with reference counts, the threads of the parallel
    loop would update the same counters of the shared arrays atomically at every row."""
    envcfg = unmanaged(ENVCFG)[i]
    if active[i]:
        _env_step(unmanaged(X)[i], unmanaged(actions)[i], unmanaged(P)[i], unmanaged(CFG)[i],
                  unmanaged(GROUNDS)[GIDX[i]], envcfg, unmanaged(obs)[i],
                  unmanaged(res)[i], unmanaged(work)[k], unmanaged(iwork)[k])
        elapsed[i] += 1
        if res[i, RES_DIVERGED] == 0.0:
            T[i] += envcfg[ENV_ST]
    else:
        res[i, RES_REWARD] = 0.0
        res[i, RES_TERMINATED] = 0.0



# -- cached entry points --------------------------------------------------------------------
#: The files compiled into the entry points, and their hash.
SOURCES = source_files(__name__)
SOURCE_HASH = sources_hash(SOURCES)


def _entry_points(key: str):
    """The cached entry points, closures over ``key`` (the sources' hash) so that numba's
    cache index, which hashes a closure's cell contents, changes with every source.

    Cached by :func:`biped_env.physics.compiled.cache.cached` rather than ``cache=True``: an unwritable
    cache folder falls back to a writable one and a damaged entry is rebuilt, so the cache
    never stops the package from working."""
    @cached(njit)
    def env_step(x, action, p, cfg, ground, envcfg, obs, res, work, iwork):
        """One env step (:func:`_env_step`): ``x`` (18,) in place, ``obs`` and ``res`` out."""
        _key = key  # noqa: F841
        _env_step(x, action, p, cfg, ground, envcfg, obs, res, work, iwork)

    @cached(njit)
    def env_step_batch(X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
                       iwork, T, elapsed):
        """:func:`env_step` for each row i of ``X`` (N, 18) with ``active[i]``, in one thread
        (``work``, ``iwork``: row 0 used), with env i's parameters (``P[i]``, ``CFG[i]``,
        ``ENVCFG[i]``) and ground ``GROUNDS[GIDX[i]]``; then its time ``T[i]`` advances by
        st unless the step diverged, and its step count ``elapsed[i]`` by one. Rows not
        active get reward 0 and are not terminated."""
        _key = key  # noqa: F841
        for i in range(X.shape[0]):
            _batch_row(i, 0, X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work,
                       iwork, T, elapsed)

    @cached(njit, parallel=True)
    def env_step_batch_parallel(X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res,
                                work, iwork, T, elapsed):
        """:func:`env_step_batch` across numba's threads."""
        _key = key  # noqa: F841
        for i in prange(X.shape[0]):
            # one row of work per thread, which stays in its core's cache
            _batch_row(i, get_thread_id(), X, actions, active, P, CFG, GROUNDS, GIDX, ENVCFG,
                       obs, res, work, iwork, T, elapsed)

    @cached(njit)
    def reset_batch(X, mask, P, CFG, GROUNDS, GIDX, ENVCFG, obs, res, work, iwork):
        """Sensors (into ``res``) and observations (into ``obs``) of the rows of ``X`` with
        ``mask[i]``, after a reset (:func:`_env_reset`), each with its own parameters and
        ground as in :func:`env_step_batch`."""
        _key = key  # noqa: F841
        for i in range(X.shape[0]):
            if mask[i]:
                _env_reset(X[i], P[i], CFG[i], GROUNDS[GIDX[i]], ENVCFG[i], obs[i], res[i],
                           work[0], iwork[0])

    return env_step, env_step_batch, env_step_batch_parallel, reset_batch


env_step, env_step_batch, env_step_batch_parallel, reset_batch = _entry_points(SOURCE_HASH)
