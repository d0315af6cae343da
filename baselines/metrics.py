"""Gait metrics of a biped rollout: pure functions, arrays in and numbers out.

They work for any policy's rollout; :mod:`baselines.evaluate` gathers the arrays. Samples
are the controller's (every ``st``); ``k`` indexes them. The arrays:

- ``touch`` (T, 2): touch sensors [s_L, s_R] (1 in contact) at each sample;
- ``tip_x`` (T, 2): leg-tip x positions [left, right] (m) at each sample;
- ``x0`` (T,): torso centre-of-mass x (m);
- ``moments`` (T, 4): the moments [ML1, MR1, ML2, MR2] (N m) held after each sample;
- ``joint_rates`` (T, 4): the rates [betaL, betaR, gammaL, gammaR] (rad/s) the moments act
  on, best the mean over each hold (angle change / st), for which the work of a held moment
  is exact.

A *step* is a touchdown: a tip that has been in the air at least ``min_air`` samples in a row
touches and stays down at least ``confirm`` samples (the PD controller's two-sample rule);
shorter contacts (scuffs, flicker) leave it airborne. Its
*length* is the landing tip's x minus the other tip's x at that sample (m, positive when the
landing foot is ahead) and its *period* the time since the previous step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Steps:
    """Touchdowns of a rollout: ``index`` (n,) sample of each, ``leg`` (n,) 0 left / 1 right,
    ``length`` (n,) step length (m), ``time`` (n,) (s)."""
    index: np.ndarray
    leg: np.ndarray
    length: np.ndarray
    time: np.ndarray


def _check(name: str, a: np.ndarray, cols: int | None) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if cols is None and a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if cols is not None and (a.ndim != 2 or a.shape[1] != cols):
        raise ValueError(f"{name} must have shape (T, {cols}), got shape {a.shape}")
    return a


def find_steps(touch: np.ndarray, tip_x: np.ndarray, st: float = 0.01, min_air: int = 3,
               confirm: int = 2) -> Steps:
    """The touchdowns of a rollout (see the module docstring).

    touch (T, 2), tip_x (T, 2) (m), st (s); min_air and confirm in samples.
    """
    touch = _check("touch", touch, 2) > 0.5
    tip_x = _check("tip_x", tip_x, 2)
    if tip_x.shape[0] != touch.shape[0]:
        raise ValueError(f"touch and tip_x need the same number of samples, got "
                         f"{touch.shape[0]} and {tip_x.shape[0]}")
    if min_air < 1 or confirm < 1:
        raise ValueError(f"min_air and confirm must be >= 1 sample, got {min_air}, {confirm}")
    T = touch.shape[0]
    idx, legs = [], []
    for leg in (0, 1):
        s = touch[:, leg]
        airborne, off = False, 0
        for k in range(T):
            if not s[k]:
                off += 1
                airborne = airborne or off >= min_air
                continue
            off = 0
            # contacts shorter than ``confirm`` (scuffs, flicker) leave the leg airborne
            if airborne and k + confirm <= T and s[k:k + confirm].all():
                idx.append(k)
                legs.append(leg)
                airborne = False
    order = np.argsort(np.array(idx, dtype=np.int64), kind="stable")
    index = np.array(idx, dtype=np.int64)[order]
    leg = np.array(legs, dtype=np.int64)[order]
    length = tip_x[index, leg] - tip_x[index, 1 - leg] if index.size else np.zeros(0)
    return Steps(index=index, leg=leg, length=length, time=index * float(st))


def alternation(steps: Steps) -> float:
    """Fraction of consecutive steps made by alternate legs (1.0 for a clean gait; NaN for
    fewer than two steps)."""
    if steps.leg.size < 2:
        return math.nan
    return float(np.mean(steps.leg[1:] != steps.leg[:-1]))


def step_symmetry(steps: Steps, skip: int = 0) -> dict[str, float]:
    """Left/right symmetry of the steps after the first ``skip``.

    Returns mean step length of each leg (m), mean period of each leg's steps (s, the time
    since the previous step), and the asymmetries |L - R| / mean(L, R) of both (NaN where a
    leg has no step).
    """
    leg, length = steps.leg[skip:], steps.length[skip:]
    period = np.diff(steps.time)[max(skip - 1, 0):] if steps.time.size > 1 else np.zeros(0)
    per_leg = steps.leg[1:][max(skip - 1, 0):] if steps.time.size > 1 else np.zeros(0, int)
    out = {}
    for name, vals, legs in (("length", length, leg), ("period", period, per_leg)):
        m = [float(np.mean(vals[legs == j])) if np.any(legs == j) else math.nan for j in (0, 1)]
        out[f"{name}_left"], out[f"{name}_right"] = m
        mean = 0.5 * (m[0] + m[1])
        out[f"{name}_asymmetry"] = abs(m[0] - m[1]) / mean if mean > 0 else math.nan
    return out


def cost_of_transport(moments: np.ndarray, joint_rates: np.ndarray, st: float,
                      total_mass: float, g: float, distance: float) -> float:
    """Sum |M * joint rate| dt / (m g distance), summed over the four joints (-); NaN when
    the distance is not positive. moments (T, 4) N m, joint_rates (T, 4) rad/s, st s."""
    M = _check("moments", moments, 4)
    w = _check("joint_rates", joint_rates, 4)
    if M.shape != w.shape:
        raise ValueError(f"moments and joint_rates need the same shape, got {M.shape} and {w.shape}")
    if not distance > 0:
        return math.nan
    return float(np.sum(np.abs(M * w)) * st / (total_mass * g * distance))


def moment_stats(moments: np.ndarray, max_torque: float) -> dict[str, float]:
    """Peak |M| and RMS M over all joints (N m), per joint lists, and the fraction of samples
    in which any moment is at +-max_torque (saturated)."""
    M = _check("moments", moments, 4)
    if M.shape[0] == 0:
        return {"peak_moment": math.nan, "rms_moment": math.nan, "saturated_fraction": math.nan,
                "peak_moment_joint": [math.nan] * 4, "rms_moment_joint": [math.nan] * 4}
    A = np.abs(M)
    return {
        "peak_moment": float(A.max()),
        "rms_moment": float(np.sqrt(np.mean(M ** 2))),
        "peak_moment_joint": A.max(axis=0).tolist(),
        "rms_moment_joint": np.sqrt(np.mean(M ** 2, axis=0)).tolist(),
        "saturated_fraction": float(np.mean(np.any(A >= max_torque * (1.0 - 1e-9), axis=1))),
    }


#: The bounds of a walk, the learned gaits' criteria on flat ground (training/README.md):
#: every episode survives, the legs' step lengths and step periods differ by at most 5 % of
#: their mean (:func:`step_symmetry`), 60 to 150 steps a minute, at least 0.5 m/s, and a cost
#: of transport no higher than the PD controller's, 0.53 (``python -m training.compare
#: --policy pd --episodes 10 --seconds 20``: 0.528, at 0.495 m/s, so that PD itself misses
#: the speed). A foot that slides (a "walk" of one touchdown in 20 s, or of 21 steps a
#: minute) fails the cadence.
WALK_BOUNDS = {"length_asymmetry": 0.05, "period_asymmetry": 0.05, "cadence": (60.0, 150.0),
               "speed": 0.5, "cost_of_transport": 0.53}


def is_unmeasured(v: float | None) -> bool:
    """Whether a gait metric is missing or NaN (no steps, one leg's steps only, no distance)."""
    return v is None or math.isnan(v)


def walk_failures(mean: dict[str, float], survived: int, episodes: int, unmeasured: int = 0) -> list[str]:
    """What keeps the gait of ``mean`` (episode means of :func:`gait_metrics`), of which
    ``survived`` of ``episodes`` episodes lasted and ``unmeasured`` had a bound's metric NaN
    (no steps, one leg's steps only, no distance), from a walk by :data:`WALK_BOUNDS`: one
    phrase per failed bound (``"cadence 21 (60 to 150 steps/min)"``); empty for a walk. A
    mean that is NaN fails its bound, and so does any unmeasured episode: a mean over the
    measured episodes alone would pass a gait that slides in some of them."""
    b = WALK_BOUNDS
    out = [] if survived == episodes else [f"survived {survived}/{episodes}"]
    if unmeasured:
        out.append(f"{unmeasured}/{episodes} episodes without steps to measure")
    for key, name in (("length_asymmetry", "length asymmetry"), ("period_asymmetry", "period asymmetry")):
        v = mean.get(key, math.nan)
        if is_unmeasured(v) or v > b[key]:
            out.append(f"{name} {'-' if is_unmeasured(v) else f'{v:.3f}'} (at most {b[key]})")
    lo, hi = b["cadence"]
    v = mean.get("cadence", math.nan)
    if is_unmeasured(v) or not lo <= v <= hi:
        out.append(f"cadence {'-' if is_unmeasured(v) else f'{v:.0f}'} ({lo:g} to {hi:g} steps/min)")
    v = mean.get("speed", math.nan)
    if is_unmeasured(v) or v < b["speed"]:
        out.append(f"speed {'-' if is_unmeasured(v) else f'{v:.3f}'} (at least {b['speed']} m/s)")
    v = mean.get("cost_of_transport", math.nan)
    if is_unmeasured(v) or v > b["cost_of_transport"]:
        out.append(f"cost of transport {'-' if is_unmeasured(v) else f'{v:.3f}'} (at most {b['cost_of_transport']})")
    return out


def gait_metrics(x0: np.ndarray, touch: np.ndarray, tip_x: np.ndarray, moments: np.ndarray,
                 joint_rates: np.ndarray, st: float, total_mass: float, g: float,
                 max_torque: float, skip_steps: int = 2) -> dict[str, float]:
    """All gait metrics of one rollout of T samples (see the module docstring for arrays).

    x0 (T + 1,): torso x at each sample and after the last hold; the others (T, ...).
    Returns: time (s survived, T st), distance (m), speed (m/s, distance / time),
    steps, step_length (m, mean), step_period (s, mean), cadence (steps/min), their values
    per leg and asymmetries (after ``skip_steps`` start-up steps), alternation,
    cost_of_transport, peak and RMS moments, saturated_fraction.
    """
    x0 = _check("x0", x0, None)
    T = touch.shape[0]
    if x0.shape[0] != T + 1:
        raise ValueError(f"x0 needs T + 1 = {T + 1} samples, got {x0.shape[0]}")
    time = T * st
    distance = float(x0[-1] - x0[0])
    steps = find_steps(touch, tip_x, st)
    out: dict[str, float] = {"time": time, "distance": distance,
                             "speed": distance / time if time > 0 else math.nan,
                             "steps": int(steps.index.size)}
    use_len = steps.length[skip_steps:]
    periods = np.diff(steps.time)[max(skip_steps - 1, 0):]
    out["step_length"] = float(np.mean(use_len)) if use_len.size else math.nan
    out["step_period"] = float(np.mean(periods)) if periods.size else math.nan
    out["cadence"] = 60.0 / out["step_period"] if periods.size and out["step_period"] > 0 else math.nan
    out["step_length_cv"] = (float(np.std(use_len) / np.mean(use_len))
                             if use_len.size > 1 and np.mean(use_len) > 0 else math.nan)
    out.update(step_symmetry(steps, skip_steps))
    out["alternation"] = alternation(steps)
    out["cost_of_transport"] = cost_of_transport(moments, joint_rates, st, total_mass, g, distance)
    out.update(moment_stats(moments, max_torque))
    return out
