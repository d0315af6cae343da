"""The kernel's 7 x 7 solves (biped_env.physics.compiled.linalg) against numpy's, and the
test that picks the pivot-free factorization of the Rosenbrock matrix
(advance.symmetric_branches) against the symmetry of the contact laws' derivatives."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from biped_env.physics.compiled import linalg
from biped_env.physics.compiled.advance import symmetric_branches
from biped_env.physics.compiled.layout import NMODES
from biped_env.physics.penalties import contact_derivatives


def _spd(rng, scale: float = 1.0) -> np.ndarray:
    M = rng.normal(size=(7, 7))
    return scale * (M @ M.T + 7 * np.eye(7))


@pytest.mark.parametrize("seed", range(5))
def test_the_solves_agree_with_numpys(seed):
    rng = np.random.default_rng(seed)
    b = rng.normal(size=7)
    # the inertia matrix's shape: x0, y0 rows m * I, no coupling between them
    A = _spd(rng)
    A[0, 1] = A[1, 0] = 0.0
    A[0, 0] = A[1, 1] = 11.0 + 7
    A = 0.5 * (A + A.T)
    want = np.linalg.solve(A, b)
    X = np.zeros((2, 7))
    linalg.cholesky_solve(A.copy(), b, X, 1)
    np.testing.assert_allclose(X[1], want, rtol=1e-12, atol=1e-12)
    # the Rosenbrock matrix: symmetric positive definite (no slide), or not symmetric
    for W in (_spd(rng, 100.0), _spd(rng) + rng.normal(size=(7, 7))):
        want = np.linalg.solve(W, b)
        B = b[None].copy()
        F = W.copy()
        piv = np.zeros(7, dtype=np.int64)
        linalg.lu_factor(F, piv)
        linalg.lu_solve(F, piv, B, 0, X, 0)
        np.testing.assert_allclose(X[0], want, rtol=1e-11, atol=1e-14)
    W = _spd(rng, 100.0)
    F = W.copy()
    F[np.triu_indices(7, 1)] = np.nan    # read from the lower triangle only
    linalg.ldl_factor(F)
    linalg.ldl_solve(F, b[None].copy(), 0, X, 0)
    np.testing.assert_allclose(X[0], np.linalg.solve(W, b), rtol=1e-11, atol=1e-14)


def _dp_dv(tangent, normal_on, sign, reset):
    d = contact_derivatives(tangent[0], tangent[1], normal_on, sign, reset, 1e4, 500.0, 1e4,
                            500.0, 0.6)
    return np.array(d[:4]).reshape(2, 2), np.array(d[4:]).reshape(2, 2)


def test_the_symmetric_branches_are_those_whose_derivatives_are_symmetric():
    """A tip's force derivatives are symmetric on every branch but a slide with the normal
    force on; symmetric_branches says so for every combination of both tips' branches."""
    t = (np.cos(0.2), np.sin(0.2))
    symmetric_leg = {}
    for touch, normal_on, sign in itertools.product((0, 1), (0, 1), (-1, 0, 1)):
        if not touch:
            symmetric_leg[touch, normal_on, sign] = True   # no force, no derivatives
            continue
        ok = True
        for reset in (False, True):
            dp, dv = _dp_dv(t, float(normal_on), float(sign), reset)
            ok &= np.allclose(dp, dp.T, rtol=0, atol=1e-9) and np.allclose(dv, dv.T, rtol=0, atol=1e-9)
        symmetric_leg[touch, normal_on, sign] = ok
    assert not symmetric_leg[1, 1, 1] and not symmetric_leg[1, 1, -1]
    assert sum(not v for v in symmetric_leg.values()) == 2
    for left, right in itertools.product(symmetric_leg, repeat=2):
        modes = np.zeros(NMODES, dtype=np.int64)
        modes[2:5], modes[5:8] = left, right
        assert symmetric_branches(modes) == (symmetric_leg[left] and symmetric_leg[right]), (left, right)
