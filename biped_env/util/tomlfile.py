"""Reading a user's TOML file (parameter files, state files) with one set of errors: a file
too large, not UTF-8 text, not TOML or unreadable raises ``ValueError`` naming the file and
what kind of file it should have been."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any


def read_toml(path: str | os.PathLike, max_bytes: int, kind: str) -> dict[str, Any]:
    """The TOML document in ``path`` (at most ``max_bytes`` bytes) as a dict; ``kind`` names
    the file in the errors (for example ``"parameter file"``)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
        if len(raw) > max_bytes:
            raise ValueError(f"{path}: larger than {max_bytes} bytes; not a {kind}")
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a valid TOML {kind} (not UTF-8 text: {exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not a valid TOML {kind}: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read {kind}: {exc}") from None
