"""Shared set-ups of the training tests."""

from __future__ import annotations

import pytest

#: A PPO config small enough to learn for a few steps in a test (over the shipped ppo.yaml).
TINY_PPO = ["vec_env=native", "n_envs=2", "hyperparams.n_steps=64", "hyperparams.batch_size=32",
            "hyperparams.n_epochs=1", "policy_kwargs.net_arch=[8]"]


@pytest.fixture
def saved_tiny_ppo(tmp_path):
    """A tiny PPO model (seed 0) after 128 steps, saved as ``tmp_path/a.zip`` with its
    VecNormalize statistics beside it (``a_vecnormalize.pkl``): ``(model, its venv, the
    config overrides that built it)``; the venv is closed afterwards."""
    from training import bench as B

    model, venv, _ = B.build("ppo", TINY_PPO, seed=0)
    model.learn(total_timesteps=128, progress_bar=False)
    model.save(tmp_path / "a.zip")
    venv.save(str(tmp_path / "a_vecnormalize.pkl"))
    yield model, venv, list(TINY_PPO)
    venv.close()


@pytest.fixture
def tiny_ppo_sets():
    """:data:`TINY_PPO` as a mapping of dotted key to value (a plan's ``set``)."""
    import yaml
    return {k: yaml.safe_load(v) for k, v in (a.split("=", 1) for a in TINY_PPO)}
