"""``biped_env.grounds``: the public name of :mod:`biped_env.physics.grounds` (the same module object)."""

import sys

from biped_env.physics import grounds

sys.modules[__name__] = grounds
