"""The simulator window (biped-sim gui), driven through matplotlib's event API headless (Agg),
and once as a real window under an X server (Xvfb, where installed)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backend_bases import KeyEvent, MouseEvent  # noqa: E402

import biped_env  # noqa: E402
from biped_env.tool import gui  # noqa: E402
from biped_env.physics.params import DEFAULTS_FILE  # noqa: E402
from biped_env.tool.statefile import read_state  # noqa: E402

HERE = Path(__file__).parent


def press(fig, x, y, name) -> None:
    fig.canvas.callbacks.process(name, MouseEvent(name, fig.canvas, x, y, button=1))


def click(fig, ax, where=(0.5, 0.5)) -> None:
    """A left click (press and release) at a point of ``ax`` in axes coordinates."""
    x, y = ax.transAxes.transform(where)
    press(fig, x, y, "button_press_event")
    press(fig, x, y, "button_release_event")


def key(fig, name: str) -> None:
    fig.canvas.callbacks.process("key_press_event", KeyEvent("key_press_event", fig.canvas, name))


def type_into(window, field: str, text: str) -> None:
    """Click into a field, clear it, type ``text`` and press enter, as a user would."""
    box = window.fields[field]
    fig = window.figure
    click(fig, box.ax, (0.99, 0.5))  # the cursor at the end
    for _ in range(len(box.text)):
        key(fig, "backspace")
    for ch in text:
        key(fig, ch)
    key(fig, "enter")
    click(fig, window.ax_progress)  # click elsewhere: typing ends
    assert window.field(field) == text


def radio(window, label: str) -> None:
    """Click the controller selector's entry ``label``."""
    labels = [t.get_text() for t in window.choice.labels]
    k = labels.index(label)
    offsets = window.choice._buttons.get_offsets()
    x, y = window.choice.ax.transAxes.transform(offsets[k])
    press(window.figure, x, y, "button_press_event")
    press(window.figure, x, y, "button_release_event")


@pytest.fixture
def window(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    w = gui.SimulatorWindow(figure=plt.figure(figsize=(13, 9)), state_out="state_t{t:.2f}.toml")
    w.figure.canvas.draw()
    yield w
    plt.close(w.figure)


def run_to_end(window, ticks: int = 10_000) -> None:
    for _ in range(ticks):
        if not window.busy:
            return
        window.poll()
    raise AssertionError(f"still simulating after {ticks} ticks: {window.messages[-3:]}")


def test_fields_start_with_the_defaults(window):
    from baselines.pd import DEFAULTS_FILE as PD_FILE
    assert window.field("params") == str(DEFAULTS_FILE)
    assert window.field("extra") == str(PD_FILE)
    assert window.field("controller") == "pd"
    assert float(window.field("seconds")) == 10.0
    assert window.field("initstate") == ""
    assert window.field("data_file") == "run.npz"
    assert window.data is None and window.viewer is None


def test_a_long_path_stays_inside_its_field(window):
    """A path longer than its field is cut at the field's edge: the Load and Save buttons and
    the length field beside the data file look the same as with a short path."""
    fig = window.figure

    def beside_data_file() -> np.ndarray:
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())
        h, w = image.shape[:2]
        (x0, y0), (x1, y1) = window.buttons["load"].ax.bbox.get_points()
        x1 = window.fields["seconds"].ax.bbox.get_points()[1][0]
        return image[int(h - y1):int(h - y0), int(x0) - 2:int(x1)].copy()

    short = beside_data_file()
    window.set_field("data_file", "/" + "/".join(["a_rather_long_folder_name"] * 8) + "/run.npz")
    assert np.array_equal(beside_data_file(), short)


@pytest.mark.slow
def test_controller_selector_sets_the_additional_parameters(window):
    from baselines.cr import DEFAULT_MODEL_FILE
    radio(window, "cr")
    assert window.field("controller") == "cr" and window.field("extra") == str(DEFAULT_MODEL_FILE)
    radio(window, "model file")
    assert window.field("controller") == "" and window.field("extra") == ""
    radio(window, "pd")
    assert window.field("controller") == "pd" and window.field("extra").endswith("pdparams.toml")
    type_into(window, "controller", "cr")  # typed by hand: the same as choosing it
    assert window.field("extra") == str(DEFAULT_MODEL_FILE) and window.choice.value_selected == "cr"
    type_into(window, "controller", "my/model.npz")
    assert window.choice.value_selected == "model file"


@pytest.mark.slow
def test_simulate_play_save_load_and_save_state(window, tmp_path):
    type_into(window, "seconds", "1")
    click(window.figure, window.buttons["simulate"].ax)
    assert window.busy
    run_to_end(window)
    assert "done: simulated 1.00 s of 1 s" in window.messages[-1], window.messages
    assert window._bar.get_width() == pytest.approx(1.0)
    data = window.data
    assert len(data) == 101 and data.meta["controller"] == "pd"
    ref = biped_env.simulate(__import__("baselines").PDController(), 1.0)
    np.testing.assert_array_equal(data.state, ref.state)  # the same record as simulate
    np.testing.assert_array_equal(data.controls, ref.controls)
    v = window.viewer
    click(window.figure, v.buttons["play"].ax)
    assert v.playing
    v.advance(0.5)
    assert v.time == pytest.approx(0.5)
    click(window.figure, v.buttons["pause"].ax)
    type_into(window, "data_file", "out/run.mat")
    click(window.figure, window.buttons["save"].ax)
    assert (tmp_path / "out" / "run.mat").is_file(), window.messages[-1]
    click(window.figure, v.buttons["save"].ax)
    state = read_state(tmp_path / "state_t0.50.toml")
    assert state["t"] == pytest.approx(0.5)
    click(window.figure, window.buttons["load"].ax)
    assert window.viewer is not v and window.source == "out/run.mat"
    np.testing.assert_array_equal(window.data.state, data.state)
    window.figure.canvas.draw()  # the new viewer draws


