"""Rendering: frames through the env, contact markers, the following camera, the ground, human mode."""

from __future__ import annotations

import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("PIL")

import biped_env  # noqa: F401  (registers the env)
from biped_env import dynamics, grounds
from biped_env.envs import rendering
from biped_env.physics.params import make_params
from biped_env.envs.rendering import Renderer

ENV_ID = "biped_env/FiveLinkBiped-v0"
W, H = 480, 360


def _mask(frame: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return np.all(frame == np.array(colour, dtype=np.uint8), axis=-1)


def _q(x0: float = 0.0) -> np.ndarray:
    q = make_params().initstate.coordinates.copy()
    q[0] = x0
    return q


# -- through the env -------------------------------------------------------------------------
def test_rgb_array_through_gym_make_has_the_image_shape_and_changes_as_the_robot_moves():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=1)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8 and first.shape == (H, W, 3)
    for _ in range(15):
        env.step(np.array([1.0, -1.0, 0.5, -0.5], dtype=np.float32))
    later = env.render()
    assert later.shape == (H, W, 3) and later.dtype == np.uint8
    assert np.count_nonzero(np.any(first != later, axis=-1)) > 200  # the legs moved
    env.close()


def test_env_width_and_height_give_the_frame_size():
    env = gym.make(ENV_ID, render_mode="rgb_array", width=200, height=150)
    env.reset(seed=0)
    assert env.render().shape == (150, 200, 3)
    env.close()


def test_render_without_render_mode_returns_none_with_a_warning():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    env.close()


def test_same_seed_gives_identical_frames():
    frames = []
    for _ in range(2):
        env = gym.make(ENV_ID, render_mode="rgb_array")
        env.reset(seed=3)
        out = []
        for _ in range(5):
            env.step(np.full(4, 0.3, dtype=np.float32))
            out.append(env.render())
        frames.append(np.stack(out))
        env.close()
    assert np.array_equal(frames[0], frames[1])


# -- the drawing -----------------------------------------------------------------------------
def _contact_pixels_near(frame: np.ndarray, centre: np.ndarray, radius: float) -> int:
    rows, cols = np.nonzero(_mask(frame, rendering.CONTACT))
    return int(np.count_nonzero(np.hypot(cols - centre[0], rows - centre[1]) <= radius))


@pytest.mark.parametrize("touch", [(0, 0), (1, 0), (0, 1), (1, 1)])
def test_contact_markers_appear_at_the_tips_whose_sensor_is_one(touch):
    params = make_params()
    r = Renderer(params, W, H, "rgb_array")
    q = _q()
    q[1] += 0.05  # whatever the sensors say, the marker follows the given touch
    frame = r.render(q, np.array(touch, dtype=float))
    pts = r.to_pixels(dynamics.link_points(q, params.robot))
    near = 2 * r._contact_r
    left = _contact_pixels_near(frame, pts[rendering.TIP_L], near)
    right = _contact_pixels_near(frame, pts[rendering.TIP_R], near)
    assert (left > 10) == bool(touch[0])
    assert (right > 10) == bool(touch[1])
    # no marker anywhere else (the tips are some 50 pixels apart, the rings do not overlap)
    assert np.count_nonzero(_mask(frame, rendering.CONTACT)) == left + right


def test_left_and_right_legs_have_their_own_colours_at_their_knees():
    params = make_params()
    r = Renderer(params, W, H, "rgb_array")
    q = _q()
    frame = r.render(q, [0.0, 0.0])
    pts = r.to_pixels(dynamics.link_points(q, params.robot))
    for knee, tip, colour in ((rendering.KNEE_L, rendering.TIP_L, rendering.LEFT_LEG),
                              (rendering.KNEE_R, rendering.TIP_R, rendering.RIGHT_LEG)):
        mid = 0.5 * (pts[knee] + pts[tip])  # the middle of the shank
        c, row = int(round(mid[0])), int(round(mid[1]))
        patch = frame[row - 1:row + 2, c - 1:c + 2]
        assert np.any(_mask(patch, colour)), f"shank colour {colour} missing at {(c, row)}"
    assert np.any(_mask(frame, rendering.LEFT_LEG)) and np.any(_mask(frame, rendering.RIGHT_LEG))


def _torso_column(frame: np.ndarray) -> float:
    _, cols = np.nonzero(_mask(frame, rendering.TORSO))
    assert cols.size > 50
    return float(cols.mean())


@pytest.mark.parametrize("x0", [0.0, 50.0])
def test_camera_puts_the_torso_near_the_centre(x0):
    r = Renderer(make_params(), W, H, "rgb_array")
    frame = r.render(_q(x0), [1.0, 1.0])
    assert abs(_torso_column(frame) - W / 2) < 0.05 * W


