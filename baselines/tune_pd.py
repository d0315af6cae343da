"""Search for the PD controller's walking-cycle constants (the part the report left out).

The report gives the PD controller's structure and gains (pdparams.m) but not the constants
of its reference logic; this script finds them by search over rollouts and writes them to
``baselines/pdparams.toml`` (``--write``).

Search space (:data:`SPACE`): 16 constants, each in a box: the torso reference ref[0] and
15 of the [cycle] section; the search works in the box scaled to [0, 1]. Everything else
(P, D, st, the initial references) stays pdparams.m's.

Objective (:func:`cost`, lower is better), summed over the scenarios of a stage
(:data:`SCENARIOS`: the report's initial state on flat ground, the env's reset noise, slopes
of +-1.5 degrees, rough ground of +-5 mm, steps of +-1 cm), each a rollout of T seconds:

- a fall (the env's termination rule) costs ``100 + 100 (1 - t/T) - 10 min(d / (v* T), 1)``,
  so that longer, further walks rank better among failures;
- a walk that covers less than a quarter of ``v* T`` costs 150 (standing still in double
  support must not beat falling forward while stepping);
- otherwise ``20 |v - v*| / v* + 20 A_len + 10 A_period + 10 CV_len + 5 max(0, 1 - alt)``
  with v the mean speed over the second half, A the left/right asymmetries of step length
  and step period, CV the step lengths' coefficient of variation and alt the fraction of
  alternating steps (:mod:`baselines.metrics`); v* = ``--speed`` (0.49 m/s, the report's
  initial speed).

Method, in two stages:

1. random search: ``--evals`` points uniform in the box, each scored on the explore stage
   (``--explore-scenarios``, default flat ground only, ``--explore-seconds`` 10 s): cheap,
   since most points fall within a second;
2. a separable CMA-style evolution strategy (:class:`SepCMA`: (mu/mu_w, lambda), diagonal
   covariance, cumulative step-size adaptation) from the best random point, ``--refine``
   evaluations scored on the robust stage (``--scenarios``, default all seven, ``--seconds``
   40 s).

Both stages run on ``--workers`` processes (2 at most; run it nice'd); the rollouts use the
``--backend`` (auto: the env's, compiled). Everything is seeded, so a rerun with the same code and
backend gives the same record.

How the shipped constants (the defaults of pdparams.toml and its ``teach`` preset) were
found, with the search's record and how the gaits walk, is in docs/PD_TUNING.md. A walk is
sensitive to rounding over tens of seconds, so after changes to the simulator a rerun may
end elsewhere; check the gait with ``python -m baselines.evaluate``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
from biped_env.util.atomic import atomic_write_text

from .evaluate import Rollout, rollout_metrics
from .pd import DEFAULTS_FILE, PDController, make_pdparams

#: The searched constants: name -> (low, high). "torso" is ref[0], the torso reference.
SPACE: dict[str, tuple[float, float]] = {
    "torso": (-0.10, 0.20),
    "dsp_lean": (-0.10, 0.25),
    "dsp_ddbeta": (-0.04, 0.01),
    "dsp_dgamma_rear": (0.0, 0.06),
    "ssp_ddbeta": (-0.03, -0.004),
    "ssp_dgamma_stance": (-0.02, 0.0),
    "ssp_dgamma_swing_bend": (0.005, 0.08),
    "ssp_dgamma_swing_straighten": (-0.08, -0.005),
    "swing_straighten_dbeta": (-0.30, 0.20),
    "dbeta_min": (-0.60, -0.15),
    "step_length": (0.20, 0.60),
    "step_length_gain": (-1.5, 1.5),
    "dbeta_min_correction": (0.0, 0.3),
    "gamma_swing_max": (0.30, 1.30),
    "gamma_swing_min": (0.00, 0.40),
    "gamma_stance_min": (0.00, 0.15),
}
NAMES = tuple(SPACE)
LOW = np.array([SPACE[n][0] for n in NAMES])
HIGH = np.array([SPACE[n][1] for n in NAMES])


@dataclass(frozen=True)
class Scenario:
    """One rollout of the objective: env keyword arguments and reset seed."""
    name: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0


#: Scenarios the objective can use (``--scenarios``): the report's initial state on flat
#: ground, the env's reset noise, and gentle terrain (from the report's initial state).
SCENARIOS: tuple[Scenario, ...] = (
    Scenario("flat", {"reset_noise_scale": 0.0}),
    Scenario("noise", {}, seed=1),
    Scenario("noise2", {}, seed=2),
    Scenario("uphill", {"reset_noise_scale": 0.0,
                        "groundp": {"ground": {"builder": "slope", "degrees": 1.5}}}),
    Scenario("downhill", {"reset_noise_scale": 0.0,
                          "groundp": {"ground": {"builder": "slope", "degrees": -1.5}}}),
    Scenario("rough", {"reset_noise_scale": 0.0,
                       "groundp": {"ground": {"builder": "rough", "amplitude": 0.005, "seed": 3}}}),
    Scenario("steps", {"reset_noise_scale": 0.0,
                       "groundp": {"ground": {"builder": "steps", "height": 0.01, "length": 1.0}}}),
    Scenario("stepsdown", {"reset_noise_scale": 0.0,
                           "groundp": {"ground": {"builder": "steps", "height": -0.01, "length": 1.0}}}),
)
#: The scenarios of the random stage and of the strategy's stage.
EXPLORE_SCENARIOS = ("flat",)
DEFAULT_SCENARIOS = ("flat", "noise", "uphill", "downhill", "rough", "steps", "stepsdown")


def to_overrides(x: np.ndarray) -> dict[str, Any]:
    """A point of the box (physical units) as make_pdparams overrides."""
    d = dict(zip(NAMES, map(float, x)))
    ref = list(make_pdparams().ref)
    ref[0] = d.pop("torso")
    return {"ref": ref, "cycle": d}


def from_params() -> np.ndarray:
    """The shipped constants as a point of the box (physical units)."""
    p = make_pdparams()
    c = p.cycle
    return np.array([p.ref[0] if n == "torso" else getattr(c, n) for n in NAMES])


# --- one rollout ----------------------------------------------------------------------
_ENVS: dict[tuple, Any] = {}


def _env(kwargs: Mapping[str, Any], seconds: float, backend: str | None):
    from .evaluate import make_env
    key = (tuple(sorted((k, repr(v)) for k, v in kwargs.items())), seconds, backend)
    if key not in _ENVS:
        _ENVS[key] = make_env(seconds, backend=backend, **kwargs)
    return _ENVS[key]


class _DirectPD:
    """The PD controller through its direct API (:meth:`PDController.moments`, float64) as a
    policy: the objective's rollouts keep its full-precision actions."""

    def __init__(self, ctrl: PDController):
        self.ctrl = ctrl

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return np.clip(self.ctrl.moments(observation) / self.ctrl.max_torque, -1.0, 1.0), state


