"""The interactive viewer of a run (the report's GUI, ch. 4), in matplotlib.

:class:`Viewer` shows the animated biped on its ground beside plots of the joint angles and
the tip forces, each with a cursor at the current time, and the report's controls: play,
pause, stop, a time slider, a slow-motion selector (none, 2x, 5x, 10x) and Save state,
which writes the state at the current time as a state file that ``biped-sim simulate
--initstate`` takes (and keeps it in :attr:`Viewer.currentstate`, the report's variable).

Every control is also a method (:meth:`Viewer.play`, :meth:`Viewer.pause`,
:meth:`Viewer.stop`, :meth:`Viewer.set_time`, :meth:`Viewer.set_slow`,
:meth:`Viewer.save_state`), and :meth:`Viewer.advance` moves the animation by an amount of
wall-clock time, so the viewer can be driven without a window (matplotlib's Agg backend).

:func:`gait_picture` draws a still of a run: stick figures at intervals on the ground.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from biped_env.physics import dynamics
from biped_env.tool.statefile import write_state
from biped_env.physics.groundtable import GroundGeometry

#: The slow-motion selector: label -> factor.
SLOW_MOTION = {"none": 1.0, "2x": 2.0, "5x": 5.0, "10x": 10.0}
#: Rows of dynamics.link_points.
TOP, TORSO_COM, HIP, KNEE_L, TIP_L, KNEE_R, TIP_R = range(7)
LEFT_COLOUR, RIGHT_COLOUR, TORSO_COLOUR = "#1f77b4", "#ff7f0e", "#3c4048"
GROUND_COLOUR, GROUND_FILL, CONTACT_COLOUR = "#5c4e3a", "#cdc1aa", "#14aa3c"
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def is_interactive_backend(backend: str) -> bool:
    """True for a matplotlib backend that opens windows."""
    name = str(backend).lower()
    return name not in _NON_INTERACTIVE and not name.startswith("module://matplotlib_inline")


def _ground_height(geom: GroundGeometry, x: float) -> float:
    return geom.height_at(x)   # the model's lookup: the end segments extend


class Viewer:
    """The interactive viewer of a :class:`biped_env.SimulationData`.

    Args:
        data: the run.
        state_out: where Save state writes; ``{t}`` in it is replaced by the time (s), as
            ``str.format`` does (default ``state_t{t:.2f}.toml`` in the working folder).
        source: the data's file name, recorded in saved states.
        fps: animation frames per second while playing.
        view_width: metres of ground in view; the camera follows the hip.
        figure: a matplotlib figure to draw in (default: a new one from pyplot).
        region: ``(left, bottom, width, height)``, the part of the figure the viewer lays
            itself out in (figure fractions; default the whole figure), so that a window can
            hold other controls beside it (:mod:`biped_env.tool.gui`).
    """

    def __init__(self, data: Any, state_out: str = "state_t{t:.2f}.toml", source: str | None = None,
                 fps: float = 25.0, view_width: float = 2.5, figure: Any = None,
                 region: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)):
        if len(data) < 1:
            raise ValueError("the data has no samples")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        self.data = data
        self.state_out = state_out
        self.source = source
        self.fps = float(fps)
        self.view_width = float(view_width)
        self.region = tuple(float(v) for v in region)
        self.currentstate: dict[str, Any] | None = None
        self.saved: list[Path] = []
        self.slow = 1.0
        self.playing = False
        self._index = 0
        self._wall = None
        self._clock: float | None = None  # the animation's continuous time while playing (s)
        self._syncing = False
        # kinematics once, from the generated code
        robot = data.robot
        self._points = np.array([dynamics.link_points(q, robot) for q in data.coordinates])
        self._ground = np.asarray(data.groundp["ground"])
        self._geom = GroundGeometry.from_ground(np.asarray(self._ground, dtype=np.float64))
        self._camera: float | None = None  # x at the centre of the view (m)
        self._background = None
        self._build(figure)
        self._animated = [self._line_left, self._line_right, self._line_torso, self._com, self._contact,
                          self._label, *self._cursors, self.time_text, self.slider.poly,
                          self.slider._handle]
        for a in self._animated:
            a.set_animated(True)
        self.slider.drawon = False  # the slider is drawn with the animated artists
        self._draw_cid = self.figure.canvas.mpl_connect("draw_event", self._on_draw)
        self._timer = self.figure.canvas.new_timer(interval=int(round(1000.0 / self.fps)))
        self._timer.add_callback(self._on_timer)
        self._show(0)

    # -- layout ---------------------------------------------------------------------------
    def _x(self, x: float) -> float:
        return self.region[0] + x * self.region[2]

    def _y(self, y: float) -> float:
        return self.region[1] + y * self.region[3]

    def _axes(self, rect: tuple[float, float, float, float]) -> Any:
        """An axes at ``rect`` in the viewer's region (fractions of the region)."""
        x, y, w, h = rect
        ax = self.figure.add_axes((self._x(x), self._y(y), w * self.region[2], h * self.region[3]))
        self._parts.append(ax)
        return ax

    def _text(self, x: float, y: float, text: str, **kwargs: Any) -> Any:
        t = self.figure.text(self._x(x), self._y(y), text, **kwargs)
        self._parts.append(t)
        return t

    def _build(self, figure: Any) -> None:
        if figure is None:
            import matplotlib.pyplot as plt
            figure = plt.figure(figsize=(12.0, 7.0))
        from matplotlib.widgets import Button, RadioButtons, Slider
        self.figure = fig = figure
        name = self.source or "run"
        try:
            fig.canvas.manager.set_window_title(f"Biped simulator - {name}")
        except AttributeError:  # no window manager under Agg
            pass
        d = self.data
        self._parts: list[Any] = []  # every axes and text made here (see remove)
        gs = fig.add_gridspec(2, 2, left=self._x(0.06), right=self._x(0.98), top=self._y(0.93),
                              bottom=self._y(0.28), width_ratios=(1.15, 1.0), hspace=0.45, wspace=0.22)
        self.ax_anim = ax = fig.add_subplot(gs[:, 0])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        g = self._ground
        ylo = float(g[1].min()) - 5.0
        ax.fill(np.concatenate([g[0], [g[0, -1], g[0, 0]]]), np.concatenate([g[1], [ylo, ylo]]),
                color=GROUND_FILL, zorder=1)
        ax.plot(g[0], g[1], color=GROUND_COLOUR, lw=1.5, zorder=2)
        self._line_left, = ax.plot([], [], "-o", color=LEFT_COLOUR, lw=4, ms=5, zorder=4, label="left")
        self._line_right, = ax.plot([], [], "-o", color=RIGHT_COLOUR, lw=4, ms=5, zorder=3, label="right")
        self._line_torso, = ax.plot([], [], "-", color=TORSO_COLOUR, lw=6, zorder=5)
        self._com, = ax.plot([], [], "o", color="white", mec=TORSO_COLOUR, mew=2, ms=7, zorder=6)
        self._contact, = ax.plot([], [], "o", mfc="none", mec=CONTACT_COLOUR, mew=2, ms=13, zorder=6)
        ax.legend(loc="upper right", fontsize=8)
        self._label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=9)

        self.ax_angles = fig.add_subplot(gs[0, 1])
        for col, name, style in ((2, r"$\alpha$", "-"), (3, r"$\beta_L$", "-"), (4, r"$\beta_R$", "-"),
                                 (5, r"$\gamma_L$", "--"), (6, r"$\gamma_R$", "--")):
            colour = {3: LEFT_COLOUR, 5: LEFT_COLOUR, 4: RIGHT_COLOUR, 6: RIGHT_COLOUR}.get(col, "k")
            self.ax_angles.plot(d.t, d.state[:, col], style, color=colour, lw=1, label=name)
        self.ax_angles.set_ylabel("joint angles (rad)")
        self.ax_angles.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8, ncol=5, frameon=False)
        self.ax_forces = fig.add_subplot(gs[1, 1], sharex=self.ax_angles)
        f = d.tip_forces
        self.ax_forces.plot(d.t, f[:, 1], "-", color=LEFT_COLOUR, lw=1, label=r"$F_{Ly}$")
        self.ax_forces.plot(d.t, f[:, 3], "-", color=RIGHT_COLOUR, lw=1, label=r"$F_{Ry}$")
        self.ax_forces.plot(d.t, f[:, 0], ":", color=LEFT_COLOUR, lw=1, label=r"$F_{Lx}$")
        self.ax_forces.plot(d.t, f[:, 2], ":", color=RIGHT_COLOUR, lw=1, label=r"$F_{Rx}$")
        self.ax_forces.set_ylabel("tip forces (N)")
        self.ax_forces.set_xlabel("t (s)")
        self.ax_forces.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8, ncol=4, frameon=False)
        span = (float(d.t[0]), float(d.t[-1]) if len(d) > 1 else float(d.t[0]) + d.st)
        self.ax_angles.set_xlim(*span)
        self._cursors = [a.axvline(d.t[0], color="crimson", lw=1) for a in (self.ax_angles, self.ax_forces)]
        self._parts += [self.ax_anim, self.ax_angles, self.ax_forces]

        # the report's controls
        self.ax_slider = self._axes((0.1, 0.11, 0.55, 0.035))
        self.slider = Slider(self.ax_slider, "t (s)", span[0], span[1], valinit=span[0],
                             valstep=d.t if len(d) > 1 else None, valfmt="%.2f")
        self.slider.valtext.set_visible(False)
        self.slider.on_changed(self._on_slider)
        self.time_text = self._text(0.67, 0.128, "", fontsize=10, va="center")
        self.buttons = {}
        for k, (key, label) in enumerate((("play", "Play"), ("pause", "Pause"), ("stop", "Stop"),
                                          ("save", "Save state"))):
            bax = self._axes((0.1 + k * 0.12, 0.03, 0.1 if key != "save" else 0.13, 0.05))
            self.buttons[key] = Button(bax, label)
        self.buttons["play"].on_clicked(lambda _e: self.play())
        self.buttons["pause"].on_clicked(lambda _e: self.pause())
        self.buttons["stop"].on_clicked(lambda _e: self.stop())
        self.buttons["save"].on_clicked(lambda _e: self._on_save())
        self.ax_slow = self._axes((0.8, 0.02, 0.09, 0.13))
        self.ax_slow.set_title("Slow motion", fontsize=9)
        self.slow_selector = RadioButtons(self.ax_slow, tuple(SLOW_MOTION), active=0)
        self.slow_selector.on_clicked(self.set_slow)
        self.status = self._text(0.1, 0.175, "", fontsize=9, color="#444444")

    # -- drawing --------------------------------------------------------------------------
    def _show(self, k: int) -> None:
        """Draw sample ``k``; the animation clock restarts from its time."""
        d = self.data
        self._clock = None
        self._index = k = int(np.clip(k, 0, len(d) - 1))
        p = self._points[k]
        self._line_left.set_data(p[[HIP, KNEE_L, TIP_L], 0], p[[HIP, KNEE_L, TIP_L], 1])
        self._line_right.set_data(p[[HIP, KNEE_R, TIP_R], 0], p[[HIP, KNEE_R, TIP_R], 1])
        self._line_torso.set_data(p[[TOP, HIP], 0], p[[TOP, HIP], 1])
        self._com.set_data([p[TORSO_COM, 0]], [p[TORSO_COM, 1]])
        touching = [tip for tip, s in ((TIP_L, d.touch[k, 0]), (TIP_R, d.touch[k, 1])) if s >= 0.5]
        self._contact.set_data(p[touching, 0], p[touching, 1])
        recentred = self._follow(float(p[HIP, 0]))
        t = float(d.t[k])
        self._label.set_text(f"t = {t:.2f} s   x0 = {d.state[k, 0]:.2f} m")
        for c in self._cursors:
            c.set_xdata([t, t])
        self.time_text.set_text(f"{t:.2f}/{float(d.t[-1]):.2f}")
        if not self._syncing and self.slider.val != d.t[k]:
            self._syncing = True
            try:
                self.slider.set_val(float(d.t[k]))
            finally:
                self._syncing = False
        if recentred or self._background is None:
            self.figure.canvas.draw_idle()
        else:
            self._blit()

    def _follow(self, x: float) -> bool:
        """Camera: re-centre on ``x`` (the hip) once it leaves the middle of the view, so that
        most frames only redraw the moving artists. True where the view moved."""
        half = 0.5 * self.view_width
        if self._camera is not None and abs(x - self._camera) <= 0.3 * self.view_width:
            return False
        self._camera = x
        y = _ground_height(self._geom, x)
        self.ax_anim.set_xlim(x - half, x + half)
        self.ax_anim.set_ylim(y - 0.25, y + 1.95)
        return True

    # Blitting: a full draw stores the still background; a frame restores it and draws only
    # the animated artists on it (a full draw of the figure takes a tenth of a second).
    def _on_draw(self, event: Any) -> None:
        # after every full draw (a window's, or savefig's in any format): the animated artists
        # on top, and for the window the background to blit on
        canvas = self.figure.canvas
        if event.canvas is canvas and getattr(canvas, "supports_blit", False):
            self._background = (canvas.copy_from_bbox(self.figure.bbox), self.figure.bbox.bounds)
        for a in self._animated:
            a.draw(event.renderer)

    def _blit(self) -> None:
        canvas = self.figure.canvas
        background, bounds = self._background
        if bounds != self.figure.bbox.bounds:  # resized, or a savefig at another dpi
            self._background = None
            canvas.draw_idle()
            return
        canvas.restore_region(background)
        for a in self._animated:
            self.figure.draw_artist(a)
        canvas.blit(self.figure.bbox)

    # -- state ----------------------------------------------------------------------------
    @property
    def index(self) -> int:
        """The sample shown."""
        return self._index

    @property
    def time(self) -> float:
        """The time shown (s)."""
        return float(self.data.t[self._index])

    def set_time(self, t: float) -> None:
        """Show the sample nearest ``t`` (s); ``ValueError`` outside the data."""
        self._show(self.data.index_at(t))
        self._wall = None

    def _on_slider(self, value: float) -> None:
        if self._syncing:
            return
        self._syncing = True
        try:
            self._show(self.data.index_at(float(value)))
        finally:
            self._syncing = False
        self._wall = None

    def set_slow(self, label: str | float) -> None:
        """Slow-motion factor: a label of :data:`SLOW_MOTION` ("none", "2x", "5x", "10x") or a
        factor >= 1 (1: real time)."""
        if isinstance(label, str):
            if label not in SLOW_MOTION:
                raise ValueError(f"slow motion must be one of {list(SLOW_MOTION)}, got {label!r}")
            factor = SLOW_MOTION[label]
        else:
            factor = float(label)
            if not (np.isfinite(factor) and factor >= 1):
                raise ValueError(f"slow-motion factor must be >= 1, got {label}")
        self.slow = factor
        labels = [lab.get_text() for lab in self.slow_selector.labels]
        for lab, f in SLOW_MOTION.items():
            if f == factor and self.slow_selector.value_selected != lab:
                self.slow_selector.set_active(labels.index(lab))  # calls back here once more
        self._wall = None

    # -- animation ------------------------------------------------------------------------
    def play(self) -> None:
        """Play from the current time (from the start when at the end)."""
        if self._index >= len(self.data) - 1:
            self._show(0)
        self.playing = True
        self._wall = None
        self.status.set_text("playing")
        self._timer.start()

    def pause(self) -> None:
        """Stop the animation at the current time."""
        self.playing = False
        self._timer.stop()
        self.status.set_text("paused")
        self.figure.canvas.draw_idle()

    def stop(self) -> None:
        """Stop the animation and go back to the start."""
        self.playing = False
        self._timer.stop()
        self.status.set_text("stopped")
        self._show(0)

    def advance(self, wall_seconds: float) -> None:
        """Move the animation on by ``wall_seconds`` of real time (at the slow-motion factor);
        at the end it pauses. Does nothing unless playing."""
        if not self.playing:
            return
        d = self.data
        if self._clock is None:
            self._clock = self.time
        self._clock += float(wall_seconds) / self.slow
        if self._clock >= float(d.t[-1]):
            self._show(len(d) - 1)
            self.pause()
            return
        clock = self._clock
        self._show(int(np.floor((clock - d.t[0]) / d.st + 1e-9)))
        self._clock = clock

    def _on_timer(self) -> None:
        now = time.perf_counter()
        if self._wall is None:
            self._wall = now
            return
        elapsed, self._wall = now - self._wall, now
        self.advance(elapsed)

    # -- Save state -----------------------------------------------------------------------
    def save_state(self, path: str | os.PathLike | None = None) -> Path:
        """Write the state at the current time as a state file and keep it in
        :attr:`currentstate`; ``path`` default :attr:`state_out` with ``{t}`` filled in."""
        state = self.data.state_at(self.time)
        target = Path(path) if path is not None else Path(self.state_out.format(t=self.time))
        target.parent.mkdir(parents=True, exist_ok=True)  # a missing folder is made
        write_state(target, state, source=self.source)
        self.currentstate = state
        self.saved.append(target)
        self.status.set_text(f"state at t = {self.time:.2f} s saved to {target}")
        self.figure.canvas.draw_idle()
        return target

    def _on_save(self) -> None:
        try:
            self.save_state()
        except (ValueError, OSError) as exc:  # shown in the window, not as a traceback
            self.status.set_text(f"state not saved: {exc}")
            self.figure.canvas.draw_idle()

    def remove(self) -> None:
        """Take the viewer out of its figure (its axes, texts, timer and callbacks), so that
        another can be laid out in its place."""
        self.playing = False
        self._timer.stop()
        self._timer.remove_callback(self._on_timer)
        self.figure.canvas.mpl_disconnect(self._draw_cid)
        for widget in (self.slider, self.slow_selector, *self.buttons.values()):
            widget.disconnect_events()
        for part in self._parts:
            part.remove()
        self._parts = []
        self._background = None
        self.figure.canvas.draw_idle()

    def show(self) -> None:
        """Open the window (blocks until it is closed)."""
        import matplotlib.pyplot as plt
        plt.show()


