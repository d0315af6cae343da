"""Varied worlds: terrain families, domain randomization and pushes, per episode and per env."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import biped_env
from biped_env import dynamics
from biped_env.envs import worldgen as _worldgen
from biped_env.envs import terrain
from biped_env.envs import worlds
from biped_env.physics.groundtable import GroundGeometry
from test_env import checker_warnings
from test_vector import _assert_same, _pair, _run

ENV_ID = biped_env.ENV_ID
RANDOMIZE = dict(mass=0.15, friction=(0.5, 1.5), ground_stiffness=(0.5, 2.0),
                 motor_strength=(0.7, 1.1), latency=(0, 2), obs_noise=0.01)
PUSHES = dict(interval=(0.1, 0.3), impulse=(5.0, 15.0), duration=0.05, direction="both")
ALL = dict(terrain="mixed", randomize=RANDOMIZE, pushes=PUSHES)


def _specs():
    yield from (terrain.parse_spec(f) for f in terrain.FAMILIES)
    yield terrain.parse_spec({"family": "slope", "degrees": (-4, 4), "length": 12.3})
    yield terrain.parse_spec({"family": "steps", "height": 0.04, "tread": (0.3, 0.6)})
    yield terrain.parse_spec({"family": "stairs", "riser": -0.03, "flight": 2, "difficulty": 0.3})
    yield terrain.parse_spec({"family": "mixed", "difficulty": 0.5, "segment": (0.5, 1.0)})


# -- terrain ---------------------------------------------------------------------------------
def test_compiled_terrain_equals_the_plain_python_builder():
    rng = np.random.default_rng(0)
    for spec in _specs():
        for _ in range(4):
            rec = terrain.draw(spec, rng)
            ground = terrain.build(rec)
            np.testing.assert_array_equal(ground, terrain.build_reference(rec), err_msg=spec.family)
            assert ground.shape == (2, terrain.point_count(spec.length))
            assert np.all(np.diff(ground[0]) > 0)
            # the table the vector env builds is the one the single env's simulator makes
            table = terrain.build_table(spec, rec["seed"])
            np.testing.assert_array_equal(table, GroundGeometry.from_ground(ground).table)


def test_start_patch_is_level_and_difficulty_zero_is_flat():
    rng = np.random.default_rng(1)
    for family in terrain.FAMILIES:
        g = terrain.build(terrain.draw(terrain.parse_spec(family), rng))
        assert np.all(g[1][g[0] <= terrain.FLAT_UNTIL + 1e-9] == 0.0), family
        g0 = terrain.build(terrain.draw(terrain.parse_spec({"family": family, "difficulty": 0}), rng))
        assert np.all(g0[1] == 0.0), family


def test_difficulty_one_reaches_the_documented_ranges():
    rng = np.random.default_rng(2)

    def heights(spec, n=40):
        return [terrain.build(terrain.draw(terrain.parse_spec(spec), rng))[1] for _ in range(n)]

    slopes = [math.degrees(math.atan(np.diff(y)[70] / terrain.DX))
              for y in heights("slope")]
    assert max(map(abs, slopes)) <= 10.0 + 1e-9 and max(slopes) > 7 and min(slopes) < -7
    rough = heights("rough")
    assert max(np.abs(y).max() for y in rough) <= 0.03 and max(np.abs(y).max() for y in rough) > 0.025
    rises = np.concatenate([np.diff(y)[np.abs(np.diff(y)) > 1e-12] for y in heights("steps")])
    assert np.abs(rises).max() <= 0.05 + 1e-12 and np.abs(rises).max() > 0.045
    risers = np.concatenate([np.diff(y)[np.abs(np.diff(y)) > 1e-12] for y in heights("stairs")])
    assert np.abs(risers).max() <= 0.05 + 1e-12 and np.abs(risers).max() > 0.045
    # an explicit range replaces the knob
    y = heights({"family": "slope", "degrees": (3, 3)}, 1)[0]
    assert abs(np.diff(y)[70] / terrain.DX - math.tan(math.radians(3))) < 1e-12


def test_terrain_record_round_trip_and_set_difficulty():
    spec = terrain.parse_spec({"family": "stairs", "riser": (0.01, 0.02)})
    rec = terrain.draw(spec, np.random.default_rng(3))
    again, spec2, seed = terrain.check_record(rec)
    assert seed == rec["seed"] and spec2.ranges == spec.ranges
    np.testing.assert_array_equal(terrain.build(again), terrain.build(rec))
    assert spec.with_difficulty(0.2).ranges["riser"] == (0.01, 0.02)   # explicit stays
    assert spec.with_difficulty(0.2).ranges["tread"] == spec.ranges["tread"]


@pytest.mark.parametrize("spec, field", [
    ("hills", "terrain.family"), ({"family": "slope", "amplitude": 0.1}, "amplitude"),
    ({"family": "rough", "difficulty": 1.5}, "terrain.difficulty"),
    ({"family": "rough", "difficulty": -0.1}, "terrain.difficulty"),
    ({"family": "slope", "degrees": (5, -5)}, "terrain.degrees"),
    ({"family": "slope", "degrees": (0, float("nan"))}, "terrain.degrees"),
    ({"family": "rough", "amplitude": (0, float("inf"))}, "terrain.amplitude"),
    ({"family": "stairs", "flight": 0}, "terrain.flight"),
    ({"family": "steps", "tread": (0.1, 0.2)}, "terrain.tread"),
    ({"family": "flat", "length": 0.0}, "terrain.length"),
    (5, "terrain"),
])
def test_bad_terrain_specs_raise_naming_the_field(spec, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        gym.make(ENV_ID, terrain=spec)


@pytest.mark.parametrize("kwargs, field", [
    ({"randomize": {"gravity": 1}}, "randomize"), ({"randomize": {"mass": 1.2}}, "randomize.mass"),
    ({"randomize": {"friction": (2, 1)}}, "randomize.friction"),
    ({"randomize": {"ground_stiffness": (0.5, float("nan"))}}, "randomize.ground_stiffness"),
    ({"randomize": {"motor_strength": (-1, 1)}}, "randomize.motor_strength"),
    ({"randomize": {"latency": (-1, 2)}}, "randomize.latency"),
    ({"randomize": {"latency": (0.5, 2)}}, "randomize.latency"),
    ({"randomize": {"obs_noise": [0.1] * 3}}, "randomize.obs_noise"),
    ({"randomize": {"obs_noise": -0.1}}, "randomize.obs_noise"),
    ({"pushes": {"impulse": -5}}, "pushes.impulse"), ({"pushes": {"impulse": (-5, 5)}}, "pushes.impulse"),
    ({"pushes": {"impulse": (10, 5)}}, "pushes.impulse"), ({"pushes": {"every": 3}}, "pushes"),
    ({"pushes": {"direction": "up"}}, "pushes.direction"),
    ({"pushes": {"duration": 0.015}}, "pushes.duration"),
    ({"pushes": {"interval": (0.05, 1.0)}}, "pushes.interval"),
    ({"pushes": {"interval": (1.0, float("inf"))}}, "pushes.interval"),
])
def test_bad_randomize_and_push_specs_raise_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        gym.make(ENV_ID, **kwargs)


def test_bad_records_raise_naming_the_field():
    env = gym.make(ENV_ID, **ALL)
    _, info = env.reset(seed=0)
    for key, change, field in [("terrain", {"family": "dunes"}, "terrain record.family"),
                               ("terrain", {"seed": -1}, "terrain record.seed"),
                               ("terrain", {"difficulty": 2.0}, "terrain record.difficulty"),
                               ("randomization", {"friction": float("nan")}, "randomization record.friction"),
                               ("randomization", {"latency": -1}, "randomization record.latency"),
                               ("pushes", {"impulse": [3.0, 1.0]}, "pushes.impulse")]:
        with pytest.raises(ValueError, match=field.replace(".", r"\.")):
            env.reset(options={key: {**info[key], **change}})


# -- the single env ------------------------------------------------------------------------
def _episode(env, seed, options=None, steps=40):
    obs, info = env.reset(seed=seed, options=options)
    out = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, _, term, trunc, step_info = env.step(rng.uniform(-0.3, 0.3, 4))
        out.append(obs)
        if term or trunc:
            break
    return info, out, env.unwrapped.params


@pytest.mark.parametrize("kwargs", [{"terrain": f} for f in terrain.FAMILIES]
                         + [{"randomize": {k: v}} for k, v in RANDOMIZE.items()]
                         + [{"pushes": PUSHES}, ALL])
def test_single_env_replays_its_world_bit_for_bit(kwargs):
    env = gym.make(ENV_ID, **kwargs)
    info, out, params = _episode(env, 5)
    records = {k: info[k] for k in ("terrain", "randomization", "pushes") if k in info}
    assert records and set(records) == {"terrain" if "terrain" in kwargs else None,
                                        "randomization" if "randomize" in kwargs else None,
                                        "pushes" if "pushes" in kwargs else None} - {None}
    _episode(env, 99)                                  # another world in between
    info2, out2, params2 = _episode(env, 5, options=records)
    np.testing.assert_array_equal(params2.groundp.ground, params.groundp.ground)
    np.testing.assert_array_equal(params2.robot.m, params.robot.m)
    assert len(out) == len(out2)
    for a, b in zip(out, out2):
        np.testing.assert_array_equal(a, b)
    # the records alone rebuild the world, whatever the generator
    fresh = gym.make(ENV_ID)
    fresh.reset(seed=123, options=records)
    np.testing.assert_array_equal(fresh.unwrapped.params.groundp.ground, params.groundp.ground)
    assert fresh.unwrapped.params.groundp.mus == params.groundp.mus


def test_randomized_parameters_are_the_base_times_the_factors():
    env = gym.make(ENV_ID, randomize=RANDOMIZE).unwrapped
    base = env.params
    _, info = env.reset(seed=1)
    rec = info["randomization"]
    p = env.params
    np.testing.assert_array_equal(p.robot.m, base.robot.m * rec["mass"])
    assert p.groundp.mus == base.groundp.mus * rec["friction"]
    assert p.groundp.muk == base.groundp.muk * rec["friction"]
    assert p.groundp.ky == base.groundp.ky * rec["ground_stiffness"]
    assert p.groundp.bx == base.groundp.bx * rec["ground_stiffness"]
    assert 0 <= rec["latency"] <= 2 and rec["mass"].shape == (3,)
    assert np.all((0.85 <= rec["mass"]) & (rec["mass"] <= 1.15))


def test_latency_and_motor_strength_act_as_defined():
    """Latency 2 is the plain env driven by the actions two steps late (zeros first);
    motor strength 0.5 the plain env at half the action (exact: a power of two)."""
    # the randomized envs draw their worlds before the reset noise: no noise here
    plain = gym.make(ENV_ID, reset_noise_scale=0.0)
    late = gym.make(ENV_ID, randomize={"latency": 2}, reset_noise_scale=0.0)
    weak = gym.make(ENV_ID, randomize={"motor_strength": 0.5}, reset_noise_scale=0.0)
    acts = np.random.default_rng(4).uniform(-0.5, 0.5, (30, 4))
    for env in (plain, late, weak):
        env.reset(seed=8)
    delayed = np.vstack([np.zeros((2, 4)), acts[:-2]])
    for a, d in zip(acts, delayed):
        o1 = plain.step(d)[0]
        o2 = late.step(a)[0]
        np.testing.assert_array_equal(o1, o2)
    plain.reset(seed=8)
    for a in acts:
        np.testing.assert_array_equal(plain.step(a * 0.5)[0], weak.step(a)[0])


def test_observation_noise_is_the_documented_normal():
    seeds = np.array([7, 2**62 + 3], dtype=np.uint64)
    obs = np.zeros((2, 15))
    _worldgen.add_noise(obs, np.array([0, 1]), seeds, np.array([4, 9]), np.ones((2, 15)))
    for r, (seed, counter) in enumerate(((7, 4), (2**62 + 3, 9))):
        for j in range(15):
            assert obs[r, j] == worlds.normal_reference(seed, counter, j, 15)
    big = np.zeros((1, 16))
    draws = []
    for k in range(4000):
        big[:] = 0
        _worldgen.add_noise(big, np.array([0]), seeds[:1], np.array([k]), np.full((1, 16), 0.05))
        draws.append(big[0].copy())
    d = np.array(draws)
    assert abs(d.std() - 0.05) < 0.002 and abs(d.mean()) < 0.002
    env = gym.make(ENV_ID, randomize={"obs_noise": [0.0] * 7 + [0.1] * 9}, reset_noise_scale=0.0)
    clean = gym.make(ENV_ID, reset_noise_scale=0.0)
    o, _ = env.reset(seed=3)
    c, _ = clean.reset(seed=3)
    assert np.array_equal(o[:7], c[:7]) and not np.array_equal(o[7:], c[7:])


def test_push_is_a_generalized_force_on_x0_y0_in_both_backends():
    """In flight the body's x momentum, (A(q) qd)[0], changes by exactly the push's
    impulse; and the compiled and the reference backends agree with the push on."""
    start = {"coordinates": [0.0, 3.0, 0.0, -0.2, 0.2, 0.3, 0.3], "speeds": [0.0] * 7,
             "gcstate": [0.0, 1.0, 0.0, 1.0]}
    push = {**worlds.PUSH_DEFAULTS, "interval": (0.1, 0.1), "impulse": (12.0, 12.0),
            "duration": 0.1, "direction": "forward", "seed": 0}
    runs = {}
    for backend in ("compiled", "reference"):
        env = gym.make(ENV_ID, backend=backend, terminate_when_unhealthy=False).unwrapped
        env.reset(options={"initstate": start, "pushes": push})
        robot = env.params.robot
        momenta, forces = [], []
        for _ in range(20):
            q, qd = env._x[0:7], env._x[7:14]
            A = dynamics.inertia_matrix(q, robot)
            momenta.append((A @ qd)[0])
            forces.append(env.step(np.zeros(4))[4]["push"][0])
        q, qd = env._x[0:7], env._x[7:14]
        momenta.append((dynamics.inertia_matrix(q, robot) @ qd)[0])
        runs[backend] = (np.array(momenta), np.array(forces), env._x.copy())
    m, f, x = runs["compiled"]
    assert f[:10].tolist() == [0.0] * 10 and f[10:20].tolist() == [120.0] * 10
    assert abs((m[-1] - m[0]) - 12.0) < 1e-6   # the integrator's error, 2e-7 here
    np.testing.assert_allclose(x, runs["reference"][2], rtol=0, atol=1e-11)


def test_pushed_run_equals_itself_replayed_and_pushes_follow_the_spec():
    env = gym.make(ENV_ID, pushes=dict(interval=(0.3, 0.5), impulse=(10.0, 20.0), duration=0.1),
                   terminate_when_unhealthy=False)
    info, out, _ = _episode(env, 11, steps=200)
    forces = []
    env.reset(seed=11, options={"pushes": info["pushes"]})
    rng = np.random.default_rng(11)
    for _ in range(200):
        forces.append(env.step(rng.uniform(-0.3, 0.3, 4))[4]["push"][0])
    f = np.array(forces)
    starts = np.flatnonzero((f != 0) & (np.concatenate([[0.0], f[:-1]]) == 0))
    assert len(starts) >= 3
    assert np.all(np.diff(starts) >= 30) and np.all(np.diff(starts) <= 50)
    assert np.all((np.abs(f[f != 0]) >= 100 - 1e-9) & (np.abs(f[f != 0]) <= 200 + 1e-9))
    assert (f > 0).any() and (f < 0).any()
    info2, out2, _ = _episode(env, 11, options={"pushes": info["pushes"]}, steps=200)
    for a, b in zip(out, out2):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("checker", ["gymnasium", "sb3"])
def test_env_checkers_stay_silent_with_every_world_on(checker):
    assert checker_warnings(gym.make(ENV_ID, **ALL).unwrapped, checker) == []


# -- the vector env ------------------------------------------------------------------------
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_equals_single_envs_in_varied_worlds(mode):
    native, oracle = _pair(4, mode, **ALL)
    ends = _run(native, oracle, 100, seed=11, mask_resets=mode == AutoresetMode.DISABLED)
    assert ends.sum() > 4


def test_parallel_vector_env_equals_single_envs_in_varied_worlds():
    native, oracle = _pair(16, **ALL)
    assert native.unwrapped._parallel
    _run(native, oracle, 40, seed=5)


def test_vector_env_replays_each_envs_world_and_sets_difficulty():
    env = gym.make_vec(ENV_ID, num_envs=5, vectorization_mode="vector_entry_point", **ALL).unwrapped
    _, info = env.reset(seed=2)
    grounds, P, CFG = env._grounds.copy(), env._P.copy(), env._CFG.copy()
    recs = {k: worlds.vector_records(info, k, 5) for k in ("terrain", "randomization", "pushes")}
    for i in range(5):
        assert recs["terrain"][i] == {k: v for k, v in env.world(i)["terrain"].items()}
    obs0 = [env.step(np.zeros((5, 4)))[0] for _ in range(3)]
    env.reset(seed=40)
    assert not np.array_equal(env._grounds, grounds)
    env.reset(seed=2, options=recs)
    np.testing.assert_array_equal(env._grounds, grounds)
    np.testing.assert_array_equal(env._P, P)
    np.testing.assert_array_equal(env._CFG, CFG)
    for o in obs0:
        np.testing.assert_array_equal(env.step(np.zeros((5, 4)))[0], o)
    # replay a masked subset; the others keep their worlds
    mask = np.array([False, True, False, True, False])
    before = env._grounds.copy()
    env.reset(options={"terrain": [None, recs["terrain"][0], None, None, None], "reset_mask": mask})
    np.testing.assert_array_equal(env._grounds[1], grounds[0])
    np.testing.assert_array_equal(env._grounds[[0, 2, 4]], before[[0, 2, 4]])
    env.set_difficulty([0.0, 0.0, 0.5, 1.0, 0.0])
    _, info = env.reset(seed=3)
    assert info["terrain"]["difficulty"].tolist() == [0.0, 0.0, 0.5, 1.0, 0.0]
    assert np.all(env._grounds[0][1] == 0.0) and not np.all(env._grounds[3][1] == 0.0)
    for bad in ([0.0] * 4, [0.0, 0.0, 0.0, 0.0, 1.5], [0.0, 0.0, 0.0, 0.0, float("nan")]):
        with pytest.raises(ValueError, match="difficult|values"):
            env.set_difficulty(bad)
    with pytest.raises(ValueError, match="one record"):
        env.reset(options={"terrain": recs["terrain"][0]})


def test_vector_frames_show_each_envs_ground():
    pytest.importorskip("PIL")
    env = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                       render_mode="rgb_array", terrain={"family": "slope", "degrees": (-10, 10)})
    env.reset(seed=0)
    frames = env.render()
    u = env.unwrapped
    for i in range(2):
        np.testing.assert_array_equal(u._renderers[i].params.groundp.ground, u._grounds[i][0:2])
    assert not np.array_equal(frames[0], frames[1])


# -- the tool and the suite ------------------------------------------------------------------
def test_simulate_records_the_world_and_a_saved_run_replays(tmp_path):
    from baselines.pd import PDController
    from biped_env.tool.simdata import load, simulate
    policy = PDController.from_env(gym.make(ENV_ID).unwrapped)
    data = simulate(policy, 1.0, terrain="steps", randomize={"mass": 0.1, "latency": (0, 1)},
                    pushes={"interval": (0.3, 0.5), "impulse": (5.0, 10.0)})
    assert set(data.meta["world"]) == {"terrain", "randomization", "pushes"}
    data.save(tmp_path / "run.npz")
    again = simulate(policy, 1.0, world=load(tmp_path / "run.npz").meta["world"])
    np.testing.assert_array_equal(again.state, data.state)
    np.testing.assert_array_equal(again.groundp["ground"], data.groundp["ground"])
    np.testing.assert_array_equal(again.robot["m"], data.robot["m"])
    with pytest.raises(ValueError, match="world"):
        simulate(policy, 0.1, world={"weather": {}})


class _Still:
    """A policy that holds every joint limp: the robot falls."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((np.asarray(obs).shape[0], 4), dtype=np.float32), None


