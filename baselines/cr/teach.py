"""Teaching the clustered-regression controller (the report's teach.m): the teaching data's
rows in the "left leg swings" frame and standardized (:func:`preprocess`), the operating
points (k-means, :func:`operatingpoints`), one PCR model per cluster (:func:`pcr`), and
:func:`teach` / :func:`teach_runs` from one run or several."""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
from biped_env.util.checks import finite_array

from .._switch import LEFT_SWINGS, detect_switch, moments_to_left_swings, to_left_swings
from .model import (INPUT_SIZE, MIN_VARIANCE, OUTPUT_SIZE, RANK_RTOL, STATE_SIZE, DataProp,
                    LocalModel)

def _data_field(data: Any, names: Sequence[str]) -> Any:
    for name in names:
        if isinstance(data, Mapping):
            if name in data:
                return data[name]
        elif hasattr(data, name):
            return getattr(data, name)
    raise ValueError(f"data has no field {names[0]!r}: teach needs data.state (T, 16) and "
                     f"data.controls (T, 4), as the simulation data of the report")


def _positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _standardize_props(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = x.mean(axis=0)
    var = x.var(axis=0, ddof=1) if x.shape[0] > 1 else np.zeros(x.shape[1])
    return mean, np.where(var > MIN_VARIANCE, var, 1.0)


def select_rows(data: Any, starti: int = 2001, stopi: int | None = None,
                initswitch: int = LEFT_SWINGS, where: str = "data") -> tuple[np.ndarray, np.ndarray]:
    """Rows ``starti .. stopi`` of one run in the "left leg swings" frame, x0 dropped, not
    standardized: ``(u (N, 15), y (N, 4) in N m)``. See :func:`preprocess` for the rows."""
    state = _data_field(data, ("state",))
    controls = _data_field(data, ("controls", "control"))
    try:
        state = np.asarray(state, dtype=np.float64)
        controls = np.asarray(controls, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where}.state and {where}.controls must be numeric arrays") from None
    if state.ndim != 2 or state.shape[1] != STATE_SIZE:
        raise ValueError(f"{where}.state must have shape (T, {STATE_SIZE}) (rows [q, qd, s_L, s_R]), "
                         f"got {state.shape}")
    if controls.ndim != 2 or controls.shape[1] != OUTPUT_SIZE:
        raise ValueError(f"{where}.controls must have shape (T, {OUTPUT_SIZE}) (rows [ML1, MR1, ML2, "
                         f"MR2] in N m), got {controls.shape}")
    if controls.shape[0] != state.shape[0]:
        raise ValueError(f"{where}.state and {where}.controls must have the same number of rows, got "
                         f"{state.shape[0]} and {controls.shape[0]}")
    T = state.shape[0]
    starti = _positive_int("starti", starti)
    stopi = T if stopi is None else _positive_int("stopi", stopi)
    if stopi > T:
        raise ValueError(f"stopi ({stopi}) is past the last row of {where} ({T}); rows are numbered from 1")
    if starti > stopi:
        raise ValueError(f"starti ({starti}) must not be past stopi ({stopi}); {where} has {T} "
                         f"rows (starti=2001 skips the first 20 s at st = 0.01)")
    for name, a, first in ((f"{where}.state", state[:stopi], 1),
                           (f"{where}.controls", controls[starti - 1:stopi], starti)):
        bad = np.nonzero(~np.all(np.isfinite(a), axis=1))[0]
        if bad.size:
            raise ValueError(f"{name} has NaN or inf in row {int(bad[0]) + first} (1-based)")
    robot = data.get("robot") if isinstance(data, Mapping) else getattr(data, "robot", None)
    switch = detect_switch(state[:stopi], initswitch, robot)[starti - 1:]
    sel = slice(starti - 1, stopi)
    u = to_left_swings(state[sel], switch)[:, 1:]
    y = moments_to_left_swings(controls[sel], switch)
    return u, y


def standardize(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, DataProp]:
    """Standardize u (N, 15) and y (N, 4) with their own mean and variance (``ddof=1`` as
    Matlab's var; a constant signal keeps variance 1): ``(U, Y, dataprop)``."""
    imean, ivar = _standardize_props(u)
    omean, ovar = _standardize_props(y)
    return (u - imean) / np.sqrt(ivar), (y - omean) / np.sqrt(ovar), DataProp(imean, ivar, omean, ovar)


def preprocess(data: Any, starti: int = 2001, stopi: int | None = None,
               initswitch: int = LEFT_SWINGS) -> tuple[np.ndarray, np.ndarray, DataProp]:
    """The report's preprocess: select rows, switch legs, drop x0, standardize.

    ``data``: an object or dict with ``state`` (T, 16) and ``controls`` (T, 4) (N m), row k
    of controls the moments applied after state row k; ``control`` is accepted for
    ``controls`` (C.3's wording). ``starti``, ``stopi``: 1-based, inclusive row numbers as in
    Matlab (rows ``starti - 1 .. stopi - 1`` in Python; ``stopi`` None: the last row). The
    switch signal is detected from row 1 on (the start of the run), so the frame of every
    selected row is right. Returns ``(U (N, 15), Y (N, 4), dataprop)`` standardized with the
    selected rows' mean and variance.
    """
    return standardize(*select_rows(data, starti, stopi, initswitch))


def _metric_factor(weight: np.ndarray | None) -> np.ndarray | None:
    """L with weight = L L^T, so squared weighted distances are Euclidean after @ L."""
    if weight is None:
        return None
    w = finite_array("cluster_weight", weight, (INPUT_SIZE, INPUT_SIZE))
    ev, vec = np.linalg.eigh(0.5 * (w + w.T))
    if np.any(ev < -1e-12 * max(1.0, np.abs(ev).max())):
        raise ValueError("cluster_weight must be positive semi-definite")
    return vec * np.sqrt(np.clip(ev, 0.0, None))


def operatingpoints(U: np.ndarray, Nop: int, epochs: int = 10, seed: int = 0,
                    cluster_weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cluster the standardized inputs U (N, 15) into ``Nop`` operating points.

    k-means (Lloyd's iterations, ``epochs`` of them) from a k-means++ start drawn with
    ``numpy.random.default_rng(seed)``: the gait's samples lie along a closed trajectory, so
    the centres spread along it. Distances are Euclidean, or weighted by ``cluster_weight``
    (15, 15) (e.g. the controller's H1). An emptied cluster is re-seeded at the sample
    farthest from its centre. Deterministic for a seed. Returns ``(I (N,), Cu (Nop, 15))``,
    I the cluster index of each sample and Cu the cluster means.
    """
    U = np.asarray(U, dtype=np.float64)
    L = _metric_factor(cluster_weight)
    X = U if L is None else U @ L
    N = X.shape[0]
    rng = np.random.default_rng(seed)
    centres = np.empty((Nop, X.shape[1]))
    centres[0] = X[rng.integers(N)]
    d2 = np.sum((X - centres[0]) ** 2, axis=1)
    for k in range(1, Nop):
        total = d2.sum()
        idx = rng.choice(N, p=d2 / total) if total > 0 else rng.integers(N)
        centres[k] = X[idx]
        d2 = np.minimum(d2, np.sum((X - centres[k]) ** 2, axis=1))

    def assign(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dist = (np.sum(X ** 2, axis=1)[:, None] - 2.0 * X @ c.T + np.sum(c ** 2, axis=1)[None, :])
        i = np.argmin(dist, axis=1)
        return i, dist[np.arange(N), i]

    I, dmin = assign(centres)
    for _ in range(epochs):
        for k in range(Nop):
            members = I == k
            if members.any():
                centres[k] = X[members].mean(axis=0)
            else:
                far = int(np.argmax(dmin))
                centres[k] = X[far]
                I[far], dmin[far] = k, 0.0
        I, dmin = assign(centres)
    Cu = np.array([U[I == k].mean(axis=0) if np.any(I == k) else np.full(U.shape[1], np.nan)
                   for k in range(Nop)])
    return I, Cu


def pcr(U: np.ndarray, Y: np.ndarray, n: int, rtol: float = RANK_RTOL) -> LocalModel:
    """One local PCR model (Table 3.2) from a cluster's standardized data U (N, 15), Y (N, 4).

    The latents are the first ``n`` principal components of U (covariances with ddof 1);
    ``n`` is cut to the cluster's rank: directions with variance at or below ``rtol`` times
    the largest, or at the level of rounding errors, are left out (a cluster of N samples
    has at most N - 1), so a small cluster never yields zero or negative latent variances.
    """
    U = np.asarray(U, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    N = U.shape[0]
    cu0, cy0 = U.mean(axis=0), Y.mean(axis=0)
    Uc, Yc = U - cu0, Y - cy0
    if N < 2:
        return LocalModel(cu0, cy0, np.zeros((0, 0)), np.zeros((0, U.shape[1])),
                          np.zeros((Y.shape[1], 0)))
    _, s, vt = np.linalg.svd(Uc, full_matrices=False)
    # rounding in the centring alone leaves singular values up to about this
    noise = 10.0 * np.finfo(float).eps * np.abs(U).max() * np.sqrt(U.size)
    keep = int(np.sum((s > noise) & (s ** 2 > rtol * s[0] ** 2)))
    lam = s ** 2 / (N - 1)
    k = min(n, keep)
    P = vt[:k].T  # (15, k)
    lam = lam[:k]
    X = Uc @ P
    Z = X / np.sqrt(lam)
    rxu = X.T @ Uc / (N - 1)
    ryz = Yc.T @ Z / (N - 1)
    return LocalModel(cu0, cy0, np.diag(1.0 / lam), rxu, ryz)


def calculatemodels(U: np.ndarray, Y: np.ndarray, I: np.ndarray, n: int,
                    Nop: int | None = None) -> list[LocalModel]:
    """One PCR model per cluster (the report's calculatemodels): cluster k is U[I == k]."""
    Nop = int(I.max()) + 1 if Nop is None else Nop
    return [pcr(U[I == k], Y[I == k], n) for k in range(Nop)]


def teach(data: Any, Nop: int = 20, n: int = 8, epochs: int = 10, starti: int = 2001,
          stopi: int | None = None, *, seed: int = 0, initswitch: int = LEFT_SWINGS,
          cluster_weight: np.ndarray | None = None) -> tuple[list[LocalModel], DataProp]:
    """Teach a clustered-regression model from PD gait data (the report's teach.m, C.3).

    Parameters
    ----------
    data:
        The simulation data (``biped_env.SimulationData`` or a dict): ``state`` (T, 16) rows
        ``[q, qd, s_L, s_R]`` from the start of the run, ``controls`` (T, 4) the moments
        (N m) applied at each row; ``st``, ``robot``, ``groundp`` are not needed.
    Nop:
        Number of operating points (clusters, local models).
    n:
        Latent variables per local model (at most 15, the input size); each cluster's model
        has fewer where the cluster's data has a lower rank.
    epochs:
        Iterations of the clustering.
    starti, stopi:
        First and last row used, 1-based and inclusive as in the report's Matlab (Python
        rows ``starti - 1`` to ``stopi - 1``); the default 2001 skips the first 20 s at
        ``st`` = 0.01 s; ``stopi`` None: to the end.
    seed:
        Seed of the clustering's start (same seed, same model).
    initswitch:
        The switch signal at row 1 (1: the left leg swings first, crcparams.m).
    cluster_weight:
        Optional (15, 15) weight of the clustering distance; None: plain Euclidean distance
        of the standardized inputs.

    Returns
    -------
    ``(model, dataprop)``: a list of ``Nop`` :class:`LocalModel` (Table 3.2) and a
    :class:`DataProp` (Table 3.3).

    Raises ``ValueError`` for bad data (shapes, NaN, rows out of range, too few samples:
    at least ``Nop * (n + 1)`` rows must be selected) or bad parameters.
    """
    return teach_runs([data], Nop, n, epochs, starti, stopi, seed=seed, initswitch=initswitch,
                      cluster_weight=cluster_weight)


def teach_runs(runs: Sequence[Any], Nop: int = 20, n: int = 8, epochs: int = 10,
               starti: int | Sequence[int] = 1, stopi: int | None | Sequence[int | None] = None, *,
               seed: int = 0, initswitch: int = LEFT_SWINGS,
               cluster_weight: np.ndarray | None = None) -> tuple[list[LocalModel], DataProp]:
    """:func:`teach` from several runs at once (an addition to the report's teach).

    Each run is a data structure as for :func:`teach`, its switch signal detected from its
    own first row; ``starti`` and ``stopi`` (1-based, inclusive) apply to every run or are
    given per run, and default to whole runs. The selected rows of all runs are pooled, then
    standardized, clustered and modelled exactly as :func:`teach` does with one run.
    """
    Nop = _positive_int("Nop", Nop)
    n = _positive_int("n", n)
    epochs = _positive_int("epochs", epochs)
    if n > INPUT_SIZE:
        raise ValueError(f"n ({n}) must not exceed the input dimension ({INPUT_SIZE}: the state "
                         f"without x0)")
    if isinstance(runs, Mapping) or not isinstance(runs, Sequence) or len(runs) == 0:
        raise ValueError("runs must be a non-empty sequence of data structures")
    R = len(runs)
    starts = [starti] * R if np.ndim(starti) == 0 else list(starti)
    stops = [stopi] * R if stopi is None or np.ndim(stopi) == 0 else list(stopi)
    if len(starts) != R or len(stops) != R:
        raise ValueError(f"starti and stopi must be one value or one per run ({R})")
    where = "data" if R == 1 else "runs[{}]"
    parts = [select_rows(r, a, b, initswitch, where.format(i)) for i, (r, a, b) in
             enumerate(zip(runs, starts, stops))]
    U, Y, dataprop = standardize(np.concatenate([p[0] for p in parts]),
                                 np.concatenate([p[1] for p in parts]))
    N = U.shape[0]
    if N < Nop * (n + 1):
        raise ValueError(f"too few samples for Nop = {Nop} clusters with n = {n}: {N} rows "
                         f"selected (starti={starti}, stopi={stopi}), need at least "
                         f"Nop * (n + 1) = {Nop * (n + 1)}")
    I, _ = operatingpoints(U, Nop, epochs, seed, cluster_weight)
    return calculatemodels(U, Y, I, n, Nop), dataprop
