"""``biped-sim``: the report's simulation tool (ch. 4, 5) on the command line.

    biped-sim simulate --controller pd --seconds 10 [--params FILE] [--extra FILE]
                       [--initstate state.toml] [--out run.npz]
    biped-sim view run.npz                        # the interactive viewer
    biped-sim video run.npz --out run.gif [--slow 2]
    biped-sim picture run.npz --out gait.png      # a still: stroboscopic stick figures
    biped-sim state run.npz --at 2.5 --out state.toml
    biped-sim teach run.npz --out model.npz       # the clustered-regression teach
    biped-sim demo                                # PD gait, 20 s: data, GIF and gait metrics
    biped-sim gui                                 # the report's simulator window

Controllers (``--controller``) are named as every tool names a policy
(:mod:`biped_env.tool.policies`): ``pd``, ``pd-PRESET``, ``cr`` (the entry-point group
``biped_env.controllers``, so that this package never imports the controllers' package
itself), ``module:Class``, an SB3 model ``.zip`` (with its VecNormalize statistics and, in a
training run's folder, its config) or a taught clustered-regression model (``.npz`` /
``.mat``). ``--extra FILE`` is the counterpart of the report's "Additional parameters" file
(pdparams.m, crcparams.m), given to the controller.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

import numpy as np

from biped_env.tool.backend import backend_choices, resolve_backend


class CommandError(Exception):
    """An error the user can act on: printed without a traceback, exit status 2."""


def _require(module: str, what: str) -> Any:
    """``module`` imported, or a :class:`CommandError` naming the extra that installs it."""
    from biped_env.util.extras import MissingExtra, require
    try:
        return require(module, what)
    except MissingExtra as exc:
        raise CommandError(str(exc)) from None


#: Output files each command writes: option -> (suffixes, what it is).
DATA_SUFFIXES = (".npz", ".mat")


def check_output(path: str | Path, suffixes: Sequence[str], what: str) -> Path:
    """An output path checked before any work: its type is one of ``suffixes`` and its
    folder exists (made where missing) and is not a file. ``CommandError`` otherwise."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise CommandError(f"{path}: unknown {what} type {path.suffix or '(none)'!r}; use "
                           f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise CommandError(f"{path}: is a folder; give a file name for the {what}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"{path}: cannot make its folder ({exc.strerror or exc})") from None
    return path


# -- controllers ------------------------------------------------------------------------------
def load_controller(spec: str, env: Any, extra: str | None = None) -> Any:
    """The policy named by ``spec`` (:func:`biped_env.tool.policies.load_policy`), built for
    ``env``; ``CommandError`` for a bad name or file."""
    from biped_env.tool.policies import load_policy
    try:
        return load_policy(spec, env, extra)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


# -- shared helpers ---------------------------------------------------------------------------
def _load_data(path: str):
    from biped_env.tool.simdata import load
    try:
        return load(path)
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if getattr(args, "params", None):
        if not Path(args.params).is_file():
            raise CommandError(f"{args.params}: no such parameter file")
        kw["params_file"] = args.params
    if getattr(args, "max_torque", None) is not None:
        kw["max_torque"] = args.max_torque
    if getattr(args, "backend", None):
        kw["backend"] = args.backend
    return kw


def prepare_run(controller: str, params: str | None = None, extra: str | None = None,
                initstate: str | None = None, max_torque: float | None = None,
                backend: str | None = None, log: Any = print) -> tuple[Any, dict[str, Any], Any]:
    """What a run needs, checked: ``(policy, env_kwargs, initstate)`` for the ``controller``
    spec with its ``extra`` file, the biped parameter file ``params``, a state file
    ``initstate`` (its dict, with ``t``, or None), ``max_torque`` and ``backend``. The
    compiled simulator is loaded (or compiled, said through ``log``) first, so that a run's
    timing leaves it out. ``CommandError`` for anything wrong."""
    from biped_env.envs.env import FiveLinkBipedEnv
    from biped_env.tool.statefile import read_state
    from biped_env.envs.warmup import warm_up

    ns = argparse.Namespace(params=params, max_torque=max_torque, backend=backend)
    kw = _env_kwargs(ns)
    from biped_env.tool.policies import run_env_kwargs
    try:
        kept = run_env_kwargs(controller)   # what the policy observes, its moment scale
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if "max_torque" in kw:
        kept.pop("max_torque", None)   # the one given here wins
    kw.update(kept)
    init = None
    if initstate:
        try:
            init = read_state(initstate)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        kw["initstate"] = init
    if extra and not Path(extra).is_file():
        raise CommandError(f"{extra}: no such file (additional parameters, --extra)")
    warm_up(resolve_backend(kw.get("backend")), log=log)
    try:
        probe_kw = dict(kw)
        if init is not None:
            probe_kw["initstate"] = {k: v for k, v in init.items() if k != "t"}
        probe = FiveLinkBipedEnv(**probe_kw)  # the env the controller is built for
    except ValueError as exc:
        raise CommandError(f"bad parameters: {exc}") from None
    try:
        policy = load_controller(controller, probe, extra or None)
    finally:
        probe.close()
    return policy, kw, init


def run_simulation(args: argparse.Namespace, out: str | None) -> Any:
    """Build the env's kwargs and the controller from ``args``, simulate, save, report."""
    from biped_env.tool.simdata import simulate

    if out:
        check_output(out, DATA_SUFFIXES, "data file")
    policy, kw, initstate = prepare_run(args.controller, args.params, args.extra, args.initstate,
                                        args.max_torque, args.backend)
    t0 = 0.0 if initstate is None else initstate["t"]
    print(f"simulating {args.seconds:g} s with {args.controller}"
          + (f" from {args.initstate} (t = {t0:g} s)" if initstate else "") + " ...", flush=True)
    world = None
    try:
        for name in ("terrain", "randomize", "pushes"):
            value = getattr(args, name, None)
            if value is not None:
                kw[name] = value if (name == "terrain" and not value.lstrip().startswith("{")) \
                    else json.loads(value)
        if getattr(args, "world", None):
            world = _load_data(args.world).meta.get("world")
            if not world:
                raise CommandError(f"{args.world}: the run has no world records to replay")
        data = simulate(policy, args.seconds, seed=args.seed, progress=not args.no_progress,
                        world=world, **kw)
    except json.JSONDecodeError as exc:
        raise CommandError(f"--terrain, --randomize, --pushes: not valid JSON: {exc}") from None
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    wall = float(data.meta.get("wall_time_s", 0.0))  # the stepping only: no setup, no compile
    data.meta["policy"] = data.meta.get("controller")
    data.meta["controller"] = f"{args.controller}" + (f" --extra {args.extra}" if args.extra else "")
    simulated = data.duration
    end = "the robot fell" if data.meta.get("terminated") else "done"
    if data.meta.get("diverged"):
        end = "the simulation diverged"
    print(f"{end}: simulated {simulated:.2f} s of {args.seconds:g} s ({len(data)} samples) "
          f"in {wall:.2f} s of time used ({simulated / wall if wall > 0 else math.inf:.2f}x real time)")
    if out:
        try:
            data.save(out)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        print(f"data written to {out}")
    return data


# -- commands ---------------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    run_simulation(args, args.out)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    matplotlib = _require("matplotlib", "the viewer")
    if args.snapshot is not None:
        check_output(args.snapshot, (".png", ".svg", ".pdf", ".jpg"), "snapshot")
    from biped_env.tool import viewer
    data = _load_data(args.data)
    if args.snapshot is None and not viewer.is_interactive_backend(matplotlib.get_backend()):
        raise CommandError(f"the matplotlib backend {matplotlib.get_backend()!r} cannot open a window "
                           f"(no display?); use --snapshot FILE.png to draw the viewer to a file")
    v = viewer.Viewer(data, state_out=args.state_out, source=args.data)
    if args.at is not None:
        try:
            v.set_time(args.at)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
    if args.snapshot is not None:
        from biped_env.util.atomic import atomic_path
        with atomic_path(args.snapshot) as tmp:
            v.figure.savefig(tmp, dpi=args.dpi)
        print(f"viewer drawn to {args.snapshot}")
        return 0
    v.show()
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    out = check_output(args.out, (".gif", ".mp4"), "video")
    _require("PIL", "drawing video frames")
    if out.suffix.lower() == ".mp4":
        _require("imageio", "writing .mp4")
        _require("imageio_ffmpeg", "writing .mp4")
    from biped_env.tool import video
    data = _load_data(args.data)
    try:
        info = video.write_video(data, args.out, slow=args.slow, fps=args.fps, width=args.width,
                                 height=args.height, start=args.start, stop=args.stop,
                                 progress=not args.no_progress)
    except (ValueError, video.VideoError) as exc:
        raise CommandError(str(exc)) from None
    print(f"video written to {args.out}: {info['frames']} frames at {info['fps']:g} fps, "
          f"{info['seconds']:.2f} s of simulation" + (f", {args.slow:g}x slow motion" if args.slow != 1 else ""))
    return 0


def cmd_picture(args: argparse.Namespace) -> int:
    check_output(args.out, (".png", ".svg", ".pdf", ".jpg"), "picture")
    _require("matplotlib", "the picture")
    from biped_env.tool import viewer
    data = _load_data(args.data)
    try:
        viewer.gait_picture(data, args.out, start=args.start, stop=args.stop, every=args.every,
                            dpi=args.dpi)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    print(f"picture written to {args.out}")
    return 0


def cmd_state(args: argparse.Namespace) -> int:
    from biped_env.tool.statefile import write_state
    check_output(args.out, (".toml",), "state file")
    data = _load_data(args.data)
    try:
        state = data.state_at(args.at)
        write_state(args.out, state, source=args.data)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    print(f"state at t = {state['t']:.4g} s (sample {data.index_at(args.at)}) written to {args.out}")
    return 0


#: The entry-point group of the tool's commands that the controllers' package provides: ``teach``
#: (a module with TeachConfig, build, save_model and REPORT_RECIPE_NOTE) and ``gait_metrics``.
TOOLS_GROUP = "biped_env.tools"


def _tool_attr(name: str, attr: str | None, what: str) -> Any:
    """The entry point ``name`` of :data:`TOOLS_GROUP` (its ``attr``), loaded on use; a clear
    error where the package that provides it is missing."""
    from importlib.metadata import entry_points
    eps = {ep.name: ep for ep in entry_points(group=TOOLS_GROUP)}
    try:
        if name not in eps:
            raise ImportError(f"no entry point {name!r} in the group {TOOLS_GROUP}")
        obj = eps[name].load()
        return obj if attr is None else getattr(obj, attr)
    except (ImportError, AttributeError) as exc:
        raise CommandError(f"{what} needs the controllers' package ({exc}); install the project with "
                           f"its baselines package (pip install -e .)") from None


def _teacher_of(data: Any, pd_params: str | None) -> str | None:
    """The PD constants file of the run ``data`` came from (None: the shipped constants),
    for the variants that ask PD again; ``CommandError`` where the run was not PD's."""
    if pd_params is not None:
        if not Path(pd_params).is_file():
            raise CommandError(f"{pd_params}: no such file (--pd-params)")
        return pd_params
    made_by = str(data.meta.get("controller", "pd")).split()
    if not made_by or made_by[0] != "pd":
        raise CommandError(f"this data was made by {' '.join(made_by) or 'an unknown controller'!r}, "
                           f"not by pd: the dagger and runs variants ask the PD controller that "
                           f"made it; give its constants with --pd-params FILE, or use --variant report")
    if "--extra" in made_by:
        extra = made_by[made_by.index("--extra") + 1:]
        if extra and Path(extra[0]).is_file():
            return extra[0]
        raise CommandError(f"the PD run used the constants {' '.join(extra)!r}, which are not found; "
                           f"give them with --pd-params FILE")
    return None


def cmd_teach(args: argparse.Namespace) -> int:
    check_output(args.out, (".npz", ".mat"), "model file")
    data = _load_data(args.data)
    TeachConfig = _tool_attr("teach", "TeachConfig", "teach")
    build = _tool_attr("teach", "build", "teach")
    save_model = _tool_attr("teach", "save_model", "teach")
    stopi = args.stopi
    pd_params = None if args.variant == "report" else _teacher_of(data, args.pd_params)
    cfg = TeachConfig(variant=args.variant, Nop=args.Nop, n=args.n, epochs=args.epochs,
                         starti=args.starti, stopi=stopi, seed=args.seed, pd_preset=None,
                         pd_params=pd_params, backend=args.backend)
    print(f"teaching from {args.data} ({len(data)} samples, variant {args.variant}): Nop={args.Nop}, "
          f"n={args.n}, epochs={args.epochs}, starti={args.starti}, "
          f"stopi={stopi if stopi else 'end'} ...", flush=True)
    if args.variant == "report":
        print(_tool_attr("teach", "REPORT_RECIPE_NOTE", "teach"), flush=True)
    else:
        from biped_env.envs.warmup import warm_up
        warm_up(resolve_backend(args.backend))
        print(f"the {args.variant} variant simulates PD and the taught controller on the way "
              f"(about {'2 to 4 min' if args.variant == 'dagger' else '30 s'})", flush=True)
    wall = time.perf_counter()
    try:
        model, dataprop, info, _ = build(cfg, data, log=print)
    except ValueError as exc:
        raise CommandError(f"teach: {exc}") from None
    wall = time.perf_counter() - wall
    info.update({"data": str(args.data), "samples": len(data), "variant": args.variant,
                 "command": "biped-sim " + " ".join(args.argv)})
    try:
        save_model(args.out, model, dataprop, info=info)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    print(f"taught {len(model)} local models in {wall:.2f} s; model written to {args.out}")
    print(f"simulate with it: biped-sim simulate --controller {args.out}")
    return 0


#: Gait metrics the demo prints, with units (from baselines.metrics.gait_metrics).
DEMO_METRICS = (("time", "s"), ("distance", "m"), ("speed", "m/s"), ("steps", ""),
                ("step_length", "m"), ("step_period", "s"), ("cadence", "steps/min"),
                ("cost_of_transport", "-"), ("peak_moment", "N m"), ("rms_moment", "N m"),
                ("saturated_fraction", "-"))


def gait_metrics_of(data: Any) -> dict[str, float]:
    """Gait metrics of a run (:func:`baselines.metrics.gait_metrics`, found on use)."""
    from biped_env.envs.env import DEFAULT_MAX_TORQUE
    from biped_env.physics import dynamics
    gait_metrics = _tool_attr("gait_metrics", None, "the gait metrics")
    T = len(data) - 1  # applied holds: the last row's control was never applied
    if T < 1:
        raise CommandError("the run is too short for gait metrics")
    tips = np.array([dynamics.tip_positions(q, data.robot) for q in data.coordinates[:T]])
    rates = np.diff(data.coordinates[:, 3:7], axis=0) / data.st
    total_mass = float(data.robot["m"][0] + 2 * data.robot["m"][1] + 2 * data.robot["m"][2])
    max_torque = float(data.meta.get("max_torque", DEFAULT_MAX_TORQUE))
    return gait_metrics(data.coordinates[:, 0], data.touch[:T], tips[:, [0, 2]], data.controls[:T],
                        rates, data.st, total_mass, data.g, max_torque)


def cmd_gui(args: argparse.Namespace) -> int:
    matplotlib = _require("matplotlib", "the simulator window")
    from biped_env.tool import viewer
    if args.snapshot is not None:
        check_output(args.snapshot, (".png", ".svg", ".pdf", ".jpg"), "snapshot")
    elif not viewer.is_interactive_backend(matplotlib.get_backend()):
        raise CommandError(f"the matplotlib backend {matplotlib.get_backend()!r} cannot open a window "
                           f"(no display?); use --snapshot FILE.png to draw the window to a file")
    if args.data is not None and not Path(args.data).is_file():
        raise CommandError(f"{args.data}: no such data file")
    from biped_env.tool.gui import SimulatorWindow
    try:
        window = SimulatorWindow(params=args.params, extra=args.extra, controller=args.controller,
                                 seconds=args.seconds, initstate=args.initstate or "",
                                 data_file=args.out, data=args.data, state_out=args.state_out,
                                 seed=args.seed, max_torque=args.max_torque, backend=args.backend)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.snapshot is not None:
        from biped_env.util.atomic import atomic_savefig
        atomic_savefig(window.figure, args.snapshot, dpi=args.dpi)
        print(f"simulator window drawn to {args.snapshot}")
        return 0
    window.show()
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    _require("PIL", "the demo's animation")
    from biped_env.tool import video
    out_dir = Path(args.out_dir)
    if args.json:
        check_output(args.json, (".json",), "metrics file")
    check_output(out_dir / "demo.gif", (".gif",), "animation")
    args.extra = args.initstate = args.params = None
    args.seed = None
    data_path = out_dir / "demo.npz"
    gif_path = out_dir / "demo.gif"
    data = run_simulation(args, str(data_path))
    try:
        info = video.write_video(data, gif_path, fps=args.fps, width=args.width, height=args.height,
                                 progress=not args.no_progress)
    except (ValueError, video.VideoError) as exc:
        raise CommandError(str(exc)) from None
    print(f"animation written to {gif_path} ({info['frames']} frames)")
    try:
        m = gait_metrics_of(data)
    except CommandError as exc:
        print(f"gait metrics unavailable: {exc}")
        return 0
    print("gait metrics:")
    for name, unit in DEMO_METRICS:
        if name in m:
            v = m[name]
            text = f"{v:.4g}" if isinstance(v, float) else str(v)
            print(f"  {name:<20} {text:>10} {unit}")
    if args.json:
        from biped_env.util.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps(
            {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in m.items()}, indent=2, default=float))
        print(f"metrics written to {args.json}")
    return 0