def test_suite_scores_success_distance_and_cost_of_transport(tmp_path):
    from baselines import suite
    from baselines.pd import PDController
    pd = PDController.from_env(gym.make(ENV_ID).unwrapped)
    walk = suite.run_scenario(pd, {}, 2, seconds=5.0)
    fall = suite.run_scenario(_Still(), {}, 2, seconds=5.0)
    assert walk["success"] == [True, True] and 2.0 < walk["distance"] < 3.0
    assert 0.3 < walk["cost_of_transport"] < 0.8
    assert fall["fell"] == [True, True] and fall["success_rate"] == 0.0
    assert math.isnan(fall["cost_of_transport"])
    short = suite.run_scenario(pd, {}, 1, seconds=3.0)   # walks, but less than 2 m
    assert short["fell"] == [False] and short["success"] == [False]
    out = {"suite": "standard", "version": suite.VERSION, "episodes": 2,
           "results": {"pd": {"flat": {k: walk[k] for k in ("success_rate", "distance",
                                                              "cost_of_transport")},
                              "rough_3cm": {"success_rate": 0.5, "distance": 1.0,
                                            "cost_of_transport": math.nan}}}}
    table = suite.markdown_table(out)
    assert "| flat | 100 % |" in table and "| rough_3cm | 50 % | 1.00 | - |" in table
    pytest.importorskip("matplotlib")
    suite.heat_map(out, str(tmp_path / "map.png"))
    assert (tmp_path / "map.png").stat().st_size > 1000
    assert len(suite.STANDARD) == 24 and set(suite.STANDARD) >= {"flat", "latency_2", "obs_noise"}


