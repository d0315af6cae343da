"""Model files of the clustered-regression controller: ``.npz``, or ``.mat`` in the report's
pdmodel.mat layout (a struct array ``model`` and a struct ``dataprop``)."""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np
from biped_env.util.atomic import atomic_write
from biped_env.util.npz import check_mat, read_npz

from .model import DATAPROP_FIELDS, MODEL_FIELDS, DataProp, LocalModel, as_dataprop, as_local_model

_NPZ_FORMAT = "clustered-regression-model-1"

def save_model(path: str | PathLike, model: Sequence[LocalModel | Mapping[str, Any]],
               dataprop: DataProp | Mapping[str, Any], info: Mapping[str, Any] | None = None) -> Path:
    """Write a model to ``.npz`` or ``.mat`` (chosen by the suffix); return the path.

    ``.mat`` (scipy.io, Matlab 5 format) holds a 1 x Nop struct array ``model`` with the
    fields of Table 3.2 and a struct ``dataprop`` (Table 3.3), vectors as rows, as the
    report's pdmodel.mat; ``.npz`` holds the same arrays (``model_<i>_<field>``,
    ``dataprop_<field>``). ``info`` (JSON-serializable, e.g. how the model was taught) is
    stored beside them; :func:`load_model_info` reads it back.

    Atomic (:mod:`biped_env.util.atomic`): the file is written beside ``path`` and renamed over
    it once complete, so a failed or killed save leaves the previous model intact.
    """
    path = Path(path)
    models = [as_local_model(m, f"model[{i}]") for i, m in enumerate(model)]
    dp = as_dataprop(dataprop)
    info_json = json.dumps(dict(info or {}), sort_keys=True)
    if path.suffix == ".npz":
        arrays: dict[str, np.ndarray] = {"format": np.array(_NPZ_FORMAT), "Nop": np.array(len(models)),
                                         "info": np.array(info_json)}
        for i, m in enumerate(models):
            for f in MODEL_FIELDS:
                arrays[f"model_{i}_{f}"] = getattr(m, f)
        for f in DATAPROP_FIELDS:
            arrays[f"dataprop_{f}"] = getattr(dp, f)
        atomic_write(path, lambda fh: np.savez(fh, **arrays))
    elif path.suffix == ".mat":
        import scipy.io
        struct = np.empty((1, len(models)), dtype=[(f, object) for f in MODEL_FIELDS])
        for i, m in enumerate(models):
            for f in MODEL_FIELDS:
                a = getattr(m, f)
                struct[0, i][f] = a.reshape(1, -1) if a.ndim == 1 else a
        dpd = {f: getattr(dp, f).reshape(1, -1) for f in DATAPROP_FIELDS}
        atomic_write(path, lambda fh: scipy.io.savemat(fh, {"model": struct, "dataprop": dpd,
                                                            "info": info_json},
                                                       do_compression=True, oned_as="row"))
    else:
        raise ValueError(f"{path}: model files end in .npz or .mat")
    return path


def _read_npz(path: Path) -> tuple[list[LocalModel], DataProp, dict]:
    try:
        files = read_npz(path)  # sizes capped before reading, every member CRC-checked
    except ValueError as exc:
        raise ValueError(f"{path}: not a readable .npz model file (truncated or corrupted?): "
                         f"{exc}") from None
    if files.get("format") is None or str(files["format"]) != _NPZ_FORMAT:
        raise ValueError(f"{path}: not a clustered-regression model file (no format "
                         f"{_NPZ_FORMAT!r}); write one with save_model")
    try:
        Nop = int(files["Nop"])
        if not 0 <= Nop <= len(files):
            raise ValueError(f"Nop must be the number of local models stored, got {Nop}")
        models = []
        for i in range(Nop):
            missing = [f for f in MODEL_FIELDS if f"model_{i}_{f}" not in files]
            if missing:
                raise ValueError(f"local model {i} lacks {missing}")
            models.append(as_local_model({f: files[f"model_{i}_{f}"] for f in MODEL_FIELDS},
                                         f"model[{i}]"))
        missing = [f for f in DATAPROP_FIELDS if f"dataprop_{f}" not in files]
        if missing:
            raise ValueError(f"dataprop lacks {missing}")
        dp = as_dataprop({f: files[f"dataprop_{f}"] for f in DATAPROP_FIELDS})
        info = json.loads(str(files["info"])) if "info" in files else {}
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"{path}: bad model file: {exc}") from None
    return models, dp, info


def _read_mat(path: Path) -> tuple[list[LocalModel], DataProp, dict]:
    import scipy.io
    try:
        check_mat(path)  # sizes capped before scipy inflates anything
        mat = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=True)
    except Exception as exc:  # scipy raises several types for a file that is not a .mat
        raise ValueError(f"{path}: not a readable .mat file ({exc})") from None
    for key in ("model", "dataprop"):
        if key not in mat:
            raise ValueError(f"{path}: no variable {key!r}; a model file holds 'model' and 'dataprop' "
                             f"as saved by `save mymodel.mat model dataprop`")
    try:
        struct, dps = mat["model"], mat["dataprop"]
        if struct.dtype.names is None or dps.dtype.names is None:
            raise ValueError("'model' and 'dataprop' must be structs")
        missing = [f for f in MODEL_FIELDS if f not in struct.dtype.names]
        if missing:
            raise ValueError(f"'model' lacks field(s) {missing}")
        missing = [f for f in DATAPROP_FIELDS if f not in dps.dtype.names]
        if missing:
            raise ValueError(f"'dataprop' lacks field(s) {missing}")
        flat = struct.reshape(-1, order="F")
        models = [as_local_model({f: flat[i][f] for f in MODEL_FIELDS}, f"model[{i}]")
                  for i in range(flat.size)]
        dp0 = dps.reshape(-1)[0]
        dp = as_dataprop({f: dp0[f] for f in DATAPROP_FIELDS})
        info = json.loads(str(mat["info"][0])) if "info" in mat and mat["info"].size else {}
    except (ValueError, TypeError, IndexError) as exc:
        raise ValueError(f"{path}: bad model file: {exc}") from None
    return models, dp, info


def _read(path: str | PathLike) -> tuple[list[LocalModel], DataProp, dict]:
    path = Path(path)
    if path.suffix not in (".npz", ".mat"):
        raise ValueError(f"{path}: model files end in .npz or .mat")
    if not path.is_file():
        raise ValueError(f"{path}: no such model file")
    return _read_npz(path) if path.suffix == ".npz" else _read_mat(path)


def load_model(path: str | PathLike) -> tuple[list[LocalModel], DataProp]:
    """Read ``(model, dataprop)`` from a ``.npz`` or ``.mat`` file written by
    :func:`save_model` (or by Matlab's ``save f.mat model dataprop``); raise ``ValueError``
    naming the file and saying what is wrong with a bad one (empty, truncated, corrupted,
    larger than the caps of :mod:`biped_env.util.npz`, or not a model)."""
    models, dp, _ = _read(path)
    return models, dp


def load_model_info(path: str | PathLike) -> dict[str, Any]:
    """The ``info`` stored with a model (how it was taught); {} if there is none."""
    return _read(path)[2]

