"""The compiled step (biped_env.physics.compiled.kernel) against the reference integrator, and its cache.

Oracle tests: each scenario is run for 1 s with the reference integrator; the compiled step
must reproduce every single step from the reference's states to 1e-12 and the whole 1 s
trajectory, run on its own with the same moments, to 1e-9. Each scenario also checks that
it exercises what it is named after (contact, sliding, the knee limiter, flight).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import biped_env
from biped_env.physics import groundtable
from biped_env.physics.compiled import kernel as _kernel
from biped_env.physics.compiled import layout
from biped_env.physics import scenarios
from biped_env.physics.params import make_params
from biped_env.physics.simulator import SimState, Simulator

#: Per step, every component of [q, qd, gcstate] (m, rad, m/s, rad/s) within
#: STEP_TOL * (1 + |value|): rounding-level differences of A and b (here L D L^T and shared
#: trig, in the reference LAPACK's LU) grow by cond(A) ~ 1e4 in qdd, to about 1e-12 rad/s
#: per step where the knee limiter stops a knee swinging at several rad/s (9e-13 at most
#: here), and to 1.5e-12 with the kernel's fused multiply-adds (jit.FASTMATH; standing).
STEP_TOL = 3e-12
TRAJECTORY_TOL = 1e-9
STEPS = 100  # 1 s at st = 0.01


@dataclass
class Run:
    params: object
    states: np.ndarray    # (STEPS + 1, 18): [q, qd, gcstate] after each step
    moments: np.ndarray   # (STEPS, 4)
    touch: np.ndarray     # (STEPS + 1, 2)


def _as_x(s: SimState) -> np.ndarray:
    return np.concatenate([s.coordinates, s.speeds, s.gcstate])


def _reference_run(params, moments_of) -> Run:
    """1 s with the reference backend; ``moments_of(k, state)`` gives the moments of step k."""
    sim = Simulator(params, "reference")
    init = params.initstate
    s = SimState(init.coordinates.copy(), init.speeds.copy(), init.gcstate.copy())
    states, moments, touch = [_as_x(s)], [], [sim.sensors(s)[0]]
    for k in range(STEPS):
        m = np.asarray(moments_of(k, s), dtype=np.float64)
        s = sim.step(s, m)
        states.append(_as_x(s))
        moments.append(m)
        touch.append(sim.sensors(s)[0])
    return Run(params, np.array(states), np.array(moments), np.array(touch))


def _hip_pd(beta0, kp=60.0, kd=2.0, knees=(0.0, 0.0)):
    def moments_of(k, s):
        q, qd = s.coordinates, s.speeds
        hips = -kp * (q[3:5] - beta0) - kd * qd[3:5]
        return [hips[0], hips[1], knees[0], knees[1]]
    return moments_of


def _walking():
    """The report's initial state (double support) under smooth open-loop moments."""
    p = make_params()
    def moments_of(k, s):
        t = k * p.st
        return [15 * np.sin(2 * np.pi * t), -15 * np.sin(2 * np.pi * t), 4 * np.cos(5 * t), 2.0]
    return _reference_run(p, moments_of)


def _drop(knee_angle=0.1, speed_x=0.0, **groundp):
    """The drop test's posture with the knees bent by ``knee_angle`` (rad) and held there by
    the limiter (``knees.max``) under the load, hips by a PD.

    Not the drop test proper: with straight legs its knees carry no moment and sit exactly
    on the limiter's bound (gamma ~ 1e-21), so that rounding decides each substep's branch
    and any two correct implementations part ways at once."""
    p0 = scenarios.drop_params()
    q = p0.initstate.coordinates.copy()
    q[5:7] = knee_angle
    speeds = np.zeros(7)
    speeds[0] = speed_x
    p = make_params(knees=dict(min=0.0, max=knee_angle), groundp=groundp or None,
                    initstate=dict(coordinates=q, speeds=speeds))
    return _reference_run(p, _hip_pd(q[3:5]))


