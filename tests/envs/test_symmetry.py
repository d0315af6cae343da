"""The left-right symmetry (biped_env.envs.symmetry): its index maps, and the model's equivariance
on both backends and in the vector env: a state and its mirror, driven by mirrored moments,
stay mirrors of each other."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import biped_env  # noqa: F401  (registers the envs)
from biped_env import symmetry
from biped_env.physics.params import make_params
from biped_env.physics.simulator import SimState, Simulator
from biped_env.envs.vector import FiveLinkBipedVectorEnv

SECONDS = 0.5
TOL = 1e-9


def test_mirror_swaps_the_legs_and_is_its_own_inverse(rng):
    q = np.array([0.1, 0.9, 0.2, 0.3, -0.4, -0.5, -0.6])
    assert symmetry.mirror_coordinates(q).tolist() == [0.1, 0.9, 0.2, -0.4, 0.3, -0.6, -0.5]
    assert symmetry.mirror_action([1.0, 2.0, 3.0, 4.0]).tolist() == [2.0, 1.0, 4.0, 3.0]
    assert symmetry.mirror_gcstate([5.0, 1.0, 6.0, 0.0]).tolist() == [6.0, 0.0, 5.0, 1.0]
    obs = np.arange(16.0)
    m = symmetry.mirror_observation(obs)
    assert m.tolist() == [0, 1, 2, 4, 3, 6, 5, 7, 8, 9, 11, 10, 13, 12, 15, 14]
    obs15 = np.arange(15.0)
    assert symmetry.mirror_observation(obs15).tolist() == [
        0, 1, 3, 2, 5, 4, 6, 7, 8, 10, 9, 12, 11, 14, 13]
    for a in (rng.normal(size=(3, 16)), rng.normal(size=(2, 5, 15)), rng.normal(size=4)):
        f = symmetry.mirror_observation if a.shape[-1] != 4 else symmetry.mirror_action
        np.testing.assert_array_equal(f(f(a)), a)
    x = rng.normal(size=(4, 18))
    np.testing.assert_array_equal(symmetry.mirror_state(symmetry.mirror_state(x)), x)
    m = symmetry.mirror_state(x[0])
    np.testing.assert_array_equal(m[0:7], symmetry.mirror_coordinates(x[0, 0:7]))
    np.testing.assert_array_equal(m[7:14], symmetry.mirror_coordinates(x[0, 7:14]))
    np.testing.assert_array_equal(m[14:18], symmetry.mirror_gcstate(x[0, 14:18]))
    d = {"coordinates": x[0, 0:7], "speeds": x[0, 7:14], "gcstate": x[0, 14:18], "t": 1.5}
    md = symmetry.mirror_state(d)
    assert md["t"] == 1.5 and md is not d
    np.testing.assert_array_equal(np.concatenate([md["coordinates"], md["speeds"], md["gcstate"]]), m)
    s = symmetry.mirror_state(SimState(x[0, 0:7], x[0, 7:14], x[0, 14:18], 2.0))
    assert isinstance(s, SimState) and s.t == 2.0
    np.testing.assert_array_equal(s.gcstate, m[14:18])


@pytest.mark.parametrize("bad, call", [
    (np.zeros(5), symmetry.mirror_action),
    (np.zeros(14), symmetry.mirror_observation),
    (np.float64(1.0), symmetry.mirror_observation),
    (np.zeros(17), symmetry.mirror_state),
    ({"coordinates": np.zeros(7)}, symmetry.mirror_state),
    (np.zeros(6), symmetry.mirror_coordinates),
])
def test_wrong_shapes_say_what_is_expected(bad, call):
    with pytest.raises(ValueError, match="must have|missing|scalar|an observation has"):
        call(bad)


def _contact_start() -> SimState:
    """The report's initial state, walked 0.3 s by the PD controller: one tip on the ground,
    the other swinging, the knee limiter and the friction cone both in play soon after."""
    env = gym.make("biped_env/FiveLinkBiped-v0", reset_noise_scale=0.0).unwrapped
    from baselines.pd import PDController
    pd = PDController(robot=env.params.robot)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(pd.predict(obs)[0])
    s = env.get_state()
    env.close()
    return SimState(np.asarray(s["coordinates"]), np.asarray(s["speeds"]), np.asarray(s["gcstate"]))


def _actions(steps: int) -> np.ndarray:
    # bang-bang and uniform moments, so that knees hit their stops and tips slip and lift
    rng = np.random.default_rng(7)
    a = rng.uniform(-1.0, 1.0, (steps, 4))
    a[::3] = np.sign(a[::3])
    return a


@pytest.mark.parametrize("backend", ["reference", "compiled"])
@pytest.mark.slow
def test_a_state_and_its_mirror_stay_mirrors(backend):
    params = make_params()
    sim = Simulator(params, backend)
    steps = round(SECONDS / params.st)
    state = _contact_start()
    mirror = symmetry.mirror_state(state)
    touched = np.zeros(2, dtype=bool)
    for a in 30.0 * _actions(steps):
        state = sim.step(state, a)
        mirror = sim.step(mirror, symmetry.mirror_action(a))
        expect = symmetry.mirror_state(state)
        np.testing.assert_allclose(mirror.coordinates, expect.coordinates, rtol=0, atol=TOL)
        np.testing.assert_allclose(mirror.speeds, expect.speeds, rtol=0, atol=TOL)
        np.testing.assert_allclose(mirror.gcstate, expect.gcstate, rtol=0, atol=TOL)
        touch, _ = sim.sensors(state)
        touch_m, _ = sim.sensors(mirror)
        np.testing.assert_array_equal(touch_m, touch[::-1])
        touched |= touch.astype(bool)
    assert touched.all(), "the run never brought both tips into contact: it tests too little"


def test_mirrored_envs_in_the_vector_env_give_mirrored_observations():
    start = _contact_start()
    env = FiveLinkBipedVectorEnv(num_envs=2, autoreset_mode="Disabled", reset_noise_scale=0.0,
                                 terminate_when_unhealthy=False)
    for i, s in enumerate((start, symmetry.mirror_state(start))):
        mask = np.arange(2) == i
        obs, _ = env.reset(options={"initstate": {"coordinates": s.coordinates,
                                                  "speeds": s.speeds, "gcstate": s.gcstate},
                                    "reset_mask": mask})
    np.testing.assert_allclose(obs[1], symmetry.mirror_observation(obs[0]), rtol=0, atol=TOL)
    steps = round(SECONDS / env.params.st)
    for a in _actions(steps):
        actions = np.stack([a, symmetry.mirror_action(a)]).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(actions)
        np.testing.assert_allclose(obs[1], symmetry.mirror_observation(obs[0]), rtol=0, atol=TOL)
        np.testing.assert_allclose(reward[1], reward[0], rtol=0, atol=TOL)
        assert terminated[0] == terminated[1]
    env.close()