# -- argument parsing -------------------------------------------------------------------------
def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return v


def _add_run_options(p: argparse.ArgumentParser, seconds: float) -> None:
    from biped_env.envs.env import DEFAULT_MAX_TORQUE
    p.add_argument("--controller", default="pd",
                   help="pd, pd-PRESET, cr, module:Class, an SB3 model .zip or a taught model .npz/.mat "
                        "(default pd)")
    p.add_argument("--seconds", type=_nonneg, default=seconds, help=f"simulation length (s), default {seconds:g}")
    p.add_argument("--max-torque", type=_positive, default=None,
                   help=f"moment of a full action (N m); default the env's ({DEFAULT_MAX_TORQUE:g}), or a "
                        f"training run's")
    p.add_argument("--backend", choices=backend_choices(), default=None,
                   help="simulator backend; auto (the default): the env's (compiled)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _data_command(sub: Any, name: str, help: str, func: Callable[[argparse.Namespace], int],
                  data: str = "data file (.npz or .mat)") -> argparse.ArgumentParser:
    """A subcommand that reads a run's data file, its first argument."""
    p = sub.add_parser(name, help=help)
    p.add_argument("data", help=data)
    p.set_defaults(func=func)
    return p


def _time_range(p: argparse.ArgumentParser, verb: str) -> None:
    p.add_argument("--start", type=float, default=None, help=f"first time {verb} (s)")
    p.add_argument("--stop", type=float, default=None, help=f"last time {verb} (s)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="biped-sim", description="The five-link biped simulation tool: simulate, view, "
        "animate, save and resume states, teach the clustered-regression controller.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("simulate", help="simulate a controlled run and save its data")
    _add_run_options(p, 10.0)
    p.add_argument("--params", metavar="FILE", help="biped parameter file (TOML laid out as bipedparams.toml)")
    p.add_argument("--extra", metavar="FILE",
                   help="additional parameters for the controller (pdparams.toml for pd, a model for cr)")
    p.add_argument("--initstate", metavar="FILE", help="start from a saved state (biped-sim state, Save state)")
    p.add_argument("--seed", type=int, default=None,
                   help="start with the env's reset noise drawn from this seed (default: exactly initstate)")
    p.add_argument("--out", default="run.npz", help="data file, .npz or .mat (default run.npz)")
    p.add_argument("--terrain", default=None, metavar="SPEC",
                   help='a terrain family (flat, slope, rough, steps, stairs, mixed) or a JSON '
                        'spec, e.g. \'{"family": "slope", "degrees": 3}\'')
    p.add_argument("--randomize", default=None, metavar="JSON",
                   help='domain randomization, e.g. \'{"mass": 0.15, "latency": [0, 2]}\'')
    p.add_argument("--pushes", default=None, metavar="JSON",
                   help='pushes, e.g. \'{"interval": [3, 5], "impulse": [10, 20]}\'')
    p.add_argument("--world", default=None, metavar="DATA",
                   help="replay the world (terrain, randomization, pushes) of a saved run")
    p.set_defaults(func=cmd_simulate)

    p = _data_command(sub, "view", "the interactive viewer of a run", cmd_view)
    p.add_argument("--state-out", default="state_t{t:.2f}.toml",
                   help="where Save state writes; {t} is the time (default state_t{t:.2f}.toml)")
    p.add_argument("--at", type=float, default=None, help="start at this time (s)")
    p.add_argument("--snapshot", metavar="PNG", default=None,
                   help="draw the viewer to this image and exit (no window needed)")
    p.add_argument("--dpi", type=_positive, default=100)

    p = _data_command(sub, "video", "write an animation (.gif or .mp4)", cmd_video)
    p.add_argument("--out", required=True, help="video file: .gif or .mp4")
    p.add_argument("--slow", type=_positive, default=1.0, help="slow-motion factor (2: half speed)")
    p.add_argument("--fps", type=_positive, default=25.0, help="frames per second (default 25)")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    _time_range(p, "shown")
    p.add_argument("--no-progress", action="store_true")

    p = _data_command(sub, "picture", "a still of the gait: stick figures at intervals", cmd_picture)
    p.add_argument("--out", required=True, help="image file (.png, .svg, .pdf)")
    _time_range(p, "drawn")
    p.add_argument("--every", type=_positive, default=0.1, help="time between figures (s), default 0.1")
    p.add_argument("--dpi", type=_positive, default=120)

    p = _data_command(sub, "state", "save the state at a time (the report's Save state)", cmd_state)
    p.add_argument("--at", type=float, required=True, help="time (s); the nearest sample is taken")
    p.add_argument("--out", default="state.toml", help="state file (default state.toml)")

    p = _data_command(sub, "teach", "teach the clustered-regression controller from a run", cmd_teach,
                        data="data file of a PD run (.npz or .mat)")
    p.add_argument("--out", required=True, help="model file, .npz or .mat")
    p.add_argument("--Nop", type=int, default=20, help="operating points (default 20)")
    p.add_argument("--n", type=int, default=8, help="latent variables per local model (default 8)")
    p.add_argument("--epochs", type=int, default=10, help="clustering iterations (default 10)")
    p.add_argument("--starti", type=int, default=2001, help="first row used, 1-based (default 2001)")
    p.add_argument("--stopi", type=int, default=None, help="last row used, 1-based (default: the end)")
    p.add_argument("--seed", type=int, default=0, help="seed of the clustering (default 0)")
    p.add_argument("--variant", choices=("dagger", "runs", "report"), default="dagger",
                   help="dagger (default): teach, then ask PD for its moments where the taught "
                   "controller goes, and teach again, until it walks; runs: add noisy PD runs; "
                   "report: the report's recipe only (falls within seconds on this model)")
    p.add_argument("--pd-params", metavar="FILE", default=None,
                   help="the PD constants the data was made with (default: from the data's record)")
    p.add_argument("--backend", choices=("reference", "compiled"), default=None,
                   help="simulator backend of the dagger and runs variants")

    p = sub.add_parser("gui", help="the report's simulator window: files, simulate, load, save, view")
    _add_run_options(p, 10.0)
    p.add_argument("--params", metavar="FILE", default=None,
                   help="biped parameter file (default the shipped bipedparams.toml)")
    p.add_argument("--extra", metavar="FILE", default=None,
                   help="additional parameters (default the controller's shipped file)")
    p.add_argument("--initstate", metavar="FILE", default=None, help="initial state file")
    p.add_argument("--seed", type=int, default=None, help="reset noise drawn from this seed")
    p.add_argument("--out", default="run.npz", help="the Data file field: what Load and Save use")
    p.add_argument("--data", default=None, help="a data file to show at once")
    p.add_argument("--state-out", default="state_t{t:.2f}.toml", help="where Save state writes")
    p.add_argument("--snapshot", metavar="PNG", default=None, help="draw the window to this image and exit")
    p.add_argument("--dpi", type=_positive, default=100)
    p.set_defaults(func=cmd_gui)

    p = sub.add_parser("demo", help="the PD gait for 20 s: data, GIF and gait metrics")
    _add_run_options(p, 20.0)
    p.add_argument("--out-dir", default=".", help="folder for demo.npz and demo.gif (default .)")
    p.add_argument("--fps", type=_positive, default=25.0)
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``biped-sim``; returns the exit status (2 for a usage or input error)."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    from biped_env.util.extras import as_missing_extra
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"biped-sim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:  # an optional module missing where no check foresaw it
        missing = as_missing_extra(exc, f"biped-sim {args.command}")
        if missing is None:
            raise
        print(f"biped-sim {args.command}: error: {missing}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"biped-sim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