@pytest.mark.slow
def test_stop_keeps_what_was_simulated(window, monkeypatch):
    monkeypatch.setattr(gui, "TICK_BUDGET_S", 0.0)  # ten steps a tick
    type_into(window, "seconds", "5")
    click(window.figure, window.buttons["simulate"].ax)
    for _ in range(3):
        window.poll()
    assert window.busy and 0 < window.run.fraction < 1
    click(window.figure, window.buttons["simulate"].ax)  # a second Simulate is refused
    assert "under way" in window.messages[-1]
    click(window.figure, window.buttons["stop"].ax)
    assert not window.busy
    assert window.messages[-1].startswith("stopped: simulated 0.30 s of 5 s")
    assert window.data.duration == pytest.approx(0.3) and window.data.meta["stopped"]


@pytest.mark.slow
def test_a_cold_compile_runs_in_the_background(window, monkeypatch):
    import threading
    from biped_env.envs import warmup
    calls = []
    release = threading.Event()   # the compile ends when the test says so, however busy the host
    monkeypatch.setattr(warmup, "needs_compile", lambda backend="compiled": True)
    monkeypatch.setattr(warmup, "warm_up", lambda *a, **kw: calls.append(release.wait(60)))
    type_into(window, "seconds", "0.2")
    click(window.figure, window.buttons["simulate"].ax)
    assert window.messages[-1].startswith("compiling the simulator once")
    window.poll()
    assert window.busy and window.run is None  # still compiling: the window answers meanwhile
    release.set()
    run_to_end(window, ticks=10_000_000)
    assert calls and window.messages[-1].startswith("done: simulated 0.20 s")


@pytest.mark.slow
def test_wrong_fields_say_why(window, tmp_path):
    cases = {"seconds": ("abc", "must be a number"),
             "params": ("nothere.toml", "no such parameter file"),
             "extra": ("nothere.toml", "no such file"),
             "initstate": ("nothere.toml", "nothere.toml"),
             "controller": ("nothere.zip", "no such model file")}
    for field, (value, message) in cases.items():
        keep = window.field(field)
        type_into(window, field, value)
        click(window.figure, window.buttons["simulate"].ax)
        assert not window.busy
        assert message in window.messages[-1] and window.messages[-1].startswith("cannot simulate"), \
            (field, window.messages[-1])
        window.set_field(field, keep)
    click(window.figure, window.buttons["save"].ax)
    assert window.messages[-1].startswith("nothing to save")
    type_into(window, "data_file", "missing.npz")
    click(window.figure, window.buttons["load"].ax)
    assert window.messages[-1].startswith("not loaded")


@pytest.mark.slow
def test_gui_command_draws_a_snapshot(tmp_path):
    from biped_env.tool.cli import main
    run = biped_env.simulate(__import__("baselines").PDController(), 0.5)
    run.save(tmp_path / "run.npz")
    out = tmp_path / "window.png"
    assert main(["gui", "--data", str(tmp_path / "run.npz"), "--snapshot", str(out)]) == 0
    assert out.stat().st_size > 10_000


def _x_server() -> str | None:
    if shutil.which("xvfb-run") and (shutil.which("import") or shutil.which("xwd")):
        return shutil.which("xvfb-run")
    return None


@pytest.mark.slow
@pytest.mark.skipif(_x_server() is None, reason="needs xvfb-run and imagemagick's import (or xwd)")
def test_real_window_under_xvfb(tmp_path):
    """The window on a real X display (TkAgg): clicks Simulate (2 s), plays, saves the data
    and a state, and takes a screenshot of the screen, which must show the window."""
    from PIL import Image
    env = {**os.environ, "MPLBACKEND": "TkAgg"}
    proc = subprocess.run([_x_server(), "-a", "-s", "-screen 0 1600x1200x24", sys.executable,
                           str(HERE / "gui_window.py"), str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "done: simulated 2.00 s of 2 s" in proc.stdout, proc.stdout
    assert (tmp_path / "run.npz").is_file() and (tmp_path / "state.toml").is_file()
    data = biped_env.load(tmp_path / "run.npz")
    assert len(data) == 201
    assert read_state(tmp_path / "state.toml")["t"] > 0  # saved while playing
    shot = np.asarray(Image.open(tmp_path / "screenshot.png").convert("RGB"))
    assert shot.shape[0] >= 600 and shot.shape[1] >= 900
    colours = {tuple(c) for c in shot[::4, ::4].reshape(-1, 3)}
    assert len(colours) > 50, "the screenshot is blank"

    def share(rgb, tol=12):
        return float(np.mean(np.all(np.abs(shot.astype(int) - rgb) <= tol, axis=-1)))
    assert share((255, 255, 255)) > 0.3          # the figure's background
    assert share((0xd9, 0xd9, 0xd9), 3) > 0.01    # the buttons' grey (0.85)
    assert share((0x1f, 0x77, 0xb4), 20) > 1e-4   # the left leg and the plots' blue
    assert share((0x4c, 0x9a, 0x5a), 8) > 1e-4    # the progress bar, full
