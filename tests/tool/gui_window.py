"""The simulator window on a real display, driven by clicks: run by tests/tool/test_gui.py under
``xvfb-run`` with ``MPLBACKEND=TkAgg``. Writes run.npz, state.toml and screenshot.png into
the folder given as the argument, and prints the window's status lines."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.backend_bases import MouseEvent

from biped_env.tool.gui import SimulatorWindow


def click(fig, ax) -> None:
    x, y = ax.transAxes.transform((0.5, 0.5))
    for name in ("button_press_event", "button_release_event"):
        fig.canvas.callbacks.process(name, MouseEvent(name, fig.canvas, x, y, button=1))


def main(out: Path) -> int:
    w = SimulatorWindow(seconds=2.0, data_file=str(out / "run.npz"), state_out=str(out / "state.toml"))
    fig = w.figure
    fig.canvas.manager.window.geometry("+0+0")
    plt.show(block=False)
    plt.pause(1.0)
    click(fig, w.buttons["simulate"].ax)
    start = time.time()
    while w.busy and time.time() - start < 240:
        plt.pause(0.05)  # the window's own timer simulates meanwhile
    print(w.messages[-1], flush=True)
    click(fig, w.viewer.buttons["play"].ax)
    start = time.time()
    while w.viewer.time < 0.5 and time.time() - start < 30:
        plt.pause(0.1)  # the animation runs on the window's timer
    print(f"playing at t = {w.viewer.time:.2f} s", flush=True)
    click(fig, w.buttons["save"].ax)
    click(fig, w.viewer.buttons["save"].ax)
    print(w.messages[-1], w.viewer.status.get_text(), flush=True)
    plt.pause(1.0)
    shot = out / "screenshot.png"
    if shutil.which("import"):
        subprocess.run(["import", "-window", "root", str(shot)], check=True, timeout=60)
    else:
        xwd = subprocess.run(["xwd", "-root", "-silent"], check=True, capture_output=True, timeout=60)
        from PIL import Image
        import io
        Image.open(io.BytesIO(xwd.stdout)).save(shot)
    plt.close(fig)
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
