"""The clustered-regression model's sizes and constants, and its data types: the local
PCR models (:class:`LocalModel`, Table 3.2) and the teaching data's statistics
(:class:`DataProp`, Table 3.3), each checked where it is built."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np
from biped_env.util.checks import finite_array

from .._switch import LEFT_SWINGS, RIGHT_SWINGS  # noqa: F401  (the switch signal's values, named here too)

#: Number of state values (the report's output (3.1)), inputs u and outputs y.
STATE_SIZE = 16
INPUT_SIZE = 15
OUTPUT_SIZE = 4
#: crcparams.m's cost weight: positions (y0 .. gammaR) and the touch sensors, not the speeds.
DEFAULT_H1 = np.diag([1.0] * 6 + [0.0] * 7 + [1.0] * 2)
#: crcparams.m's averaging width.
DEFAULT_SIGMA2 = 0.05
#: The shipped model, taught by ``python -m baselines.teach_default``.
DEFAULT_MODEL_FILE = Path(__file__).resolve().parent.parent / "pdmodel.npz"
#: Latent directions whose variance is below this fraction of the cluster's largest are
#: left out of the PCR (a cluster's rank guard).
RANK_RTOL = 1e-9
#: Variances at or below this are taken as 1 when standardizing (a constant signal).
MIN_VARIANCE = 1e-12

MODEL_FIELDS = ("Cu0", "Cy0", "Pxx0", "Rxu0", "Ryz0")
DATAPROP_FIELDS = ("inputmean", "inputvariance", "outputmean", "outputvariance")


@dataclass(frozen=True, eq=False)
class LocalModel:
    """One local PCR model (Table 3.2) with n latent variables, in standardized units.

    Cu0 (15,): cluster mean of u; Cy0 (4,): cluster mean of y; Pxx0 (n, n): inverse latent
    covariance; Rxu0 (n, 15): covariance of x and u; Ryz0 (4, n): covariance of y and z.
    """
    Cu0: np.ndarray
    Cy0: np.ndarray
    Pxx0: np.ndarray
    Rxu0: np.ndarray
    Ryz0: np.ndarray

    @property
    def n(self) -> int:
        """Number of latent variables of this model."""
        return int(self.Pxx0.shape[0])

    def gain(self) -> np.ndarray:
        """The local linear map B (4, 15) with y = Cy0 + B (u - Cu0)."""
        w, v = np.linalg.eigh(0.5 * (self.Pxx0 + self.Pxx0.T))
        sqrt_pxx = (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T
        return self.Ryz0 @ sqrt_pxx @ self.Pxx0 @ self.Rxu0

    def estimate(self, u: np.ndarray) -> np.ndarray:
        """Local estimate y (..., 4) at standardized inputs u (..., 15)."""
        return self.Cy0 + (np.asarray(u) - self.Cu0) @ self.gain().T


@dataclass(frozen=True, eq=False)
class DataProp:
    """Means and variances of the whole teaching data (Table 3.3), used to standardize u
    (15,) and to restore y (4,) in N m: u_std = (u - inputmean) / sqrt(inputvariance)."""
    inputmean: np.ndarray
    inputvariance: np.ndarray
    outputmean: np.ndarray
    outputvariance: np.ndarray


def _get(obj: Any, name: str, where: str) -> Any:
    if isinstance(obj, Mapping):
        if name not in obj:
            raise ValueError(f"{where} has no field {name!r}")
        return obj[name]
    if not hasattr(obj, name):
        raise ValueError(f"{where} has no field {name!r}")
    return getattr(obj, name)


def as_local_model(m: LocalModel | Mapping[str, Any], where: str = "model") -> LocalModel:
    """Check a local model given as a :class:`LocalModel`, a dict or a struct with the
    fields of Table 3.2; raise ``ValueError`` saying which field is wrong."""
    cu0 = finite_array(f"{where}.Cu0", _get(m, "Cu0", where), (INPUT_SIZE,), any_vector_layout=True)
    cy0 = finite_array(f"{where}.Cy0", _get(m, "Cy0", where), (OUTPUT_SIZE,), any_vector_layout=True)
    try:
        pxx = np.array(_get(m, "Pxx0", where), dtype=np.float64)
        rxu = np.array(_get(m, "Rxu0", where), dtype=np.float64)
        ryz = np.array(_get(m, "Ryz0", where), dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where}: Pxx0, Rxu0 and Ryz0 must be numeric matrices") from None
    if pxx.size <= 1:  # a 1 x 1 or empty matrix may lose its shape in a file
        pxx = pxx.reshape(pxx.size, pxx.size)
    if pxx.ndim != 2 or pxx.shape[0] != pxx.shape[1]:
        raise ValueError(f"{where}.Pxx0 must be a square (n, n) matrix, got shape {pxx.shape}")
    n = pxx.shape[0]
    if n == 0:
        rxu, ryz = rxu.reshape(0, INPUT_SIZE), ryz.reshape(OUTPUT_SIZE, 0)
    pxx = finite_array(f"{where}.Pxx0", pxx, (n, n))
    rxu = finite_array(f"{where}.Rxu0", rxu, (n, INPUT_SIZE))
    ryz = finite_array(f"{where}.Ryz0", ryz, (OUTPUT_SIZE, n))
    if n:
        ev = np.linalg.eigvalsh(0.5 * (pxx + pxx.T))
        if ev.min() < -1e-12 * np.abs(ev).max():
            raise ValueError(f"{where}.Pxx0 must be positive semi-definite (an inverse covariance)")
    return LocalModel(cu0, cy0, pxx, rxu, ryz)


def as_dataprop(d: DataProp | Mapping[str, Any], where: str = "dataprop") -> DataProp:
    """Check a :class:`DataProp`, dict or struct with the fields of Table 3.3."""
    out = {}
    for name in DATAPROP_FIELDS:
        size = INPUT_SIZE if name.startswith("input") else OUTPUT_SIZE
        out[name] = finite_array(f"{where}.{name}", _get(d, name, where), (size,), any_vector_layout=True)
        if name.endswith("variance") and np.any(out[name] <= 0):
            raise ValueError(f"{where}.{name} must be positive, got {out[name].tolist()}")
    return DataProp(**out)
