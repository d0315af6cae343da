"""The compile cache (biped_env.physics.compiled.cache) never makes the package unusable.

Fast tests run the cache on a one-line function in a package of their own (a compile of
well under a second); the slow ones run the kernel itself (a compile of about 25 s) in a
fresh process on a copy of the package, with every cache folder it could use under the
test's control.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

import biped_env

_PKG = textwrap.dedent("""
    from numba import njit
    from biped_env.physics.compiled.cache import cached

    @cached(njit)
    def twice(a):
        return 2 * a
""")

_RUN = textwrap.dedent("""
    import json, warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import minipkg.fn as m
        value = m.twice(21)
    stats = m.twice.stats
    print(json.dumps({"value": value, "path": stats.cache_path,
                      "hits": sum(stats.cache_hits.values()),
                      "misses": sum(stats.cache_misses.values()),
                      "warnings": [str(w.message) for w in caught
                                   if w.category.__name__ == "CompileCacheWarning"]}))
""")


def _blocked(root: Path) -> Path:
    """A path under a regular file: no folder can ever be made there (even by root)."""
    blocker = root / "blocker"
    blocker.write_text("")
    return blocker


def _env(**paths: Path | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    for key, value in paths.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = str(value)
    return env


@pytest.fixture
def mini(tmp_path) -> Path:
    pkg = tmp_path / "src" / "minipkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "fn.py").write_text(_PKG)
    return tmp_path


def _run_mini(root: Path, **paths: Path | None) -> dict:
    env = _env(PYTHONPATH=root / "src", **paths)
    out = subprocess.run([sys.executable, "-c", _RUN], env=env, cwd=root, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_falls_back_to_the_user_cache_then_a_temporary_folder(mini):
    blocker = _blocked(mini)
    (mini / "src" / "minipkg" / "__pycache__").write_text("")  # the package folder: unwritable
    tmp = mini / "tmp"
    tmp.mkdir()
    user = mini / "usercache"
    first = _run_mini(mini, NUMBA_CACHE_DIR=blocker / "c", XDG_CACHE_HOME=user, TMPDIR=tmp)
    assert first["value"] == 42 and first["path"].startswith(str(user))
    assert len(first["warnings"]) == 1 and str(blocker / "c") in first["warnings"][0]
    # the user cache unwritable too: the temporary folder, private to this user
    r = _run_mini(mini, NUMBA_CACHE_DIR=blocker / "c", XDG_CACHE_HOME=blocker / "x",
                  HOME=blocker / "h", TMPDIR=tmp)
    assert r["value"] == 42 and r["path"].startswith(str(tmp / "biped_env-numba-"))
    assert len(r["warnings"]) == 1 and "caching in" in r["warnings"][0]
    assert (os.stat(Path(r["path"]).parent).st_mode & 0o777) == 0o700
    again = _run_mini(mini, NUMBA_CACHE_DIR=blocker / "c", XDG_CACHE_HOME=blocker / "x",
                      HOME=blocker / "h", TMPDIR=tmp)
    assert again["hits"] == 1 and again["misses"] == 0


@pytest.mark.slow
def test_a_temporary_folder_others_can_write_is_not_used(mini):
    blocker = _blocked(mini)
    (mini / "src" / "minipkg" / "__pycache__").write_text("")
    tmp = mini / "tmp"
    tmp.mkdir()
    shared = tmp / f"biped_env-numba-{os.getuid()}"
    shared.mkdir(mode=0o777)
    os.chmod(shared, 0o777)
    r = _run_mini(mini, NUMBA_CACHE_DIR=blocker / "c", XDG_CACHE_HOME=blocker / "x",
                  HOME=blocker / "h", TMPDIR=tmp)
    assert r["value"] == 42 and r["misses"] == 1
    assert len(r["warnings"]) == 1 and "no writable folder" in r["warnings"][0]
    assert list(shared.iterdir()) == []


def test_without_any_writable_folder_it_runs_uncached(monkeypatch):
    from numba import njit

    from biped_env.physics.compiled import cache as _jitcache
    monkeypatch.setattr(_jitcache._Impl, "_locator_classes", [])
    monkeypatch.setattr(_jitcache, "_WARNED", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")

        @_jitcache.cached(njit)
        def thrice(a):
            return 3 * a

        assert thrice(2) == 6
    msgs = [str(w.message) for w in caught if w.category is _jitcache.CompileCacheWarning]
    assert len(msgs) == 1 and "no writable folder" in msgs[0]


def test_a_numba_without_the_internals_uses_its_own_cache_guarded(monkeypatch):
    from numba import njit

    from biped_env.physics.compiled import cache as _jitcache
    monkeypatch.setattr(_jitcache, "AVAILABLE", False)
    monkeypatch.setattr(_jitcache, "_WARNED", set())
    dispatcher = njit(lambda a: 4 * a)
    calls = []
    monkeypatch.setattr(dispatcher, "enable_caching", lambda: calls.append(1) or 1 / 0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert _jitcache.enable_cache(dispatcher) is dispatcher
    assert calls == [1] and dispatcher(2) == 8
    assert [str(w.message) for w in caught if w.category is _jitcache.CompileCacheWarning]


@pytest.mark.parametrize("damage", ["empty index", "truncated index", "garbage index",
                                    "empty data", "truncated data", "garbage data"])
@pytest.mark.slow
def test_a_damaged_entry_is_rebuilt(mini, damage):
    cache = mini / "cache"
    first = _run_mini(mini, NUMBA_CACHE_DIR=cache)
    assert first["misses"] == 1 and not first["warnings"]
    kind, part = damage.split()
    files = list(cache.rglob("*.nbi" if part == "index" else "*.nbc"))
    assert len(files) == 1
    raw = files[0].read_bytes()
    files[0].write_bytes({"empty": b"", "truncated": raw[: len(raw) // 3],
                          "garbage": os.urandom(len(raw))}[kind])
    fixed = _run_mini(mini, NUMBA_CACHE_DIR=cache)
    assert fixed["value"] == 42 and fixed["misses"] == 1
    assert len(fixed["warnings"]) == 1 and "damaged compile cache entry" in fixed["warnings"][0]
    again = _run_mini(mini, NUMBA_CACHE_DIR=cache)
    assert again["hits"] == 1 and again["misses"] == 0 and not again["warnings"]


@pytest.mark.slow
def test_an_unreadable_index_is_a_warning_not_an_error(mini):
    cache = mini / "cache"
    _run_mini(mini, NUMBA_CACHE_DIR=cache)
    (index,) = cache.rglob("*.nbi")
    index.unlink()
    index.mkdir()  # cannot be read, removed or written: neither load nor save can use it
    r = _run_mini(mini, NUMBA_CACHE_DIR=cache)
    assert r["value"] == 42 and r["misses"] == 1
    assert len(r["warnings"]) == 2
    assert "damaged compile cache entry" in r["warnings"][0]
    assert "cannot write the compile cache" in r["warnings"][1]


# -- the kernel itself ---------------------------------------------------------------------------
_KERNEL_RUN = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from biped_env.envs.env import FiveLinkBipedEnv
        from biped_env.envs import compiled as _kernel
        assert _kernel.__file__.startswith(sys.argv[1]), _kernel.__file__
        env = FiveLinkBipedEnv()
        obs, _ = env.reset(seed=3)
        obs, *_ = env.step(np.array([0.2, -0.1, 0.3, 0.0]))
    stats = [f.stats for f in (_kernel.env_step, _kernel.reset_batch)]
    print(json.dumps({"obs": obs.tolist(), "paths": [s.cache_path for s in stats],
                      "hits": sum(sum(s.cache_hits.values()) for s in stats),
                      "misses": sum(sum(s.cache_misses.values()) for s in stats),
                      "warnings": [str(w.message) for w in caught
                                   if w.category.__name__ == "CompileCacheWarning"]}))
""")