@pytest.mark.parametrize("speed", [0.5, 4.0])  # m/s: a walk, and a run whose lag hits max_lag
@pytest.mark.slow
def test_camera_follows_smoothly_and_keeps_the_torso_in_view(speed):
    params = make_params()
    r = Renderer(params, W, H, "rgb_array", fps=100)
    dt = 0.01  # s
    cams, offsets = [], []
    for k in range(300):
        t = k * dt
        r.render(_q(speed * t), [1.0, 0.0], t=t)
        cams.append(r.camera[0])
        offsets.append(speed * t - r.camera[0])
    steps = np.diff(cams)
    assert np.all(steps >= 0) and np.all(steps <= speed * dt + 1e-12)  # no jumps, never ahead
    assert max(offsets) <= r.max_lag + 1e-12
    # first-order lag: the steady offset is speed * tau, capped at max_lag
    assert offsets[-1] == pytest.approx(min(speed * r.camera_tau, r.max_lag), rel=0.05)
    # a teleport far beyond the view snaps the camera to the torso
    frame = r.render(_q(speed * 3.0 + 50.0), [1.0, 0.0], t=3.0)
    assert r.camera[0] == speed * 3.0 + 50.0 and abs(_torso_column(frame) - W / 2) < 0.05 * W


def test_camera_is_deterministic_and_reset_snaps_it():
    seq = [(_q(0.02 * k), 0.01 * k) for k in range(20)]
    a, b = Renderer(make_params(), W, H, "rgb_array"), Renderer(make_params(), W, H, "rgb_array")
    fa = [a.render(q, [1, 1], t=t) for q, t in seq]
    fb = [b.render(q, [1, 1], t=t) for q, t in seq]
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb))
    a.render(_q(1.5), [1, 1], t=0.3)
    assert a.camera[0] < 1.5 - 1e-3  # lagging behind a 1.5 m move
    a.reset()
    a.render(_q(1.5), [1, 1], t=0.0)
    assert a.camera[0] == 1.5
    # without times a frame counts as 1/fps; a time that runs backwards also snaps
    a.render(_q(2.0), [1, 1], t=0.01)
    a.render(_q(2.2), [1, 1], t=0.0)
    assert a.camera[0] == 2.2


def _surface_rows(frame: np.ndarray) -> np.ndarray:
    """Per column, the top row of the ground line (NaN where the column has none)."""
    line = _mask(frame, rendering.GROUND_LINE)
    rows = np.argmax(line, axis=0).astype(float)
    rows[~line.any(axis=0)] = np.nan
    return rows


@pytest.mark.parametrize("ground", [
    grounds.slope(10.0, x_start=-5, x_stop=20, x_from=0.0),
    grounds.steps(height=0.1, length=0.5, x_start=-5, x_stop=20, x_from=-0.6),
    np.array([[-0.5, 0.5], [0.0, 0.05]]),  # shorter than the view: its end segments are extended
], ids=["slope", "steps", "two-point"])
def test_ground_is_drawn_where_the_ground_is(ground):
    params = make_params(groundp={"ground": ground})
    r = Renderer(params, W, H, "rgb_array")
    q = _q()
    q[1] += 3.0  # the robot out of the way, above the view
    frame = r.render(q, [0.0, 0.0])
    geom = r._geom
    measured = _surface_rows(frame)
    cols = np.arange(W)
    found = ~np.isnan(measured)
    assert found.mean() > 0.9
    # expected: between the highest and the lowest ground point a pixel either side of the
    # column's centre (a step's riser spans many rows in one or two columns)
    xs = r.camera[0] + (cols[:, None] + np.linspace(-1.5, 1.5, 13)[None, :] - W / 2) / r.scale
    ys = np.vectorize(geom.height_at)(xs)
    top = H / 2 - (ys.max(axis=1) - r.camera[1]) * r.scale
    low = H / 2 - (ys.min(axis=1) - r.camera[1]) * r.scale
    m = measured[found]
    assert np.all(m >= top[found] - 3.0) and np.all(m <= low[found] + 3.0)  # line width 2
    expected = H / 2 - (np.vectorize(geom.height_at)(xs[:, 6]) - r.camera[1]) * r.scale
    assert np.median(np.abs(m - expected[found])) <= 1.0
    # filled below the line, sky above
    mid = W // 2
    below = int(expected[mid]) + 6
    assert tuple(frame[below, mid]) in (rendering.GROUND_FILL, rendering.TICK)
    assert tuple(frame[int(expected[mid]) - 6, mid]) == rendering.SKY


