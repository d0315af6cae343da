"""The biped's left-right symmetry: its two legs are alike and move in one plane, so swapping
them maps every motion of the model onto another motion of the model.

Swapping the legs exchanges ``betaL <-> betaR`` and ``gammaL <-> gammaR`` (and their speeds),
the touch sensors ``s_L <-> s_R``, the two halves of the contact memory ``gcstate`` and the
moments ``ML1 <-> MR1``, ``ML2 <-> MR2``; ``x0``, ``y0`` and ``alpha`` (the torso) stay. No
sign changes: both legs' angles are measured the same way. A state and its mirror, driven by
mirrored moments, stay mirrors of each other (``tests/envs/test_symmetry.py`` checks this on both
backends and in the vector env).

Every function takes one vector or a batch (the last axis the vector's), returns a new array,
and is its own inverse. The index maps are plain tuples so that other code (a mirror loss,
data augmentation) can gather with them.
"""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np

from biped_env.physics.coordinates import COORDINATES

#: q (7,) = [x0, y0, alpha, betaL, betaR, gammaL, gammaR]: the mirror's q[i] is q[COORDINATE_MIRROR[i]].
COORDINATE_MIRROR = (0, 1, 2, 4, 3, 6, 5)
#: moments (4,) = [ML1, MR1, ML2, MR2] (hips, then knees).
MOMENT_MIRROR = (1, 0, 3, 2)
#: gcstate (4,) = [x0'L, slidingL, x0'R, slidingR].
GCSTATE_MIRROR = (2, 3, 0, 1)

assert tuple(COORDINATES[i] for i in COORDINATE_MIRROR) == (
    "x0", "y0", "alpha", "betaR", "betaL", "gammaR", "gammaL")


def observation_mirror(obs_size: int) -> tuple[int, ...]:
    """The index map of an observation of ``obs_size`` values: 16, [q, qd, s_L, s_R], or 15,
    the same without x0 (``exclude_current_positions_from_observation``)."""
    if obs_size == 16:
        q = COORDINATE_MIRROR
    elif obs_size == 15:
        q = tuple(i - 1 for i in COORDINATE_MIRROR[1:])
    else:
        raise ValueError(f"an observation has 16 values (or 15 without x0), got {obs_size}")
    n = len(q)
    return q + tuple(n + i for i in COORDINATE_MIRROR) + (n + 8, n + 7)


def _gather(x: Any, index: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim == 0 or a.shape[-1] != len(index):
        raise ValueError(f"{what} must have {len(index)} values on its last axis, got shape {a.shape}")
    return a[..., list(index)]


def mirror_observation(obs: Any) -> np.ndarray:
    """The observation (16 or 15 values, or a batch of them) of the mirrored state."""
    a = np.asarray(obs)
    if a.ndim == 0:
        raise ValueError("an observation must be an array of 16 (or 15) values, got a scalar")
    return _gather(a, observation_mirror(a.shape[-1]), "an observation")


def mirror_action(action: Any) -> np.ndarray:
    """The action (4 values [ML1, MR1, ML2, MR2], normalized or in N m; or a batch) with the
    legs swapped."""
    return _gather(action, MOMENT_MIRROR, "an action")


def mirror_coordinates(q: Any) -> np.ndarray:
    """Coordinates (or speeds) q (7,) or a batch, with the legs swapped."""
    return _gather(q, COORDINATE_MIRROR, "coordinates")


def mirror_gcstate(gcstate: Any) -> np.ndarray:
    """The contact memory (4,) or a batch, with the legs swapped."""
    return _gather(gcstate, GCSTATE_MIRROR, "gcstate")


def mirror_state(state: Any) -> Any:
    """The mirrored state, of the form given: a dict(coordinates, speeds, gcstate[, t]) as
    ``env.get_state()`` returns (a new dict; ``t`` kept), a
    :class:`biped_env.physics.simulator.SimState`, or the kernel's flat state (18,) = [q, qd, gcstate]
    (or a batch of them)."""
    from biped_env.physics.simulator import SimState

    if isinstance(state, SimState):
        return SimState(mirror_coordinates(state.coordinates), mirror_coordinates(state.speeds),
                        mirror_gcstate(state.gcstate), state.t)
    if isinstance(state, Mapping):
        missing = {"coordinates", "speeds", "gcstate"} - set(state)
        if missing:
            raise ValueError(f"state is missing field(s) {sorted(missing)}")
        out = dict(state)
        out["coordinates"] = mirror_coordinates(state["coordinates"])
        out["speeds"] = mirror_coordinates(state["speeds"])
        out["gcstate"] = mirror_gcstate(state["gcstate"])
        return out
    x = np.asarray(state)
    if x.ndim == 0 or x.shape[-1] != 18:
        raise ValueError(f"a flat state must have 18 values [q, qd, gcstate] on its last axis, "
                         f"got shape {x.shape}")
    index = COORDINATE_MIRROR + tuple(7 + i for i in COORDINATE_MIRROR) + tuple(
        14 + i for i in GCSTATE_MIRROR)
    return x[..., list(index)]
