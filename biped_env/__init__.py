"""A Gymnasium environment of the planar five-link biped of Haavisto's simulation tool report.

``import biped_env`` registers ``biped_env/FiveLinkBiped-v0`` (single env and native vector
env). ``biped_env.simulate`` and ``biped_env.load`` are the report's simulation tool.
"""

from gymnasium.envs.registration import register

from biped_env.physics.params import BipedParams, make_params  # noqa: F401
from biped_env.physics.simulator import SimState, Simulator  # noqa: F401

ENV_ID = "biped_env/FiveLinkBiped-v0"

register(
    id=ENV_ID,
    entry_point="biped_env.envs.env:FiveLinkBipedEnv",
    vector_entry_point="biped_env.envs.vector:FiveLinkBipedVectorEnv",
    max_episode_steps=1000,
)

__version__ = "0.1.0"

_LAZY = {"simulate": "tool.rollout", "load": "tool.simdata", "SimulationData": "tool.simdata"}


def __getattr__(name):
    # The simulation tool is imported on first use, keeping ``import biped_env`` light.
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
