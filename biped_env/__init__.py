"""A Gymnasium environment of the planar five-link biped of Haavisto's simulation tool report.

``import biped_env`` registers ``biped_env/FiveLinkBiped-v0``.
"""

from gymnasium.envs.registration import register

from .params import make_params, BipedParams  # noqa: F401
from .simulator import Simulator, SimState  # noqa: F401

ENV_ID = "biped_env/FiveLinkBiped-v0"

register(
    id=ENV_ID,
    entry_point="biped_env.env:FiveLinkBipedEnv",
    max_episode_steps=1000,
)

__version__ = "0.1.0"