def _package_copy(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    shutil.copytree(Path(biped_env.__file__).parent, root / "biped_env",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return root


def _run_kernel(root: Path, **paths: Path | None) -> dict:
    env = _env(PYTHONPATH=root, **paths)
    out = subprocess.run([sys.executable, "-c", _KERNEL_RUN, str(root)], env=env, cwd=root,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_kernel_with_no_writable_cache_folder_falls_back_to_a_temporary_one(tmp_path):
    """A read-only install: the package's __pycache__, NUMBA_CACHE_DIR, HOME and the user
    cache all unwritable. Every construction used to raise 'no locator available'."""
    root = _package_copy(tmp_path)
    for package in {p.parent for p in (root / "biped_env").rglob("*.py")}:
        (package / "__pycache__").write_text("")   # every package's own cache folder: unwritable
    blocker = _blocked(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    where = dict(NUMBA_CACHE_DIR=blocker / "c", XDG_CACHE_HOME=blocker / "x", HOME=blocker / "h",
                 TMPDIR=tmp)
    cold = _run_kernel(root, **where)
    assert len(cold["warnings"]) == 1 and "caching in" in cold["warnings"][0]
    assert all(p.startswith(str(tmp / "biped_env-numba-")) for p in cold["paths"])
    warm = _run_kernel(root, **where)
    assert warm["misses"] == 0 and warm["hits"] == 2
    assert warm["obs"] == cold["obs"]


@pytest.mark.slow
def test_kernel_with_damaged_cache_files_rebuilds_them(tmp_path):
    """Truncated, empty and garbage files in the cache: every construction used to raise
    UnpicklingError / EOFError until the cache was deleted by hand."""
    root = _package_copy(tmp_path)
    cache = tmp_path / "cache"
    cold = _run_kernel(root, NUMBA_CACHE_DIR=cache)
    assert not cold["warnings"]
    index = sorted(cache.rglob("*env_step-*.nbi"))[0]
    data = sorted(cache.rglob("*reset_batch-*.nbc"))[0]
    raw = data.read_bytes()
    index.write_bytes(b"")                        # empty index of env_step
    data.write_bytes(raw[: len(raw) // 2])        # truncated data of reset_batch
    fixed = _run_kernel(root, NUMBA_CACHE_DIR=cache)
    assert fixed["obs"] == cold["obs"]
    assert fixed["misses"] == 2 and len(fixed["warnings"]) == 1
    assert "damaged compile cache entry" in fixed["warnings"][0]
    for f in list(cache.rglob("*env_step-*.nbc")):
        f.write_bytes(os.urandom(f.stat().st_size))   # garbage data
    garbage = _run_kernel(root, NUMBA_CACHE_DIR=cache)
    assert garbage["obs"] == cold["obs"] and garbage["misses"] == 1
    warm = _run_kernel(root, NUMBA_CACHE_DIR=cache)
    assert warm["obs"] == cold["obs"] and warm["misses"] == 0 and not warm["warnings"]
