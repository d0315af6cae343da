"""The simulator backend a tool runs on: one rule for ``--backend`` and ``backend:`` in a
training config.

``auto`` (or nothing given) is the env's default backend, ``compiled``; any other name must
be one of :data:`biped_env.physics.simulator.Simulator.BACKENDS`. Both backends ship with
the package (the compiled one is numba, a core dependency), so there is nothing to fall
back from.
"""

from __future__ import annotations

import inspect

#: What ``--backend`` takes.
AUTO = "auto"


def default_backend() -> str:
    """The env's default backend (the default of ``FiveLinkBipedEnv(backend=...)``)."""
    from biped_env.envs.env import FiveLinkBipedEnv
    return inspect.signature(FiveLinkBipedEnv.__init__).parameters["backend"].default


def resolve_backend(backend: str | None) -> str:
    """``None`` or ``"auto"``: :func:`default_backend`; a backend's name: itself;
    ``ValueError`` for anything else."""
    from biped_env.physics.simulator import Simulator

    if backend is None or backend == AUTO:
        return default_backend()
    if backend not in Simulator.BACKENDS:
        raise ValueError(f"backend must be {AUTO} or one of {Simulator.BACKENDS}, got {backend!r}")
    return backend


def backend_choices() -> tuple[str, ...]:
    """``auto`` and the backends' names, for an argument parser's choices."""
    from biped_env.physics.simulator import Simulator
    return (AUTO, *Simulator.BACKENDS)
