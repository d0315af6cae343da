"""Teach the shipped clustered-regression model from PD gait data (the report's 5.2).

The report's recipe: simulate the PD-controlled biped for about 100 s, then
``[model, dataprop] = teach(data)`` and save it (pdmodel.mat). This command does that and
writes ``baselines/pdmodel.npz`` (and, with ``--mat``, the same model as a .mat file):

    python -m baselines.teach_default                       # the report's recipe
    python -m baselines.teach_default --variant dagger ...  # see "Variants" below

Variants (``--variant``); ``teach`` itself is always the report's, the variants only choose
the data it is given:

- ``report``: one PD run of ``--seconds`` from the report's initial state,
  ``teach(data, Nop, n, epochs, starti, stopi)``.
- ``runs``: the same run plus ``--runs - 1`` PD runs from the initial state with the env's
  reset noise (uniform, half-width ``--noise``, seeds 1, 2, ...), pooled by
  :func:`baselines.cr.teach_runs` (``--starti`` applies to the first run; the noisy runs
  are used from ``--runs-starti``).
- ``dagger``: the ``runs`` model, then ``--dagger-iters`` rounds of DAgger-style
  relabelling: the taught controller walks (from the initial state and from
  ``--dagger-episodes - 1`` noisy starts, ``--dagger-seconds`` each or until it falls),
  the PD controller watches the same states (its memory following them) and its moments at
  those states become new teaching data (the last ``--dagger-trim`` s before a fall are
  left out); the model is taught again from all data so far. With ``--beta`` > 0 the
  applied moments are ``beta * PD + (1 - beta) * taught`` (beta halves each round).

After teaching, ``--check SECONDS`` runs the taught controller from the report's initial
state on flat ground beside PD and prints both walking times and mean speeds.
``--data FILE`` reuses recorded PD data (:func:`biped_env.load`) for the first run;
``--data-out FILE`` saves the first run's data.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .cr import (DEFAULT_MODEL_FILE, DEFAULT_SIGMA2, ClusteredRegressionController, DataProp,
                 LocalModel, save_model, teach, teach_runs)


def best_backend() -> str:
    """The fastest simulator backend available ("compiled" where it exists)."""
    from biped_env.simulator import Simulator
    return "compiled" if "compiled" in Simulator.BACKENDS else "reference"


def pd_run(seconds: float, seed: int | None = None, backend: str | None = None,
           noise: float = 5e-3) -> Any:
    """Simulate the PD controller for ``seconds`` (s): from the report's initial state
    (``seed`` None) or with the env's reset noise of half-width ``noise`` drawn with
    ``seed``. Returns :class:`biped_env.SimulationData`."""
    import biped_env
    from .pd import PDController
    return biped_env.simulate(PDController(), seconds, seed=seed, reset_noise_scale=noise,
                              backend=backend or best_backend())


@dataclass
class Walk:
    """A closed-loop run: ``time`` walked (s) before a fall or the end, ``distance`` (m)
    of the torso, mean ``speed`` (m/s), ``fell``."""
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
                              backend=backend or best_backend(), **env_kwargs)
    return _walk_of(data)


def _walk_of(data: Any) -> Walk:
    t = data.duration
    d = float(data.state[-1, 0] - data.state[0, 0])
    return Walk(t, d, d / t if t > 0 else 0.0, bool(data.meta.get("terminated", False)))


class Relabel:
    """A policy for DAgger-style data: applies the learner's moments (blended with the
    expert's by ``beta``) and records the expert's moments (N m) at every state it sees.

    Both controllers are run through their direct API (``reset``, ``moments`` in N m) so the
    expert's memory follows the visited states. ``labels`` holds one row per call.
    """

    def __init__(self, learner: ClusteredRegressionController, expert: Any, beta: float = 0.0,
                 max_torque: float = 50.0):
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


def relabelled_run(learner: ClusteredRegressionController, seconds: float, seed: int | None,
                   backend: str | None, noise: float, beta: float, trim: float) -> dict[str, Any] | None:
    """One DAgger episode: the states the learner visits with PD's moments at them, as a
    data dict (state, controls, robot), the last ``trim`` s before a fall left out (None if
    nothing is left)."""
    import biped_env
    from .pd import PDController
    policy = Relabel(learner, PDController(), beta, learner.max_torque)
    data = biped_env.simulate(policy, seconds, seed=seed, reset_noise_scale=noise,
                              backend=backend or best_backend())
    labels = np.array(policy.labels)
    T = len(data)
    if data.meta.get("terminated"):
        T -= int(round(trim / data.st))
    if T < 2:
        return None
    return {"state": data.state[:T], "controls": labels[:T], "robot": data.robot,
            "walked": data.duration, "fell": bool(data.meta.get("terminated"))}


def build(variant: str = "report", seconds: float = 100.0, Nop: int = 20, n: int = 8,
          epochs: int = 10, starti: int = 2001, stopi: int | None = None, seed: int = 0,
          runs: int = 5, runs_seconds: float | None = None, runs_starti: int = 1,
          noise: float = 5e-3, dagger_iters: int = 3, dagger_episodes: int = 3,
          dagger_seconds: float = 30.0, dagger_trim: float = 0.3, beta: float = 0.0,
          sigma2: float = DEFAULT_SIGMA2, backend: str | None = None, data: Any = None,
          log: Any = print) -> tuple[list[LocalModel], DataProp, dict[str, Any], Any]:
    """Gather PD data for ``variant`` and teach; returns ``(model, dataprop, info,
    first_run_data)``, ``info`` saying how the model was made (stored with the model)."""
    if variant not in ("report", "runs", "dagger"):
        raise ValueError(f"variant must be report, runs or dagger, got {variant!r}")
    backend = backend or best_backend()
    info: dict[str, Any] = {"variant": variant, "seconds": seconds, "Nop": Nop, "n": n,
                            "epochs": epochs, "starti": starti, "stopi": stopi, "seed": seed,
                            "backend": backend}
    t0 = time.perf_counter()
    if data is None:
        log(f"simulating {seconds:g} s of PD gait from the report's initial state ({backend})")
        data = pd_run(seconds, None, backend)
    if data.meta.get("terminated"):
        log(f"warning: the PD run fell after {data.duration:.2f} s")
    if variant == "report":
        model, dataprop = teach(data, Nop, n, epochs, starti, stopi, seed=seed)
        info["elapsed_s"] = time.perf_counter() - t0
        return model, dataprop, info, data

    run_list: list[Any] = [data]
    starts: list[int] = [starti]
    stops: list[int | None] = [stopi]
    rs = seconds if runs_seconds is None else runs_seconds
    for k in range(1, runs):
        log(f"PD run {k + 1}/{runs}: {rs:g} s, reset noise {noise:g}, seed {k}")
        d = pd_run(rs, k, backend, noise)
        if d.meta.get("terminated"):
            log(f"  (fell after {d.duration:.2f} s)")
        if len(d) >= runs_starti:
            run_list.append(d)
            starts.append(runs_starti)
            stops.append(None)
    info.update(runs=runs, runs_seconds=rs, runs_starti=runs_starti, noise=noise)
    model, dataprop = teach_runs(run_list, Nop, n, epochs, starts, stops, seed=seed)
    if variant == "runs":
        info["elapsed_s"] = time.perf_counter() - t0
        return model, dataprop, info, data

    info.update(dagger_iters=dagger_iters, dagger_episodes=dagger_episodes,
                dagger_seconds=dagger_seconds, dagger_trim=dagger_trim, beta=beta, sigma2=sigma2,
                dagger_walked=[])
    b = beta
    for it in range(dagger_iters):
        learner = ClusteredRegressionController(model, dataprop, sigma2)
        walked = []
        for e in range(dagger_episodes):
            ep_seed = None if e == 0 else 1000 * (it + 1) + e
            d = relabelled_run(learner, dagger_seconds, ep_seed, backend, noise, b, dagger_trim)
            if d is None:
                continue
            walked.append(round(d["walked"], 2))
            run_list.append(d)
            starts.append(1)
            stops.append(None)
        info["dagger_walked"].append(walked)
        log(f"DAgger round {it + 1}/{dagger_iters} (beta {b:g}): taught controller walked {walked} s")
        model, dataprop = teach_runs(run_list, Nop, n, epochs, starts, stops, seed=seed)
        b *= 0.5
    info["elapsed_s"] = time.perf_counter() - t0
    return model, dataprop, info, data


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.teach_default",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--variant", choices=("report", "runs", "dagger"), default="report",
                    help="which data teach gets (see the module docstring)")
    ap.add_argument("--seconds", type=float, default=100.0, help="length of the first PD run (s)")
    ap.add_argument("--Nop", type=int, default=20, help="operating points (local models)")
    ap.add_argument("--n", type=int, default=8, help="latent variables per local model")
    ap.add_argument("--epochs", type=int, default=10, help="clustering iterations")
    ap.add_argument("--starti", type=int, default=2001, help="first row of the first run (1-based)")
    ap.add_argument("--stopi", type=int, default=None, help="last row of the first run (1-based)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the clustering")
    ap.add_argument("--runs", type=int, default=5, help="PD runs for the runs/dagger variants")
    ap.add_argument("--runs-seconds", type=float, default=None, help="length of the noisy PD runs (s)")
    ap.add_argument("--runs-starti", type=int, default=1, help="first row used of the noisy runs")
    ap.add_argument("--noise", type=float, default=5e-3, help="reset noise half-width")
    ap.add_argument("--dagger-iters", type=int, default=3, help="DAgger rounds")
    ap.add_argument("--dagger-episodes", type=int, default=3, help="episodes per DAgger round")
    ap.add_argument("--dagger-seconds", type=float, default=30.0, help="length of a DAgger episode (s)")
    ap.add_argument("--dagger-trim", type=float, default=0.3, help="seconds before a fall left out")
    ap.add_argument("--beta", type=float, default=0.0, help="share of PD in the applied moments")
    ap.add_argument("--sigma2", type=float, default=DEFAULT_SIGMA2, help="averaging width for DAgger and --check")
    ap.add_argument("--backend", type=str, default=None, help="simulator backend (default: fastest)")
    ap.add_argument("--data", type=str, default=None, help="recorded PD data for the first run")
    ap.add_argument("--data-out", type=str, default=None, help="save the first run's PD data here")
    ap.add_argument("--out", type=str, default=str(DEFAULT_MODEL_FILE), help="model file (.npz or .mat)")
    ap.add_argument("--mat", action="store_true", help="also write the model as .mat beside --out")
    ap.add_argument("--check", type=float, default=0.0, help="then walk this long (s) beside PD")
    args = ap.parse_args(argv)

    data = None
    if args.data:
        import biped_env
        data = biped_env.load(args.data)
    try:
        model, dataprop, info, first = build(
            args.variant, args.seconds, args.Nop, args.n, args.epochs, args.starti, args.stopi,
            args.seed, args.runs, args.runs_seconds, args.runs_starti, args.noise,
            args.dagger_iters, args.dagger_episodes, args.dagger_seconds, args.dagger_trim,
            args.beta, args.sigma2, args.backend, data)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.data_out:
        first.save(args.data_out)
    info["command"] = "python -m baselines.teach_default " + " ".join(sys.argv[1:] if argv is None else argv)
    out = save_model(args.out, model, dataprop, info)
    print(f"wrote {out} ({len(model)} local models, n = {[m.n for m in model]})")
    if args.mat:
        mat = save_model(Path(args.out).with_suffix(".mat"), model, dataprop, info)
        print(f"wrote {mat}")
    if args.check > 0:
        from .pd import PDController
        cr = ClusteredRegressionController(model, dataprop, args.sigma2)
        w_cr = walk(cr, args.check, backend=args.backend)
        w_pd = walk(PDController(), args.check, backend=args.backend)
        print(json.dumps({"cr": w_cr.__dict__, "pd": w_pd.__dict__}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