def _push_forces(env, steps):
    """The largest push force |Fx| (N) of each env of a vector env over ``steps`` steps of
    limp joints."""
    top = np.zeros(env.num_envs)
    for _ in range(steps):
        _, _, _, _, info = env.step(np.zeros((env.num_envs, 4)))
        if "push" in info:
            top = np.maximum(top, np.abs(info["push"][:, 0]))
    return top


def test_push_levels_scale_each_envs_impulses_and_their_records():
    spec = {"interval": (0.2, 0.3), "impulse": (10.0, 10.0), "duration": 0.1, "direction": "forward"}
    env = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       pushes=spec).unwrapped
    np.testing.assert_array_equal(env.push_levels, np.ones(3))
    env.set_push_level([0.0, 0.5, 1.0])
    np.testing.assert_array_equal(env.push_levels, [0.0, 0.5, 1.0])
    _, info = env.reset(seed=3)
    recs = worlds.vector_records(info, "pushes", 3)
    assert [list(r["impulse"]) for r in recs] == [[0.0, 0.0], [5.0, 5.0], [10.0, 10.0]]
    np.testing.assert_allclose(_push_forces(env, 40), [0.0, 50.0, 100.0])   # impulse / 0.1 s
    # the records replay as drawn in an env at the spec's own level
    again = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                         pushes=spec).unwrapped
    again.reset(seed=3, options={"pushes": recs})
    np.testing.assert_allclose(_push_forces(again, 40), [0.0, 50.0, 100.0])
    with pytest.raises(ValueError, match="push level must lie in"):
        env.set_push_level([0.0, 1.5, 1.0])
    with pytest.raises(ValueError, match="3 numbers, one per env"):
        env.set_push_level([0.5, 0.5])
    plain = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point").unwrapped
    assert plain.push_levels is None
    with pytest.raises(ValueError, match="no pushes"):
        plain.set_push_level([1.0, 1.0])


