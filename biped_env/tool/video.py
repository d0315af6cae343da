"""Animations of a run: GIF (Pillow) or MP4 (imageio with ffmpeg), frames by
:class:`biped_env.envs.rendering.Renderer`.

Frame ``j`` shows the sample nearest ``start + j / (fps * slow)``: at ``slow = 1`` the video
plays in real time, at ``slow = 2`` at half speed. GIF stores frame durations in hundredths of
a second, and viewers slow down frames shorter than 2/100 s, so GIF ``fps`` is capped at 50.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from collections.abc import Iterator

import numpy as np

from biped_env.util.atomic import atomic_path, atomic_write

GIF_MAX_FPS = 50.0
VIDEO_TYPES = (".gif", ".mp4")


class VideoError(Exception):
    """The video cannot be written here (a missing encoder), with what to install."""


def frame_indices(data: Any, fps: float, slow: float = 1.0, start: float | None = None,
                  stop: float | None = None) -> np.ndarray:
    """Sample rows shown by each frame: nearest to ``start + j / (fps * slow)`` up to ``stop``."""
    for name, v in (("fps", fps), ("slow", slow)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    t0 = float(data.t[0]) if start is None else float(start)
    t1 = float(data.t[-1]) if stop is None else float(stop)
    i0, i1 = data.index_at(t0), data.index_at(t1)
    if i1 < i0:
        raise ValueError(f"stop ({t1} s) comes before start ({t0} s)")
    span = data.t[i1] - data.t[i0]
    dt = 1.0 / (fps * slow)  # simulated seconds per frame
    n = int(np.floor(span / dt + 1e-9)) + 1
    return np.minimum(i0 + np.rint(np.arange(n) * dt / data.st).astype(int), i1)


def _frames(data: Any, rows: np.ndarray, width: int, height: int, fps: float) -> Iterator[np.ndarray]:
    try:
        from biped_env.envs.rendering import Renderer
    except ImportError as exc:
        raise VideoError(f"drawing frames needs Pillow: pip install \"biped-env[render]\" ({exc})") from None
    renderer = Renderer(data.params(), width, height, "rgb_array", fps=fps)
    try:
        for k in rows:
            yield renderer.render(data.coordinates[k], data.touch[k], float(data.t[k]))
    finally:
        renderer.close()


def write_video(data: Any, path: str | os.PathLike, slow: float = 1.0, fps: float = 25.0,
                width: int = 480, height: int = 360, start: float | None = None,
                stop: float | None = None, progress: bool = False) -> dict[str, Any]:
    """Write an animation of ``data`` (a :class:`biped_env.SimulationData`) to ``path``.

    The type follows the suffix: ``.gif`` (Pillow; ``fps`` at most 50) or ``.mp4`` (H.264
    through imageio and its ffmpeg plugin, ``pip install imageio-ffmpeg``). ``slow``: the
    slow-motion factor; ``start``, ``stop``: the time range shown (s); ``width``, ``height``:
    pixels. The file appears only once complete. Returns dict(frames, fps, seconds).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_TYPES:
        raise ValueError(f"{path}: unknown video type {path.suffix!r}; use .gif or .mp4")
    if suffix == ".gif" and fps > GIF_MAX_FPS:
        raise ValueError(f"a GIF plays at most {GIF_MAX_FPS:g} frames per second, got fps = {fps:g}")
    for name, v in (("width", width), ("height", height)):
        if int(v) != v or v < 16:
            raise ValueError(f"{name} must be a whole number of pixels >= 16, got {v}")
    if suffix == ".mp4" and (width % 2 or height % 2):
        raise ValueError(f"an MP4 needs an even width and height, got {width} x {height}")
    rows = frame_indices(data, fps, slow, start, stop)
    from biped_env.util.extras import progress_bar
    bar = progress_bar(len(rows), progress, "frame", "rendering")

    def frames() -> Iterator[np.ndarray]:
        for f in _frames(data, rows, int(width), int(height), fps):
            if bar is not None:
                bar.update(1)
            yield f

    try:
        if suffix == ".gif":
            _write_gif(path, frames(), fps, _palette(data, rows, int(width), int(height), fps))
        else:
            _write_mp4(path, frames(), fps)
    finally:
        if bar is not None:
            bar.close()
    return {"frames": int(len(rows)), "fps": float(fps),
            "seconds": float(data.t[rows[-1]] - data.t[rows[0]])}


def _palette(data: Any, rows: np.ndarray, width: int, height: int, fps: float) -> Any:
    """One 64-colour palette from a few frames spread over the run, so that colours stay
    steady from frame to frame and the file small."""
    from PIL import Image
    picks = rows[np.linspace(0, len(rows) - 1, min(len(rows), 6)).round().astype(int)]
    strip = np.concatenate(list(_frames(data, picks, width, height, fps)), axis=1)
    return Image.fromarray(strip).quantize(colors=64, method=Image.Quantize.MEDIANCUT)


def _write_gif(path: Path, frames: Iterator[np.ndarray], fps: float, palette: Any) -> None:
    from PIL import Image
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    duration = int(round(1000.0 / fps))
    atomic_write(path, lambda f: images[0].save(f, format="GIF", save_all=True, append_images=images[1:],
                                                duration=duration, loop=0, optimize=False))


def _write_mp4(path: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the plugin's encoder)
    except ImportError:
        raise VideoError('writing .mp4 needs imageio and imageio-ffmpeg, in the render extra: '
                         'pip install "biped-env[render]" (or write a .gif)') from None
    with atomic_path(path) as tmp:  # the encoder writes by name; the suffix stays .mp4
        writer = imageio.get_writer(str(tmp), fps=fps, codec="libx264", quality=7,
                                    macro_block_size=2, pixelformat="yuv420p")
        try:
            for f in frames:
                writer.append_data(f)
        finally:
            writer.close()


__all__ = ["write_video", "frame_indices", "VideoError", "GIF_MAX_FPS"]