def run(overrides: Mapping[str, Any], scenario: Scenario, seconds: float,
        backend: str | None = None) -> dict[str, float]:
    """Roll the PD controller with ``overrides`` out in ``scenario`` through the env (its
    reset, rules and end); gait metrics plus ``steady_speed`` (m/s, over the second half)
    and ``fell``."""
    from biped_env.tool.rollout import Episode

    env = _env(scenario.env_kwargs, seconds, backend)
    base = env.unwrapped
    ctrl = PDController.from_env(env, overrides)
    obs, _ = env.reset(seed=scenario.seed)
    ep = Episode(_DirectPD(ctrl), env, obs)
    qs, touch, moments = [obs[:7]], [obs[14:16]], []
    while not ep.done:
        m, _, _ = ep.step()
        qs.append(ep.obs[:7])
        touch.append(ep.obs[14:16])
        moments.append(m)
    terminated = ep.terminated
    mt = ctrl.max_torque
    T = len(moments)
    ro = Rollout(np.array(qs), np.zeros((T + 1, 7)), np.array(touch), np.array(moments),
                 np.zeros(T), bool(terminated), float(base.params.st))
    out = rollout_metrics(ro, base.params, mt)
    xs = ro.q[:, 0]
    half = T // 2
    st = base.params.st
    out["steady_speed"] = float((xs[-1] - xs[half]) / ((T - half) * st)) if T > 1 else 0.0
    out["fell"] = bool(terminated)
    return out


def cost(m: Mapping[str, float], seconds: float, speed: float) -> float:
    """The objective of one rollout's metrics (see the module docstring)."""
    T = seconds
    reach = max(m["distance"], 0.0) / (speed * T)
    if m["fell"]:
        return 100.0 + 100.0 * (1.0 - m["time"] / T) - 10.0 * min(reach, 1.0)
    if reach < 0.25:
        return 150.0
    def z(v):  # missing statistics (too few steps) count as bad
        return 1.0 if v is None or not math.isfinite(v) else v
    return (20.0 * abs(m["steady_speed"] - speed) / speed + 20.0 * z(m["length_asymmetry"])
            + 10.0 * z(m["period_asymmetry"]) + 10.0 * z(m["step_length_cv"])
            + 5.0 * max(0.0, 1.0 - z(m["alternation"])))


