"""Atomic file writes: the one way the package and its tools write a file.

Every file the project writes (simulation data, state files, controller models, JSON
records, reports, pictures, videos, trained policies) goes through :func:`atomic_write` or
:func:`atomic_path`. The new contents go to a temporary file beside the target, named
``.<name>.<pid>-<8 hex>.part<suffix>`` (hidden, in the same folder so that the rename never
crosses file systems), which is flushed and synced to disk and only then renamed over the
target (``os.replace``: atomic on POSIX and Windows); the folder is synced after the rename
where the platform allows. So at any moment, even after a crash, a kill -9 or a full disk,
the target is either the previous file, intact, or the new one, complete.

If writing fails the temporary file is removed and the target left as it was. A write that
was killed leaves its temporary file behind: the next write to the same target removes
such stale files (:func:`clean_stale_parts`), those whose writing process is no longer
running or that have not been touched for :data:`STALE_AFTER_S` seconds.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
import time
from pathlib import Path
from typing import Any, BinaryIO
from collections.abc import Callable, Iterator

#: A temporary file untouched for this long is stale even if its process seems alive (s).
STALE_AFTER_S = 3600.0


def _target(path: str | os.PathLike) -> tuple[Path, Path]:
    """The file to replace (a symlink's target, so that the link survives) and its folder;
    ``ValueError`` if the folder does not exist."""
    path = Path(path)
    if path.is_symlink():
        path = path.resolve()
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{path}: folder {folder} does not exist")
    if path.is_dir():
        raise ValueError(f"{path} is a folder, not a file")
    return path, folder


def _part_pattern(path: Path) -> re.Pattern:
    # ours: .<name>.<pid>-<hex>.part<suffix>; earlier versions wrote .<name>.<hex>.part
    return re.compile(r"\." + re.escape(path.name) + r"\.(?:(\d+)-)?[0-9a-f]{8}\.part"
                      + r"(?:" + re.escape(path.suffix) + r")?\Z")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    if os.name == "nt":  # os.kill would end the process there; rely on the age alone
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def clean_stale_parts(path: str | os.PathLike) -> list[Path]:
    """Remove the stale temporary files of earlier writes to ``path``; return those removed.

    A temporary file is stale when the process that wrote it (its pid is in its name) is
    not running, or when it has not been modified for :data:`STALE_AFTER_S` seconds. Only
    files named as :func:`atomic_write` names them for this ``path`` are looked at; errors
    are ignored (another process may be cleaning at the same time)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    pattern = _part_pattern(path)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        m = pattern.match(entry.name)
        if m is None:
            continue
        try:
            old = now - entry.stat(follow_symlinks=False).st_mtime > STALE_AFTER_S
            if old or (m.group(1) is not None and not _alive(int(m.group(1)))):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _new_part(path: Path, folder: Path) -> tuple[Path, int]:
    for _ in range(100):
        tmp = folder / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.part{path.suffix}"
        try:
            # 0o666 less the umask, as an ordinary new file gets
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
            return tmp, fd
        except FileExistsError:
            continue
    raise OSError(f"cannot create a temporary file beside {path}")


def _keep_mode(tmp: Path, path: Path) -> None:
    """Give the new file the permissions of the one it replaces."""
    try:
        os.chmod(tmp, stat.S_IMODE(os.stat(path).st_mode))
    except OSError:
        pass


def _sync_folder(folder: Path) -> None:
    try:  # make the rename itself durable where the platform allows
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def _discard(tmp: Path) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], Any]) -> Path:
    """Write ``path`` atomically: ``write(f)`` fills a binary file object, the new file
    replaces ``path`` only once it is complete and on disk (see the module docstring).

    If ``write`` raises, the temporary file is removed, ``path`` is left as it was and the
    exception propagates. Raises ``ValueError`` if the folder does not exist. Returns the
    path written."""
    path, folder = _target(path)
    clean_stale_parts(path)
    tmp, fd = _new_part(path, folder)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        _discard(tmp)
        raise
    _commit(tmp, path, folder)
    return path


def _commit(tmp: Path, path: Path, folder: Path) -> None:
    """Rename the synced temporary file ``tmp`` over ``path`` (with ``path``'s mode), then
    sync the folder; on a failure the temporary file is removed."""
    try:
        _keep_mode(tmp, path)
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
    _sync_folder(folder)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Context manager for writers that need a file name (a video encoder, matplotlib's
    ``savefig``, a zip writer): yields the temporary file's path, which has ``path``'s
    suffix; on a clean exit the file written there is synced and renamed over ``path``,
    on an exception removed (``path`` left as it was)."""
    path, folder = _target(path)
    clean_stale_parts(path)
    tmp, fd = _new_part(path, folder)
    os.close(fd)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException:
        _discard(tmp)
        raise
    _commit(tmp, path, folder)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """:func:`atomic_write` of ``data``."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """:func:`atomic_write` of ``text`` (encoded with ``encoding``, newlines as given)."""
    data = text.encode(encoding)
    return atomic_write(path, lambda f: f.write(data))


def atomic_savefig(fig: Any, path: str | os.PathLike, **kwargs: Any) -> Path:
    """``fig.savefig`` (matplotlib) to ``path`` through :func:`atomic_path`, in the format
    of ``path``'s suffix (matplotlib's default format where it has none)."""
    path = Path(path)
    if "format" not in kwargs:
        import matplotlib
        kwargs["format"] = path.suffix[1:].lower() or matplotlib.rcParams["savefig.format"]
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return path


__all__ = ["atomic_write", "atomic_path", "atomic_write_bytes", "atomic_write_text",
           "atomic_savefig", "clean_stale_parts", "STALE_AFTER_S"]
