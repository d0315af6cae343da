"""The report's PD walking controller (3.2, B.2, C.2) as a reference policy.

Two parts, as in the report's *PD control* block:

1. **Create references** (the walking cycle), written for "the left leg swings"; at every
   other step the state is switched (the permutation of
   :func:`baselines._switch.switch_legs_state`) before the cycle reads it, and the references
   it keeps are switched with it, so that in the real frame they run on without a jump.

   - *Phase and leg switch*: a new step starts when the swinging leg, having left the ground
     in this step, has touched down for two samples (and lies ahead of the stance leg). Then
     the legs are switched, the stored references with them, and the step-length error
     (tip distance minus ``step_length``) is measured.
   - *Double support* (both tips down, the swing leg not lifted yet): the references hold
     until the torso has moved forward past the front tip, ``x_front - x0 < dsp_lean``;
     then each sample ``dbeta += dsp_ddbeta`` and the rear knee ``gammaL += dsp_dgamma_rear``
     (it bends to lift the rear leg), up to ``gamma_swing_max``.
   - *Single support* (only the stance tip down): each sample ``dbeta += ssp_ddbeta`` down to
     its lower limit ``dbeta_min + clip(step_length_gain * error, +-dbeta_min_correction)``
     (the step-length feedback); the stance knee straightens, ``gammaR += ssp_dgamma_stance``
     down to ``gamma_stance_min``; the swing knee bends, ``gammaL += ssp_dgamma_swing_bend`` up
     to ``gamma_swing_max``, until the measured dbeta falls below ``swing_straighten_dbeta``;
     from then on (latched until the next step) it straightens,
     ``gammaL += ssp_dgamma_swing_straighten`` down to ``gamma_swing_min``.
   - Otherwise (flight, or only the swing tip down) the references hold. The torso reference
     is ``ref[0]`` throughout.

2. **Controller**: four discrete SISO PD loops on ``[dbeta, gammaL, gammaR, alpha]``,

       u = P e + D (e - e_prev) / st,    e = reference - measured,

   with P and D taken from the phase's column (both down, only L, only R, neither), the D
   term zeroed for one sample when a loop's D changes; then the conversion to moments:
   ``MR1 += u_dbeta``, ``ML1 -= u_dbeta``, ``ML2 = u_gammaL``, ``MR2 = u_gammaR``, and the torso
   output added to the stance leg's hip moment (split equally when both or neither tip
   touches). The moments are clipped to ``+-max_torque``.

The constants live in ``pdparams.toml`` beside this file (see :func:`load_pdparams`): P, D,
st and the initial references are pdparams.m's; the [cycle] constants and the torso
reference ref[0], which the report does not give, are found by ``python -m
baselines.tune_pd`` (the search and its record are documented there).

Choices the report leaves open, made here:

- a touchdown switches the legs only if the swinging tip lies ahead of the stance tip (a
  scuff behind it is not a step); the double-support changes run only before the rear leg
  has lifted, and the sample of an unconfirmed touchdown holds the references;
- the step-length error is 0 before the first step;
- the D term is the backward difference of the error over one sample (a discrete PD);
- the dbeta output goes whole to both hips (+ right, - left), so that it is the generalized
  force on dbeta and no net moment on the torso; the torso output is split equally in flight
  as in double support;
- the moments are clipped to the env's ``max_torque``.

Interfaces:

- SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)``:
  normalized actions ``M / max_torque``; ``state`` is the controller's memory, one row of
  :data:`MEMORY_SIZE` floats per env, reset where ``episode_start`` is true, so it works
  with ``stable_baselines3.common.evaluation.evaluate_policy`` and vector envs.
- The direct API in N m: :meth:`PDController.moments` (stateful) and
  :meth:`PDController.step` (functional, memory in and out).

Observations are the env's 16 values ``[q, qd, s_L, s_R]``; 15 values (x0 left out) work as
well, since the controller uses x0 only relative to the tips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np

from biped_env.envs.env import DEFAULT_MAX_TORQUE
from biped_env.physics.params import load_toml
from biped_env.util.checks import finite_array, finite_number

from ._switch import STATE_SWITCH, new_step

DEFAULTS_FILE = Path(__file__).with_name("pdparams.toml")

#: Columns of P and D: the phase from the touch sensors.
PHASE_BOTH, PHASE_LEFT, PHASE_RIGHT, PHASE_NEITHER = 0, 1, 2, 3
#: Rows of P and D: the controlled variables.
LOOPS = ("dbeta", "gammaL", "gammaR", "alpha")


@dataclass(frozen=True)
class Cycle:
    """The walking cycle's designed constants (rad, rad per sample, m); see the module doc."""
    dsp_lean: float
    dsp_ddbeta: float
    dsp_dgamma_rear: float
    ssp_ddbeta: float
    ssp_dgamma_stance: float
    ssp_dgamma_swing_bend: float
    ssp_dgamma_swing_straighten: float
    swing_straighten_dbeta: float
    dbeta_min: float
    step_length: float
    step_length_gain: float
    dbeta_min_correction: float
    gamma_swing_max: float
    gamma_swing_min: float
    gamma_stance_min: float


