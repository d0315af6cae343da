"""Pushes at a gait event (training.phasepush): the spec's checks, and the pushes of a PD
walk checked by hand against the sensors and the spec, in the native vector env."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.envs import make_vec_env  # noqa: E402
from training.phasepush import DEFAULTS, PhasePushes, check_phase_pushes, check_phase_pushes_key  # noqa: E402

#: The env's own pushes never come (one every 1000 s): every push below is a phase push.
NEVER = {"interval": (1000.0, 1000.0), "impulse": (1.0, 1.0), "duration": 0.05, "direction": "both"}


def test_spec_defaults_and_errors_name_the_field():
    assert check_phase_pushes(None) is None
    full = check_phase_pushes({})
    assert full["direction"] == DEFAULTS["direction"] and full["share"] == DEFAULTS["share"]
    assert full["impulse"] == tuple(DEFAULTS["impulse"]) and full["gap"] == tuple(DEFAULTS["gap"])
    assert check_phase_pushes({"impulse": 15.0})["impulse"] == (15.0, 15.0)
    for bad, field in (({"impulse": [9.0, 3.0]}, "phase_pushes.impulse"),
                       ({"impulse": [-1.0, 3.0]}, "phase_pushes.impulse"),
                       ({"delay": [0.0, float("nan")]}, "phase_pushes.delay"),
                       ({"gap": "often"}, "phase_pushes.gap"),
                       ({"direction": "sideways"}, "phase_pushes.direction"),
                       ({"share": 0.0}, "phase_pushes.share"),
                       ({"share": 1.5}, "phase_pushes.share"),
                       ({"event": "landing"}, "phase_pushes.event"),
                       ({"when": "now"}, "phase_pushes"),
                       ([5.0, 18.0], "phase_pushes")):
        with pytest.raises(ValueError, match=field):
            check_phase_pushes(bad)
    assert check_phase_pushes_key(None) == []
    assert check_phase_pushes_key({})[0]["event"] == "liftoff"
    two = check_phase_pushes_key([{}, {"event": "touchdown", "direction": "forward"}])
    assert [(t["event"], t["direction"]) for t in two] == [("liftoff", "both"), ("touchdown", "forward")]
    for bad, field in (([], "phase_pushes must be"), ([{}, {"gap": -1}], r"phase_pushes\[1\].gap"),
                       ("liftoff", "phase_pushes must be")):
        with pytest.raises(ValueError, match=field):
            check_phase_pushes_key(bad)


def test_config_needs_env_pushes_and_the_native_vector_env():
    cfg = C.load_config("ppo")
    pushed = {**cfg, "env_kwargs": {**cfg["env_kwargs"], "pushes": {"impulse": [0.0, 15.0]}}}
    with pytest.raises(ValueError, match="phase_pushes: the training envs need pushes"):
        C.check_config("ppo", {**cfg, "phase_pushes": {}})
    with pytest.raises(ValueError, match="phase_pushes: needs vec_env: native"):
        C.check_config("ppo", {**pushed, "vec_env": "dummy", "phase_pushes": {}})
    C.check_config("ppo", {**pushed, "vec_env": "native", "phase_pushes": {"impulse": 15.0}})
    with pytest.raises(ValueError, match="phase_pushes.share"):
        C.check_config("ppo", {**pushed, "vec_env": "native", "phase_pushes": {"share": -1}})


@pytest.mark.parametrize("event, direction", [("liftoff", "backward"), ("liftoff", "both"),
                                              ("touchdown", "forward")])
def test_pushes_begin_after_an_event_past_the_gap(event, direction):
    """The PD controller's steps in 6 envs (episodes end and start again), pushed by the
    wrapper only: each push begins ``delay`` steps after the step after one whose touch
    sensor went from 1 to 0 (lift-off) or 0 to 1 (touchdown), that event the first one
    ``gap`` or more after the env's last pushed step or its episode's start; each has the
    spec's impulse and direction."""
    from baselines.pd import PDController
    n, st, steps, gap = 6, 0.01, 5, 60      # 0.05 s pushes of 2 N s: 40 N for 5 steps
    spec = {"event": event, "impulse": [2.0, 2.0], "direction": direction, "delay": [0.03, 0.03],
            "gap": [0.6, 0.6]}
    before, after = (1.0, 0.0) if event == "liftoff" else (0.0, 1.0)
    venv = PhasePushes(make_vec_env({"pushes": NEVER}, n, 3000, "native"), spec, seed=3)
    venv.seed(11)
    obs = venv.reset()
    pd = PDController()
    touch = np.full((n, 2), -1.0)
    last = np.full(n, -1)                 # the env's last pushed step (its start: the step before)
    events = [[] for _ in range(n)]        # event steps past the gap, not yet pushed
    prev = np.zeros(n, dtype=bool)
    signs, pushes, ended = set(), 0, 0
    for k in range(900):
        obs, _, dones, infos = venv.step(pd.predict(obs)[0])
        force = np.array([np.asarray(i["push"])[0] for i in infos])
        now = force != 0.0
        for e in np.flatnonzero(now & ~prev):
            # the first event past the gap, 4 steps before (3 of delay, then the push)
            assert events[e] and events[e][0] == k - 4, (e, k, events[e])
            assert abs(force[e]) == pytest.approx(2.0 / (steps * st))
            signs.add(np.sign(force[e]))
            pushes += 1
        for e in np.flatnonzero(now):
            last[e] = k
            events[e] = []
        prev = now
        s = np.array([[i["s_L"], i["s_R"]] for i in infos])
        for e in np.flatnonzero(np.any((touch == before) & (s == after), axis=1) & ~now):
            if k - last[e] >= gap:
                events[e].append(k)
        touch = s
        for e in np.flatnonzero(dones):
            touch[e], last[e], events[e], prev[e] = -1.0, k, [], False
            ended += 1
    assert venv.pushes == pushes >= 2 * n, (venv.pushes, pushes, ended)
    assert signs == {"backward": {-1.0}, "forward": {1.0}, "both": {-1.0, 1.0}}[direction]
    venv.close()


