"""The compiled simulator step: the reference integrator's algorithm in numba, one call per
``st``, as cached entry points (:func:`step`, :func:`sensors`).

The package, by job: :mod:`.layout` (the ``cfg`` vector, the branches and the work arrays,
declared once), :mod:`.jit` (numba options, unmanaged views, the model's pure functions
registered), :mod:`.trig` and :mod:`.evaluate` (the generated equations), :mod:`.penalties`
(the penalty laws of :mod:`biped_env.physics.penalties` on a whole state, and their
Jacobians), :mod:`.linalg`, :mod:`.advance` (the step), :mod:`.cache` (the on-disk cache).
The env step that :mod:`biped_env.envs.compiled` builds on top is cached the same way.

What differs is only how it is computed:

- the generated A(q), b(q, qd, M, F) and tip kinematics are inlined into one function per
  evaluation, so that the sines and cosines of the shared angles are computed once, and
  A and b take them from the five link angles' only (:mod:`biped_env.physics.compiled.trig`);
- qdd = A^-1 b by eliminating the constant x0, y0 rows first (A[0, 0] = A[1, 1] = total
  mass, A[0, 1] = 0) and an L D L^T (square-root-free Cholesky) factorization of the 5 x 5
  rest; the Rosenbrock matrix W, factored once per substep, by L D L^T without pivoting
  where no tip slides (W is then symmetric positive definite: 2 to 5 % faster under random
  actions) and by an LU factorization with partial pivoting where one does; ROS2's first
  stage uses A0 qdd = b directly instead of solving and multiplying back, and keeps its
  evaluation when a piece of a substep starts where the failed try did;
- the ground segment of a tip is searched from the previous one, by bisection only when it
  moved further than one segment;
- multiplies and adds are fused where the CPU has fused multiply-adds (numba's
  ``fastmath={"contract"}``, :data:`.jit.FASTMATH`): one rounding instead of two;
- everything runs in place on work arrays that the caller allocates once (:func:`make_work`;
  the env step allocates nothing, which also keeps the parallel batch free of contention on
  numba's allocator), passed as unmanaged views (no reference counting), and the stage
  functions are inlined into the step (numba ``inline="always"``): a call passing a dozen
  arrays cost as much as a Cholesky. The exception is a tip's contact law
  (:func:`biped_env.physics.penalties.contact_law`, scalars in and out), called where it is used: inlined at its call
  sites it made the first compile a third longer (23 s against 17 s here) for no
  measurable speed.

Stale caches: numba's on-disk cache checks only the file of the cached function, not those
of the functions it calls. The cached entry points are therefore built as closures over
:data:`SOURCE_HASH`, a hash of every source compiled into them (this module and every
``biped_env`` module it imports, directly or not: :func:`.cache.source_files`); numba keys a
closure's cache entry on its cell contents, so any edit to any of them compiles afresh.
Only the entry points are cached.
"""

from __future__ import annotations

from biped_env.physics.compiled.advance import sensors_alloc, step_alloc
from biped_env.physics.compiled.cache import cached, source_files, sources_hash
from biped_env.physics.compiled.jit import njit

#: The files compiled into the entry points, and their hash.
SOURCES = source_files(__name__)
SOURCE_HASH = sources_hash(SOURCES)


def _entry_points(key: str):
    """The cached entry points, closures over ``key`` (the sources' hash) so that numba's
    cache index, which hashes a closure's cell contents, changes with every source.

    Cached by :func:`biped_env.physics.compiled.cache.cached` rather than ``cache=True``: an
    unwritable cache folder falls back to a writable one and a damaged entry is rebuilt, so
    the cache never stops the package from working."""

    @cached(njit)
    def step(x, moments, p, cfg, ground):
        """Advance ``x`` (18,) in place by st with ``moments`` (4,) (N m) held; returns
        the numbers of substep solves and of rejected pieces."""
        _key = key  # noqa: F841  (ties the cache entry to the sources)
        return step_alloc(x, moments, p, cfg, ground)

    @cached(njit)
    def sensors(x, p, cfg, ground, out):
        """``out`` (6,) = [s_L, s_R, FLx, FLy, FRx, FRy] at ``x`` (18,)."""
        _key = key  # noqa: F841
        sensors_alloc(x, p, cfg, ground, out)

    return step, sensors


step, sensors = _entry_points(SOURCE_HASH)
