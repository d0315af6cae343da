"""The kernel's linear algebra on 7 x 7 systems, in place, results into a row of a 2-D
array: qdd = A^-1 b by eliminating the constant x0, y0 rows first and an L D L^T
factorization of the 5 x 5 rest (:func:`cholesky_solve`), and the Rosenbrock matrix by an
L D L^T factorization without pivoting where it is symmetric positive definite (no tip
slides: :func:`ldl_factor`, :func:`ldl_solve`), else by an LU factorization with partial
pivoting (:func:`lu_factor`, :func:`lu_solve`). The reference integrator uses
``numpy.linalg.solve``; the tests compare them (``tests/physics/compiled/test_linalg.py``,
and the kernel's step against the reference's)."""

from __future__ import annotations

from biped_env.physics.compiled.jit import njit

# -- linear algebra ------------------------------------------------------------------------
# Results go into a row ``r`` of a 2-D array: slicing a row off inside the substep loop would
# cost numba a pair of atomic reference-count updates per call.
@njit
def cholesky_solve(A, b, X, r):
    """X[r] = A^-1 b for the inertia matrix A (7, 7), factored in place.

    Rows and columns 0, 1 (x0, y0) are m_total * I (A[0, 1] = 0): they are eliminated first,
    and the 5 x 5 Schur complement S = A22 - A21 A21^T / m_total is factored as L D L^T
    (unit lower L below the diagonal of A[2:, 2:], 1/D on it): no square roots, and one
    division per column instead of one per use."""
    inv_m = 1.0 / A[0, 0]
    # S into the lower triangle of A[2:, 2:]
    for i in range(2, 7):
        for j in range(2, i + 1):
            A[i, j] -= (A[i, 0] * A[j, 0] + A[i, 1] * A[j, 1]) * inv_m
    # L D L^T of S: L below the diagonal, D on it
    for j in range(2, 7):
        d = A[j, j]
        for k in range(2, j):
            d -= A[j, k] * A[j, k] * A[k, k]
        A[j, j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, 7):
            s = A[i, j]
            for k in range(2, j):
                s -= A[i, k] * A[j, k] * A[k, k]
            A[i, j] = s * inv_d
    # right-hand side of the angular part: b2 - A21 b1 / m
    for i in range(2, 7):
        X[r, i] = b[i] - (A[i, 0] * b[0] + A[i, 1] * b[1]) * inv_m
    # L y = rhs, y /= D, L^T x = y
    for i in range(3, 7):
        s = X[r, i]
        for k in range(2, i):
            s -= A[i, k] * X[r, k]
        X[r, i] = s
    for i in range(2, 7):
        X[r, i] = X[r, i] / A[i, i]
    for i in range(5, 1, -1):
        s = X[r, i]
        for k in range(i + 1, 7):
            s -= A[k, i] * X[r, k]
        X[r, i] = s
    # x0, y0: (b1 - A21^T x2) / m
    for c in range(2):
        s = b[c]
        for k in range(2, 7):
            s -= A[k, c] * X[r, k]
        X[r, c] = s * inv_m


@njit
def lu_factor(W, piv):
    """LU factorization with partial pivoting of W (7, 7), in place; the diagonal keeps the
    reciprocals of the pivots (no longer needed by the elimination once a column is done),
    so that the solves multiply."""
    n = 7
    for j in range(n):
        p = j
        big = abs(W[j, j])
        for i in range(j + 1, n):
            if abs(W[i, j]) > big:
                big = abs(W[i, j])
                p = i
        piv[j] = p
        if p != j:
            for c in range(n):
                t = W[j, c]
                W[j, c] = W[p, c]
                W[p, c] = t
        inv = 1.0 / W[j, j]
        for i in range(j + 1, n):
            W[i, j] *= inv
            l = W[i, j]
            for c in range(j + 1, n):
                W[i, c] -= l * W[j, c]
        W[j, j] = inv


@njit
def lu_solve(W, piv, B, rb, X, r):
    """X[r] = W^-1 B[rb] with the factors of :func:`lu_factor`."""
    n = 7
    for i in range(n):
        X[r, i] = B[rb, i]
    for j in range(n):
        p = piv[j]
        if p != j:
            t = X[r, j]
            X[r, j] = X[r, p]
            X[r, p] = t
    for i in range(1, n):
        s = X[r, i]
        for k in range(i):
            s -= W[i, k] * X[r, k]
        X[r, i] = s
    for i in range(n - 1, -1, -1):
        s = X[r, i]
        for k in range(i + 1, n):
            s -= W[i, k] * X[r, k]
        X[r, i] = s * W[i, i]


@njit
def ldl_factor(W):
    """L D L^T factorization without pivoting of the symmetric positive definite W (7, 7),
    from its lower triangle, in place: unit lower L below the diagonal, 1/D on it; the
    upper triangle holds L D^T as work (the Rosenbrock matrix where no tip slides:
    :func:`biped_env.physics.compiled.advance.symmetric_branches`)."""
    n = 7
    for j in range(n):
        # row j of L D into the upper triangle's column j: W[k, j] = L[j, k] D[k]
        d = W[j, j]
        for k in range(j):
            v = W[j, k] * W[k, k]
            W[k, j] = v
            d -= W[j, k] * v
        W[j, j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, n):
            s = W[i, j]
            for k in range(j):
                s -= W[i, k] * W[k, j]
            W[i, j] = s * inv_d
    for j in range(n):
        W[j, j] = 1.0 / W[j, j]


@njit
def ldl_solve(W, B, rb, X, r):
    """X[r] = W^-1 B[rb] with the factors of :func:`ldl_factor`."""
    n = 7
    for i in range(n):
        s = B[rb, i]
        for k in range(i):
            s -= W[i, k] * X[r, k]
        X[r, i] = s
    for i in range(n):
        X[r, i] *= W[i, i]
    for i in range(n - 2, -1, -1):
        s = X[r, i]
        for k in range(i + 1, n):
            s -= W[k, i] * X[r, k]
        X[r, i] = s
