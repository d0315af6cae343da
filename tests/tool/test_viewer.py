"""The viewer, driven headless (Agg): widgets, animation clock, cursor, Save state; the still."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backend_bases import MouseEvent  # noqa: E402

from biped_env import dynamics  # noqa: E402
from biped_env.tool.simdata import simulate  # noqa: E402
from biped_env.tool.statefile import read_state, states_equal  # noqa: E402
from biped_env.tool.viewer import HIP, KNEE_L, TIP_L, SLOW_MOTION, Viewer, gait_picture  # noqa: E402

from test_simdata import AT_REST, Constant, JointHold  # noqa: E402


@pytest.fixture(scope="module")
def run():
    """1 s of the standing hold: 101 samples."""
    return simulate(JointHold(), 1.0, initstate=AT_REST)


@pytest.fixture
def viewer(run, tmp_path):
    v = Viewer(run, state_out=str(tmp_path / "state_t{t:.2f}.toml"), source="run.npz")
    v.figure.canvas.draw()
    yield v
    plt.close(v.figure)


def click(fig, ax, where=(0.5, 0.5)) -> None:
    """A left click (press and release) at a point of ``ax`` in axes coordinates."""
    x, y = ax.transAxes.transform(where)
    for name in ("button_press_event", "button_release_event"):
        fig.canvas.callbacks.process(name, MouseEvent(name, fig.canvas, x, y, button=1))


@pytest.mark.slow
def test_play_pause_stop_buttons(viewer):
    assert not viewer.playing and viewer.time == 0.0
    click(viewer.figure, viewer.buttons["play"].ax)
    assert viewer.playing
    viewer.advance(0.25)
    assert viewer.time == pytest.approx(0.25)
    click(viewer.figure, viewer.buttons["pause"].ax)
    assert not viewer.playing
    viewer.advance(0.3)  # paused: nothing moves
    assert viewer.time == pytest.approx(0.25)
    click(viewer.figure, viewer.buttons["stop"].ax)
    assert not viewer.playing and viewer.index == 0


@pytest.mark.slow
def test_many_small_ticks_add_up(viewer):
    viewer.play()
    for _ in range(40):
        viewer.advance(0.004)  # shorter than a sample each
    assert viewer.time == pytest.approx(0.16)


@pytest.mark.slow
def test_slow_motion_selector(viewer):
    sel = viewer.slow_selector
    assert list(SLOW_MOTION) == [t.get_text() for t in sel.labels] == ["none", "2x", "5x", "10x"]
    sel.set_active(2)
    assert viewer.slow == 5.0
    viewer.play()
    viewer.advance(0.5)
    assert viewer.time == pytest.approx(0.1)
    viewer.set_slow("10x")
    assert sel.value_selected == "10x"
    viewer.advance(1.0)
    assert viewer.time == pytest.approx(0.2)
    with pytest.raises(ValueError, match="slow motion must be one of"):
        viewer.set_slow("3x")


@pytest.mark.slow
def test_play_to_the_end_pauses_and_play_restarts(viewer, run):
    viewer.play()
    viewer.advance(5.0)
    assert not viewer.playing and viewer.index == len(run) - 1
    viewer.play()
    assert viewer.playing and viewer.index == 0


@pytest.mark.slow
def test_slider_moves_biped_and_cursors(viewer, run):
    viewer.slider.set_val(0.37)
    k = 37
    assert viewer.index == k and viewer.time == run.t[k]
    pts = dynamics.link_points(run.coordinates[k], run.robot)
    x, y = viewer._line_left.get_data()
    np.testing.assert_array_equal(x, pts[[HIP, KNEE_L, TIP_L], 0])
    np.testing.assert_array_equal(y, pts[[HIP, KNEE_L, TIP_L], 1])
    for cursor in viewer._cursors:
        assert list(cursor.get_xdata()) == [run.t[k], run.t[k]]
    assert viewer.time_text.get_text() == "0.37/1.00"
    lo, hi = viewer.ax_anim.get_xlim()
    assert lo < pts[HIP, 0] < hi
    # playing moves the slider with it
    viewer.play()
    viewer.advance(0.1)
    assert viewer.slider.val == pytest.approx(0.47)


@pytest.mark.slow
def test_slider_by_mouse(viewer, run):
    click(viewer.figure, viewer.ax_slider, (0.5, 0.5))
    assert viewer.time == pytest.approx(0.5, abs=0.011)


@pytest.mark.slow
def test_save_state_button_writes_the_state_at_the_current_time(viewer, run, tmp_path):
    viewer.set_time(0.62)
    click(viewer.figure, viewer.buttons["save"].ax)
    path = tmp_path / "state_t0.62.toml"
    assert viewer.saved == [path] and path.is_file()
    saved = read_state(path)
    expected = run.state_at(0.62)
    assert states_equal(saved, expected)
    np.testing.assert_array_equal(saved["coordinates"], run.state[62, :7])
    np.testing.assert_array_equal(saved["speeds"], run.state[62, 7:14])
    np.testing.assert_array_equal(saved["gcstate"], run.gcstate[62])
    assert states_equal(viewer.currentstate, expected)
    assert "saved" in viewer.status.get_text()


@pytest.mark.slow
def test_saved_state_resumes(viewer, run, tmp_path):
    viewer.set_time(0.5)
    path = viewer.save_state(tmp_path / "mid.toml")
    again = run.replay(0.5, 0.8, initstate=read_state(path))
    np.testing.assert_allclose(again.state, run.state[50:81], rtol=0, atol=1e-9)


@pytest.mark.slow
def test_contact_markers_follow_the_touch_sensors(run, tmp_path):
    d = simulate(Constant(), 0.4, terminate_when_unhealthy=False)  # a tip lifts
    v = Viewer(d, state_out=str(tmp_path / "s.toml"))
    try:
        for k in range(len(d)):
            v.set_time(d.t[k])
            assert len(v._contact.get_xdata()) == int(d.touch[k].sum())
    finally:
        plt.close(v.figure)


@pytest.mark.slow
def test_a_one_sample_run_opens(tmp_path):
    d = simulate(Constant(), 0.0)
    v = Viewer(d, state_out=str(tmp_path / "s.toml"))
    try:
        v.figure.canvas.draw()
        v.play()
        v.advance(1.0)
        assert v.index == 0 and not v.playing
    finally:
        plt.close(v.figure)


def test_gait_picture(run, tmp_path):
    path = gait_picture(run, tmp_path / "gait.png", every=0.2)
    assert path.stat().st_size > 5_000
    with pytest.raises(ValueError, match="every"):
        gait_picture(run, tmp_path / "x.png", every=0.0)
    with pytest.raises(ValueError, match="before start"):
        gait_picture(run, tmp_path / "x.png", start=0.8, stop=0.2)


@pytest.mark.slow
def test_blitted_frames_equal_a_full_redraw(viewer, run):
    canvas = viewer.figure.canvas
    for t in (0.1, 0.55, 0.9):
        viewer.set_time(t)  # a blitted frame: only the moving artists are redrawn
        blitted = np.asarray(canvas.buffer_rgba()).copy()
        canvas.draw()
        full = np.asarray(canvas.buffer_rgba())
        assert np.array_equal(blitted, full), t


@pytest.mark.slow
def test_snapshot_shows_the_biped(viewer, tmp_path):
    from PIL import Image
    viewer.set_time(0.5)
    viewer.figure.savefig(tmp_path / "a.png")
    viewer._line_left.set_visible(False)
    viewer.figure.savefig(tmp_path / "b.png")
    a = np.asarray(Image.open(tmp_path / "a.png"))
    b = np.asarray(Image.open(tmp_path / "b.png"))
    assert a.shape == b.shape and np.count_nonzero(np.any(a != b, axis=-1)) > 200


@pytest.mark.slow
def test_save_state_without_contact_memory_reports_in_the_window(run, tmp_path):
    import dataclasses
    blind = dataclasses.replace(run, gcstate=np.full_like(run.gcstate, np.nan))  # as a report .mat
    v = Viewer(blind, state_out=str(tmp_path / "s.toml"))
    try:
        v.figure.canvas.draw()
        click(v.figure, v.buttons["save"].ax)
        assert "state not saved" in v.status.get_text() and "gcstate" in v.status.get_text()
        assert not (tmp_path / "s.toml").exists() and v.currentstate is None
    finally:
        plt.close(v.figure)
