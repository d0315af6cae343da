"""The report's simulator window (ch. 4, Fig. 4.1) in matplotlib: ``biped-sim gui``.

:class:`SimulatorWindow` is the report's GUI in one window: at the top the fields of a run,

- **Biped parameters**: the biped parameter file (the report's bipedparams.m; default the
  shipped ``bipedparams.toml``);
- **Additional parameters**: the controller's own file (pdparams.m, crcparams.m: default the
  shipped ``pdparams.toml`` for ``pd``, the shipped model for ``cr``, none for a model file);
- **Controller**: ``pd``, ``cr``, a taught model ``.npz`` / ``.mat`` or an SB3 ``.zip`` (the
  names of :func:`biped_env.tool.cli.load_controller`; the selector beside it fills the field);
- **Simulation length** (s) and an optional **initial state** file (a Save state file; empty:
  the report's initial state);
- **Simulate**, which runs in chunks from the window's timer, so the window stays live, with
  a progress bar, and **Stop**, which ends it early and keeps what was simulated;
- **Data file** with **Load** and **Save** (``.npz`` or ``.mat``);

and below them the viewer of :mod:`biped_env.tool.viewer` on the data simulated or loaded: the
animation, play / pause / stop, the time slider, slow motion, the joint-angle and tip-force
plots and Save state.

Every control is also a method (:meth:`SimulatorWindow.simulate`, :meth:`~SimulatorWindow.stop`,
:meth:`~SimulatorWindow.load`, :meth:`~SimulatorWindow.save`, :meth:`~SimulatorWindow.poll`:
one tick of the timer), so the window can be driven without a display (matplotlib's Agg
backend, whose timers never fire). A first simulation on a cold cache compiles the simulator
(:mod:`biped_env.envs.warmup`) in a background thread while the window says so.

:class:`biped_env.tool.rollout.SimulationRun` is the simulation the window runs: the same
record as :func:`biped_env.simulate`, made a chunk of steps at a time.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from biped_env.tool import simdata
from biped_env.tool.rollout import SimulationRun
from biped_env.tool.simdata import SimulationData

#: Seconds of simulation work per timer tick (the window answers between ticks).
TICK_BUDGET_S = 0.08
#: The timer's period (ms).
TICK_MS = 40
#: The viewer's part of the window (figure fractions: left, bottom, width, height).
VIEWER_REGION = (0.0, 0.0, 1.0, 0.70)
#: The controller selector's entries.
CONTROLLER_CHOICES = ("pd", "cr", "model file")


def default_files() -> dict[str, str]:
    """The shipped parameter files: ``params`` (bipedparams.toml), and per controller name
    the default additional-parameter file where the controllers' package is installed."""
    from biped_env.physics.params import DEFAULTS_FILE
    out = {"params": str(DEFAULTS_FILE)}
    from biped_env.tool.policies import controller_names
    for name, ep in controller_names().items():
        try:
            extra = getattr(ep.load(), "default_extra_file", None)
        except (ImportError, AttributeError):
            continue
        if extra is not None:
            out[name] = str(extra)
    return out