def _standing():
    """Dropped from 3 cm with bent knees onto a high-friction ground: touchdown and settling
    in double support (with the default friction the splayed tips slide for most of the
    second, by an amount that depends on the step size, as slips do)."""
    return _drop(mus=3.0, muk=2.5)


def _flight():
    """High above the ground, knees free: no penalty force, RK3 substeps only."""
    p = scenarios.flight_params()
    return _reference_run(p, lambda k, s: [3.0, -2.0, 1.0, -1.0])


def _flight_knee_limiter():
    """In the air with the default knee limits and knee moments that hyperextend."""
    p = make_params(initstate=dict(coordinates=[0, 8.0, 0.0, -0.1, 0.2, 0.3, 0.05],
                                   speeds=[0.5, 1.0, 0.0, 0.5, -0.5, -2.0, -1.0]))
    return _reference_run(p, lambda k, s: [0.0, 0.0, -6.0, -3.0])


def _sliding():
    """Dropped with 0.5 m/s forward speed onto a low-friction ground: the tips slide."""
    return _drop(speed_x=0.5, mus=0.3, muk=0.2)


def _slope():
    """Dropped onto a 10 degree slope (tilted contact frames), knees bending under load."""
    p0 = scenarios.drop_params()
    q = p0.initstate.coordinates.copy()
    q[1] += 0.1
    p = make_params(groundp=dict(ground={"builder": "slope", "degrees": 10.0, "x_from": -1.0}),
                    initstate=dict(coordinates=q, speeds=np.zeros(7)))
    return _reference_run(p, _hip_pd(q[3:5], knees=(-5.0, -5.0)))


def _knee_limiter_on_ground():
    """The report's initial state with the left knee hyperextended and closing."""
    p0 = make_params()
    q = p0.initstate.coordinates.copy()
    qd = p0.initstate.speeds.copy()
    q[5], qd[5] = -0.03, -1.0
    p = make_params(initstate=dict(coordinates=q, speeds=qd))
    return _reference_run(p, lambda k, s: [0.0, 0.0, -3.0, 0.0])


SCENARIOS = {
    "walking": _walking, "standing": _standing, "flight": _flight,
    "flight_knee_limiter": _flight_knee_limiter, "sliding": _sliding, "slope": _slope,
    "knee_limiter_on_ground": _knee_limiter_on_ground,
}


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def run(request) -> tuple[str, Run]:
    return request.param, SCENARIOS[request.param]()


def _kernel_args(params):
    return (np.array(params.constants()), layout.make_cfg(params), layout.make_ground(params))


@pytest.mark.slow
def test_scenario_exercises_its_case(run):
    name, r = run
    q, gc, touch = r.states[:, :7], r.states[:, 14:], r.touch
    kn = r.params.knees
    if name.startswith("flight"):
        assert not touch.any()
    else:
        assert touch.any()
    both = (touch[1:] == 1) & (touch[:-1] == 1)
    moved = np.abs(np.diff(gc[:, [0, 2]], axis=0)) > 1e-3
    if name == "sliding":
        assert (both & moved).any(), "no tip slid while in contact"
    if name == "standing":
        assert (touch == 1).all(axis=1)[-20:].all(), "not in double support at the end"
        assert not (both & moved)[-50:].any(), "a tip slid while standing"
    if "knee_limiter" in name:
        assert ((q[:, 5:7] < kn.min) | (q[:, 5:7] > kn.max)).any(), "knee limiter never engaged"


def test_each_step_equals_reference(run):
    name, r = run
    p, cfg, ground = _kernel_args(r.params)
    worst = 0.0
    for k in range(STEPS):
        x = r.states[k].copy()
        _kernel.step(x, r.moments[k].copy(), p, cfg, ground)
        want = r.states[k + 1]
        worst = max(worst, float((np.abs(x - want) / (1.0 + np.abs(want))).max()))
    assert worst <= STEP_TOL, f"{name}: largest per-step difference {worst:.3g}"


