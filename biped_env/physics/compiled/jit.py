"""numba as the kernel uses it: :func:`njit` with numpy's error model, unmanaged array views
(:func:`unmanaged`), tuples of short rows, and the registration of the model's pure
functions (the ``JITABLE`` of :mod:`biped_env.physics.groundtable`,
:mod:`biped_env.physics.stepping` and :mod:`biped_env.physics.penalties`), which are written
once in the subset numba compiles and called as plain Python elsewhere."""

from __future__ import annotations

from numba import njit as _numba_njit
from numba import typeof
from numba.extending import intrinsic, register_jitable
from numba.np.arrayobj import make_array, populate_array

from biped_env.physics import groundtable, penalties, stepping


#: The one fast-math flag the kernel is compiled with: ``contract``, which lets LLVM fuse a
#: multiply and an add into one fused multiply-add (one rounding instead of two) where the
#: CPU has them. It made the vector env 17 % faster under random actions (N = 256, one
#: thread: 55.5k against 47.3k env steps/s, the same run); the results differ from the
#: unfused ones by rounding only, and a state still replays bit for bit on the same machine.
#: The other flags gained nothing more, and ``nnan`` / ``ninf`` would let LLVM drop the
#: checks that report a diverged step, so none of them is used.
FASTMATH = frozenset({"contract"})


def njit(*args, **kwargs):
    """numba.njit with numpy's error model (a zero pivot gives inf or NaN, and the env then
    reports a diverged step, instead of raising inside the kernel) and :data:`FASTMATH`."""
    kwargs.setdefault("error_model", "numpy")
    kwargs.setdefault("fastmath", set(FASTMATH))
    return _numba_njit(*args, **kwargs)


@intrinsic
def unmanaged(typingctx, arr):
    """A view of ``arr`` without a memory-info pointer: numba does not reference-count it.

    numba increments and decrements (atomically) the reference count of every array argument
    of every call it cannot prune; in the substep loop that cost as much as the physics. The
    caller must keep ``arr`` alive while the view is used (here: the kernel's arguments and
    work arrays, held by the calling frame)."""
    def codegen(context, builder, signature, args):
        src = make_array(signature.args[0])(context, builder, value=args[0])
        dst = make_array(signature.return_type)(context, builder)
        populate_array(dst, data=src.data, shape=src.shape, strides=src.strides,
                       itemsize=src.itemsize, meminfo=None)
        return dst._getvalue()
    return arr(arr), codegen



#: The modules whose ``JITABLE`` functions compiled code may call (their names).
REGISTERED: list[str] = []


def register(module) -> None:
    """Let compiled code call the plain functions of ``module.JITABLE``."""
    for fn in module.JITABLE:
        register_jitable(fn)
    REGISTERED.append(module.__name__)


for _module in (groundtable, stepping, penalties):
    register(_module)


def bound(dispatcher, *args):
    """The compiled function of ``dispatcher`` for the numba types of ``args``, compiled (or
    loaded from the cache) where needed: a call to it skips the dispatcher's resolution of
    the arguments' types (about 2 us for ten arrays, beside a kernel step of 10 us from the
    report's initial state).

    It must be called with arguments of exactly those types only (for arrays: dtype,
    dimensions, C layout), which it does not check; the caller owns that guarantee (the
    single env passes its own work arrays and a C-contiguous float64 action)."""
    sig = tuple(typeof(a) for a in args)
    dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point


@njit
def as_tuple7(v):
    return (v[0], v[1], v[2], v[3], v[4], v[5], v[6])


@njit
def as_tuple10(v):
    return (v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9])



@njit
def row_tuple7(V, r):
    return (V[r, 0], V[r, 1], V[r, 2], V[r, 3], V[r, 4], V[r, 5], V[r, 6])

