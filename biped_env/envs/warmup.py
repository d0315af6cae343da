"""The compiled simulator's one-time compile, said and done before a run.

numba compiles the env step the first time it is called and caches it on disk (see
:mod:`biped_env.physics.compiled.kernel`): 25 to 45 s once, about 1 s in later processes. A tool that times
a run calls :func:`warm_up` first, so that the user is told what the wait is (one line, only
when the cache is cold) and the run's time used and real-time figures leave the compile out.

:func:`needs_compile` looks into numba's cache index for an entry of the current sources
(the entry points are closures over the sources' hash, so an edited kernel has none); it
returns None where it cannot tell (a numba whose cache internals differ), and the warm-up
then simply says nothing.
"""

from __future__ import annotations

import time
from typing import Any
from collections.abc import Callable

#: About how long a cold compile takes (the README's benchmark range, and slow hosts).
COMPILE_ESTIMATE = "about 25 s, up to a minute on a slow or busy machine"
#: The entry points the single env calls (reset and step).
_ENV_ENTRY_POINTS = ("reset_batch", "env_step")


def _cached(dispatcher: Any) -> bool:
    """True where numba's on-disk cache holds an entry of this function's current code."""
    cache = dispatcher._cache
    probe = cache._index_key((), dispatcher.targetctx.codegen())
    index = cache._cache_file._load_index()
    return any(isinstance(k, tuple) and k[1:] == probe[1:] for k in index)


def needs_compile(backend: str = "compiled") -> bool | None:
    """Whether the first env step of this process will compile the kernel: False for the
    reference backend, or where the kernel is compiled in this process or cached on disk;
    None where numba's cache cannot be read."""
    if backend != "compiled":
        return False
    try:
        from biped_env.envs import compiled as _kernel
        dispatchers = [getattr(_kernel, name) for name in _ENV_ENTRY_POINTS]
        if all(d.signatures for d in dispatchers):
            return False
        return not all(d.signatures or _cached(d) for d in dispatchers)
    except Exception:  # numba's cache layout is not public: unknown, not an error
        return None


def compile_notice() -> str:
    """The line said before a cold compile."""
    return f"compiling the simulator once ({COMPILE_ESTIMATE}; later runs start in about 1 s) ..."


def warm_up(backend: str | None = "compiled", log: Callable[[str], Any] | None = print,
            **env_kwargs: Any) -> float:
    """Load or compile the env's compiled step now (one reset and one step of an env with
    ``env_kwargs``), saying so through ``log`` first where it compiles. Returns the seconds
    it took (0 for the reference backend). ``backend`` None or ``"auto"``: the env's default,
    compiled."""
    if backend not in (None, "auto", "compiled"):
        return 0.0
    if needs_compile("compiled") and log is not None:
        log(compile_notice())
    import numpy as np
    from biped_env.envs.env import FiveLinkBipedEnv
    wall = time.perf_counter()
    env = FiveLinkBipedEnv(backend="compiled", **env_kwargs)
    try:
        env.reset(seed=0)
        env.step(np.zeros(4))
    finally:
        env.close()
    return time.perf_counter() - wall


__all__ = ["needs_compile", "warm_up", "compile_notice", "COMPILE_ESTIMATE"]
