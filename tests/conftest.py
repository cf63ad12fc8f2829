"""Shared fixtures: parameters and seeded states."""

import numpy as np
import pytest

from cubex_pin.linearize import discrete_model
from cubex_pin.mpc import build_problem, get_solver
from cubex_pin.params import CubeParams


@pytest.fixture(scope="session")
def params() -> CubeParams:
    return CubeParams()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# ------------------------------------------------ MPC: one model per system
@pytest.fixture(scope="module", params=["edge", "corner"])
def model(request):
    """The discrete (ZOH, 16 ms) linear model with current inputs."""
    return discrete_model(CubeParams(), request.param)


@pytest.fixture(scope="module")
def problem(model):
    """The MPC QP (3.54) of ``model`` with the default weights."""
    return build_problem(model)


@pytest.fixture(scope="module")
def reference(problem):
    """The exact active-set solution (quadprog on the condensed QP)."""
    return get_solver("reference", problem)