@dataclass(frozen=True)
class PDParams:
    """Controller parameters: sample time ``st`` (s), initial references ``ref`` (4,) =
    [alpha, dbeta, gammaL, gammaR] (rad; ref[0] is the torso reference), gains ``P`` (4, 4)
    (N m/rad) and ``D`` (4, 4) (N m s/rad) with rows [dbeta, gammaL, gammaR, alpha] and
    columns [both, only L, only R, neither], and the walking cycle's constants."""
    st: float
    ref: np.ndarray
    P: np.ndarray
    D: np.ndarray
    cycle: Cycle

    def to_dict(self) -> dict[str, Any]:
        """Plain values in the layout of pdparams.toml."""
        return {"st": self.st, "ref": self.ref.tolist(), "P": self.P.tolist(),
                "D": self.D.tolist(),
                "cycle": {f.name: getattr(self.cycle, f.name) for f in fields(Cycle)}}


def presets() -> list[str]:
    """Names of the presets in pdparams.toml (alternative designed constants)."""
    return sorted(load_toml(DEFAULTS_FILE).get("presets", {}))


def make_pdparams(overrides: Mapping[str, Any] | None = None,
                  base: Mapping[str, Any] | None = None, preset: str | None = None) -> PDParams:
    """Defaults from pdparams.toml, then the ``preset`` of that file (if named), then
    ``base`` (a dict in that layout, e.g. a parameter file), then ``overrides``.

    ``overrides`` may name top-level entries (``st``, ``ref``, ``P``, ``D``) and, in a
    ``cycle`` dict, any of the cycle's constants. Raises ``ValueError`` naming what is wrong.
    """
    defaults = load_toml(DEFAULTS_FILE)
    shipped = defaults.pop("presets", {})
    if preset is not None and preset not in shipped:
        raise ValueError(f"unknown PD preset {preset!r}; pdparams.toml has {sorted(shipped)}")
    d = {k: v for k, v in defaults.items() if k != "cycle"}
    cyc = dict(defaults.get("cycle", {}))
    if base is not None:  # a copy of pdparams.toml carries presets: only the shipped ones count
        base = {k: v for k, v in base.items() if k != "presets"}
    for src in (shipped.get(preset) if preset else None, base, overrides):
        if src is None:
            continue
        unknown = set(src) - {"st", "ref", "P", "D", "cycle"}
        if unknown:
            raise ValueError(f"PD parameters: unknown entries {sorted(unknown)}; "
                             f"known: cycle, D, P, ref, st")
        if "cycle" in src:
            if not isinstance(src["cycle"], Mapping):
                raise ValueError("PD parameters: cycle must be a table of constants")
            bad = set(src["cycle"]) - {f.name for f in fields(Cycle)}
            if bad:
                raise ValueError(f"PD parameters: unknown cycle constant(s) {sorted(bad)}; "
                                 f"known: {sorted(f.name for f in fields(Cycle))}")
            cyc.update(src["cycle"])
        d.update({k: v for k, v in src.items() if k != "cycle"})
    missing = {f.name for f in fields(Cycle)} - set(cyc)
    if missing:
        raise ValueError(f"PD parameters: cycle constant(s) {sorted(missing)} missing")

    st = finite_number("st", d["st"])
    if st <= 0:
        raise ValueError(f"st must be positive, got {st}")
    ref, P, D = (finite_array(k, d[k], shape) for k, shape in (("ref", (4,)), ("P", (4, 4)), ("D", (4, 4))))
    for a in (ref, P, D):
        a.setflags(write=False)  # the constants are shared
    if np.any(P < 0) or np.any(D < 0):
        raise ValueError("P and D gains must be >= 0")
    c = Cycle(**{f.name: finite_number(f"cycle.{f.name}", cyc[f.name]) for f in fields(Cycle)})
    if not 0 <= c.gamma_stance_min:
        raise ValueError(f"cycle.gamma_stance_min must be >= 0 (a knee bends one way), "
                         f"got {c.gamma_stance_min}")
    if not c.gamma_swing_min <= c.gamma_swing_max:
        raise ValueError(f"cycle.gamma_swing_min ({c.gamma_swing_min}) must not exceed "
                         f"cycle.gamma_swing_max ({c.gamma_swing_max})")
    if c.dbeta_min_correction < 0:
        raise ValueError(f"cycle.dbeta_min_correction must be >= 0, got {c.dbeta_min_correction}")
    return PDParams(st=st, ref=ref, P=P, D=D, cycle=c)