def test_a_push_on_demand_equals_the_scheduled_push_of_its_impulse():
    # env 0 is pushed by its schedule at step 50 (0.5 s), env 1 (whose schedule never comes)
    # on demand before its step 50, env 2 not at all: 0 and 1 stay equal bit for bit
    sched = {"interval": (0.5, 0.5), "impulse": (12.0, 12.0), "duration": 0.1, "direction": "backward"}
    never = {**sched, "interval": (1000.0, 1000.0)}
    env = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       pushes=never).unwrapped
    _, info = env.reset(seed=[7, 7, 7])      # the same start in each env
    recs = worlds.vector_records(info, "pushes", 3)
    recs[0] = {**recs[0], "interval": np.array(sched["interval"])}
    obs, _ = env.reset(seed=[7, 7, 7], options={"pushes": recs})
    from baselines.pd import PDController
    pd = PDController()
    forces = []
    for k in range(80):
        if k == 50:
            env.push_now([0.0, -12.0, 0.0])
        obs, _, term, trunc, info = env.step(pd.predict(obs)[0])
        assert not (term.any() or trunc.any())
        forces.append(np.asarray(info["push"])[:, 0].copy())
        np.testing.assert_array_equal(env._X[0], env._X[1])
    forces = np.array(forces)
    np.testing.assert_allclose(forces[50:60, :2], -12.0 / 0.1)
    assert not forces[:50].any() and not forces[60:].any() and not forces[:, 2].any()
    assert not np.array_equal(env._X[1], env._X[2])
    # a push on demand while a scheduled one waits: the schedule goes on after it
    obs, _ = env.reset(seed=[7, 7, 7], options={"pushes": recs})
    for k in range(60):
        if k == 45:
            env.push_now([5.0, 0.0, 0.0])      # 45 to 54 on demand, then 55 to 59 of the schedule's
        obs, _, _, _, info = env.step(pd.predict(obs)[0])
        f = np.asarray(info["push"])[0, 0]
        want = 50.0 if 45 <= k < 55 else (-120.0 if 55 <= k < 60 else 0.0)
        assert f == pytest.approx(want), k
    with pytest.raises(ValueError, match="3 numbers"):
        env.push_now([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        env.push_now([np.nan, 0.0, 0.0])
    plain = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point").unwrapped
    with pytest.raises(ValueError, match="no pushes"):
        plain.push_now([1.0, 0.0])


def test_push_ladder_is_the_standard_push_from_gentle_to_felling():
    from baselines import suite
    from baselines.pd import PDController
    assert len(suite.PUSHES) == 2 * len(suite.PUSH_LADDER) and suite.SUITES["pushes"] is suite.PUSHES
    for short, direction in (("fwd", "forward"), ("back", "backward")):
        standard = suite.STANDARD[f"push_{short}_15"]["pushes"]
        for i in suite.PUSH_LADDER:
            spec = suite.PUSHES[f"push_{short}_{i:g}"]["pushes"]
            assert spec == {**standard, "impulse": (i, i)} and spec["direction"] == direction
    assert suite.PUSHES["push_fwd_15"] == suite.STANDARD["push_fwd_15"]
    # PD walks through the ladder's first push and falls at its last (one push in 8 s)
    pd = PDController.from_env(gym.make(ENV_ID).unwrapped)
    assert suite.run_scenario(pd, suite.PUSHES["push_fwd_1"], 2, seconds=8.0)["success"] == [True, True]
    assert suite.run_scenario(pd, suite.PUSHES["push_fwd_15"], 2, seconds=8.0)["fell"] == [True, True]


@pytest.mark.parametrize("family", terrain.FAMILIES)
def test_vector_env_rebuilds_every_family_from_its_records(family):
    env = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       terrain=family, randomize=RANDOMIZE).unwrapped
    _, info = env.reset(seed=4)
    grounds, P, CFG, E = env._grounds.copy(), env._P.copy(), env._CFG.copy(), env._ENVCFG.copy()
    single = gym.make(ENV_ID, terrain=family, randomize=RANDOMIZE).unwrapped
    for i in range(3):
        single.reset(seed=4 + i)
        np.testing.assert_array_equal(single.params.groundp.ground, grounds[i][0:2])
    recs = {k: worlds.vector_records(info, k, 3) for k in ("terrain", "randomization")}
    env.reset(seed=50)
    env.reset(options=recs)
    for a, b in ((env._grounds, grounds), (env._P, P), (env._CFG, CFG), (env._ENVCFG, E)):
        np.testing.assert_array_equal(a, b)


def test_suite_command_writes_the_table_the_json_and_the_heat_map(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    import json

    from baselines import evaluate, suite
    small = {"flat": {}, "latency_2": suite.STANDARD["latency_2"]}
    monkeypatch.setitem(suite.SUITES, "standard", small)
    monkeypatch.setattr(suite, "SECONDS", 2.0)
    rc = evaluate.main(["--suite", "standard", "--policy", "pd", "--episodes", "2",
                        "--json", str(tmp_path / "out.json"), "--out", str(tmp_path / "d")])
    assert rc == 0
    out = json.loads((tmp_path / "out.json").read_text())
    assert set(out) == {"suite", "version", "episodes", "results"}
    assert out["suite"] == "standard" and out["version"] == suite.VERSION and out["episodes"] == 2
    assert set(out["results"]["pd"]) == set(small)
    for r in out["results"]["pd"].values():
        assert set(r) == {"success_rate", "distance", "cost_of_transport"}
    assert out["results"]["pd"]["flat"]["success_rate"] == 0.0   # 2 s: less than 2 m
    assert "| flat |" in capsys.readouterr().out
    assert {p.name for p in (tmp_path / "d").iterdir()} == {"suite.md", "suite.json", "suite.png"}
    with pytest.raises(SystemExit):
        evaluate.main(["--suite", "hard", "--policy", "pd"])


def test_vector_env_without_specs_replays_records_given_as_options():
    """A plain vector env takes randomization and push records per env, as single envs do
    (info["push"] only for the envs whose episodes have pushes)."""
    donor = gym.make(ENV_ID, randomize=RANDOMIZE, pushes=PUSHES)
    _, info = donor.reset(seed=1)
    native, oracle = _pair(3)
    opts = {"randomization": [None, info["randomization"], None],
            "pushes": [info["pushes"], None, info["pushes"]]}
    _assert_same(native.reset(seed=2, options=opts), oracle_reset(oracle, 2, opts), "reset")
    acts = np.random.default_rng(0).uniform(-0.2, 0.2, (15, 3, 4)).astype(np.float32)
    for k, a in enumerate(acts):
        out = native.step(a)
        _assert_same(out, oracle.step(a), f"step {k}")
    assert out[4]["_push"].tolist() == [True, False, True]


def oracle_reset(oracle, seed, opts):
    """Gymnasium's SyncVectorEnv takes one options dict for all envs: reset each env with
    its own records, then gather the infos as it does."""
    obs, infos = [], {}
    for i, env in enumerate(oracle.envs):
        o, info = env.reset(seed=seed + i, options={k: v[i] for k, v in opts.items()
                                                   if v[i] is not None})
        obs.append(o)
        infos = oracle._add_info(infos, info, i)
    oracle._observations = np.stack(obs)
    oracle._autoreset_envs = np.zeros(oracle.num_envs, dtype=np.bool_)
    return np.stack(obs), infos


def test_vectorized_first_pushes_equal_the_push_schedule():
    rng = np.random.default_rng(6)
    seeds = rng.integers(0, 2**63 - 1, 50)
    u = worlds.u01_array(seeds, 7)
    assert u.tolist() == [terrain.u01(int(s), 7) for s in seeds]
    cols = {"seed": seeds, "duration": np.full(50, 0.05),
            "interval": np.tile([0.2, 1.7], (50, 1)), "impulse": np.tile([1.0, 30.0], (50, 1)),
            "direction": ["both", "forward", "backward", "both", "both"] * 10}
    begin, end, force = worlds.first_pushes(cols, 0.01)
    for j in range(50):
        sched = worlds.PushSchedule({"interval": cols["interval"][j], "impulse": cols["impulse"][j],
                                     "duration": 0.05, "direction": cols["direction"][j],
                                     "seed": int(seeds[j])}, 0.01)
        assert (sched.begin, sched.end, sched.force) == (begin[j], end[j], force[j])


def test_envs_with_worlds_pickle_and_continue_identically():
    import pickle
    acts = np.random.default_rng(2).uniform(-0.2, 0.2, (20, 2, 4))
    for env in (gym.make(ENV_ID, **ALL).unwrapped,
                gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **ALL)):
        env.reset(seed=3)
        single = not hasattr(env, "num_envs")
        for a in acts[:5]:
            env.step(a[0] if single else a)
        copy = pickle.loads(pickle.dumps(env))
        for a in acts[5:]:
            x, y = env.step(a[0] if single else a), copy.step(a[0] if single else a)
            np.testing.assert_array_equal(x[0], y[0])


# -- worlds end with their episode, and starts do not depend on the world ------------------------
def test_vector_env_world_from_options_ends_with_its_episode():
    """A record given in one reset's options acts for that episode only: the next reset
    without options is a plain episode again, as in single envs."""
    donor = gym.make(ENV_ID, randomize={"motor_strength": (0.0, 0.0), "latency": 3}, pushes=PUSHES)
    _, info = donor.reset(seed=1)
    native, oracle = _pair(2)
    opts = {"randomization": [info["randomization"], None], "pushes": [info["pushes"], None]}
    _assert_same(native.reset(seed=0, options=opts), oracle_reset(oracle, 0, opts), "reset")
    _assert_same(native.reset(seed=3), oracle.reset(seed=3), "plain reset")
    assert native.unwrapped.world(0) == {}
    acts = np.random.default_rng(1).uniform(-0.5, 0.5, (12, 2, 4)).astype(np.float32)
    for k, a in enumerate(acts):
        _assert_same(native.step(a), oracle.step(a), f"step {k}")


@pytest.mark.slow
def test_single_env_push_ends_with_its_episode():
    for backend in ("compiled", "reference"):
        env = gym.make(ENV_ID, backend=backend).unwrapped
        push = {"interval": (0.3, 0.3), "impulse": (20.0, 20.0), "duration": 0.2,
                "direction": "forward", "seed": 5}
        env.reset(seed=0, options={"pushes": push})
        for _ in range(35):   # a push is acting after 0.3 s
            _, _, _, _, info = env.step(np.zeros(4))
        assert info["push"][0] == 100.0
        env.reset(seed=1)
        fresh = gym.make(ENV_ID, backend=backend).unwrapped
        fresh.reset(seed=1)
        for _ in range(10):
            a = env.step(np.zeros(4))[0]
            b = fresh.step(np.zeros(4))[0]
        np.testing.assert_array_equal(a, b)


def test_a_latency_queue_keeps_copies_of_the_actions():
    runs = []
    for reuse in (True, False):
        env = gym.make(ENV_ID, randomize={"latency": 2})
        env.reset(seed=0)
        buf = np.zeros(4)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(12):
            a = rng.uniform(-1, 1, 4)
            if reuse:
                buf[:] = a
                a = buf
            out.append(env.step(a)[0])
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("world", [dict(terrain="rough"), dict(randomize=RANDOMIZE),
                                   dict(pushes=PUSHES), ALL])
def test_a_seed_starts_every_world_from_the_same_state(world):
    """The reset noise comes before the world's draws: the suite's scenarios of one seed
    start alike, and a world replayed from its records starts where it was drawn."""
    plain = gym.make(ENV_ID).unwrapped
    varied = gym.make(ENV_ID, **world).unwrapped
    for seed in (0, 7):
        plain.reset(seed=seed)
        _, info = varied.reset(seed=seed)
        np.testing.assert_array_equal(varied._x[0:14], plain._x[0:14])
    records = {k: info[k] for k in ("terrain", "randomization", "pushes") if k in info}
    replay = gym.make(ENV_ID).unwrapped
    replay.reset(seed=7, options=records)
    np.testing.assert_array_equal(replay._x, varied._x)
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **world)
    vec.reset(seed=7)
    np.testing.assert_array_equal(vec.unwrapped._X[0, 0:14], plain._x[0:14])


