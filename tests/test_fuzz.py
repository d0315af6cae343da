"""Property tests of every input: it either works or raises ValueError.

Hypothesis draws parameters, env settings, states, actions, seeds and damaged files; each
test asserts the contract of the package's inputs: a call either works, with finite
observations and rewards, or raises ``ValueError`` (never another exception), and never
hangs (each example is bounded by a timer, and by hypothesis's deadline).

Bounded for CI: the module runs in well under a minute at the default example counts.
``BIPED_FUZZ_EXAMPLES=N`` runs N examples per test instead; the local campaign is five runs
of ``BIPED_FUZZ_EXAMPLES=2000 python -m pytest tests/test_fuzz.py --hypothesis-seed=S``
(a campaign found scipy crashing on a damaged .mat, now checked first by
:func:`biped_env.util.npz.check_mat`; since then 5 x 12,000 examples have found nothing).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from biped_env import grounds  # noqa: E402
from biped_env.envs.env import FiveLinkBipedEnv  # noqa: E402
from biped_env.physics.params import BipedParams, load_toml, make_params  # noqa: E402

#: Examples per test: the CI default, or the BIPED_FUZZ_EXAMPLES environment variable.
EXAMPLES = int(os.environ.get("BIPED_FUZZ_EXAMPLES", "0")) or None
#: Longest one example may take before it counts as a hang (s).
HANG_S = 30.0


def fuzz(default: int):
    """Hypothesis settings: ``default`` examples (or BIPED_FUZZ_EXAMPLES), no example
    database (nothing written beside the tests), no deadline.

    No deadline: the reference backend's step of a wild state (speeds of hundreds of rad/s)
    takes up to ``substeps * (2 * 2**REFINE_DEPTH - 1)`` solves, some seconds, so three of
    them on a busy 2-core host can pass a 10 s deadline; Hypothesis then shrinks with a
    tracer on, which can slow such a step past :data:`HANG_S` (a CI run ended so, the first
    failure hidden behind the hang). :func:`bounded` still catches a call that does not
    end."""
    return settings(max_examples=EXAMPLES or default, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much],
                    print_blob=True)


class Hang(BaseException):
    """An example ran past :data:`HANG_S`."""


@contextlib.contextmanager
def bounded(seconds: float = HANG_S):
    """Raise :class:`Hang` in the main thread after ``seconds`` (where SIGALRM exists)."""
    if not hasattr(signal, "setitimer"):
        yield
        return

    def ring(signum, frame):
        raise Hang(f"no result after {seconds} s")

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def works_or_value_error(fn, *args, **kwargs):
    """``fn(...)``'s result, or None where it raised ValueError; anything else fails."""
    with bounded():
        try:
            out = fn(*args, **kwargs)
        except ValueError as exc:
            hypothesis.event(f"{getattr(fn, '__name__', fn)}: ValueError"
                             + (f" ({str(exc)[:30]})" if os.environ.get("BIPED_FUZZ_WHY") else ""))
            return None
    hypothesis.event(f"{getattr(fn, '__name__', fn)}: works")
    return out


# -- strategies --------------------------------------------------------------------------------
huge_ints = st.integers(min_value=-(10**400), max_value=10**400)
any_float = st.floats(allow_nan=True, allow_infinity=True)
junk = st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.binary(max_size=4),
                 huge_ints, any_float, st.lists(any_float, max_size=3),
                 st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))


def mostly(valid, *invalid, weight: int = 10):
    """``valid`` about ``weight`` times as often as each of ``invalid``."""
    # distinct copies: one_of would merge the same strategy given twice
    return st.one_of(*[valid.map(lambda v: v) for _ in range(weight)], *invalid)


def number(lo: float, hi: float):
    """Mostly numbers in [lo, hi], sometimes any float or junk."""
    return mostly(st.floats(lo, hi), any_float, junk)


def vector(n: int, lo: float, hi: float):
    return mostly(st.lists(st.floats(lo, hi), min_size=n, max_size=n),
                  st.lists(any_float, min_size=n, max_size=n),
                  st.lists(number(lo, hi), min_size=0, max_size=n + 1), junk, weight=12)


def section(fields: dict):
    return mostly(st.fixed_dictionaries({}, optional=fields), junk)


