"""Shared helpers of the tests: random robots and states, seeded.

The tree mirrors the packages: tests/physics (and physics/compiled), tests/envs, tests/tool,
tests/util, tests/baselines, tests/training; the tests at this level cross the layers (fuzzing,
bad inputs everywhere)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# the transcription of the report's Appendix A (tests/physics/appendix_a.py) is imported by name
sys.path.insert(0, str(Path(__file__).parent / "physics"))


def random_robot(rng: np.random.Generator) -> dict:
    """A robot dict with random lengths (m), centre-of-mass distances in (0, l] and masses (kg)."""
    l = rng.uniform(0.2, 1.5, 3)
    r = l * rng.uniform(0.05, 1.0, 3)
    m = rng.uniform(0.2, 10.0, 3)
    return {"l": l, "r": r, "m": m}


def random_q(rng: np.random.Generator) -> np.ndarray:
    """Coordinates [x0, y0, alpha, betaL, betaR, gammaL, gammaR] anywhere (m, rad)."""
    return np.concatenate([rng.uniform(-2.0, 2.0, 2), rng.uniform(-np.pi, np.pi, 5)])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)
