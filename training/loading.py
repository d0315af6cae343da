"""A trained model back as a policy of the env, for the evaluation tools."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from biped_env.tool.policies import SB3Policy, load_sb3, run_config_path

#: A trained model as a policy of the env (the one SB3 policy of every tool).
LearnedPolicy = SB3Policy


def load_policy(path: str | os.PathLike, device: str = "cpu") -> Any:
    """Load a model saved by :func:`train` (a ``.zip``) with its run's config and
    VecNormalize statistics (in a checkpoint folder, the run folder above):
    :func:`biped_env.tool.policies.load_sb3`, for a model that belongs to a run. A
    residual run gives a :class:`biped_env.tool.policies.ResidualPolicy` with PD under it.
    Only load files you trust: SB3 zips and the statistics are pickles."""
    model_path = Path(path)
    if model_path.is_file() and run_config_path(model_path) is None:
        raise ValueError(f"no config.yaml beside {str(model_path)!r}: it says the algorithm and observation")
    return load_sb3(model_path, device=device)
