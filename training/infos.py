"""One step's infos as SB3 wants them (one mapping per env) without building a dict per env:
the step's values stay in columns (one array per key, shared by all envs) and each env's
info is a small view onto them (:class:`EnvInfo`).

SB3's interface asks a ``VecEnv`` for a list of one info dict per env and step. At 256 envs
building those dicts, and then adding a wrapper's keys to each, cost as much as a sixth of
the simulator's own time per step (``training/README.md``, the training benchmark). Here
:func:`step_infos` makes the list from the columns, and a wrapper that adds a key for every
env calls :func:`set_info_column`, which stores one column where the infos are such views
and falls back to writing each dict where they are not (a ``DummyVecEnv``'s, or one that a
wrapper replaced by a copy). Reading a view gives what the dict would hold: a 1-d column's
entry as a Python number (``ndarray.tolist``'s types), a 2-d column's row as an array view.

    infos = step_infos({"x_position": x, "TimeLimit.truncated": late}, n)
    infos[3]["x_position"]            # a float
    set_info_column(infos, "reward_energy", energy)
"""

from __future__ import annotations

import operator
from itertools import compress, repeat
from types import MappingProxyType
from collections.abc import Iterator, MutableMapping, Sequence
from typing import Any

import numpy as np


class StepColumns:
    """The columns of one step (key -> array with one row per env) and the views made of
    them, one per env (``views[i]`` is env i's info as :func:`step_infos` gave it)."""

    __slots__ = ("columns", "views", "marked")

    def __init__(self, columns: dict[str, np.ndarray], n: int):
        for key, col in columns.items():
            if np.ndim(col) < 1 or len(col) != n:
                raise ValueError(f"info column {key!r}: expected one entry per env ({n}), got shape "
                                 f"{np.shape(col)}")
        self.columns = columns
        self.views = list(map(EnvInfo, repeat(self, n), range(n)))
        # the envs whose views hold keys of their own or left the columns: the only ones
        # that set_info_column must visit one by one
        self.marked: set[int] = set()

    def release(self) -> None:
        """Forget the views (they stay readable and writable, one by one): the step and its
        views no longer hold each other, so they go when their last user drops them instead
        of waiting for the cycle collector. :func:`set_info_column` writes each view of a
        released step in turn, as it writes dicts."""
        self.views = []


def _entry(col: np.ndarray, i: int) -> Any:
    # a 1-d column's entry as the Python number that tolist() gives; a row of a 2-d one as a view
    return col[i] if col.ndim > 1 else col[i].item()


#: the keys of its own of a view that has none (shared; a view makes its own dict when set)
_NO_KEYS: MappingProxyType = MappingProxyType({})


class EnvInfo(MutableMapping):
    """Env ``i``'s info of one step: the step's columns (:class:`StepColumns`) read at row
    ``i``, with the keys set on this env alone (``info[k] = v``) over them. A dict in every
    use SB3 and its wrappers make of an info (``get``, ``in``, ``[]``, assignment, ``copy``,
    iteration, equality with a dict); ``copy()`` gives a plain dict."""

    __slots__ = ("_step", "_i", "_own")

    def __init__(self, step: StepColumns, i: int):
        self._step = step
        self._i = i
        self._own: MutableMapping[str, Any] = _NO_KEYS   # type: ignore[assignment]

    def __getitem__(self, key: str) -> Any:
        own = self._own
        if key in own:
            return own[key]
        col = self._step.columns.get(key)
        if col is None:
            raise KeyError(key)
        return _entry(col, self._i)

    def get(self, key: str, default: Any = None) -> Any:
        own = self._own
        if key in own:
            return own[key]
        col = self._step.columns.get(key)
        return default if col is None else _entry(col, self._i)

    def __contains__(self, key: object) -> bool:
        return key in self._own or key in self._step.columns

    def __setitem__(self, key: str, value: Any) -> None:
        if self._own is _NO_KEYS:
            self._own = {}
        self._own[key] = value
        self._step.marked.add(self._i)

    def __delitem__(self, key: str) -> None:
        if key not in self:
            raise KeyError(key)
        if key in self._step.columns:
            # the column is every env's: this env keeps its other values, in their order, as
            # its own, and leaves the step's columns
            self._own = {k: self[k] for k in self if k != key}
            self._step.marked.add(self._i)
            self._step = StepColumns({}, 0)
        else:
            del self._own[key]

    def __iter__(self) -> Iterator[str]:
        # a dict's order: the columns' keys (a value of its own keeps its column's place),
        # then the keys set on this env alone
        columns = self._step.columns
        yield from columns
        for key in self._own:
            if key not in columns:
                yield key

    def __len__(self) -> int:
        columns = self._step.columns
        return len(columns) + sum(1 for key in self._own if key not in columns)

    def copy(self) -> dict[str, Any]:
        i, own = self._i, self._own
        out = {key: own[key] if key in own else _entry(col, i) for key, col in self._step.columns.items()}
        for key, value in own.items():
            if key not in out:
                out[key] = value
        return out

    def __repr__(self) -> str:
        return f"EnvInfo({self.copy()!r})"


