"""The on-disk compile cache of the kernel's entry points, made so that it can never make
the package unusable.

numba's own cache (``njit(cache=True)``) fails hard in two cases: where none of its
folders is writable (the package's ``__pycache__``, ``NUMBA_CACHE_DIR``, the user cache)
every decoration raises ``RuntimeError: cannot cache function ...: no locator available``,
and a damaged cache file (truncated, empty, garbage: a full disk, a copy cut short) makes
every load raise ``UnpicklingError`` or ``EOFError`` until it is deleted by hand.
:func:`cached` gives the same cache with these rules instead:

- **Where.** The first writable folder of: ``NUMBA_CACHE_DIR`` (when set), the package's
  ``__pycache__``, the user cache folder (numba's, e.g. ``~/.cache/numba``), and a private
  folder in the system's temporary folder (``biped_env-numba-<user>``, made with mode 0700
  and used only when it belongs to this user and no one else can write it). Falling back
  past the first choice gives one :class:`CompileCacheWarning` per process, naming both
  folders. Where no folder at all is writable, the kernel is compiled in each process,
  uncached, after one warning.
- **Damage.** A cache entry that cannot be read back (its index or data file fails to
  unpickle, or its compiled code fails to load) is removed, with one warning, and the
  function is compiled afresh and saved again; a failure to save (a full disk) is a
  warning, not an error.

The cache's keys are numba's own (signature, target and the function's bytecode and
closure), so an entry is found, or not, exactly as with ``cache=True``.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import stat
import tempfile
import warnings
from typing import Any
from collections.abc import Callable, Sequence
from pathlib import Path

from numba.core import caching as _caching
from numba.core import config as _config


class CompileCacheWarning(UserWarning):
    """The compile cache is not where it would be, or an entry of it was damaged."""


_WARNED: set[str] = set()


def _warn_once(kind: str, message: str) -> None:
    if kind in _WARNED:
        return
    _WARNED.add(kind)
    warnings.warn(message, CompileCacheWarning, stacklevel=4)


def _locator(*names: str) -> Any:
    """numba's locator class of the first of ``names`` it has (they were renamed in 0.61)."""
    for name in names:
        cls = getattr(_caching, name, None)
        if cls is not None:
            return cls
    return None


_UserProvided = _locator("UserProvidedCacheLocator", "_UserProvidedCacheLocator")
_InTree = _locator("InTreeCacheLocator", "_InTreeCacheLocator")
_UserWide = _locator("UserWideCacheLocator", "_UserWideCacheLocator")
_SourceBacked = _locator("_SourceFileBackedLocatorMixin")
_LocatorBase = _locator("_CacheLocator")
#: Whether this numba has the internals the cache below builds on; where it does not (a
#: future numba), :func:`enable_cache` uses numba's own cache, guarded.
AVAILABLE = None not in (_InTree, _SourceBacked, _LocatorBase) and all(
    hasattr(_caching, name) for name in ("IndexDataCacheFile", "CompileResultCacheImpl",
                                         "FunctionCache"))
if not AVAILABLE:  # keep the class statements below importable
    _SourceBacked = _LocatorBase = object
_IndexDataCacheFile = getattr(_caching, "IndexDataCacheFile", object)
_CompileResultCacheImpl = getattr(_caching, "CompileResultCacheImpl", object)
_FunctionCache = getattr(_caching, "FunctionCache", object)


def temp_root() -> str:
    """This user's private cache folder in the system's temporary folder."""
    try:
        user = str(os.getuid())
    except AttributeError:  # Windows
        user = os.environ.get("USERNAME", "user")
    return os.path.join(tempfile.gettempdir(), f"biped_env-numba-{user}")


class _TempCacheLocator(_SourceBacked, _LocatorBase):
    """The last fallback: :func:`temp_root`, if it is private to this user."""

    def __init__(self, py_func: Callable, py_file: str):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(temp_root(), self.get_suitable_cache_subpath(py_file))

    def get_cache_path(self) -> str:
        return self._cache_path

    def ensure_cache_path(self) -> None:
        root = temp_root()
        os.makedirs(root, mode=0o700, exist_ok=True)
        st = os.lstat(root)
        # a folder someone else made or can write could hold planted cache files
        if not stat.S_ISDIR(st.st_mode) or st.st_mode & 0o022 or \
                (hasattr(os, "getuid") and st.st_uid != os.getuid()):
            raise OSError(f"{root} is not a folder private to this user")
        super().ensure_cache_path()


_LOCATORS = [cls for cls in (_UserProvided, _InTree, _UserWide, _TempCacheLocator) if cls is not None]


def _first_choice(py_file: str) -> str:
    if _config.CACHE_DIR:
        return str(_config.CACHE_DIR)
    return os.path.join(os.path.dirname(py_file), "__pycache__")


class _Damaged(Exception):
    """A cache file that exists but cannot be read back."""


