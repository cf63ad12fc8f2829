"""Shared fixtures: parameters and seeded states; the hypothesis settings profiles."""

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from cubex_pin.linearize import discrete_model
from cubex_pin.mpc import build_problem, get_solver
from cubex_pin.params import CubeParams


# ------------------------------------------------ hypothesis profiles
#: Examples per strategy of the property tests (tests/test_properties.py): a few dozen in
#: the default suite ("cubex-default"), 2000 in their copies marked ``slow``
#: ("cubex-slow", run by ``pytest -m slow``).  CUBEX_HYPOTHESIS_PROFILE picks the profile
#: of the unmarked copies (e.g. ``cubex-slow`` for 2000 examples in the default run).  No
#: deadline: a CLI example builds a model.  Other test files keep their own settings.
_COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                      HealthCheck.data_too_large])
settings.register_profile("cubex-default", max_examples=25, **_COMMON)
settings.register_profile("cubex-slow", max_examples=2000, **_COMMON)
PROPERTY_PROFILE = os.environ.get("CUBEX_HYPOTHESIS_PROFILE", "cubex-default")


# ------------------------------------------------ external tools of the firmware tests
def require_tools(*finders) -> None:
    """Run each ``find_*`` (it raises with the install hint when its tool is missing).

    A missing tool skips the test on a developer's machine and FAILS it when the
    environment variable CI is set: a CI machine must run the firmware tests
    (``.ci/run`` installs the tools).
    """
    from cubex_pin.errors import CompilerNotFound, SolverNotFound

    for find in finders:
        try:
            find()
        except (SolverNotFound, CompilerNotFound) as exc:
            if os.environ.get("CI"):
                pytest.fail(f"CI must have the firmware tools: {exc}")
            pytest.skip(str(exc))


@pytest.fixture(scope="session")
def host_cc() -> str:
    """The host C compiler (skip, or fail under CI, without one)."""
    from cubex_pin.mpc.compiled import find_compiler

    require_tools(find_compiler)
    return find_compiler()


@pytest.fixture(scope="session")
def firmware_tools() -> None:
    """arm-none-eabi-gcc, qemu-system-arm and a host C compiler (skip, or fail under CI)."""
    from cubex_pin.embedded.qemu import find_qemu
    from cubex_pin.embedded.target import find_toolchain
    from cubex_pin.mpc.compiled import find_compiler

    require_tools(find_toolchain, find_qemu, find_compiler)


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


# ------------------------------------------------ the default report
@pytest.fixture(scope="session")
def default_verify(tmp_path_factory):
    """``cubex verify --out DIR`` with every default, in a fresh process as a user runs it,
    once per session: the golden comparison (tests/test_golden.py) and the report's schema
    checks (tests/test_cli_verify.py) read the same report instead of computing it twice.

    Returns (exit status, DIR, stderr).
    """
    out = tmp_path_factory.mktemp("verify-default") / "verify"
    done = subprocess.run([sys.executable, "-m", "cubex_pin", "verify", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    return done.returncode, out, done.stderr