def test_a_push_spec_takes_no_seed_and_records_only_for_resetting_envs():
    with pytest.raises(ValueError, match="pushes: unknown key"):
        gym.make(ENV_ID, pushes={"seed": 5})
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    donor = gym.make(ENV_ID, pushes=PUSHES)
    _, info = donor.reset(seed=0)
    with pytest.raises(ValueError, match="not in reset_mask"):
        vec.reset(options={"pushes": [None, info["pushes"]],
                           "reset_mask": np.array([True, False])})


def test_open_loop_replay_refuses_worlds_between_controls_and_robot():
    from baselines.pd import PDController
    pd = PDController()
    for world in ({"randomize": {"motor_strength": 0.8}}, {"randomize": {"latency": 1}},
                  {"pushes": PUSHES}):
        data = biped_env.simulate(pd, 0.3, seed=0, **world)
        with pytest.raises(ValueError, match="open-loop replay"):
            data.replay(0.0, 0.2)
    data = biped_env.simulate(pd, 0.3, seed=0, randomize={"mass": 0.1, "friction": (0.8, 1.2)})
    again = data.replay(0.0, 0.2)
    np.testing.assert_allclose(again.state, data.state[:len(again.state)], rtol=0, atol=1e-12)


# -- the height above the ground in the observation -------------------------------------------
def test_height_above_ground_is_observed_as_defined_in_both_backends():
    """``height_above_ground=True``: the observation's y0 is y0 - ground(x0) of the state,
    on the episode's own terrain, on both backends; every other entry is as without it; on
    the default flat ground the two observations are the same bit for bit."""
    from biped_env.physics.groundtable import ground_height
    from biped_env.envs.env import FiveLinkBipedEnv
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.3, 0.3, (60, 4))
    for kwargs in ({"terrain": {"family": "slope", "degrees": -5.0}},
                   {"terrain": {"family": "steps", "height": 0.04, "tread": (0.3, 0.4)}}, {}):
        for backend in ("compiled", "reference"):
            env = FiveLinkBipedEnv(backend=backend, height_above_ground=True, **kwargs)
            world = FiveLinkBipedEnv(backend=backend, **kwargs)
            o, _ = env.reset(seed=4)
            w, _ = world.reset(seed=4)
            # the robot moved 3 m on, onto the terrain, its height kept above the ground
            s = env.get_state()
            table = env._sim.ground_table
            x0, y0 = s["coordinates"][0:2]
            s["coordinates"][0:2] = x0 + 3.0, y0 + ground_height(table, x0 + 3.0) - ground_height(table, x0)
            env.set_state(s)
            world.set_state(s)
            seen = []
            for a in actions:
                o, _, term, _, _ = env.step(a)
                w, _, term_w, _, _ = world.step(a)
                q = env.get_state()["coordinates"]
                height = q[1] - ground_height(table, q[0])
                assert o[1] == height and w[1] == q[1], (kwargs, backend)
                np.testing.assert_array_equal(np.delete(o, 1), np.delete(w, 1))
                assert term == term_w
                seen.append(q[1] - height)
                if term:
                    break
            if kwargs:
                # the ground under the robot was not at height 0
                assert min(abs(g) for g in seen) > 1e-3, (kwargs, backend)
            else:
                assert max(abs(g) for g in seen) == 0.0


def test_vector_env_observes_the_height_above_each_envs_ground():
    native, oracle = _pair(4, height_above_ground=True, terrain="mixed")
    _run(native, oracle, 60, seed=8)


def test_height_above_ground_must_be_a_bool():
    with pytest.raises(ValueError, match="height_above_ground"):
        gym.make(ENV_ID, height_above_ground="yes")