class _CheckedCacheFile(_IndexDataCacheFile):
    """numba's index and data files, whose read failures other than a missing file are
    reported as :class:`_Damaged`."""

    def _load_index(self):
        try:
            return super()._load_index()
        except Exception as exc:
            raise _Damaged(f"{self._index_path}: {type(exc).__name__}: {exc}") from exc

    def _load_data(self, name):
        try:
            return super()._load_data(name)
        except OSError:
            raise
        except Exception as exc:
            raise _Damaged(f"{self._data_path(name)}: {type(exc).__name__}: {exc}") from exc

    def remove_all(self) -> list[str]:
        """Remove this function's index and data files; return the names removed."""
        removed = []
        index = os.path.basename(self._index_path)
        stem = index[:-len(".nbi")]
        try:
            names = os.listdir(self._cache_path)
        except OSError:
            return removed
        for name in names:
            if name == index or (name.startswith(stem + ".") and name.endswith(".nbc")):
                try:
                    os.unlink(os.path.join(self._cache_path, name))
                    removed.append(name)
                except OSError:
                    pass
        return removed


class _Impl(_CompileResultCacheImpl):
    _locator_classes = _LOCATORS


class RobustFunctionCache(_FunctionCache):
    """numba's per-function cache with the fallbacks and repairs of the module docstring."""

    _impl_class = _Impl

    def __init__(self, py_func: Callable):
        super().__init__(py_func)
        self._cache_file = _CheckedCacheFile(cache_path=self._cache_path,
                                             filename_base=self._impl.filename_base,
                                             source_stamp=self._impl.locator.get_source_stamp())

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except Exception as exc:  # any failure to read an entry back: drop it, compile again
            removed = self._cache_file.remove_all()
            _warn_once("damaged", f"biped_env: a damaged compile cache entry in {self._cache_path} "
                                  f"was removed ({exc}; files {removed}); compiling afresh")
            return None

    def save_overload(self, sig, data):
        try:
            super().save_overload(sig, data)
        except Exception as exc:
            _warn_once("save", f"biped_env: cannot write the compile cache in {self._cache_path} "
                               f"({type(exc).__name__}: {exc}); the kernel works, but the next "
                               f"process compiles it again")


def enable_cache(dispatcher: Any) -> Any:
    """Give a numba dispatcher (made without ``cache=True``) the cache of this module;
    return it. Never raises: without any writable folder it stays uncached (one warning)."""
    py_func = dispatcher.py_func
    if not AVAILABLE:
        try:
            dispatcher.enable_caching()
        except Exception as exc:
            _warn_once("none", f"biped_env: the compile cache is off ({exc}); the kernel is "
                               f"compiled in every process")
        return dispatcher
    try:
        cache = RobustFunctionCache(py_func)
    except Exception as exc:
        _warn_once("none", f"biped_env: no writable folder for the compile cache ({exc}); the "
                           f"kernel is compiled in every process (about 25 s). Set "
                           f"NUMBA_CACHE_DIR to a writable folder to cache it")
        return dispatcher
    dispatcher._cache = cache
    first = _first_choice(cache._impl.locator._py_file)
    where = cache.cache_path
    if not os.path.abspath(where).startswith(os.path.abspath(first)):
        _warn_once("moved", f"biped_env: cannot write the compile cache to {first}; caching in "
                            f"{where} instead (set NUMBA_CACHE_DIR to choose the folder)")
    return dispatcher


def cached(jit: Callable[..., Any], **options: Any) -> Callable[[Callable], Any]:
    """Decorator: ``jit(**options)(func)`` with the compile cache of this module (instead of
    ``cache=True``)."""
    if options.get("cache"):
        raise ValueError("cached() gives the cache itself; do not pass cache=True")

    def decorate(func: Callable) -> Any:
        return enable_cache(jit(**options)(func))

    return decorate


__all__ = ["cached", "enable_cache", "CompileCacheWarning", "RobustFunctionCache", "temp_root"]


def source_files(*modules: str) -> list[Path]:
    """The source files compiled into entry points defined by ``modules`` (dotted names): those
    modules' files and the files of every ``biped_env`` module they import, directly or through
    each other, found by reading their import statements; package ``__init__`` files (which
    hold no compiled code) are left out. Sorted by module name."""
    found: dict[str, Path] = {}
    todo = list(modules)
    while todo:
        name = todo.pop()
        if name in found:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
            continue
        path = Path(spec.origin)
        if path.name != "__init__.py":
            found[name] = path
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            for candidate in names:
                if candidate.startswith("biped_env.") and candidate not in found and _is_module(candidate):
                    todo.append(candidate)
    return [found[k] for k in sorted(found)]


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def sources_hash(paths: Sequence[Path]) -> str:
    """sha256 over the given source files' names (within the package) and bytes (hex)."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for path in paths:
        path = Path(path).resolve()
        h.update((path.relative_to(root).as_posix() if path.is_relative_to(root) else path.name).encode())
        h.update(Path(path).read_bytes())
    return h.hexdigest()
