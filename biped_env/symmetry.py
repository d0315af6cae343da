"""``biped_env.symmetry``: the public name of :mod:`biped_env.envs.symmetry` (the same module object)."""

import sys

from biped_env.envs import symmetry

sys.modules[__name__] = symmetry