def evaluate_point(args: tuple) -> tuple[float, list[dict[str, float]]]:
    """Cost and per-scenario metrics of a point of the box (physical units)."""
    x, seconds, speed, backend, scenarios = args
    ov = to_overrides(np.asarray(x))
    total, per = 0.0, []
    for sc in scenarios:
        try:
            m = run(ov, sc, seconds, backend)
        except ValueError:  # bad constants (e.g. gamma_swing_min > gamma_swing_max)
            return 1000.0, []
        c = cost(m, seconds, speed)
        m["cost"] = c
        per.append(m)
        total += c
    return total, per


# --- search -----------------------------------------------------------------------------
class SepCMA:
    """A separable CMA-style evolution strategy on [0, 1]^d (points clipped into the box).

    (mu/mu_w, lambda) recombination, a diagonal covariance updated rank-mu and by the
    evolution path, and cumulative step-size adaptation, after Hansen's tutorial (2016)
    with the diagonal learning rate of Ros & Hansen (2008).
    """

    def __init__(self, mean: np.ndarray, sigma: float, lam: int, rng: np.random.Generator):
        self.d = d = mean.size
        self.mean = mean.copy()
        self.sigma = sigma
        self.lam = lam
        self.mu = lam // 2
        w = np.log(self.mu + 0.5) - np.log(np.arange(1, self.mu + 1))
        self.w = w / w.sum()
        self.mueff = 1.0 / np.sum(self.w ** 2)
        self.cs = (self.mueff + 2) / (d + self.mueff + 5)
        self.ds = 1 + 2 * max(0.0, math.sqrt((self.mueff - 1) / (d + 1)) - 1) + self.cs
        self.cc = (4 + self.mueff / d) / (d + 4 + 2 * self.mueff / d)
        self.c1 = 2 / ((d + 1.3) ** 2 + self.mueff) * (d + 2) / 3
        self.cmu = min(1 - self.c1, 2 * (self.mueff - 2 + 1 / self.mueff) / ((d + 2) ** 2 + self.mueff)
                       * (d + 2) / 3)
        self.C = np.ones(d)
        self.ps = np.zeros(d)
        self.pc = np.zeros(d)
        self.chi = math.sqrt(d) * (1 - 1 / (4 * d) + 1 / (21 * d * d))
        self.rng = rng
        self._z: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        self._z = self.rng.standard_normal((self.lam, self.d))
        return np.clip(self.mean + self.sigma * np.sqrt(self.C) * self._z, 0.0, 1.0)

    def tell(self, points: np.ndarray, costs: np.ndarray) -> None:
        order = np.argsort(costs)[: self.mu]
        y = (points[order] - self.mean) / self.sigma  # steps as taken (after clipping)
        yw = self.w @ y
        self.mean = np.clip(self.mean + self.sigma * yw, 0.0, 1.0)
        self.ps = (1 - self.cs) * self.ps + math.sqrt(self.cs * (2 - self.cs) * self.mueff) * yw / np.sqrt(self.C)
        hs = np.linalg.norm(self.ps) / self.chi < 1.4 + 2 / (self.d + 1)
        self.pc = (1 - self.cc) * self.pc + hs * math.sqrt(self.cc * (2 - self.cc) * self.mueff) * yw
        self.C = ((1 - self.c1 - self.cmu) * self.C + self.c1 * self.pc ** 2
                  + self.cmu * (self.w @ (y ** 2)))
        self.sigma *= math.exp(self.cs / self.ds * (np.linalg.norm(self.ps) / self.chi - 1))
        self.sigma = min(self.sigma, 0.5)


def _map(pool, fn, items):
    return pool.map(fn, items) if pool is not None else list(map(fn, items))


@dataclass(frozen=True)
class Stage:
    """Rollout length (s) and scenarios of one stage of the search."""
    seconds: float
    scenarios: tuple[Scenario, ...]