builder = st.one_of(
    st.fixed_dictionaries({"builder": st.just("flat")},
                          optional={"dx": number(1e-4, 2.0), "x_start": number(-1e7, 0),
                                    "x_stop": number(1.0, 1e7), "height": number(-1e7, 1e7)}),
    st.fixed_dictionaries({"builder": st.just("slope"), "degrees": number(-95, 95)},
                          optional={"dx": number(1e-4, 2.0), "x_from": number(-10, 10)}),
    st.fixed_dictionaries({"builder": st.just("steps")},
                          optional={"height": number(-1.0, 1.0), "length": number(1e-6, 10.0),
                                    "ramp": number(1e-7, 1.0), "dx": number(1e-4, 2.0),
                                    "x_stop": number(1.0, 1e7), "x_from": number(-10, 10)}),
    st.fixed_dictionaries({"builder": st.just("rough")},
                          optional={"amplitude": number(0, 1e7), "seed": st.one_of(st.integers(-5, 10**6), junk),
                                    "dx": number(1e-4, 2.0)}),
    st.fixed_dictionaries({"builder": junk}),
    st.fixed_dictionaries({"builder": st.just("flat"), "bogus": junk}),
)

ground_array = st.one_of(
    st.integers(2, 6).flatmap(lambda n: st.tuples(
        st.lists(st.floats(-1e308, 1e308), min_size=n, max_size=n),
        st.lists(st.floats(-1e308, 1e308), min_size=n, max_size=n)).map(
        lambda xy: [sorted(xy[0]), xy[1]])),
    st.integers(2, 6).flatmap(lambda n: st.tuples(
        st.lists(st.floats(-20, 20), min_size=n, max_size=n, unique=True),
        st.lists(st.floats(-1, 1), min_size=n, max_size=n)).map(
        lambda xy: [sorted(xy[0]), xy[1]])),
    st.lists(st.lists(any_float, max_size=4), max_size=3), junk)

params_kwargs = st.fixed_dictionaries({}, optional={
    "robot": section({"l": vector(3, 0.01, 5), "r": vector(3, 0.005, 5),
                      "m": vector(3, 0.01, 100)}),
    "initstate": (section({"coordinates": vector(7, -5, 5), "speeds": vector(7, -10, 10),
                                    "gcstate": st.one_of(
                                        st.tuples(st.floats(-5, 5), st.sampled_from([0.0, 1.0, 0.5, 7.0]),
                                                  st.floats(-5, 5), st.sampled_from([0, 1, -1])).map(list),
                                        vector(4, -5, 5))})),
    "knees": section({"kk": number(0, 1e6), "bk": number(0, 1e4),
                      "min": number(-1, 1), "max": number(0, 4)}),
    "groundp": section({"ground": st.one_of(builder, ground_array),
                        "ky": number(0, 1e6), "by": number(0, 1e4), "kx": number(0, 1e6),
                        "bx": number(0, 1e4), "mus": number(0, 3), "muk": number(0, 3)}),
    "g": number(-20, 20),
    "st": st.one_of(number(1e-4, 1.0), st.floats(1e-320, 1e6)),
    "sim_dt": st.one_of(number(1e-5, 0.01), st.floats(5e-324, 1e3)),
})


@given(kwargs=params_kwargs)
@fuzz(1000)
@pytest.mark.slow
def test_parameters_work_or_raise_value_error(kwargs):
    p = works_or_value_error(make_params, **kwargs)
    if p is not None:
        assert isinstance(p, BipedParams)
        assert 1 <= p.substeps <= 100_000
        assert np.all(np.isfinite(p.groundp.ground)) and p.groundp.ground.shape[1] <= 1_000_000


@given(name=st.sampled_from(sorted(grounds.BUILDERS)),
       args=st.dictionaries(st.sampled_from(["x_start", "x_stop", "dx", "height", "degrees", "length",
                                             "ramp", "x_from", "amplitude", "seed", "other"]),
                            st.one_of(number(-1e7, 1e7), number(1e-9, 1.0)), max_size=4))
@fuzz(800)
@pytest.mark.slow
def test_ground_builders_work_or_raise_value_error(name, args):
    out = works_or_value_error(grounds.build, {"builder": name, **args})
    if out is not None:
        assert out.ndim == 2 and out.shape[0] == 2 and out.shape[1] <= 1_000_001


