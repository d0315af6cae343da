"""The grace window after a push (training.grace): the column reader it uses, the window
by hand, the gait terms and the clock's term left out in it, in both kinds of vector env, and
the floor on the window's rewards."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.clock import GaitClock  # noqa: E402
from training.envs import make_vec_env  # noqa: E402
from training.grace import GraceFloor, PushWindow, check_floor, check_grace  # noqa: E402
from training.infos import info_column, step_infos  # noqa: E402
from training.reward import GaitReward  # noqa: E402

KW = {"exclude_current_positions_from_observation": True,
      "pushes": {"interval": (0.1, 0.2), "impulse": (1.0, 2.0), "duration": 0.03, "direction": "both"}}


def test_info_column_reads_views_and_dicts_as_get_does():
    n = 5
    cols = {"push": np.arange(2.0 * n).reshape(n, 2), "x": np.arange(n) * 0.5}
    views = step_infos(cols, n)
    views[1] = views[1].copy()                   # a wrapper's copy
    views[2]["push"] = np.array([9.0, 9.0])      # a value of its own
    del views[3]["x"]                            # a view that left its step's columns
    want = np.array([np.asarray(v.get("push", np.zeros(2))) for v in views])
    np.testing.assert_array_equal(info_column(views, "push", np.zeros(2)), want)
    assert want[2].tolist() == [9.0, 9.0] and want[3].tolist() == [6.0, 7.0]
    np.testing.assert_array_equal(info_column(views, "missing", 0.0), np.zeros(n))
    dicts = [{"x": 1.0}, {}, {"x": 3.0}]
    np.testing.assert_array_equal(info_column(dicts, "x", -1.0), [1.0, -1.0, 3.0])
    col = info_column(step_infos(cols, n), "x", 0.0)
    col[0] = 99.0                                # a copy, not the step's column
    assert cols["x"][0] == 0.0


def test_the_window_covers_the_pushed_steps_and_grace_after_them():
    w = PushWindow(2, grace=0.03, st=0.01)
    pushed = {3, 4, 9}                           # env 0's pushed steps; env 1 is never pushed
    seen = []
    for k in range(14):
        infos = [{"push": np.array([5.0 if k in pushed else 0.0, 0.0])}, {}]
        dones = np.array([k == 11, False])       # env 0's episode ends at step 11
        seen.append(w.step(infos, dones))
    seen = np.array(seen)
    assert not seen[:, 1].any()
    assert np.flatnonzero(seen[:, 0]).tolist() == [3, 4, 5, 6, 7, 9, 10, 11]   # 12, 13: new episode
    assert not PushWindow(1, 0.0, 0.01).step([{"push": np.ones(2)}], np.zeros(1)).any()
    assert PushWindow(1, 0.005, 0.01).step([{"push": np.ones(2)}], np.zeros(1)).all()  # the push itself


@pytest.mark.parametrize("kind", ["dummy", "native"])
def test_no_gait_or_clock_term_is_paid_in_the_window(kind):
    """The same envs, seeds and actions with and without a grace of 0.05 s: the rewards agree
    outside the window (found by hand from info["push"]); in it the grace run is paid the
    rewards without the terms (their info values are 0 there)."""
    n, st, grace = 3, 0.01, 0.05
    runs = []
    for g in (0.0, grace):
        venv = make_vec_env(dict(KW), n, 300, kind)
        venv = GaitReward(venv, energy=0.7, action_rate=0.3, air_time=2.0, posture=0.4, push_grace=g)
        venv = GaitClock(venv, weight=0.5, push_grace=g)
        venv.seed(3)
        venv.reset()
        runs.append(venv)
    rng = np.random.default_rng(1)
    since = np.full(n, 10**6)
    inside = outside = 0
    terms = ("reward_energy", "reward_action_rate", "reward_air_time", "reward_posture", "reward_clock")
    for _ in range(400):
        a = rng.uniform(-0.3, 0.3, (n, 4))
        (o0, r0, d0, i0), (o1, r1, d1, i1) = (v.step(a) for v in runs)
        np.testing.assert_array_equal(o0, o1)
        pushed = np.array([np.any(np.asarray(i0[k].get("push", np.zeros(2))) != 0) for k in range(n)])
        since = np.where(pushed, 0, since + 1)
        window = since <= round(grace / st)
        shaped = np.array([sum(i0[k][t] for t in terms) for k in range(n)])
        np.testing.assert_allclose(r1, np.where(window, r0 - shaped, r0), rtol=1e-5, atol=1e-4)
        for k in np.flatnonzero(window):
            assert all(i1[k][t] == 0.0 for t in terms)
        inside += int(np.sum(window & (np.abs(shaped) > 1e-3)))
        outside += int(np.sum(~window))
        since[d0] = 10**6
    assert inside > 20 and outside > 200, (inside, outside)
    for v in runs:
        v.close()


def test_config_checks_push_grace():
    cfg = C.load_config("ppo")
    assert check_grace(None) == 0.0 and check_grace(0.5) == 0.5
    with pytest.raises(ValueError, match="push_grace: the training envs have no pushes"):
        C.check_config("ppo", {**cfg, "push_grace": 0.5})
    C.check_config("ppo", {**cfg, "push_grace": 0.5,
                           "env_kwargs": {**cfg["env_kwargs"], "pushes": {"impulse": [0.0, 15.0]}}})
    for bad in (-0.1, "long", float("nan")):
        with pytest.raises(ValueError, match="push_grace"):
            check_grace(bad)


@pytest.mark.parametrize("kind", ["dummy", "native"])
def test_the_floor_raises_the_window_rewards_only(kind):
    """The same envs, seeds and actions with and without a floor of 0.5 on a 0.05 s window:
    outside the window (found by hand from info["push"]) the rewards agree; in it the floored
    run is paid max(reward, 0.5), and info["reward_grace_floor"] holds what was added. Bang-bang
    actions, so that some window rewards lie below the floor and some above it."""
    n, st, grace, floor = 3, 0.01, 0.05, 0.5
    runs = []
    for f in (None, floor):
        venv = make_vec_env(dict(KW), n, 300, kind)
        if f is not None:
            venv = GraceFloor(venv, grace, f)
        venv.seed(4)
        venv.reset()
        runs.append(venv)
    rng = np.random.default_rng(2)
    since = np.full(n, 10**6)
    raised = kept = outside = 0
    for _ in range(400):
        a = np.sign(rng.uniform(-1.0, 1.0, (n, 4)))
        (o0, r0, d0, i0), (o1, r1, d1, i1) = (v.step(a) for v in runs)
        np.testing.assert_array_equal(o0, o1)
        pushed = np.array([np.any(np.asarray(i0[k].get("push", np.zeros(2))) != 0) for k in range(n)])
        since = np.where(pushed, 0, since + 1)
        window = since <= round(grace / st)
        want = np.where(window, np.maximum(r0, floor), r0)
        np.testing.assert_allclose(r1, want, rtol=1e-6, atol=1e-6)
        added = np.array([i1[k]["reward_grace_floor"] for k in range(n)])
        np.testing.assert_allclose(added, want - r0, rtol=1e-5, atol=1e-5)
        raised += int(np.sum(window & (r0 < floor)))
        kept += int(np.sum(window & (r0 > floor)))
        outside += int(np.sum(~window))
        since[d0] = 10**6
    assert raised > 5 and kept > 5 and outside > 200, (raised, kept, outside)
    for v in runs:
        v.close()


def test_config_checks_push_grace_floor():
    cfg = C.load_config("ppo")
    pushed = {**cfg, "env_kwargs": {**cfg["env_kwargs"], "pushes": {"impulse": [0.0, 15.0]}}}
    assert check_floor(None) is None and check_floor(0) == 0.0 and check_floor(-1.5) == -1.5
    C.check_config("ppo", {**pushed, "push_grace": 0.5, "push_grace_floor": 0.0})
    with pytest.raises(ValueError, match="push_grace_floor: needs a grace window"):
        C.check_config("ppo", {**pushed, "push_grace_floor": 0.0})
    for bad in ("low", float("inf"), [0.0]):
        with pytest.raises(ValueError, match="push_grace_floor"):
            check_floor(bad)
    venv = make_vec_env(dict(KW), 1, 10, "dummy")
    with pytest.raises(ValueError, match="needs a grace window"):
        GraceFloor(venv, 0.0, 0.0)
    with pytest.raises(ValueError, match="floor must be a number"):
        GraceFloor(venv, 0.1, None)
    venv.close()