def search(evals: int, refine: int, explore: Stage, robust: Stage, speed: float, workers: int,
           seed: int, backend: str | None, start: np.ndarray | None = None, sigma: float = 0.05,
           spread: float | None = None, lam: int = 12, log=None, checkpoint=None
           ) -> dict[str, Any]:
    """Random search (``evals`` points scored on ``explore``), then the evolution strategy
    (``refine`` points scored on ``robust``) from the best of them. Returns the record: the
    best point of the strategy (of the random stage if ``refine`` is 0), its cost and
    per-scenario metrics, evaluations, wall time, and every point with its stage and cost.

    The random stage draws uniformly in the box, or, with ``start`` and ``spread``, from a
    normal distribution of that standard deviation (box units) about ``start``; ``start``
    itself is evaluated first. ``checkpoint``, if given, is called with the best point so far
    after every generation."""
    if log is None:
        def log(msg: str) -> None:
            print(msg, flush=True)
    if evals < 1:
        raise ValueError(f"evals must be >= 1 (the strategy starts from the best of them), got {evals}")
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    pool = None
    if workers > 1:
        import multiprocessing as mp
        pool = mp.get_context("fork").Pool(min(workers, 2))
    history: list[tuple[str, float, np.ndarray]] = []
    best: dict[str, Any] = {}

    def batch(us: np.ndarray, stage: Stage, name: str) -> np.ndarray:
        res = _map(pool, evaluate_point, [(LOW + u * (HIGH - LOW), stage.seconds, speed, backend,
                                           stage.scenarios) for u in us])
        cs = np.array([r[0] for r in res])
        for u, (c, m) in zip(us, res):
            history.append((name, c, u))
            if c < best.get(name, (math.inf,))[0]:
                best[name] = (c, u.copy(), m)
        return cs

    def point(u: np.ndarray) -> dict[str, float]:
        return dict(zip(NAMES, map(float, LOW + u * (HIGH - LOW))))

    try:
        u0 = None if start is None else np.clip((start - LOW) / (HIGH - LOW), 0, 1)
        if u0 is not None and spread is not None:
            us = np.clip(u0 + spread * rng.standard_normal((evals, len(NAMES))), 0, 1)
        else:
            us = rng.random((evals, len(NAMES)))
        if u0 is not None:
            us[0] = u0
        for i in range(0, evals, 20):
            batch(us[i:i + 20], explore, "random")
            log(f"random {min(i + 20, evals)}/{evals}: best cost {best['random'][0]:.3f} "
                f"({time.perf_counter() - t0:.0f} s)")
        es = SepCMA(best["random"][1], sigma, lam=lam, rng=rng)
        done = 0
        while done < refine:
            pts = es.ask()
            cs = batch(pts, robust, "refine")
            es.tell(pts, cs)
            done += len(pts)
            log(f"refine {done}/{refine}: gen best {cs.min():.3f}, best {best['refine'][0]:.3f}, "
                f"sigma {es.sigma:.3f} ({time.perf_counter() - t0:.0f} s)")
            if checkpoint is not None:
                checkpoint({"best": point(best["refine"][1]), "cost": best["refine"][0],
                            "evaluations": len(history)})
    except KeyboardInterrupt:
        if pool is not None:
            pool.terminate()
            pool.join()
            pool = None
        raise
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    final = "refine" if "refine" in best else "random"
    c, u, m = best[final]
    stage = robust if final == "refine" else explore
    return {"best": point(u), "cost": c, "stage": final, "metrics": m,
            "random_best": point(best["random"][1]), "random_cost": best["random"][0],
            "evaluations": len(history), "wall_s": time.perf_counter() - t0,
            "seconds": stage.seconds, "speed": speed,
            "scenarios": [s.name for s in stage.scenarios],
            "explore": {"seconds": explore.seconds, "scenarios": [s.name for s in explore.scenarios]},
            "robust": {"seconds": robust.seconds, "scenarios": [s.name for s in robust.scenarios]},
            "backend": backend, "names": list(NAMES),
            "history": [[name, float(c)] + (LOW + u * (HIGH - LOW)).tolist()
                        for name, c, u in history]}


def write_params(best: Mapping[str, float], path: Path = DEFAULTS_FILE,
                 preset: str | None = None) -> None:
    """Rewrite ref[0] and the cycle values of a pdparams.toml in place, keeping its comments:
    the defaults (``ref`` at the top, ``[cycle]``), or those of ``[presets.<preset>]`` and
    ``[presets.<preset>.cycle]``, which must exist in the file."""
    top, cyc = ("", "cycle") if preset is None else (f"presets.{preset}", f"presets.{preset}.cycle")
    lines = Path(path).read_text().splitlines()
    if preset is not None and f"[{top}]" not in (l.strip() for l in lines):
        raise ValueError(f"{path} has no [{top}] table to write the preset into")
    out, section = [], ""
    for line in lines:
        s = line.strip()
        if s.startswith("["):
            section = s.strip("[]")
        key = s.split("=", 1)[0].strip() if "=" in s and not s.startswith("#") else None
        if key == "ref" and section == top:
            ref = list(make_pdparams().ref)  # ref[1:] are pdparams.m's
            ref[0] = best["torso"]
            line = "ref = [" + ", ".join(f"{v:.6g}" for v in ref) + "]"
        elif section == cyc and key in best:
            comment = line.split("#", 1)[1] if "#" in line else ""
            val = f"{key} = {best[key]:.6g}"
            line = f"{val:<36} # {comment.strip()}" if comment else val
        out.append(line)
    atomic_write_text(path, "\n".join(out) + "\n")


