"""Shared fixtures: a synthetic 25-parameter model and smooth tracks scaled by its std."""

from __future__ import annotations

import numpy as np
import pytest

from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, TableSettings

N_PARAMS = 25


def model_std(n: int = N_PARAMS) -> np.ndarray:
    """Eigenvalue-like decay: the first parameter carries most of the variance."""
    return (3.0 * 0.85 ** np.arange(n)).astype(np.float64)


@pytest.fixture(scope="session")
def std() -> np.ndarray:
    return model_std()


@pytest.fixture(scope="session")
def table(std) -> CodecTable:
    return CodecTable.build("test-model-1", std, TableSettings(bitrate=1300.0, fps=25.0))


@pytest.fixture(scope="session")
def track(std) -> np.ndarray:
    return smooth_trajectory(std, 400, rho=0.9, order=2, seed=1)