def step_infos(columns: dict[str, np.ndarray], n: int) -> list[EnvInfo]:
    """One info per env (a list, as SB3's ``VecEnv.step_wait`` returns) over ``columns``
    (key -> array of ``n`` rows); the arrays are kept, not copied, so the caller gives
    arrays that nothing changes afterwards. (A vector env that makes one such step after
    another keeps the :class:`StepColumns` instead and releases each at the next.)"""
    return list(StepColumns(columns, n).views)


def _one_step(infos: Sequence[MutableMapping[str, Any]]) -> StepColumns | None:
    """The step whose views ``infos`` mostly are (one per env), or None (plain dicts)."""
    step = next((info._step for info in infos if isinstance(info, EnvInfo)), None)
    return step if step is not None and len(step.views) == len(infos) else None


def _apart(step: StepColumns, infos: Sequence[MutableMapping[str, Any]]) -> list[int]:
    """The envs whose info must be visited one by one, in order: those that are not the
    step's views (a wrapper's copies) and the marked ones (keys of their own, or out of the
    columns)."""
    others = compress(range(len(infos)), map(operator.is_not, infos, step.views))
    return sorted(step.marked.union(others))


def set_info_column(infos: Sequence[MutableMapping[str, Any]], key: str, values: np.ndarray) -> None:
    """``infos[i][key] = values[i]`` for every env (a 1-d array's entries as Python numbers,
    as :func:`step_infos` reads them): one new column where ``infos`` are the views of one
    step, a write per info where an info is something else (a dict)."""
    values = np.asarray(values)
    if values.ndim < 1 or len(values) != len(infos):
        raise ValueError(f"info column {key!r}: expected one entry per env ({len(infos)}), got "
                         f"shape {values.shape}")
    step = _one_step(infos)
    col = values.copy()
    visit = range(len(infos)) if step is None else _apart(step, infos)
    views = None if step is None else step.views
    for i in visit:
        info = infos[i]
        if views is not None and info is views[i] and info._step is step:
            if info._own is not _NO_KEYS:
                info._own.pop(key, None)   # the column is the value now
        else:
            info[key] = _entry(col, i)
    if views is not None:
        step.columns[key] = col


def info_column(infos: Sequence[MutableMapping[str, Any]], key: str, default: Any) -> np.ndarray:
    """``np.array([info.get(key, default) for info in infos])``, taken from the step's column
    where ``infos`` are the views of one step (only the views that hold a value of their own
    or left the columns, and infos that are not views, are read one by one)."""
    step = _one_step(infos)
    if step is None or key not in step.columns:
        return np.array([np.asarray(info.get(key, default)) for info in infos])
    col = np.array(step.columns[key])
    for i in _apart(step, infos):
        col[i] = infos[i].get(key, default)
    return col


__all__ = ["EnvInfo", "StepColumns", "step_infos", "set_info_column", "info_column"]