def _start_point(spec: str | None) -> np.ndarray | None:
    if spec is None:
        return None
    if spec == "shipped":
        return from_params()
    best = json.loads(Path(spec).read_text())["best"]
    shipped = dict(zip(NAMES, from_params()))  # for names the record does not have
    return np.array([best.get(n, shipped[n]) for n in NAMES], dtype=float)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.tune_pd", description=__doc__.split("\n\n")[0])
    ap.add_argument("--evals", type=int, default=2000, help="random-search evaluations")
    ap.add_argument("--refine", type=int, default=960, help="evolution-strategy evaluations")
    ap.add_argument("--explore-seconds", type=float, default=10.0,
                    help="rollout length of the random stage (s)")
    ap.add_argument("--explore-scenarios", type=str, default=",".join(EXPLORE_SCENARIOS),
                    help="comma-separated scenario names for the random stage")
    ap.add_argument("--seconds", type=float, default=40.0,
                    help="rollout length of the strategy's stage (s)")
    ap.add_argument("--scenarios", type=str, default=",".join(DEFAULT_SCENARIOS),
                    help="comma-separated scenario names for the strategy's stage")
    ap.add_argument("--speed", type=float, default=0.49, help="target speed v* (m/s)")
    ap.add_argument("--workers", type=int, default=2, help="processes (2 at most)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sigma", type=float, default=0.05, help="initial step of the strategy, box units")
    ap.add_argument("--lam", type=int, default=12, help="population of the strategy")
    ap.add_argument("--start", type=str, default=None,
                    help="'shipped' (pdparams.toml) or a record JSON whose best point starts the "
                         "search (names it lacks: the shipped values)")
    ap.add_argument("--spread", type=float, default=None,
                    help="draw the random stage about --start with this deviation (box units)")
    ap.add_argument("--backend", type=str, default="auto",
                    help="simulator backend; auto: compiled where available, else reference")
    ap.add_argument("--record", type=str, default=None, help="write the search record (JSON) here")
    ap.add_argument("--write", action="store_true", help="write the best constants to pdparams.toml")
    ap.add_argument("--preset", type=str, default=None,
                    help="with --write: write them to this preset of pdparams.toml instead of the defaults")
    args = ap.parse_args(argv)
    if args.workers > 2:
        ap.error("--workers: 2 at most (the machine is shared)")
    from biped_env.tool.backend import resolve_backend
    backend = resolve_backend(args.backend)
    known = {s.name: s for s in SCENARIOS}

    def stage(seconds: float, spec: str, flag: str) -> Stage:
        names = [n for n in spec.split(",") if n]
        bad = [n for n in names if n not in known]
        if bad or not names:
            ap.error(f"{flag}: unknown {bad}; choose from {sorted(known)}")
        return Stage(seconds, tuple(known[n] for n in names))

    explore = stage(args.explore_seconds, args.explore_scenarios, "--explore-scenarios")
    robust = stage(args.seconds, args.scenarios, "--scenarios")
    try:
        start = _start_point(args.start)
    except (ValueError, OSError, KeyError) as exc:
        ap.error(f"--start: {exc}")
    rec = search(args.evals, args.refine, explore, robust, args.speed, args.workers, args.seed,
                 backend, start=start, sigma=args.sigma, spread=args.spread, lam=args.lam,
                 checkpoint=(lambda r: atomic_write_text(args.record, json.dumps(r, indent=1)))
                 if args.record else None)
    rec["command"] = "python -m baselines.tune_pd " + " ".join(sys.argv[1:] if argv is None else argv)
    from .evaluate import _jsonable
    text = json.dumps(_jsonable(rec), indent=2, allow_nan=False)
    print(text)
    if args.record:
        atomic_write_text(args.record, text)
    if args.write:
        write_params(rec["best"], preset=args.preset)
        print(f"wrote {DEFAULTS_FILE}" + (f" [presets.{args.preset}]" if args.preset else ""))
    return 0


def _terminate(signum, frame):  # let ``search`` close its worker pool on kill
    raise KeyboardInterrupt


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import signal
    signal.signal(signal.SIGTERM, _terminate)
    from biped_env.util.extras import run_main
    raise SystemExit(run_main("python -m baselines.tune_pd", main))