def test_one_second_trajectory_equals_reference(run):
    name, r = run
    p, cfg, ground = _kernel_args(r.params)
    x = r.states[0].copy()
    worst = 0.0
    for k in range(STEPS):
        _kernel.step(x, r.moments[k].copy(), p, cfg, ground)
        worst = max(worst, float(np.abs(x - r.states[k + 1]).max()))
    assert worst <= TRAJECTORY_TOL, f"{name}: 1 s trajectory apart by {worst:.3g}"


def test_sensors_equal_reference(run):
    name, r = run
    ref = Simulator(r.params, "reference")
    fast = Simulator(r.params, "compiled")
    for k in range(0, STEPS + 1, 5):
        x = r.states[k]
        s = SimState(x[:7], x[7:14], x[14:])
        (t0, f0), (t1, f1) = ref.sensors(s), fast.sensors(s)
        np.testing.assert_array_equal(t0, t1)
        np.testing.assert_allclose(f1, f0, rtol=1e-12, atol=1e-9)


def test_simulator_backends_agree():
    p = make_params()
    init = p.initstate
    a = b = SimState(init.coordinates, init.speeds, init.gcstate, 0.0)
    ref, fast = Simulator(p, "reference"), Simulator(p, "compiled")
    for _ in range(20):
        a, b = ref.step(a, [5.0, -5.0, 1.0, 0.0]), fast.step(b, [5.0, -5.0, 1.0, 0.0])
    assert b.t == a.t
    np.testing.assert_allclose(b.coordinates, a.coordinates, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.gcstate, a.gcstate, rtol=0, atol=1e-10)


def test_simulator_rejects_bad_moments():
    sim = Simulator(make_params(), "compiled")
    init = sim.params.initstate
    s = SimState(init.coordinates, init.speeds, init.gcstate)
    with pytest.raises(ValueError, match="moments"):
        sim.step(s, np.zeros(3))
    with pytest.raises(ValueError, match="backend"):
        Simulator(make_params(), "fast")


def test_ground_segment_matches_searchsorted(rng):
    table = layout.make_ground(make_params(groundp=dict(ground={"builder": "rough"})))
    xs = table[0]
    probes = np.concatenate([rng.uniform(-6, 1001, 300), xs[::997], xs[::997] - 1e-12,
                             [-np.inf, np.inf, np.nan, xs[0], xs[-1]]])
    for v in probes:
        want = min(max(int(np.searchsorted(xs, v, side="right")) - 1, 0), xs.size - 2)
        for hint in (-1, want, want + 1, want - 1, 0, xs.size - 2, 17):
            assert groundtable.ground_segment(table, 0, float(v), hint) == want, (v, hint)


def test_zero_pivot_gives_nan_not_an_exception():
    """numpy's error model: a degenerate robot yields a non-finite state, which the env
    reports as diverged, instead of an exception inside the kernel."""
    p = make_params()
    args = _kernel_args(p)
    x = np.concatenate([p.initstate.coordinates, p.initstate.speeds, p.initstate.gcstate])
    x[:7] = np.nan
    _kernel.step(x, np.zeros(4), *args)
    assert not np.isfinite(x[:14]).all()