def load_pdparams(path: str | Path | None = None, preset: str | None = None) -> PDParams:
    """Parameters from a TOML file laid out as pdparams.toml (only changed entries needed);
    ``None`` gives the shipped defaults; ``preset`` applies a preset of pdparams.toml first."""
    return make_pdparams(base=None if path is None else load_toml(path), preset=preset)


# --- memory ---------------------------------------------------------------------------
# One row of floats per env; the layout is internal but documented for inspection.
M_REF = slice(0, 4)      # stored references, in the "left swings" frame [alpha, dbeta, gL, gR]
M_LEFT_SWINGS = 4        # 1 while the left leg swings (the report's switch signal), else 0
M_LIFTED = 5             # 1 once the swing leg has left the ground in this step
M_TOUCH_COUNT = 6        # samples the swing leg has touched since it last left the ground
M_LATCH = 7              # 1 once the swing knee has begun to straighten (this step)
M_STEP_ERROR = 8         # previous step length minus the nominal one (m)
M_PREV_E = slice(9, 13)  # last errors of the four loops (real frame, rows of P)
M_PREV_D = slice(13, 17)  # last D gains of the four loops (NaN: none yet)
M_STEPS = 17             # steps taken (leg switches)
MEMORY_SIZE = 18


def initial_memory(params: PDParams) -> np.ndarray:
    """Controller memory at the report's start: DSP with the left leg behind, about to swing."""
    m = np.zeros(MEMORY_SIZE)
    m[M_REF] = params.ref
    m[M_LEFT_SWINGS] = 1.0
    m[M_PREV_D] = np.nan
    return m


def _tips_rel(q: np.ndarray, l1: float, l2: float, r0: float) -> tuple[float, float]:
    """Tip x positions relative to x0 (m), [left, right] (docs/MODEL.md's kinematics)."""
    a = q[2]
    hip = -r0 * math.sin(a)
    phl, phr = a - q[3], a - q[4]
    xl = hip - l1 * math.sin(phl) - l2 * math.sin(phl + q[5])
    xr = hip - l1 * math.sin(phr) - l2 * math.sin(phr + q[6])
    return xl, xr


def phase_of(s_left: float, s_right: float) -> int:
    """Column of P and D from the touch sensors: 0 both down, 1 only left, 2 only right, 3 neither."""
    left, right = s_left > 0.5, s_right > 0.5
    if left and right:
        return PHASE_BOTH
    if left:
        return PHASE_LEFT
    if right:
        return PHASE_RIGHT
    return PHASE_NEITHER


