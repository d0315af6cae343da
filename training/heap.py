"""The Python heap while a model learns: the objects made before learning starts (torch's
and numba's modules, the compiled kernels, the model and its envs, some 400,000 of them)
are set apart from the cyclic garbage collector (``gc.freeze``), so that its full
collections, which visit every tracked object, visit only what learning itself makes.

A rollout makes thousands of small containers per vector step (SB3's per-env infos, the
buffers' batches), so the collector runs its young generations often and a full collection
now and then. Measured on the shipped PPO set-up (64 updates, 12 s, ``model.learn`` timed
with ``gc.callbacks``, alternating processes on an idle 2-core host): one full collection
over the set-up's objects took 0.19 to 0.20 s, the collector 0.38 s in all without the
freeze and 0.16 to 0.18 s with it (no full collection over the set-up), 42.5k / 41.9k
against 44.1k / 43.5k env steps/s. Nothing learning makes is kept longer than without it:
the young generations and later full collections run as before.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def frozen_setup() -> Iterator[None]:
    """Collect the garbage there is, then freeze every object that survives for the body of
    the ``with``; unfreeze them after it, so that a process that trains again (a test, a
    sweep in one process) gets them back into collection. Where something else froze
    objects already (``gc.get_freeze_count() > 0``) or the collector is off, the heap is
    left as it is."""
    if gc.get_freeze_count() > 0 or not gc.isenabled():
        yield
        return
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