# -- the on-disk cache can not run stale ----------------------------------------------------
_PROBE = textwrap.dedent("""
    import json, sys
    import numpy as np
    from biped_env.physics.compiled import kernel as _kernel
    from biped_env.physics.compiled import layout
    from biped_env.physics import integrator
    from biped_env.physics.params import make_params
    assert _kernel.__file__.startswith(sys.argv[1]), _kernel.__file__
    p = make_params(groundp=dict(ground=[[-5.0, 0.0, 5.0], [0.1, 0.0, 0.1]]))
    x = np.concatenate([p.initstate.coordinates, p.initstate.speeds, p.initstate.gcstate])
    m = np.array([5.0, -5.0, 1.0, 0.0])
    args = (np.array(p.constants()), layout.make_cfg(p), layout.make_ground(p))
    out = np.empty(6)
    _kernel.sensors(x, *args, out)
    stats = _kernel.sensors.stats
    model = integrator.Model(p)
    touch, force = integrator.sensors(model, x[:7], x[7:14], x[14:])
    print(json.dumps({"sensors": out.tolist(), "reference": touch.tolist() + force.tolist(),
                      "hits": sum(stats.cache_hits.values()),
                      "misses": sum(stats.cache_misses.values())}))
""")


def _probe(root: Path, cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", _PROBE, str(root)], env=env, cwd=root,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} not found once in {path.name}"
    path.write_text(text.replace(old, new))


@pytest.mark.slow
def test_edited_callees_are_never_run_stale(tmp_path):
    """Edit a copy of the generated code and of the ground lookup, which the cached kernel
    calls from other modules: the next process must compile afresh and see it."""
    src = Path(biped_env.__file__).parent
    root = tmp_path / "src"
    shutil.copytree(src, root / "biped_env", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "numba_cache"

    first = _probe(root, cache)
    assert first["misses"] == 1 and first["hits"] == 0
    np.testing.assert_allclose(first["sensors"], first["reference"], rtol=1e-12, atol=1e-9)
    again = _probe(root, cache)
    assert again["hits"] == 1 and again["misses"] == 0, "the warm cache was not used"
    assert again["sensors"] == first["sensors"]

    # a callee in the generated module: the left tip 1 cm lower
    _edit(root / "biped_env" / "physics" / "generated.py",
          "out[1] = -l1*cos(t0) - l2*cos(t1) - t3", "out[1] = -l1*cos(t0) - l2*cos(t1) - t3 - 0.01")
    edited = _probe(root, cache)
    assert edited["misses"] == 1, "the edit of generated.py did not recompile the kernel"
    assert edited["sensors"][3] != first["sensors"][3]
    np.testing.assert_allclose(edited["sensors"], edited["reference"], rtol=1e-12, atol=1e-9)

    # a callee in the ground lookup: every tip measured on the first ground segment
    _edit(root / "biped_env" / "physics" / "groundtable.py", "    n = table.shape[1]\n",
          "    n = table.shape[1]\n    return 0\n")
    shared = _probe(root, cache)
    assert shared["misses"] == 1, "the edit of groundtable.py did not recompile the kernel"
    assert shared["sensors"] != edited["sensors"]


def test_the_kernels_sources_are_every_module_it_compiles(tmp_path):
    """The cache key covers every module whose functions compiled code calls (those registered
    as jitable, those wrapped by njit) and no module that only runs as Python; a change of any
    byte of one of them changes the key."""
    from biped_env.envs import compiled as env_compiled
    from biped_env.physics.compiled import jit

    def modules(sources):
        root = Path(biped_env.__file__).parent
        return {p.relative_to(root).with_suffix("").as_posix().replace("/", ".") for p in sources}

    physics = modules(_kernel.SOURCES)
    compiled_folder = {f"physics.compiled.{p.stem}" for p in Path(_kernel.__file__).parent.glob("*.py")
                       if p.name != "__init__.py"}
    assert compiled_folder <= physics
    assert {"physics.generated", "physics.groundtable", "physics.stepping", "physics.penalties"} <= physics
    registered = {m.removeprefix("biped_env.") for m in jit.REGISTERED}
    assert registered <= modules(env_compiled.SOURCES) and registered - {"envs.rules"} <= physics
    # the env step builds on the simulator step (not on its entry points)
    assert modules(env_compiled.SOURCES) == (physics - {"physics.compiled.kernel"}) | {"envs.compiled", "envs.rules"}
    for plain in ("physics.integrator", "physics.params", "physics.simulator", "envs.env"):
        assert plain not in physics | modules(env_compiled.SOURCES), plain
    # the key follows the bytes
    copies = []
    for path in _kernel.SOURCES:
        dst = tmp_path / path.relative_to(Path(biped_env.__file__).parent)
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(path.read_bytes())
        copies.append(dst)
    from biped_env.physics.compiled.cache import sources_hash
    before = sources_hash(copies)
    target = next(c for c in copies if c.name == "penalties.py" and c.parent.name == "physics")
    target.write_text(target.read_text().replace("fn = -ky * yp - by * ypd", "fn = -ky * yp - by * ypd  "))
    assert sources_hash(copies) != before


def test_shared_trig_equals_the_generated_functions(rng):
    from biped_env.physics import generated as gen
    from biped_env.physics.compiled.trig import share_trig
    mass, rhs = share_trig(gen.mass_matrix), share_trig(gen.rhs)
    assert mass is not gen.mass_matrix and rhs is not gen.rhs, "the rewrite did not apply"
    p = np.array(make_params().constants())
    for _ in range(200):
        q, qd = rng.uniform(-4, 4, 7), rng.uniform(-5, 5, 7)
        m, f = rng.uniform(-50, 50, 4), rng.uniform(-500, 500, 4)
        a0, a1, b0, b1 = np.empty((7, 7)), np.empty((7, 7)), np.empty(7), np.empty(7)
        gen.mass_matrix(q, p, a0)
        mass(q, p, a1)
        gen.rhs(q, qd, m, f, p, b0)
        rhs(q, qd, m, f, p, b1)
        np.testing.assert_allclose(a1, a0, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(b1, b0, rtol=1e-12, atol=1e-11)


def test_shared_trig_leaves_unexpected_source_alone():
    from biped_env.physics.compiled.trig import share_trig

    def no_angles(q, p, out):
        out[0] = q[0]
    assert share_trig(no_angles) is no_angles
    assert share_trig(len) is len


def test_ground_lookups_match_numpy_on_the_polyline_and_its_extensions():
    """The ground table and the height lookup against numpy: the table's rows are the points,
    their arc lengths and the segment tangents; the height is numpy.interp inside the ground
    and the end segments extended outside it."""
    p = make_params(groundp=dict(ground={"builder": "steps"}))
    gx, gy = np.asarray(p.groundp.ground[0]), np.asarray(p.groundp.ground[1])
    table = layout.make_ground(p)
    seg = np.hypot(np.diff(gx), np.diff(gy))
    np.testing.assert_array_equal(table[0], gx)
    np.testing.assert_array_equal(table[1], gy)
    np.testing.assert_allclose(table[2], np.concatenate([[0.0], np.cumsum(seg)]), rtol=1e-12)
    np.testing.assert_allclose(table[3, :-1], np.diff(gx) / seg, rtol=1e-14)
    np.testing.assert_allclose(table[4, :-1], np.diff(gy) / seg, rtol=1e-14, atol=1e-15)
    sims = [Simulator(p, "reference"), Simulator(p, "compiled")]
    rng = np.random.default_rng(0)
    inside = np.concatenate([rng.uniform(gx[0], gx[-1], 300), gx[1:-1], [1.0, 1.005]])
    for x in inside:
        want = np.interp(x, gx, gy)
        for sim in sims:
            assert abs(sim.ground_height(x) - want) < 1e-12, (x, sim.backend)
            assert abs(groundtable.ground_height(sim.ground_table, x) - want) < 1e-12
    for x in (gx[0] - 0.5, gx[-1] + 7.0):
        i, j = (0, 1) if x < gx[0] else (-2, -1)
        want = gy[i] + (x - gx[i]) * (gy[j] - gy[i]) / (gx[j] - gx[i])
        assert abs(sims[0].ground_height(x) - want) < 1e-9
