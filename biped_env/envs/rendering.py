"""Drawing of the five-link biped: RGB frames with Pillow, a window with matplotlib.

:class:`Renderer` is what :meth:`biped_env.envs.env.FiveLinkBipedEnv.render` uses. It draws, in
a side view with +x to the right and +y up:

- the ground polyline of ``groundp.ground`` (the part in view, its end segments extended as
  the contact model extends them), filled below, with a tick every 0.5 m and a label every 1 m;
- the torso (dark grey), the left leg (blue) and the right leg (orange), each thigh and shank
  a thick line between the points of :func:`biped_env.physics.dynamics.link_points`;
- the hip and knees as dots, the torso's centre of mass as a ring, the tips as small dots;
- a green ring about each tip whose touch sensor is 1;
- the time (when given) and the torso x0 as text in the top left corner, a legend top right.

The camera follows the torso horizontally and the ground height under it vertically, through a
first-order lag of time constant ``camera_tau`` (s) whose offset is capped at ``max_lag`` (m),
so that the view moves smoothly yet keeps the torso near the centre. The camera depends only on
the sequence of frames drawn (deterministic); it jumps straight to the torso on the first frame,
after :meth:`Renderer.reset`, when the time runs backwards, and when the torso is more than a
view's width away.

Pillow (and matplotlib for ``render_mode="human"``) come with the ``render`` extra:
``pip install biped-env[render]``.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt

from biped_env.physics import dynamics
from biped_env.physics.groundtable import GroundGeometry
from biped_env.physics.params import BipedParams

RENDER_MODES = ("rgb_array", "human")
INSTALL_HINT = 'pip install "biped-env[render]"'

# Colours (RGB). Blue and orange stay distinguishable under the common colour-vision deficiencies.
SKY = (236, 241, 246)
GROUND_FILL = (205, 193, 170)
GROUND_LINE = (92, 78, 58)
TICK = (130, 115, 90)
TEXT = (40, 40, 40)
TORSO = (60, 64, 72)
LEFT_LEG = (31, 119, 180)
RIGHT_LEG = (255, 127, 14)
JOINT = (25, 25, 25)
CONTACT = (20, 170, 60)

# Rows of dynamics.link_points
TOP, TORSO_COM, HIP, KNEE_L, TIP_L, KNEE_R, TIP_R = range(7)

# Non-interactive matplotlib backends: "human" mode cannot show a window with these.
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
_PIXEL_LIMIT = 1.0e5  # pixel coordinates are clipped to +-this before they reach Pillow


def _import_pil() -> tuple[Any, Any, Any]:
    """Pillow's Image, ImageDraw and ImageFont, or an ImportError saying how to install them."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as exc:
        from biped_env.util.extras import MissingExtra
        raise MissingExtra("PIL", "rendering the biped") from exc
    return Image, ImageDraw, ImageFont


def _import_matplotlib() -> Any:
    """matplotlib, or an ImportError saying how to install it."""
    try:
        import matplotlib
    except ImportError as exc:
        from biped_env.util.extras import MissingExtra
        raise MissingExtra("matplotlib", "render_mode='human'") from exc
    return matplotlib


def _is_interactive_backend(backend: str) -> bool:
    """Whether a matplotlib backend name can open a window."""
    name = backend.lower()
    if name.startswith("module://"):
        return "inline" not in name  # notebooks' inline backend shows no live window
    return name not in _NON_INTERACTIVE