# -- the env: settings, states, actions -----------------------------------------------------
settings_kwargs = st.fixed_dictionaries({}, optional={
    "max_torque": number(1e-3, 1e3), "forward_reward_weight": number(-10, 10),
    "ctrl_cost_weight": st.one_of(number(-1, 1), st.floats(-1e308, 1e308)),
    "healthy_reward": number(-10, 10), "reset_noise_scale": number(0, 0.1),
    "terminate_when_unhealthy": mostly(st.booleans(), junk),
    "exclude_current_positions_from_observation": mostly(st.booleans(), junk),
    "healthy_z_range": mostly(st.tuples(st.floats(-1, 1), st.floats(0.5, 3)), junk),
    "healthy_angle_range": mostly(st.tuples(st.floats(-2, 0), st.floats(0, 2)), junk),
    "width": mostly(st.integers(16, 1024), st.integers(-5, 20000), junk),
    "height": mostly(st.integers(16, 1024), st.integers(-5, 20000), junk),
    "st": st.sampled_from([0.01, 0.02, 0.005, 0.03]),
    "sim_dt": st.sampled_from([0.002, 0.001, 0.005, 0.01, 0.003]),
    "groundp": st.one_of(section({"ground": builder}), section({"ground": ground_array}),
                         section({"ky": number(0, 1e6), "by": number(0, 1e4), "mus": number(0, 3)})),
    "knees": section({"kk": number(0, 1e5), "bk": number(0, 1e3)}),
    "initstate": section({"speeds": vector(7, -5, 5), "coordinates": vector(7, -1, 2)}),
    "g": number(-20, 20),
    "robot": section({"m": vector(3, 0.1, 50), "l": vector(3, 0.1, 2)}),
})

action = st.one_of(
    st.lists(st.floats(-3, 3), min_size=4, max_size=4).map(np.array),
    st.lists(st.floats(-3, 3), min_size=4, max_size=4).map(np.array),
    st.lists(any_float, min_size=4, max_size=4).map(np.array),
    st.lists(st.floats(-1e308, 1e308), min_size=4, max_size=4),
    st.lists(number(-1, 1), max_size=5), junk)

state_change = st.fixed_dictionaries({}, optional={
    "coordinates": vector(7, -3, 3), "speeds": vector(7, -20, 20),
    "gcstate": st.one_of(st.tuples(st.floats(-5, 5), st.sampled_from([0.0, 1.0, 0.5, 7.0, -0.0]),
                                   st.floats(-5, 5), st.sampled_from([0.0, 1.0, np.nan])).map(list),
                         vector(4, -5, 5)),
    "t": number(0, 1e6), "extra": junk})


@functools.cache
def _default_env(backend: str) -> FiveLinkBipedEnv:
    env = FiveLinkBipedEnv(backend=backend)
    env.reset(seed=0)
    env.step(np.zeros(4))
    return env


@pytest.fixture(scope="module", autouse=True)
def _compiled_before_the_examples():
    """Compile the kernels (tens of seconds on a cold cache) before any example runs, so
    that neither the hang timer nor hypothesis's deadline counts the compile."""
    _default_env("compiled")
    _vector()


def _check_step(env, a) -> None:
    before = env.get_state()
    with bounded():
        try:
            obs, reward, terminated, truncated, info = env.step(a)
        except ValueError:
            hypothesis.event("step: ValueError")
            after = env.get_state()
            assert all(np.array_equal(before[k], after[k]) for k in before), "a bad action changed the state"
            return
    hypothesis.event("step: works" + (", diverged" if info["diverged"] else ""))
    assert np.all(np.isfinite(obs)), f"non-finite observation {obs}"
    assert math.isfinite(reward), f"non-finite reward {reward}"
    assert isinstance(terminated, bool) and truncated is False


@given(kwargs=settings_kwargs, seed=st.one_of(st.none(), st.integers(-3, 2**64), junk),
       actions=st.lists(action, min_size=1, max_size=6))
@fuzz(500)
@pytest.mark.slow
def test_env_settings_and_actions(kwargs, seed, actions):
    env = works_or_value_error(FiveLinkBipedEnv, **kwargs)
    if env is None:
        return
    out = works_or_value_error(env.reset, seed=seed)
    if out is None:
        out = env.reset(seed=0)
    assert np.all(np.isfinite(out[0]))
    for a in actions:
        _check_step(env, a)


@given(change=state_change, actions=st.lists(action, min_size=1, max_size=3),
       backend=st.sampled_from(["compiled", "compiled", "compiled", "reference"]))
@fuzz(800)
@pytest.mark.slow
def test_set_state_then_step(change, actions, backend):
    env = _default_env(backend)
    env.reset(seed=0)
    before = env.get_state()
    state = {**before, **change}
    with bounded():
        try:
            env.set_state(state)
            taken = True
        except ValueError:
            taken = False
    after = env.get_state()
    if taken:
        for k in ("coordinates", "speeds", "gcstate"):
            np.testing.assert_array_equal(after[k], np.asarray(state[k], dtype=float))
    else:
        assert all(np.array_equal(before[k], after[k]) for k in before), "a bad state was half set"
    for a in actions:
        _check_step(env, a)


