"""``biped_env.dynamics``: the public name of :mod:`biped_env.physics.dynamics` (the same module object)."""

import sys

from biped_env.physics import dynamics

sys.modules[__name__] = dynamics
