"""Teach the shipped clustered-regression model from PD gait data (the report's 5.2).

The report's recipe: simulate the PD-controlled biped for about 100 s, then
``[model, dataprop] = teach(data)`` and save it (pdmodel.mat). This command does that and
writes ``baselines/pdmodel.npz`` (with ``--mat`` also the .mat file for Matlab users):

    python -m baselines.teach_default --variant report      # the report's recipe only
    python -m baselines.teach_default                       # the shipped model (dagger)

Variants (``--variant``). :func:`baselines.cr.teach` itself is always the report's; the
variants only choose the data it is given:

- ``report``: one PD run of ``--seconds`` from the report's initial state,
  ``teach(data, Nop, n, epochs, starti, stopi)``.
- ``runs``: that run plus ``--runs - 1`` PD runs of ``--runs-seconds`` with the env's reset
  noise (uniform, half-width ``--noise``, seeds 1, 2, ...), pooled by
  :func:`baselines.cr.teach_runs`; ``--starti`` applies to the first run, the noisy runs
  are used from ``--runs-starti``. Where PD itself falls, its last ``--trim`` s are left out.
- ``dagger``: the ``runs`` model, then ``--dagger-iters`` rounds of DAgger-style
  relabelling. In each round the taught controller walks ``--dagger-episodes`` episodes
  (the first from the report's initial state, the others from noisy starts) of
  ``--dagger-seconds`` or until it falls; a PD controller watches the same states (its
  memory following them) and its moments at those states become new teaching data (the
  last ``--trim`` s before a fall left out). The model is taught again from all data so
  far and validated: it walks ``--validate-seconds`` from the report's initial state and
  from ``--validate-starts - 1`` noisy starts; the round with the longest walks (from the
  initial state first, then on average, then with the mean speed nearest PD's) gives the
  result; the rounds stop once every validation walk lasts ``--validate-seconds``
  (``--early-stop 0`` runs them all). With ``--beta`` > 0 the applied
  moments are ``beta * PD + (1 - beta) * taught``, beta halving each round.

``biped-sim teach`` runs the same variants (default ``dagger``) from a data file, asking the
PD controller that made the data (its constants from the data's record, or ``--pd-params``).

``--check SECONDS`` then walks the result from the report's initial state on flat ground
beside PD and prints both walking times and mean speeds. ``--data FILE`` reuses recorded PD
data (:func:`biped_env.load`) for the first run; ``--data-out FILE`` saves it.

The shipped ``baselines/pdmodel.npz`` stores the command that made it (see
:func:`baselines.cr.load_model_info`).

``--table`` measures the walking time of the taught controller against the variant and
Nop, n, sigma2 (a Markdown table); the measured table, and why the report's recipe alone
does not close the loop on this model, are in docs/CR_TEACHING.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

import numpy as np
from biped_env.envs.env import DEFAULT_MAX_TORQUE
from biped_env.tool.backend import resolve_backend

from .cr import (DEFAULT_MODEL_FILE, DEFAULT_SIGMA2, ClusteredRegressionController, DataProp,
                 LocalModel, save_model, teach, teach_runs)

VARIANTS = ("report", "runs", "dagger")


def _opt(default: Any, help: str) -> Any:
    return field(default=default, metadata={"help": help})


@dataclass
class TeachConfig:
    """How the default model is taught; each field is a command-line option."""
    variant: str = _opt("dagger", "which data teach gets: report, runs or dagger")
    seconds: float = _opt(100.0, "length of the first PD run, from the report's initial state (s)")
    Nop: int = _opt(20, "operating points (local models)")
    n: int = _opt(8, "latent variables per local model")
    epochs: int = _opt(10, "clustering iterations")
    starti: int = _opt(2001, "first row used of the first run (1-based, as the report's teach)")
    stopi: int | None = _opt(None, "last row used of the first run (1-based; default: the end)")
    seed: int = _opt(0, "seed of the clustering")
    runs: int = _opt(5, "PD runs in all (runs, dagger)")
    runs_seconds: float = _opt(60.0, "length of each noisy PD run (s)")
    runs_starti: int = _opt(1, "first row used of the noisy PD runs (1-based)")
    noise: float = _opt(5e-3, "half-width of the env's uniform reset noise for noisy starts")
    trim: float = _opt(0.3, "seconds before a fall left out of the teaching data")
    dagger_iters: int = _opt(30, "DAgger rounds (at most; see early_stop)")
    dagger_episodes: int = _opt(4, "episodes per DAgger round")
    dagger_seconds: float = _opt(30.0, "length of a DAgger episode (s)")
    beta: float = _opt(0.0, "share of PD in the applied moments in the first DAgger round")
    validate_seconds: float = _opt(60.0, "length of each validation walk (s)")
    validate_starts: int = _opt(3, "validation walks per round: the initial state, then noisy starts")
    sigma2: float = _opt(DEFAULT_SIGMA2, "averaging width of the controller in DAgger and checks")
    backend: str | None = _opt(None, "simulator backend (default: the fastest available)")
    pd_preset: str | None = _opt("teach", "the PD controller taught: a preset of "
                                 "baselines/pdparams.toml (the default constants if empty)")
    pd_params: str | None = _opt(None, "the PD controller's constants: a file laid out as "
                                 "pdparams.toml (default: the shipped file)")
    early_stop: int = _opt(1, "1: stop the DAgger rounds once every validation walk lasts "
                           "--validate-seconds; 0: run them all")

    def check(self) -> None:
        """Raise ``ValueError`` for values that cannot work."""
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in ("seconds", "runs_seconds", "dagger_seconds", "validate_seconds", "sigma2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("runs", "dagger_episodes", "validate_starts"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.dagger_iters < 0 or self.noise < 0 or self.trim < 0:
            raise ValueError("dagger_iters, noise and trim must be >= 0")
        if not 0 <= self.beta <= 1:
            raise ValueError(f"beta must lie in [0, 1], got {self.beta}")


def pd_controller(preset: str | None = None, params: str | None = None) -> Any:
    """A fresh PD controller: the constants of ``params`` (a pdparams TOML; None: the shipped
    file) with the ``preset`` of pdparams.toml applied under them (None or "": none)."""
    from .pd import PDController
    return PDController(params=params, preset=preset or None)


def pd_run(seconds: float, seed: int | None = None, backend: str | None = None,
           noise: float = 5e-3, preset: str | None = None, params: str | None = None) -> Any:
    """Simulate the PD controller (its ``preset``) for ``seconds`` (s): from the report's
    initial state (``seed`` None) or with the env's reset noise of half-width ``noise``
    drawn with ``seed``. Returns :class:`biped_env.SimulationData`."""
    import biped_env
    return biped_env.simulate(pd_controller(preset, params), seconds, seed=seed,
                              reset_noise_scale=noise, backend=resolve_backend(backend))


@dataclass
class Walk:
    """A closed-loop run: ``time`` walked (s) before a fall or the end, ``distance`` (m)
    of the torso, mean ``speed`` (m/s) over the run, ``fell``."""
    time: float
    distance: float
    speed: float
    fell: bool


def walk(policy: Any, seconds: float, seed: int | None = None, backend: str | None = None,
         noise: float = 5e-3, **env_kwargs: Any) -> Walk:
    """Run ``policy`` (SB3 ``predict``) from the report's initial state on flat ground
    (``seed`` None) or from a noisy start; how long and how fast it walked."""
    import biped_env
    data = biped_env.simulate(policy, seconds, seed=seed, reset_noise_scale=noise,
                              backend=resolve_backend(backend), **env_kwargs)
    t = data.duration
    d = float(data.state[-1, 0] - data.state[0, 0])
    return Walk(t, d, d / t if t > 0 else 0.0, bool(data.meta.get("terminated", False)))


class Relabel:
    """A policy for DAgger-style data: applies the learner's moments (blended with the
    expert's by ``beta``) and records the expert's moments (N m) at every state it sees.

    Both controllers run through their direct API (``reset``, ``moments`` in N m), so the
    expert's memory follows the visited states. ``labels`` holds one row per call.
    """

    def __init__(self, learner: ClusteredRegressionController, expert: Any, beta: float = 0.0,
                 max_torque: float = DEFAULT_MAX_TORQUE):
        self.learner, self.expert, self.beta, self.max_torque = learner, expert, beta, max_torque
        self.labels: list[np.ndarray] = []

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float64).reshape(-1)
        if episode_start is not None and np.any(episode_start):
            self.learner.reset()
            self.expert.reset()
            self.labels = []
        m_exp = self.expert.moments(obs)
        m_lrn = self.learner.moments(obs)
        self.labels.append(m_exp)
        m = self.beta * m_exp + (1.0 - self.beta) * m_lrn
        return np.clip(m / self.max_torque, -1.0, 1.0).astype(np.float32), None


def _trimmed_rows(data: Any, trim: float) -> int:
    """Rows kept of a run: all, or all but the last ``trim`` s if it fell."""
    T = len(data)
    if data.meta.get("terminated"):
        T -= int(round(trim / data.st))
    return T


def relabelled_run(learner: ClusteredRegressionController, seconds: float, seed: int | None,
                   backend: str | None, noise: float, beta: float, trim: float,
                   preset: str | None = None, params: str | None = None
                   ) -> tuple[dict[str, Any] | None, float]:
    """One DAgger episode: ``(run, walked)``, the run the states the learner visits with PD's
    moments at them (a data dict: state, controls, robot; the last ``trim`` s before a fall
    left out; None if nothing is left) and the time walked (s)."""
    import biped_env
    policy = Relabel(learner, pd_controller(preset, params), beta, learner.max_torque)
    data = biped_env.simulate(policy, seconds, seed=seed, reset_noise_scale=noise,
                              backend=resolve_backend(backend))
    T = _trimmed_rows(data, trim)
    if T < 2:
        return None, data.duration
    return {"state": data.state[:T], "controls": np.array(policy.labels)[:T], "robot": data.robot}, data.duration


def validate(model: list[LocalModel], dataprop: DataProp, cfg: TeachConfig) -> list[Walk]:
    """Walks of the taught controller: from the report's initial state, then from
    ``validate_starts - 1`` noisy starts (seeds 9001, 9002, ...)."""
    ctrl = ClusteredRegressionController(model, dataprop, cfg.sigma2)
    seeds = [None] + [9000 + k for k in range(1, cfg.validate_starts)]
    return [walk(ctrl, cfg.validate_seconds, s, cfg.backend, cfg.noise) for s in seeds]


def build(cfg: TeachConfig, data: Any = None, log: Callable[[str], Any] = print
          ) -> tuple[list[LocalModel], DataProp, dict[str, Any], Any]:
    """Gather PD data for ``cfg.variant`` and teach; returns ``(model, dataprop, info,
    first_run_data)``, ``info`` saying how the model was made (stored with the model)."""
    cfg = dataclasses.replace(cfg, backend=resolve_backend(cfg.backend))
    cfg.check()
    info: dict[str, Any] = {"config": dataclasses.asdict(cfg)}
    t0 = time.perf_counter()
    if data is None:
        log(f"simulating {cfg.seconds:g} s of PD gait from the report's initial state ({cfg.backend})")
        data = pd_run(cfg.seconds, None, cfg.backend, preset=cfg.pd_preset, params=cfg.pd_params)
    if data.meta.get("terminated"):
        log(f"warning: the PD run fell after {data.duration:.2f} s")
    if cfg.variant == "report":
        model, dataprop = teach(data, cfg.Nop, cfg.n, cfg.epochs, cfg.starti, cfg.stopi, seed=cfg.seed)
        info["elapsed_s"] = time.perf_counter() - t0
        return model, dataprop, info, data

    run_list: list[Any] = [data]
    starts: list[int] = [cfg.starti]
    stops: list[int | None] = [cfg.stopi]
    for k in range(1, cfg.runs):
        d = pd_run(cfg.runs_seconds, k, cfg.backend, cfg.noise, cfg.pd_preset, cfg.pd_params)
        log(f"PD run {k + 1}/{cfg.runs} (reset noise {cfg.noise:g}, seed {k}): "
            f"{'fell after' if d.meta.get('terminated') else 'walked'} {d.duration:.2f} s")
        T = _trimmed_rows(d, cfg.trim)
        if T >= cfg.runs_starti:
            run_list.append(d)
            starts.append(cfg.runs_starti)
            stops.append(T)

    def fit() -> tuple[list[LocalModel], DataProp]:
        return teach_runs(run_list, cfg.Nop, cfg.n, cfg.epochs, starts, stops, seed=cfg.seed)

    model, dataprop = fit()
    if cfg.variant == "runs":
        info["elapsed_s"] = time.perf_counter() - t0
        return model, dataprop, info, data

    v_pd = walk(pd_controller(cfg.pd_preset, cfg.pd_params), cfg.validate_seconds, None,
                cfg.backend).speed
    info["pd_speed"] = v_pd

    def score(walks: list[Walk]) -> tuple[float, float, float]:
        # longest walk from the initial state, then on average, then the speed nearest PD's
        full = [abs(w.speed - v_pd) / abs(v_pd) for w in walks if not w.fell] or [np.inf]
        return walks[0].time, float(np.mean([w.time for w in walks])), -float(np.mean(full))

    walks = validate(model, dataprop, cfg)
    best = (score(walks), 0, model, dataprop)
    rounds = [{"round": 0, "validation_walked": [round(w.time, 2) for w in walks],
               "validation_speed": [round(w.speed, 3) for w in walks]}]
    log(f"runs model: validation walks {rounds[0]['validation_walked']} s")
    beta = cfg.beta
    for it in range(1, cfg.dagger_iters + 1):
        learner = ClusteredRegressionController(model, dataprop, cfg.sigma2)
        walked = []
        for e in range(cfg.dagger_episodes):
            ep_seed = None if e == 0 else 1000 * it + e
            run, t = relabelled_run(learner, cfg.dagger_seconds, ep_seed, cfg.backend, cfg.noise,
                                    beta, cfg.trim, cfg.pd_preset, cfg.pd_params)
            walked.append(round(t, 2))
            if run is not None:
                run_list.append(run)
                starts.append(1)
                stops.append(None)
        model, dataprop = fit()
        walks = validate(model, dataprop, cfg)
        rounds.append({"round": it, "dagger_walked": walked,
                       "validation_walked": [round(w.time, 2) for w in walks],
                       "validation_speed": [round(w.speed, 3) for w in walks]})
        log(f"DAgger round {it}/{cfg.dagger_iters} (beta {beta:g}): episodes walked {walked} s; "
            f"validation walks {rounds[-1]['validation_walked']} s at "
            f"{rounds[-1]['validation_speed']} m/s (PD {v_pd:.3f} m/s)")
        if score(walks) > best[0]:
            best = (score(walks), it, model, dataprop)
        beta *= 0.5
        if cfg.early_stop and all(not w.fell and w.time >= cfg.validate_seconds - 1e-9 for w in walks):
            log(f"every validation walk lasted {cfg.validate_seconds:g} s: no more rounds")
            break
    _, best_round, model, dataprop = best
    log(f"result: the model of round {best_round}")
    info.update(rounds=rounds, best_round=best_round, elapsed_s=time.perf_counter() - t0)
    return model, dataprop, info, data


#: The grid of :func:`table`: (variant, starti, Nop, n, sigma2 values).
TABLE_GRID: tuple[tuple[str, int, int, int, tuple[float, ...]], ...] = (
    *[(v, s, Nop, n, (0.02, 0.05, 0.1)) for v, s in (("report", 2001), ("report", 1), ("runs", 2001))
      for Nop, n in ((10, 6), (20, 8), (40, 10))],
    *[("dagger", 2001, Nop, n, (s2,)) for Nop, n, s2 in
      ((10, 6, 0.05), (20, 8, 0.05), (40, 10, 0.05), (20, 8, 0.02), (20, 8, 0.1))],
)


def table(cfg: TeachConfig, data: Any = None, noisy_starts: int = 5, seconds: float = 60.0,
          grid: Sequence[tuple[str, int, int, int, tuple[float, ...]]] = TABLE_GRID,
          log: Callable[[str], Any] = print) -> list[dict[str, Any]]:
    """Walking time against variant, starti, Nop, n and sigma2 (the rest of ``cfg`` fixed).

    For each row the model is taught as :func:`build` does (DAgger with that sigma2), then
    the controller walks ``seconds`` from the report's initial state and from
    ``noisy_starts`` noisy starts (seeds 501, 502, ...). Returns one dict per row.
    """
    backend = resolve_backend(cfg.backend)
    if data is None:
        data = pd_run(cfg.seconds, None, backend, preset=cfg.pd_preset, params=cfg.pd_params)
    rows = []
    for variant, starti, Nop, n, sigmas in grid:
        built = None
        for s2 in sigmas:
            c = dataclasses.replace(cfg, variant=variant, starti=starti, Nop=Nop, n=n, sigma2=s2,
                                    backend=backend)
            if built is None or variant == "dagger":
                built = build(c, data, log=lambda _: None)
            ctrl = ClusteredRegressionController(built[0], built[1], s2)
            w0 = walk(ctrl, seconds, None, backend)
            noisy = [walk(ctrl, seconds, 500 + k, backend, cfg.noise).time for k in range(1, noisy_starts + 1)]
            row = {"variant": variant, "starti": starti, "Nop": Nop, "n": n, "sigma2": s2,
                   "walked_s": round(w0.time, 2), "speed": round(w0.speed, 3),
                   "noisy_mean_s": round(float(np.mean(noisy)), 1),
                   "noisy_full": sum(t >= seconds - 1e-9 for t in noisy)}
            rows.append(row)
            log(json.dumps(row))
    return rows


def format_table(rows: Sequence[dict[str, Any]], seconds: float = 60.0) -> str:
    """The rows of :func:`table` as a Markdown table."""
    head = ("| variant | starti | Nop | n | sigma2 | walked (s) | speed (m/s) | noisy starts: "
            f"mean walked (s) | noisy starts walking {seconds:g} s |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['starti']} | {r['Nop']} | {r['n']} | {r['sigma2']:g} | "
                     f"{r['walked_s']:g} | {r['speed']:.3f} | {r['noisy_mean_s']:g} | {r['noisy_full']} |")
    return "\n".join(lines)


#: What the report's recipe does on this model (said when ``--variant report`` is chosen).
REPORT_RECIPE_NOTE = (
    "note: the report's recipe (one PD run, teach from row 2001) gives a controller that falls "
    "within seconds from the report's initial state on this model: that state lies far from "
    "every operating point taught from 20 s on, and in closed loop small errors lead to states "
    "PD never visited, where the local linear models extrapolate (behaviour cloning's "
    "compounding error; PD's moments also depend on its references, which the state does not "
    "show). The default variant, dagger, asks PD for its moments at the states the taught "
    "controller visits, and walks.")

_TYPES = {"int": int, "float": float, "str": str, "int | None": int, "str | None": str}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.teach_default",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(TeachConfig):
        kind = _TYPES[str(f.type)]
        kwargs: dict[str, Any] = {"type": kind, "default": f.default, "help": f.metadata["help"]}
        if f.name == "variant":
            kwargs["choices"] = VARIANTS
        ap.add_argument("--" + f.name.replace("_", "-"), dest=f.name, **kwargs)
    ap.add_argument("--data", type=str, default=None, help="recorded PD data for the first run")
    ap.add_argument("--data-out", type=str, default=None, help="save the first run's PD data here")
    ap.add_argument("--out", type=str, default=str(DEFAULT_MODEL_FILE), help="model file (.npz or .mat)")
    ap.add_argument("--mat", action="store_true", help="also write the model as .mat beside --out")
    ap.add_argument("--check", type=float, default=0.0, help="then walk this long (s) beside PD")
    ap.add_argument("--table", action="store_true",
                    help="instead of writing a model, print the table of walking times (TABLE_GRID)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    cfg = TeachConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TeachConfig)})
    try:
        data = None
        if args.data:
            import biped_env
            data = biped_env.load(args.data)
        if args.table:
            print(format_table(table(cfg, data)))
            return 0
        from biped_env.envs.warmup import warm_up
        warm_up(resolve_backend(cfg.backend))  # a cold compile said, and done first
        model, dataprop, info, first = build(cfg, data)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.data_out:
        first.save(args.data_out)
    if cfg.variant == "report":
        print(REPORT_RECIPE_NOTE)
    given = sys.argv[1:] if argv is None else list(argv)
    info["command"] = " ".join(["python -m baselines.teach_default", *given])
    out = save_model(args.out, model, dataprop, info)
    print(f"wrote {out} ({len(model)} local models, n = {[m.n for m in model]})")
    if args.mat:
        print(f"wrote {save_model(Path(args.out).with_suffix('.mat'), model, dataprop, info)}")
    if args.check > 0:
        ctrl = ClusteredRegressionController(model, dataprop, cfg.sigma2)
        backend = resolve_backend(cfg.backend)
        w_cr = walk(ctrl, args.check, backend=backend)
        w_pd = walk(pd_controller(cfg.pd_preset, cfg.pd_params), args.check, backend=backend)
        print(json.dumps({"cr": dataclasses.asdict(w_cr), "pd": dataclasses.asdict(w_pd)}))
    return 0


if __name__ == "__main__":
    from biped_env.util.extras import run_main
    sys.exit(run_main("python -m baselines.teach_default", main))