class Renderer:
    """Draws the biped's frames; shows them in a window in ``"human"`` mode.

    Args:
        params: the env's parameters (robot dimensions and ``groundp.ground`` are used).
        width, height: image size (pixels), each at least 16.
        render_mode: ``"rgb_array"`` (:meth:`render` returns the frame) or ``"human"``
            (:meth:`render` shows it in a matplotlib window paced at ``fps`` and returns None).
        fps: frames per second (1/s): the pace of the window, and the time between two frames
            that the camera assumes when :meth:`render` is given no time.
        view_width: metres across the image; the scale is smaller when the robot's standing
            height (l0 + l1 + l2) would not fit 0.8 of the image height.
        camera_tau: time constant of the camera's lag (s); 0 locks it to the torso.
        max_lag: largest horizontal distance between the torso and the image centre (m).
    """

    def __init__(self, params: BipedParams, width: int = 480, height: int = 360,
                 render_mode: str = "rgb_array", fps: float = 100.0, *, view_width: float = 3.0,
                 camera_tau: float = 0.25, max_lag: float = 0.5):
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or int(v) != v or v < 16:
                raise ValueError(f"{name} must be a whole number of pixels >= 16, got {v!r}")
        for name, v in (("fps", fps), ("view_width", view_width), ("max_lag", max_lag)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite positive number, got {v!r}")
        if not (math.isfinite(camera_tau) and camera_tau >= 0):
            raise ValueError(f"camera_tau must be a finite non-negative number (s), got {camera_tau!r}")
        self._Image, self._ImageDraw, ImageFont = _import_pil()
        self.width, self.height = int(width), int(height)
        self.render_mode = render_mode
        self.fps = float(fps)
        self.camera_tau = float(camera_tau)
        self.max_lag = float(max_lag)
        self._view_width = float(view_width)
        font_px = max(10, self.height // 32)
        try:
            self._font = ImageFont.load_default(size=font_px)
        except TypeError:  # Pillow < 10.1: a fixed bitmap font
            self._font = ImageFont.load_default()
        probe = self._ImageDraw.Draw(self._Image.new("RGB", (1, 1)))
        self._legend = [((self.width - 6 - probe.textlength(word, font=self._font), 4 + k * (font_px + 2)),
                         word, colour)
                        for k, (word, colour) in enumerate((("left", LEFT_LEG), ("right", RIGHT_LEG)))]
        self._set_params(params)
        self.reset()
        # "human" mode window state
        self._fig = self._image_artist = self._plt = None
        self._window_disabled = False
        self._last_shown = None

    # -- setup ---------------------------------------------------------------------------
    def _set_params(self, params: BipedParams) -> None:
        self.params = params
        self._geom = GroundGeometry.from_ground(np.asarray(params.groundp.ground, dtype=np.float64))
        stand = float(np.sum(params.robot.l))  # standing height, l0 + l1 + l2 (m)
        self.scale = min(self.width / self._view_width, self.height / (1.25 * stand))  # pixels/m
        self._centre_above_ground = 0.5 * stand  # world height of the image centre above the ground
        s = self.scale
        self._link_w = max(2, round(0.035 * s))
        self._joint_r = max(2, round(0.022 * s))
        self._tip_r = max(1, round(0.012 * s))
        self._contact_r = max(4, round(0.05 * s))
        self._contact_w = max(2, round(0.014 * s))
        self._ground_w = max(1, round(0.012 * s))

    def reset(self, params: BipedParams | None = None) -> None:
        """Start a new episode: the camera jumps to the torso at the next frame.

        Args:
            params: new parameters (e.g. a new ground), or None to keep the current ones.
        """
        if params is not None:
            self._set_params(params)
        self.camera = None  # world point (x, y) at the image centre, m; None until the first frame
        self._last_t = None

    # -- camera --------------------------------------------------------------------------
    def _update_camera(self, x0: float, t: float | None) -> np.ndarray:
        target = np.array([x0, self._geom.height_at(x0) + self._centre_above_ground])
        dt = 1.0 / self.fps if t is None or self._last_t is None else t - self._last_t
        self._last_t = t
        if self.camera is None or dt < 0 or abs(target[0] - self.camera[0]) > self._view_width:
            self.camera = target
            return self.camera
        gain = 1.0 if self.camera_tau == 0 else -math.expm1(-dt / self.camera_tau)
        cam = self.camera + gain * (target - self.camera)
        cam[0] = min(max(cam[0], x0 - self.max_lag), x0 + self.max_lag)
        self.camera = cam
        return cam

    def to_pixels(self, points: npt.ArrayLike) -> np.ndarray:
        """World points (m), shape (..., 2), to image pixels (column, row) for the current camera.

        Row 0 is the top of the image. Valid after the first frame (raises RuntimeError before).
        """
        if self.camera is None:
            raise RuntimeError("the camera is placed by the first render(); call it first")
        p = np.asarray(points, dtype=np.float64)
        out = np.empty_like(p)
        out[..., 0] = 0.5 * self.width + (p[..., 0] - self.camera[0]) * self.scale
        out[..., 1] = 0.5 * self.height - (p[..., 1] - self.camera[1]) * self.scale
        return np.clip(out, -_PIXEL_LIMIT, _PIXEL_LIMIT, out=out)

    # -- drawing -------------------------------------------------------------------------
    def draw(self, q: npt.ArrayLike, touch: npt.ArrayLike, t: float | None = None) -> np.ndarray:
        """Draw one frame and advance the camera.

        Args:
            q: coordinates [x0, y0, alpha, betaL, betaR, gammaL, gammaR] (m, rad), shape (7,).
            touch: touch sensors [s_L, s_R], shape (2,); a tip is marked in contact when >= 0.5.
            t: simulation time (s), or None. When given, the camera lags by the time elapsed
                since the previous frame (else by 1/fps) and the time is printed.
        Returns:
            The frame, uint8 array of shape (height, width, 3).
        """
        q = np.asarray(q, dtype=np.float64)
        touch = np.asarray(touch, dtype=np.float64)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be 7 finite coordinates, got shape {q.shape}: {q.tolist()}")
        if touch.shape != (2,) or not np.all(np.isfinite(touch)):
            raise ValueError(f"touch must be 2 finite touch sensors [s_L, s_R], got {touch.tolist()}")
        if t is not None and not math.isfinite(t):
            raise ValueError(f"t must be a finite time (s) or None, got {t!r}")
        self._update_camera(float(q[0]), None if t is None else float(t))

        img = self._Image.new("RGB", (self.width, self.height), SKY)
        draw = self._ImageDraw.Draw(img)
        self._draw_ground(draw)
        pts = self.to_pixels(dynamics.link_points(q, self.params.robot))
        xy = [(float(c), float(r)) for c, r in pts]
        w = self._link_w
        draw.line([xy[HIP], xy[KNEE_L], xy[TIP_L]], fill=LEFT_LEG, width=w, joint="curve")
        draw.line([xy[HIP], xy[KNEE_R], xy[TIP_R]], fill=RIGHT_LEG, width=w, joint="curve")
        draw.line([xy[TOP], xy[HIP]], fill=TORSO, width=w + 2)
        for i in (HIP, KNEE_L, KNEE_R):
            _disc(draw, xy[i], self._joint_r, JOINT)
        _disc(draw, xy[TORSO_COM], self._joint_r + 1, TORSO, outline=SKY, width=2)
        for i in (TIP_L, TIP_R):
            _disc(draw, xy[i], self._tip_r, JOINT)
        for i, tip in ((0, TIP_L), (1, TIP_R)):
            if touch[i] >= 0.5:
                _ring(draw, xy[tip], self._contact_r, CONTACT, self._contact_w)
        label = f"x0 = {q[0]:.2f} m" if t is None else f"t = {t:.2f} s   x0 = {q[0]:.2f} m"
        draw.text((6, 4), label, fill=TEXT, font=self._font)
        for pos, word, colour in self._legend:
            draw.text(pos, word, fill=colour, font=self._font)
        return np.array(img)  # a fresh, writable (height, width, 3) uint8 copy

    def _draw_ground(self, draw: Any) -> None:
        half = 0.5 * self.width / self.scale + 0.05
        x_lo, x_hi = self.camera[0] - half, self.camera[0] + half
        gx, gy = self._geom.x, self._geom.y
        i0, i1 = np.searchsorted(gx, [x_lo, x_hi], side="right")
        # the points in view, and the view's edges on the (end-extended) polyline
        xs = np.concatenate([[x_lo], gx[i0:i1], [x_hi]])
        ys = np.concatenate([[self._geom.height_at(x_lo)], gy[i0:i1], [self._geom.height_at(x_hi)]])
        line = self.to_pixels(np.column_stack([xs, ys]))
        surface = [(float(c), float(r)) for c, r in line]
        bottom = float(self.height + 2)
        draw.polygon(surface + [(surface[-1][0], bottom), (surface[0][0], bottom)], fill=GROUND_FILL)
        draw.line(surface, fill=GROUND_LINE, width=self._ground_w)
        # ticks every 0.5 m (longer, labelled, at whole metres) so that motion shows on level ground
        k0, k1 = math.ceil(x_lo / 0.5), math.floor(x_hi / 0.5)
        for k in range(k0, k1 + 1):
            xk = 0.5 * k
            whole = k % 2 == 0
            depth = 0.08 if whole else 0.04
            yk = self._geom.height_at(xk)
            (c, r0), (_, r1) = self.to_pixels([[xk, yk], [xk, yk - depth]])
            draw.line([(c, r0), (c, r1)], fill=TICK, width=1)
            if whole:
                draw.text((c + 3, r1 - 2), f"{xk:g}", fill=TICK, font=self._font)

    # -- public API ----------------------------------------------------------------------
    def render(self, q: npt.ArrayLike, touch: npt.ArrayLike, t: float | None = None) -> np.ndarray | None:
        """``"rgb_array"``: the frame (see :meth:`draw`). ``"human"``: show it, return None.

        In ``"human"`` mode on a machine without a display (a non-interactive matplotlib
        backend such as Agg) it warns once and does nothing.
        """
        if self.render_mode == "rgb_array":
            return self.draw(q, touch, t)
        if self._window_disabled:
            return None
        if self._fig is None and not self._open_window():
            return None
        frame = self.draw(q, touch, t)
        self._show(frame)
        return None

    def _open_window(self) -> bool:
        matplotlib = _import_matplotlib()
        backend = str(matplotlib.get_backend())
        if not _is_interactive_backend(backend):
            self._disable_window(f"the matplotlib backend {backend!r} cannot open a window "
                                 "(no display?)")
            return False
        try:  # pyplot may fail here too: a GUI backend asked for on a headless machine
            import matplotlib.pyplot as plt

            dpi = 100.0
            fig = plt.figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            blank = np.zeros((self.height, self.width, 3), dtype=np.uint8)
            self._image_artist = ax.imshow(blank, interpolation="nearest")
            manager = getattr(fig.canvas, "manager", None)
            if manager is not None:
                manager.set_window_title("FiveLinkBiped")
            fig.show()
        except Exception as exc:  # a GUI toolkit that fails to start (no display) must not crash
            self._disable_window(f"opening a matplotlib window failed ({type(exc).__name__}: {exc})")
            return False
        self._fig, self._plt = fig, plt
        return True

    def _disable_window(self, why: str) -> None:
        self._window_disabled = True
        warnings.warn(f"render_mode='human': {why}; rendering does nothing. Use "
                      "render_mode='rgb_array' to get the frames.", UserWarning, stacklevel=4)

    def _show(self, frame: np.ndarray) -> None:
        if not self._plt.fignum_exists(self._fig.number):
            return  # the window was closed: stop showing
        self._image_artist.set_data(frame)
        period = 1.0 / self.fps
        now = time.perf_counter()
        wait = period if self._last_shown is None else period - (now - self._last_shown)
        # as plt.pause, but on this figure only and without raising its window each frame
        self._fig.canvas.draw_idle()
        self._fig.canvas.start_event_loop(max(wait, 1e-3))
        self._last_shown = time.perf_counter()

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._fig is not None:
            self._plt.close(self._fig)
            self._fig = self._image_artist = None


def _disc(draw: Any, centre: tuple[float, float], radius: float, fill: tuple,
          outline: tuple | None = None, width: int = 1) -> None:
    c, r = centre
    draw.ellipse([c - radius, r - radius, c + radius, r + radius], fill=fill, outline=outline,
                 width=width)


def _ring(draw: Any, centre: tuple[float, float], radius: float, colour: tuple, width: int) -> None:
    c, r = centre
    draw.ellipse([c - radius, r - radius, c + radius, r + radius], outline=colour, width=width)


def save_initial_state(path: str, width: int = 480, height: int = 360) -> None:
    """Save a PNG of the report's initial state on the default ground (docs/initial_state.png)."""
    from biped_env.physics.params import make_params
    from biped_env.physics.simulator import SimState, Simulator

    params = make_params()
    init = params.initstate
    state = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy(), 0.0)
    touch, _ = Simulator(params).sensors(state)
    frame = Renderer(params, width, height).draw(state.coordinates, touch, t=0.0)
    Image, _, _ = _import_pil()
    from biped_env.util.atomic import atomic_path
    with atomic_path(path) as tmp:  # the suffix stays, so Pillow picks the format
        Image.fromarray(frame).save(tmp)


__all__ = ["Renderer", "RENDER_MODES", "INSTALL_HINT", "save_initial_state"]


if __name__ == "__main__":  # python -m biped_env.envs.rendering docs/initial_state.png
    import sys

    from biped_env.util.extras import run_main

    def _main(argv):
        save_initial_state(argv[0] if argv else "initial_state.png")
        return 0
    sys.exit(run_main("python -m biped_env.envs.rendering", _main, sys.argv[1:]))