class PDController:
    """The report's PD walking controller; see the module docstring for the logic.

    params: a :class:`PDParams`, a path to a TOML file laid out as pdparams.toml, a dict of
        overrides (as :func:`make_pdparams`), or None for the shipped defaults.
    robot: link lengths and centre-of-mass distances, an object or dict with ``l`` (3,) and
        ``r`` (3,) (m); default bipedparams' robot.
    max_torque: the env's moment of a full action (N m); actions are ``M / max_torque`` and
        the moments are clipped to +-max_torque.
    preset: a preset of pdparams.toml (:func:`presets`) applied under ``params``.
    """

    #: The additional-parameter file a tool offers by default (the shipped constants).
    default_extra_file = DEFAULTS_FILE

    def __init__(self, params: PDParams | str | Path | Mapping[str, Any] | None = None,
                 robot: Any = None, max_torque: float = DEFAULT_MAX_TORQUE, preset: str | None = None):
        if params is None or isinstance(params, (str, Path)):
            params = load_pdparams(params, preset=preset)
        elif isinstance(params, Mapping):
            params = make_pdparams(params, preset=preset)
        elif not isinstance(params, PDParams):
            raise ValueError(f"params must be PDParams, a TOML path, a dict or None, got {type(params).__name__}")
        elif preset is not None:
            raise ValueError("preset applies to parameter files and dicts, not to PDParams")
        self.params = params
        if robot is None:
            from biped_env.physics.params import make_params
            robot = make_params().robot
        if isinstance(robot, Mapping):
            l, r = np.asarray(robot["l"], float), np.asarray(robot["r"], float)
        else:
            l, r = np.asarray(robot.l, float), np.asarray(robot.r, float)
        if l.shape != (3,) or r.shape != (3,):
            raise ValueError("robot needs l and r of 3 values each (m)")
        self._l1, self._l2, self._r0 = float(l[1]), float(l[2]), float(r[0])
        mt = finite_number("max_torque", max_torque)
        if mt <= 0:
            raise ValueError(f"max_torque must be positive, got {mt}")
        self.max_torque = mt
        self._memory = initial_memory(params)
        self._c = params.cycle
        self._st = params.st
        self._torso = float(params.ref[0])
        self._P = params.P.T.tolist()  # indexed [phase][loop]
        self._D = params.D.T.tolist()

    @classmethod
    def from_env(cls, env: Any, params: PDParams | str | Path | Mapping[str, Any] | None = None,
                 preset: str | None = None) -> PDController:
        """A controller for ``env`` (a FiveLinkBiped env, wrapped or not): its robot and
        max_torque; raises ``ValueError`` if the env's sample time differs from ``st``."""
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        ctrl = cls(params, robot=base.params.robot, max_torque=base.max_torque, preset=preset)
        if abs(base.params.st - ctrl.params.st) > 1e-12:
            raise ValueError(f"the env's sample time st = {base.params.st} s differs from the "
                             f"controller's st = {ctrl.params.st} s")
        return ctrl

    # -- the core: one sample ------------------------------------------------------------
    def step(self, obs: np.ndarray, memory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One controller sample: state (16,) or (15,) without x0, memory (MEMORY_SIZE,) ->
        (moments [ML1, MR1, ML2, MR2] (N m), new memory). ``memory`` is not modified."""
        o = np.asarray(obs, dtype=np.float64)
        if o.shape == (15,):
            o = np.concatenate([[0.0], o])
        if o.shape != (16,):
            raise ValueError(f"observation must have 16 values [q, qd, s_L, s_R] (or 15 without x0), "
                             f"got shape {np.shape(obs)}")
        m = np.asarray(memory, dtype=np.float64)
        if m.shape != (MEMORY_SIZE,):
            raise ValueError(f"memory must have shape ({MEMORY_SIZE},), got {m.shape}")
        ml = m.tolist()
        M = self._sample(o.tolist(), ml)
        return np.array(M), np.array(ml)

    def _sample(self, o: list, m: list) -> list:
        """The sample on plain floats (fast): updates the memory list ``m`` in place."""
        self._update_references(o, m)
        return self._control(o, m)

    def _update_references(self, o: list, m: list) -> None:
        c = self._c
        left_swings = m[M_LEFT_SWINGS] > 0.5
        f = o if left_swings else [o[i] for i in STATE_SWITCH]
        s_sw, s_st = f[14] > 0.5, f[15] > 0.5
        x_sw, x_st = _tips_rel(f, self._l1, self._l2, self._r0)

        # Phase: the swing leg's touchdown, confirmed for two samples, starts a new step.
        m[M_LIFTED], m[M_TOUCH_COUNT], switch = new_step(m[M_LIFTED], m[M_TOUCH_COUNT], s_sw,
                                                         s_st, x_sw > x_st)
        a, db, gl, gr = m[0:4]
        if switch:
            left_swings = not left_swings
            m[M_LEFT_SWINGS] = 1.0 if left_swings else 0.0
            db, gl, gr = -db, gr, gl  # the stored references follow the switch
            m[M_LIFTED] = 0.0
            m[M_TOUCH_COUNT] = 0.0
            m[M_LATCH] = 0.0
            m[M_STEPS] += 1.0
            # the old swing tip is now the front one
            m[M_STEP_ERROR] = (x_sw - x_st) - c.step_length
            x_sw, x_st = x_st, x_sw
            s_sw, s_st = s_st, s_sw
            f = o if left_swings else [o[i] for i in STATE_SWITCH]

        a = self._torso
        if s_sw and s_st and m[M_LIFTED] < 0.5:
            # double support, the rear (next swing) leg not yet lifted: wait for the torso
            # to pass the front tip by dsp_lean
            if x_st < c.dsp_lean:
                db += c.dsp_ddbeta
                gl = min(gl + c.dsp_dgamma_rear, c.gamma_swing_max)
        elif s_st and not s_sw:
            # single support on the frame's right leg
            corr = c.step_length_gain * m[M_STEP_ERROR]
            corr = max(-c.dbeta_min_correction, min(c.dbeta_min_correction, corr))
            db = max(db + c.ssp_ddbeta, c.dbeta_min + corr)
            gr = max(gr + c.ssp_dgamma_stance, c.gamma_stance_min)
            if m[M_LATCH] < 0.5 and (f[4] - f[3]) < c.swing_straighten_dbeta:
                m[M_LATCH] = 1.0
            if m[M_LATCH] < 0.5:
                gl = min(gl + c.ssp_dgamma_swing_bend, c.gamma_swing_max)
            else:
                gl = max(gl + c.ssp_dgamma_swing_straighten, c.gamma_swing_min)
        m[0:4] = [a, db, gl, gr]

    def references(self, memory: np.ndarray) -> np.ndarray:
        """The references in the real frame [alpha, dbeta, gammaL, gammaR] (rad) of a memory."""
        return np.array(self._real_refs(list(memory)))

    @staticmethod
    def _real_refs(m: list) -> list:
        a, db, gl, gr = m[0:4]
        if m[M_LEFT_SWINGS] > 0.5:
            return [a, db, gl, gr]
        return [a, -db, gr, gl]

    def _control(self, o: list, m: list) -> list:
        a, db, gl, gr = self._real_refs(m)
        phase = phase_of(o[14], o[15])
        e = (db - (o[4] - o[3]), gl - o[5], gr - o[6], a - o[2])
        Pk, Dk = self._P[phase], self._D[phase]
        u = [0.0] * 4
        for i in range(4):
            pe, pd = m[9 + i], m[13 + i]
            # the D term is zeroed for one sample where D changed (and on the first sample,
            # where the last D is NaN)
            d_term = Dk[i] * (e[i] - pe) / self._st if Dk[i] == pd else 0.0
            u[i] = Pk[i] * e[i] + d_term
            m[9 + i] = e[i]
            m[13 + i] = Dk[i]
        return self._moments(u, phase, self.max_torque)

    @staticmethod
    def _moments(u: Sequence[float], phase: int, max_torque: float) -> list:
        u_db, u_gl, u_gr, u_a = u
        ml1, mr1 = -u_db, u_db
        if phase == PHASE_LEFT:
            ml1 += u_a
        elif phase == PHASE_RIGHT:
            mr1 += u_a
        else:  # both down: split equally; neither: no stance leg, split as well
            ml1 += 0.5 * u_a
            mr1 += 0.5 * u_a
        return [max(-max_torque, min(max_torque, v)) for v in (ml1, mr1, u_gl, u_gr)]

    @staticmethod
    def to_moments(u: np.ndarray, phase: int, max_torque: float = math.inf) -> np.ndarray:
        """The four loop outputs u = [dbeta, gammaL, gammaR, alpha] (N m) to the moments
        [ML1, MR1, ML2, MR2] (N m) in ``phase`` (a column of P), clipped to +-max_torque:
        ``MR1 = u_dbeta``, ``ML1 = -u_dbeta``, the knees' outputs as they are, and the torso's
        added to the stance hip (halves in double support and in flight)."""
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (4,):
            raise ValueError(f"u must have 4 values [dbeta, gammaL, gammaR, alpha], got shape {u.shape}")
        if phase not in (PHASE_BOTH, PHASE_LEFT, PHASE_RIGHT, PHASE_NEITHER):
            raise ValueError(f"phase must be 0 (both), 1 (only left), 2 (only right) or 3 (neither), got {phase}")
        return np.array(PDController._moments(u.tolist(), phase, max_torque))

    # -- direct API in N m ---------------------------------------------------------------
    def reset(self) -> None:
        """Forget the memory of :meth:`moments`: back to the report's start."""
        self._memory = initial_memory(self.params)

    def moments(self, obs: np.ndarray) -> np.ndarray:
        """Moments [ML1, MR1, ML2, MR2] (N m) for the state ``obs`` (16,), keeping the memory
        inside the controller (call :meth:`reset` at a new episode)."""
        M, self._memory = self.step(obs, self._memory)
        return M

    @property
    def memory(self) -> np.ndarray:
        """A copy of the memory the direct API carries."""
        return self._memory.copy()

    # -- SB3 policy interface ------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's policy interface: ``observation`` (16,) or (n_envs, 16) -> (normalized action
        (4,) or (n_envs, 4) float32, memory (n_envs, MEMORY_SIZE)). ``state`` is the memory
        returned by the previous call (None: fresh); rows where ``episode_start`` is true are
        reset. ``deterministic`` is accepted for compatibility (the controller is)."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs2 = obs[None, :] if single else obs
        if obs2.ndim != 2 or obs2.shape[1] not in (15, 16):
            raise ValueError(f"observation must have shape (16,) or (n_envs, 16), got {obs.shape}")
        n = obs2.shape[0]
        if state is None:
            mem = np.tile(initial_memory(self.params), (n, 1))
        else:
            mem = np.array(state, dtype=np.float64).reshape(-1, MEMORY_SIZE) if np.size(state) else None
            if mem is None or mem.shape != (n, MEMORY_SIZE):
                raise ValueError(f"state must be the memory of shape ({n}, {MEMORY_SIZE}) the last "
                                 f"predict returned, got shape {np.shape(state)}")
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.size == 1 and n > 1:
                starts = np.repeat(starts, n)
            if starts.shape != (n,):
                raise ValueError(f"episode_start must have {n} entries, got shape {np.shape(episode_start)}")
            if np.any(starts):
                mem[starts] = initial_memory(self.params)
        actions = np.empty((n, 4), dtype=np.float32)
        for i in range(n):
            M, mem[i] = self.step(obs2[i], mem[i])
            actions[i] = M / self.max_torque
        return (actions[0] if single else actions), mem