def test_the_evaluation_envs_layer_pushes_nothing():
    """``wrap_envs(..., training=False)`` gives the evaluation env the same layers (SB3's
    statistics sync walks both wrapper chains side by side), inactive: its steps equal the
    bare env's bit for bit, while the training env's layers push (one per spec)."""
    from training import train as T
    cfg = {"phase_pushes": [{"impulse": 5.0, "gap": 0.1, "delay": 0.0},
                            {"event": "touchdown", "impulse": 3.0, "gap": 0.1, "delay": 0.0}]}
    kw = {"pushes": NEVER}
    runs = [T.wrap_envs(cfg, make_vec_env(dict(kw), 3, 400, "native"), training=False, seed=1),
            make_vec_env(dict(kw), 3, 400, "native"),
            T.wrap_envs(cfg, make_vec_env(dict(kw), 3, 400, "native"), seed=1)]
    assert isinstance(runs[0], PhasePushes) and not runs[0].active and runs[2].active
    assert isinstance(runs[0].venv, PhasePushes) and isinstance(runs[2].venv, PhasePushes)
    assert (runs[2].event, runs[2].venv.event) == ("touchdown", "liftoff")
    for v in runs:
        v.seed(5)
        v.reset()
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = rng.uniform(-0.5, 0.5, (3, 4))
        (o0, r0, *_), (o1, r1, *_), _ = (v.step(a) for v in runs)
        np.testing.assert_array_equal(o0, o1)
        np.testing.assert_array_equal(r0, r1)
    assert runs[0].pushes == runs[0].venv.pushes == 0
    assert runs[2].pushes > 0 and runs[2].venv.pushes > 0
    for v in runs:
        v.close()