def gait_picture(data: Any, path: str | os.PathLike, start: float | None = None,
                 stop: float | None = None, every: float = 0.1, dpi: float = 120,
                 height_in: float = 3.0) -> Path:
    """Draw stick figures of the run every ``every`` seconds from ``start`` to ``stop`` (s)
    on the ground, older ones fainter, with the joint angles below; write to ``path``
    (any type matplotlib writes: .png, .svg, .pdf). Returns the path."""
    from matplotlib.figure import Figure

    if not (np.isfinite(every) and every > 0):
        raise ValueError(f"every must be a positive time (s), got {every}")
    i0 = data.index_at(data.t[0] if start is None else start)
    i1 = data.index_at(data.t[-1] if stop is None else stop)
    if i1 < i0:
        raise ValueError(f"stop ({stop} s) comes before start ({start} s)")
    stride = max(1, int(round(every / data.st)))
    rows = np.arange(i0, i1 + 1, stride)
    pts = np.array([dynamics.link_points(data.coordinates[k], data.robot) for k in rows])
    x_lo = float(pts[:, :, 0].min()) - 0.2
    x_hi = float(pts[:, :, 0].max()) + 0.2
    y_span = float(pts[:, :, 1].max() - pts[:, :, 1].min()) + 0.3
    # the stick figures at equal scale in x and y, ``height_in`` inches high
    width_in = float(np.clip(height_in * (x_hi - x_lo) / y_span + 0.8, 5.0, 16.0))
    fig = Figure(figsize=(width_in, height_in * 1.65), layout="constrained")
    ax, ax2 = fig.subplots(2, 1, gridspec_kw={"height_ratios": (2.2, 1.0)})
    g = np.asarray(data.groundp["ground"])
    ax.plot(g[0], g[1], color=GROUND_COLOUR, lw=1.5)
    ylo = float(g[1].min()) - 1.0
    ax.fill(np.concatenate([g[0], [g[0, -1], g[0, 0]]]), np.concatenate([g[1], [ylo, ylo]]),
            color=GROUND_FILL)
    n = len(rows)
    for j, p in enumerate(pts):
        a = 0.25 + 0.75 * (j + 1) / n
        ax.plot(p[[HIP, KNEE_L, TIP_L], 0], p[[HIP, KNEE_L, TIP_L], 1], color=LEFT_COLOUR, alpha=a, lw=1.5)
        ax.plot(p[[HIP, KNEE_R, TIP_R], 0], p[[HIP, KNEE_R, TIP_R], 1], color=RIGHT_COLOUR, alpha=a, lw=1.5)
        ax.plot(p[[TOP, HIP], 0], p[[TOP, HIP], 1], color=TORSO_COLOUR, alpha=a, lw=2.5)
    ax.set_xlim(x_lo, x_hi)
    ys = pts[:, :, 1]
    y_ground = GroundGeometry.from_ground(np.asarray(g, dtype=np.float64)).height_at(0.5 * (x_lo + x_hi))
    ax.set_ylim(min(float(ys.min()), y_ground) - 0.1, float(ys.max()) + 0.1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    t = data.t[i0:i1 + 1]
    ax.set_title(f"{data.meta.get('controller', 'run')}: t = {t[0]:.2f} to {t[-1]:.2f} s, "
                 f"a figure every {stride * data.st:g} s", fontsize=9)
    for col, name, ls, colour in ((3, r"$\beta_L$", "-", LEFT_COLOUR), (4, r"$\beta_R$", "-", RIGHT_COLOUR),
                                  (5, r"$\gamma_L$", "--", LEFT_COLOUR), (6, r"$\gamma_R$", "--", RIGHT_COLOUR),
                                  (2, r"$\alpha$", "-", "k")):
        ax2.plot(t, data.state[i0:i1 + 1, col], ls, color=colour, lw=1, label=name)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("angles (rad)")
    ax2.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=7, ncol=5, frameon=False)
    path = Path(path)
    import matplotlib
    from biped_env.util.atomic import atomic_path
    with atomic_path(path) as tmp:  # written whole beside path, then renamed over it
        fig.savefig(tmp, dpi=dpi, format=path.suffix[1:].lower() or matplotlib.rcParams["savefig.format"])
    return path


__all__ = ["Viewer", "gait_picture", "SLOW_MOTION", "is_interactive_backend"]