class SimulatorWindow:
    """The report's simulator window; see the module docstring.

    Args:
        params: biped parameter file (default the shipped bipedparams.toml).
        extra: additional parameter file (default that of ``controller``; "" for none).
        controller: ``pd``, ``cr``, a model ``.npz`` / ``.mat`` or an SB3 ``.zip``.
        seconds: simulation length (s).
        initstate: a state file to start from ("" for the report's initial state).
        data_file: the file Load reads and Save writes (.npz or .mat).
        data: a run to show at once (a :class:`SimulationData` or a data file's path).
        state_out: where the viewer's Save state writes (``{t}``: the time).
        seed, max_torque, backend: as ``biped-sim simulate`` takes them.
        figure: a matplotlib figure (default a new pyplot figure, a window where the backend
            has them).
    """

    def __init__(self, params: str | None = None, extra: str | None = None, controller: str = "pd",
                 seconds: float = 10.0, initstate: str = "", data_file: str = "run.npz",
                 data: Any = None, state_out: str = "state_t{t:.2f}.toml", seed: int | None = None,
                 max_torque: float | None = None, backend: str | None = None, figure: Any = None):
        self.defaults = default_files()
        self.seed, self.max_torque, self.backend = seed, max_torque, backend
        self.state_out = state_out
        self.data: SimulationData | None = None
        self.source: str | None = None
        self.viewer: Any = None
        self.run: SimulationRun | None = None
        self.messages: list[str] = []
        self._compiling: threading.Thread | None = None
        self._last_draw = 0.0
        self._syncing_choice = False  # the selector set from the controller field
        if extra is None:
            extra = self.defaults.get(controller, "")
        self._build(figure, params or self.defaults["params"], extra, controller, seconds, initstate,
                    data_file)
        self._timer = self.figure.canvas.new_timer(interval=TICK_MS)
        self._timer.add_callback(self.poll)
        if data is not None:
            self._show_data(data if isinstance(data, SimulationData) else simdata.load(data),
                            None if isinstance(data, SimulationData) else str(data))
        self.say("ready: set the files and the length, then Simulate; or Load a data file")

    # -- layout ---------------------------------------------------------------------------
    def _build(self, figure: Any, params: str, extra: str, controller: str, seconds: float,
               initstate: str, data_file: str) -> None:
        if figure is None:
            import matplotlib.pyplot as plt
            figure = plt.figure(figsize=(13.0, 9.0))
        from matplotlib.patches import Rectangle
        from matplotlib.widgets import Button, RadioButtons, TextBox
        self.figure = fig = figure
        try:
            fig.canvas.manager.set_window_title("Biped simulator")
        except AttributeError:  # no window manager under Agg
            pass
        fig.text(0.02, 0.975, "Biped simulator", fontsize=13, weight="bold", va="center")
        self.fields: dict[str, Any] = {}
        rows = (("params", "Biped parameters", params, 0.935, 0.47),
                ("extra", "Additional parameters", extra, 0.895, 0.47),
                ("controller", "Controller", controller, 0.855, 0.47),
                ("initstate", "Initial state file", initstate, 0.815, 0.47),
                ("data_file", "Data file", data_file, 0.775, 0.25))
        for key, label, value, y, width in rows:
            ax = fig.add_axes((0.17, y - 0.015, width, 0.03))
            self.fields[key] = TextBox(ax, label + " ", initial=str(value))
        ax = fig.add_axes((0.585, 0.775 - 0.015, 0.055, 0.03))
        self.fields["seconds"] = TextBox(ax, "Length (s) ", initial=f"{seconds:g}")
        for box in self.fields.values():
            # a long path stays inside its box instead of running over the widgets beside it
            box.text_disp.set_clip_on(True)
            box.text_disp.set_clip_box(box.ax.bbox)
        self.hint = fig.text(0.645, 0.855, "pd, cr, .npz/.mat, .zip",
                             fontsize=8, color="#555555", va="center")
        self.ax_choice = fig.add_axes((0.70, 0.885, 0.085, 0.075))
        self.ax_choice.set_title("Controller", fontsize=9)
        active = CONTROLLER_CHOICES.index(controller) if controller in CONTROLLER_CHOICES[:2] else 2
        self.choice = RadioButtons(self.ax_choice, CONTROLLER_CHOICES, active=active)
        self.choice.on_clicked(self.choose_controller)
        self.fields["controller"].on_submit(self._on_controller_typed)
        self.buttons: dict[str, Any] = {}
        for key, label, rect in (("load", "Load", (0.43, 0.76, 0.04, 0.03)),
                                 ("save", "Save", (0.475, 0.76, 0.04, 0.03)),
                                 ("simulate", "Simulate", (0.80, 0.905, 0.17, 0.05)),
                                 ("stop", "Stop simulation", (0.80, 0.845, 0.17, 0.045))):
            self.buttons[key] = Button(fig.add_axes(rect), label)
        self.buttons["load"].on_clicked(lambda _e: self.load())
        self.buttons["save"].on_clicked(lambda _e: self.save())
        self.buttons["simulate"].on_clicked(lambda _e: self.simulate())
        self.buttons["stop"].on_clicked(lambda _e: self.stop())
        self.ax_progress = ax = fig.add_axes((0.80, 0.79, 0.17, 0.03))
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xticks([])
        ax.set_yticks([])
        self._bar = Rectangle((0, 0), 0.0, 1.0, color="#4c9a5a")
        ax.add_patch(self._bar)
        self.progress_text = ax.text(0.5, 0.5, "", ha="center", va="center", fontsize=8)
        self.status = fig.text(0.02, 0.727, "", fontsize=9, color="#333333", va="center")
        fig.add_artist(_rule(fig, 0.71))
        self._placeholder = fig.text(0.5, 0.35, "Simulate, or Load a data file, to see the run here",
                                     ha="center", va="center", fontsize=12, color="#777777")

    # -- fields ---------------------------------------------------------------------------
    def field(self, key: str) -> str:
        """The text of a field (params, extra, controller, seconds, initstate, data_file)."""
        return self.fields[key].text.strip()

    def set_field(self, key: str, value: str) -> None:
        self.fields[key].set_val(str(value))

    def choose_controller(self, label: str) -> None:
        """The selector: ``pd`` or ``cr`` fill the controller field and its default additional
        parameters; ``model file`` leaves the field for a model's path, with no additional file."""
        if self._syncing_choice:
            return  # set from the controller field: nothing more to fill in
        if label in ("pd", "cr"):
            if self.field("controller") != label:
                self.set_field("controller", label)
            self.set_field("extra", self.defaults.get(label, ""))
        elif label == "model file":
            if self.field("controller") in ("pd", "cr"):
                self.set_field("controller", "")
            self.set_field("extra", "")
        self.say(f"controller: {self.field('controller') or '(type a model file)'}")

    def _on_controller_typed(self, text: str) -> None:
        # a name typed by hand: its default additional parameters replace the other name's
        text = text.strip()
        if text in ("pd", "cr") and self.field("extra") in (self.defaults.get("pd"), self.defaults.get("cr"), ""):
            self.set_field("extra", self.defaults.get(text, ""))
        labels = [lab.get_text() for lab in self.choice.labels]
        want = text if text in ("pd", "cr") else "model file"
        if self.choice.value_selected != want and text:
            self._syncing_choice = True
            try:
                self.choice.set_active(labels.index(want))
            finally:
                self._syncing_choice = False

    def say(self, text: str) -> None:
        """Show a line in the status bar (and keep it in :attr:`messages`)."""
        self.messages.append(text)
        self.status.set_text(text)
        self.figure.canvas.draw_idle()

    # -- simulate -------------------------------------------------------------------------
    def _seconds(self) -> float:
        """The length field, checked: ``ValueError`` with the reason."""
        try:
            seconds = float(self.field("seconds"))
        except ValueError:
            raise ValueError(f"the length must be a number of seconds, got {self.field('seconds')!r}") from None
        if not (np.isfinite(seconds) and seconds > 0):
            raise ValueError(f"the length must be a positive number of seconds, got {seconds:g}")
        if not self.field("controller"):
            raise ValueError("give a controller: pd, cr, a model .npz/.mat or an SB3 .zip")
        return seconds

    def _request(self) -> dict[str, Any]:
        """The run the fields describe, checked: ``ValueError`` with the reason. It builds
        an env and the controller: on a cold cache only after the compile."""
        from biped_env.tool.cli import CommandError, prepare_run
        seconds = self._seconds()
        controller = self.field("controller")
        extra = self.field("extra") or None
        if Path(controller).suffix.lower() in (".zip", ".npz", ".mat") and extra in (
                self.defaults.get("pd"), self.defaults.get("cr")):
            extra = None  # a model file is the whole controller: the names' defaults do not apply
        try:
            policy, kw, init = prepare_run(controller, params=self.field("params") or None,
                                           extra=extra,
                                           initstate=self.field("initstate") or None,
                                           max_torque=self.max_torque, backend=self.backend)
        except CommandError as exc:
            raise ValueError(str(exc)) from None
        # the record names the controller as biped-sim simulate does (teach reads it back)
        label = controller if extra in (None, self.defaults.get(controller)) else f"{controller} --extra {extra}"
        return {"policy": policy, "seconds": seconds, "env_kwargs": kw, "controller": label,
                "t0": 0.0 if init is None else float(init["t"])}

    @property
    def busy(self) -> bool:
        """A simulation (or the simulator's compile) is under way."""
        return self.run is not None or self._compiling is not None

    def simulate(self) -> bool:
        """Start a simulation as the fields say; False (and the reason in the status bar) if
        they are wrong or one is under way. It goes on from the timer (:meth:`poll`)."""
        if self.busy:
            self.say("a simulation is under way: Stop it first")
            return False
        try:
            self._seconds()
        except ValueError as exc:
            self.say(f"cannot simulate: {exc}")
            return False
        from biped_env.envs import warmup
        if warmup.needs_compile(self.backend or "compiled"):
            # the compile holds no lock the window needs: it runs beside the window's events
            self.say(warmup.compile_notice())
            self._compiling = threading.Thread(target=warmup.warm_up, kwargs={"log": None}, daemon=True)
            self._compiling.start()
            self._timer.start()
            self._draw_progress(0.0, "compiling")
            return True
        return self._start_run()

    def _start_run(self) -> bool:
        """Check the fields, build the controller and start the run (False: the reason said)."""
        try:
            req = self._request()
            self.run = SimulationRun(req["policy"], req["seconds"], seed=self.seed, **req["env_kwargs"])
        except ValueError as exc:
            self.say(f"cannot simulate: {exc}")
            self._timer.stop()
            return False
        self._timer.start()
        self._draw_progress(0.0, "starting")
        self.run.label = req["controller"]
        self.say(f"simulating {req['seconds']:g} s with {req['controller']}"
                 + (f" from t = {req['t0']:g} s" if req["t0"] else "") + " ...")
        return True

    def poll(self) -> None:
        """One tick of the timer: go on with the compile or the simulation for a moment."""
        if self._compiling is not None:
            if self._compiling.is_alive():
                return
            self._compiling = None
            if not self._start_run():
                return
        run = self.run
        if run is None:
            self._timer.stop()
            return
        try:
            run.advance(budget_s=TICK_BUDGET_S)
        except ValueError as exc:  # a policy giving a bad action
            run.stop()
            self.say(f"simulation stopped: {exc}")
        if run.done:
            self._finish()
            return
        now = time.perf_counter()
        if now - self._last_draw > 0.25:
            self._last_draw = now
            self._draw_progress(run.fraction, f"{run.simulated:.2f} / {run.seconds:g} s")

    def stop(self) -> None:
        """Stop the simulation under way, keeping what was simulated."""
        if self.run is None:
            self.say("no simulation is under way")
            return
        self.run.stop()
        self._finish()

    def _finish(self) -> None:
        run, self.run = self.run, None
        self._timer.stop()
        data = run.result()
        data.meta["controller"] = run.label
        end = ("stopped" if run.stopped else "the simulation diverged" if run.diverged
               else "the robot fell" if run.terminated else "done")
        rate = data.duration / run.wall if run.wall > 0 else float("inf")
        self._draw_progress(run.fraction, f"{data.duration:.2f} / {run.seconds:g} s")
        self._show_data(data, None)
        self.say(f"{end}: simulated {data.duration:.2f} s of {run.seconds:g} s in {run.wall:.2f} s "
                 f"of time used ({rate:.2f}x real time); Save writes it to {self.field('data_file')}")

    def _draw_progress(self, fraction: float, text: str) -> None:
        self._bar.set_width(float(np.clip(fraction, 0.0, 1.0)))
        self.progress_text.set_text(text)
        self.figure.canvas.draw_idle()

    # -- data -----------------------------------------------------------------------------
    def _show_data(self, data: SimulationData, source: str | None) -> None:
        from biped_env.tool.viewer import Viewer
        if self.viewer is not None:
            self.viewer.remove()
        self._placeholder.set_visible(False)
        self.data, self.source = data, source
        self.viewer = Viewer(data, state_out=self.state_out, source=source, figure=self.figure,
                             region=VIEWER_REGION)
        self.figure.canvas.draw_idle()

    def load(self, path: str | None = None) -> bool:
        """Load a data file (default the Data file field) into the viewer."""
        path = path or self.field("data_file")
        if self.busy:
            self.say("a simulation is under way: Stop it first")
            return False
        try:
            data = simdata.load(path)
        except (ValueError, OSError) as exc:
            self.say(f"not loaded: {exc}")
            return False
        self._show_data(data, str(path))
        self.say(f"loaded {path}: {data.duration:.2f} s, {len(data)} samples "
                 f"({data.meta.get('controller', 'unknown controller')})")
        return True

    def save(self, path: str | None = None) -> bool:
        """Save the data shown (default to the Data file field), .npz or .mat."""
        path = path or self.field("data_file")
        if self.data is None:
            self.say("nothing to save: Simulate or Load first")
            return False
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self.data.save(path)
        except (ValueError, OSError) as exc:
            self.say(f"not saved: {exc}")
            return False
        self.source = str(path)
        if self.viewer is not None:
            self.viewer.source = str(path)
        self.say(f"data written to {path}")
        return True

    def show(self) -> None:
        """Open the window (blocks until it is closed)."""
        import matplotlib.pyplot as plt
        plt.show()


def _rule(fig: Any, y: float) -> Any:
    """A thin line across the window at height ``y`` (figure fraction)."""
    from matplotlib.lines import Line2D
    return Line2D([0.01, 0.99], [y, y], transform=fig.transFigure, color="#bbbbbb", lw=0.8)


__all__ = ["SimulatorWindow", "SimulationRun", "default_files"]