def test_reset_with_new_params_draws_the_new_ground():
    r = Renderer(make_params(), W, H, "rgb_array")
    q = _q()
    flat = r.render(q, [1, 1])
    r.reset(make_params(groundp={"ground": grounds.steps(0.15, 0.4, x_start=-5, x_stop=20,
                                                            x_from=-0.3)}))
    stairs = r.render(q, [1, 1])
    assert np.nanmax(np.abs(_surface_rows(flat) - _surface_rows(stairs))) > 10


# -- human mode ------------------------------------------------------------------------------
@pytest.fixture
def agg():
    matplotlib = pytest.importorskip("matplotlib")
    old = matplotlib.get_backend()
    matplotlib.use("Agg", force=True)
    yield matplotlib
    matplotlib.use(old, force=True)


def test_human_mode_headless_warns_once_and_does_nothing(agg):
    r = Renderer(make_params(), W, H, "human")
    with pytest.warns(UserWarning, match="cannot open a window"):
        assert r.render(_q(), [1, 1]) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert r.render(_q(), [1, 1]) is None
    r.close()


def test_human_mode_headless_through_the_env_does_not_crash(agg):
    env = gym.make(ENV_ID, render_mode="human")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env.reset(seed=0)
        for _ in range(3):
            env.step(env.action_space.sample())
        assert env.render() is None
    env.close()


def test_human_mode_with_a_gui_that_fails_to_start_warns_and_does_nothing(agg, monkeypatch):
    plt = pytest.importorskip("matplotlib.pyplot")
    monkeypatch.setattr(rendering, "_is_interactive_backend", lambda backend: True)

    def no_display(*args, **kwargs):
        raise RuntimeError("no display name and no $DISPLAY environment variable")

    monkeypatch.setattr(plt, "figure", no_display)
    r = Renderer(make_params(), W, H, "human")
    with pytest.warns(UserWarning, match="opening a matplotlib window failed"):
        assert r.render(_q(), [1, 1]) is None
    assert r.render(_q(), [1, 1]) is None
    r.close()


def test_human_mode_updates_one_image_in_place(agg, monkeypatch):
    # Agg stands in for a GUI backend: the window code runs, nothing is shown.
    monkeypatch.setattr(rendering, "_is_interactive_backend", lambda backend: True)
    plt = pytest.importorskip("matplotlib.pyplot")
    r = Renderer(make_params(), W, H, "human", fps=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Agg says it cannot show figures
        r.render(_q(0.0), [1, 1], t=0.0)
        fig, artist = r._fig, r._image_artist
        r.render(_q(0.1), [0, 1], t=0.01)
    assert r._fig is fig and r._image_artist is artist
    assert len(fig.axes) == 1 and len(fig.axes[0].images) == 1
    shown = np.asarray(artist.get_array())
    expected = Renderer(make_params(), W, H, "rgb_array")
    expected.render(_q(0.0), [1, 1], t=0.0)
    assert np.array_equal(shown, expected.render(_q(0.1), [0, 1], t=0.01))
    number = fig.number
    r.close()
    assert not plt.fignum_exists(number)


# -- errors ----------------------------------------------------------------------------------
def test_missing_pillow_names_the_render_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(ImportError, match=r'pip install "biped-env\[render\]"'):
        Renderer(make_params(), W, H, "rgb_array")


def test_missing_matplotlib_names_the_render_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    r = Renderer(make_params(), W, H, "human")
    with pytest.raises(ImportError, match=r'pip install "biped-env\[render\]"'):
        r.render(_q(), [1, 1])


@pytest.mark.parametrize("kwargs, match", [
    (dict(render_mode="video"), "render_mode"),
    (dict(width=0), "width"),
    (dict(height=10.5), "height"),
    (dict(fps=0.0), "fps"),
    (dict(camera_tau=-1.0), "camera_tau"),
])
def test_bad_renderer_arguments_raise(kwargs, match):
    args = dict(width=W, height=H, render_mode="rgb_array") | kwargs
    with pytest.raises(ValueError, match=match):
        Renderer(make_params(), **args)


@pytest.mark.parametrize("q, touch, match", [
    (np.zeros(6), [0, 0], "q must"),
    (np.full(7, np.nan), [0, 0], "q must"),
    (None, [0, 0, 0], "touch must"),
])
def test_bad_state_raises(q, touch, match):
    r = Renderer(make_params(), W, H, "rgb_array")
    with pytest.raises(ValueError, match=match):
        r.render(_q() if q is None else q, touch)