@given(seed=st.one_of(st.none(), st.integers(-3, 2**64), junk,
                      st.lists(st.one_of(st.none(), st.integers(-2, 100), junk), min_size=0, max_size=4)),
       actions=st.lists(st.one_of(st.lists(st.lists(st.floats(-2, 2), min_size=4, max_size=4),
                                           min_size=3, max_size=3).map(np.array), junk), max_size=3))
@fuzz(500)
@pytest.mark.slow
def test_vector_env_seeds_and_actions(seed, actions):
    v = _vector()
    out = works_or_value_error(v.reset, seed=seed)
    if out is None:
        out = v.reset(seed=0)
    assert np.all(np.isfinite(out[0]))
    for a in actions:
        with bounded():
            try:
                obs, rew, term, trunc, info = v.step(a)
            except ValueError:
                continue
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))


@functools.cache
def _vector():
    import gymnasium as gym
    v = gym.make_vec("biped_env/FiveLinkBiped-v0", num_envs=3, vectorization_mode="vector_entry_point")
    # the first step compiles the batch kernels (tens of seconds on a cold cache): done here,
    # outside the examples' hang timer
    v.reset(seed=0)
    v.step(np.zeros((3, 4), np.float32))
    return v


# -- files --------------------------------------------------------------------------------------
_TMP = Path(tempfile.mkdtemp(prefix="biped-fuzz-"))


@functools.cache
def _originals() -> dict[str, bytes]:
    from baselines.cr import DEFAULT_MODEL_FILE, load_model, save_model
    from biped_env.tool.simdata import open_loop
    from biped_env.tool.statefile import write_state
    d = open_loop(np.zeros((4, 4)))
    d.save(_TMP / "data.npz")
    d.save(_TMP / "data.mat")
    model, dp = load_model(DEFAULT_MODEL_FILE)
    save_model(_TMP / "model.mat", model[:2], dp)
    write_state(_TMP / "state.toml", d.state_at(0.0))
    (_TMP / "params.toml").write_text('st = 0.01\n[groundp]\nground = { builder = "steps", length = 0.5 }\n'
                                      '[knees]\nkk = 900.0\n')
    import scipy.io
    mat = scipy.io.loadmat(_TMP / "data.mat")  # the same data in an uncompressed file
    scipy.io.savemat(_TMP / "data-plain.mat", {"data": mat["data"]}, do_compression=False)
    out = {name: (_TMP / name).read_bytes() for name in ("data.npz", "data.mat", "model.mat",
                                                        "data-plain.mat", "state.toml",
                                                        "params.toml")}
    out["model.npz"] = Path(DEFAULT_MODEL_FILE).read_bytes()
    return out


def _read(name: str, path: Path):
    from baselines.cr import load_model
    from biped_env.tool.simdata import load
    from biped_env.tool.statefile import read_state
    if name.startswith("data"):
        return load(path)
    if name.startswith("model"):
        return load_model(path)
    if name == "state.toml":
        return read_state(path)
    return make_params(base=load_toml(path))


@st.composite
def damaged(draw):
    name = draw(st.sampled_from(sorted(_originals())))
    raw = bytearray(_originals()[name])
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "zero", "replace", "grow"]))
        i = draw(st.integers(0, max(len(raw) - 1, 0)))
        if kind == "truncate":
            del raw[i:]
        elif kind == "flip" and raw:
            raw[i] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            raw[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "zero":
            raw[i:i + draw(st.integers(1, 64))] = bytes(min(64, len(raw) - i))
        elif kind == "replace":
            raw = bytearray(draw(st.binary(max_size=64)))
        elif kind == "grow":  # a number in a text file made long
            raw[i:i] = b"9" * draw(st.integers(1, 400))
    return name, bytes(raw)


@given(case=damaged())
@fuzz(600)
@pytest.mark.slow
def test_damaged_files_load_or_raise_value_error(case):
    name, raw = case
    path = _TMP / f"damaged-{name}"
    path.write_bytes(raw)
    works_or_value_error(_read, name, path)


def test_originals_load():
    for name in _originals():
        path = _TMP / f"copy-{name}"
        path.write_bytes(_originals()[name])
        assert _read(name, path) is not None
