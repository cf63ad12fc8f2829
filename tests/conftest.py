"""Shared fixtures: parameters and seeded states."""

import numpy as np
import pytest

from cubex_pin.params import CubeParams


@pytest.fixture(scope="session")
def params() -> CubeParams:
    return CubeParams()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
