"""State files: the report's Save state (``currentstate``) as a small TOML file.

A state file holds everything the robot needs to resume (report Table 3.1, "Robot initial
state", with the contact memory) and the time it was taken at::

    # Saved state of the five-link biped ...
    source = "run.npz"   # where it was taken from (informative)
    t = 2.5              # time of the state in its run (s)

    [initstate]
    coordinates = [...]  # q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR] (m, rad)
    speeds = [...]       # qd (m/s, rad/s)
    gcstate = [...]      # [x0'L, slidingL, x0'R, slidingR] (m, flag, m, flag)

``biped-sim simulate --initstate FILE`` and ``biped_env.simulate(..., initstate=read_state(FILE))``
start from it. Floats are written with Python's shortest round-trip repr, so a state read
back is bit-identical to the one written.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.util.atomic import atomic_write  # noqa: F401  (the one shared helper; was defined here)
from biped_env.physics.simulator import SimState
from biped_env.util.tomlfile import read_toml

#: Largest state file read (bytes); a state file is a few hundred.
MAX_STATE_FILE_BYTES = 2**20


_FIELDS = (("coordinates", 7, "q = [x0, y0, alpha, betaL, betaR, gammaL, gammaR] (m, rad)"),
           ("speeds", 7, "qd, time derivatives of the coordinates (m/s, rad/s)"),
           ("gcstate", 4, "[x0'L, slidingL, x0'R, slidingR]: tip anchors in world x (m), sliding flags"))
_TOP_KEYS = {"t", "source", "initstate"}


def _float(v: float) -> str:
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"state values must be finite, got {v}")
    return repr(v)


def _toml_string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = "".join(c if c.isprintable() else f"\\u{ord(c):04x}" for c in out)
    return f'"{out}"'


def format_state(state: Mapping[str, Any], source: str | None = None) -> str:
    """The text of a state file for ``state`` = dict(coordinates, speeds, gcstate[, t])."""
    s = SimState.from_mapping(state)  # checks shapes and finiteness
    lines = ["# Saved state of the five-link biped (the report's Save state, with the contact memory).",
             "# Resume with: biped-sim simulate --initstate THIS_FILE"]
    if source is not None:
        lines.append(f"source = {_toml_string(str(source))}")
    lines += [f"t = {_float(s.t)}  # time of the state in its run (s)", "", "[initstate]"]
    for name, _, what in _FIELDS:
        values = ", ".join(_float(v) for v in getattr(s, name))
        lines.append(f"{name} = [{values}]  # {what}")
    return "\n".join(lines) + "\n"


def write_state(path: str | os.PathLike, state: Mapping[str, Any], source: str | None = None) -> Path:
    """Write ``state`` (dict(coordinates, speeds, gcstate[, t])) to ``path`` atomically.

    An existing file is replaced only once the new one is complete. Returns the path.
    """
    text = format_state(state, source)
    path = Path(path)
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))
    return path


def parse_state(doc: Mapping[str, Any], where: str = "state") -> dict[str, Any]:
    """dict(coordinates, speeds, gcstate, t) from a parsed state file; ``ValueError`` if malformed."""
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise ValueError(f"{where}: unknown entries {sorted(unknown)}; a state file holds "
                         f"t, source and an [initstate] table")
    ini = doc.get("initstate")
    if not isinstance(ini, Mapping):
        raise ValueError(f"{where}: no [initstate] table (coordinates, speeds, gcstate)")
    extra = set(ini) - {name for name, _, _ in _FIELDS}
    if extra:
        raise ValueError(f"{where}: [initstate] has unknown field(s) {sorted(extra)}; "
                         f"known: coordinates, speeds, gcstate")
    t = doc.get("t", 0.0)
    if isinstance(t, bool) or not isinstance(t, (int, float)):
        raise ValueError(f"{where}: t must be a number (s), got {t!r}")
    try:
        s = SimState.from_mapping({**ini, "t": t})
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    for i in (1, 3):
        if s.gcstate[i] not in (0.0, 1.0):
            raise ValueError(f"{where}: gcstate[{i}] (a sliding flag) must be 0 or 1, got {s.gcstate[i]}")
    return s.as_dict()


def read_state(path: str | os.PathLike) -> dict[str, Any]:
    """Read a state file: dict(coordinates (7,), speeds (7,), gcstate (4,), t).

    Raises ``ValueError`` naming the file and what is wrong (not TOML, missing or unknown
    fields, wrong lengths, non-finite values).
    """
    doc = read_toml(path, MAX_STATE_FILE_BYTES, "state file")
    return parse_state(doc, str(Path(path)))


def states_equal(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """True when two states have bit-identical coordinates, speeds, gcstate and t."""
    return all(np.array_equal(np.asarray(a[k], float), np.asarray(b[k], float))
               for k in ("coordinates", "speeds", "gcstate")) and float(a.get("t", 0.0)) == float(b.get("t", 0.0))


__all__ = ["atomic_write", "format_state", "write_state", "read_state", "parse_state", "states_equal"]
