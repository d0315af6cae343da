"""Knee limiter (report 2.3): a one-sided spring-damper moment outside [min, max]."""

from __future__ import annotations

import numpy as np
import pytest

from biped_env.physics.knees import knee_moments
from biped_env.physics.params import Knees, make_params
from biped_env.physics.simulator import Simulator, SimState

KNEES = Knees(kk=1000.0, bk=100.0, min=0.0, max=2.5)


def _one(gamma: float, gammadot: float, knees: Knees = KNEES) -> tuple[float, float, float, int]:
    """Limiter on the left knee alone (the right one sits inside the range)."""
    m, dk, db, mode = knee_moments(np.array([gamma, 1.0]), np.array([gammadot, 0.0]), knees)
    assert m[1] == 0.0 and dk[1] == 0.0 and db[1] == 0.0 and mode[1] == 0
    return float(m[0]), float(dk[0]), float(db[0]), mode[0]


@pytest.mark.parametrize("gamma", [0.0, 1e-9, 1.0, 2.5 - 1e-9, 2.5])
@pytest.mark.parametrize("gammadot", [-50.0, 0.0, 50.0])
def test_zero_inside_the_range(gamma, gammadot):
    assert _one(gamma, gammadot) == (0.0, 0.0, 0.0, 0)


def test_below_min_spring_damper():
    # kk (min - gamma) - bk gammadot, >= 0
    assert _one(-0.01, 0.0) == (pytest.approx(10.0), -1000.0, -100.0, -1)
    m, *_ = _one(-0.01, -0.2)        # still closing: the damper adds
    assert m == pytest.approx(10.0 + 20.0)
    m, *_ = _one(-0.01, 0.05)        # opening, slower than the spring: less moment
    assert m == pytest.approx(10.0 - 5.0)


def test_below_min_clipped_at_the_sign():
    # opening fast: kk (min - gamma) - bk gammadot < 0 is not applied (no pull into the stop)
    assert _one(-0.01, 0.2) == (0.0, 0.0, 0.0, 0)
    assert _one(-0.01, 0.1 + 1e-9) == (0.0, 0.0, 0.0, 0)


def test_above_max_spring_damper():
    # kk (max - gamma) - bk gammadot, <= 0
    assert _one(2.52, 0.0) == (pytest.approx(-20.0), -1000.0, -100.0, 1)
    m, *_ = _one(2.52, 0.3)
    assert m == pytest.approx(-20.0 - 30.0)
    m, *_ = _one(2.52, -0.1)
    assert m == pytest.approx(-20.0 + 10.0)


def test_above_max_clipped_at_the_sign():
    assert _one(2.52, -0.5) == (0.0, 0.0, 0.0, 0)


def test_both_knees_independently():
    m, dk, db, mode = knee_moments(np.array([-0.02, 2.6]), np.array([0.0, 0.1]), KNEES)
    np.testing.assert_allclose(m, [20.0, -100.0 - 10.0])
    np.testing.assert_array_equal(dk, [-1000.0, -1000.0])
    np.testing.assert_array_equal(db, [-100.0, -100.0])
    assert mode == (-1, 1)


def test_derivatives_match_finite_differences(rng):
    h = 1e-7
    for _ in range(200):
        gamma = rng.uniform(-0.2, 2.7, 2)
        gammadot = rng.uniform(-1.0, 1.0, 2)
        m, dk, db, mode = knee_moments(gamma, gammadot, KNEES)
        for i in range(2):
            e = np.zeros(2)
            e[i] = h
            # within the frozen branch the moment is linear, so the difference is exact
            fd_k = (knee_moments(gamma + e, gammadot, KNEES, mode)[0]
                    - knee_moments(gamma - e, gammadot, KNEES, mode)[0]) / (2 * h)
            fd_b = (knee_moments(gamma, gammadot + e, KNEES, mode)[0]
                    - knee_moments(gamma, gammadot - e, KNEES, mode)[0]) / (2 * h)
            assert fd_k[i] == pytest.approx(dk[i], abs=1e-4)
            assert fd_b[i] == pytest.approx(db[i], abs=1e-4)
            assert fd_k[1 - i] == 0.0 and fd_b[1 - i] == 0.0


def test_frozen_mode_is_used():
    # the integrator holds a branch over a substep: a forced branch applies its formula
    m, dk, _, mode = knee_moments(np.array([0.01, 1.0]), np.array([0.0, 0.0]), KNEES, (-1, 0))
    assert m[0] == pytest.approx(-10.0) and dk[0] == -1000.0 and mode == (-1, 0)
    m, _, _, mode = knee_moments(np.array([-0.01, 1.0]), np.array([0.0, 0.0]), KNEES, (0, 0))
    assert m[0] == 0.0 and mode == (0, 0)


def test_knees_driven_past_the_limits_are_held_in_flight():
    # High above the ground (free fall, no contact), left knee driven below min and right
    # knee above max by a constant 2 N m: each settles where the limiter's spring balances
    # the drive, gamma = limit -+ 2 / kk, and never goes much past it.
    kn = make_params().knees
    q0 = np.array([0.0, 10.0, 0.0, -0.2, 0.2, 0.05, kn.max - 0.1])
    p = make_params(initstate=dict(coordinates=q0, speeds=np.zeros(7)))
    sim = Simulator(p)
    s = SimState(q0.copy(), np.zeros(7), p.initstate.gcstate.copy())
    drive = 2.0
    gammas = []
    for _ in range(100):  # 1 s
        s = sim.step(s, np.array([0.0, 0.0, -drive, drive]))
        gammas.append(s.coordinates[5:7].copy())
    gammas = np.array(gammas)
    assert sim.sensors(s)[0].tolist() == [0.0, 0.0]
    assert np.all(np.isfinite(s.coordinates)) and np.all(np.isfinite(s.speeds))
    assert gammas[-1, 0] == pytest.approx(kn.min - drive / kn.kk, abs=1e-5)
    assert gammas[-1, 1] == pytest.approx(kn.max + drive / kn.kk, abs=1e-5)
    assert gammas[:, 0].min() > kn.min - 2 * drive / kn.kk
    assert gammas[:, 1].max() < kn.max + 2 * drive / kn.kk
    np.testing.assert_allclose(s.speeds[5:7], 0.0, atol=1e-4)
