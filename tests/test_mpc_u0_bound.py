"""The certificate on |u0 - u0*| (U0Certificate) and the stop rule built on it, numpy and C."""

from __future__ import annotations

import numpy as np
import pytest

from cubex_pin.errors import CompilerNotFound, ProblemError
from cubex_pin.linearize import discrete_model, offset_state
from cubex_pin.mpc import FastDualGradient, build_problem, get_solver
from cubex_pin.mpc.compiled import CompiledDualGradient, find_compiler
from cubex_pin.mpc.solution import CONVERGED, MAX_ITER, U0Certificate
from cubex_pin.params import CubeParams

try:
    COMPILER = find_compiler()
except CompilerNotFound:
    COMPILER = None
needs_cc = pytest.mark.skipif(COMPILER is None, reason="no C compiler: no compiled kernel")

#: The reference (quadprog on the condensed QP, an exact active-set solve) is accurate to
#: ~1e-10 A (cubex compare's cross-check with Clarabel: 2.8e-10 A); a bound may fall
#: below the measured error by that much only.
REFERENCE_A = 1e-9


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("ckernel_u0")


def states(problem, rng, count: int, deg: float) -> list[np.ndarray]:
    """Random states within +-deg (angles) and +-0.1 deg/deg rad/s (rates)."""
    n = problem.nx // 2
    return [np.concatenate([np.radians(deg) * rng.uniform(-1, 1, n),
                            0.1 * deg * rng.uniform(-1, 1, n)]) for _ in range(count)]


def error(u0: np.ndarray, ref) -> float:
    return float(np.abs(u0 - ref.u0).max())


# ------------------------------------------------------------------ a true bound
@pytest.mark.parametrize("deg", [0.05, 1.0, 2.5], ids=["inactive", "active", "saturated"])
def test_bound_holds_for_any_dual(problem, reference, deg):
    # the certificate is valid for *every* multiplier y, not only near-optimal ones
    rng = np.random.default_rng(7)
    cert = U0Certificate(problem)
    solver = FastDualGradient(problem, "factored", tol=1e-12, max_iter=3000, warm_start="cold")
    for x0 in states(problem, rng, 4, deg):
        ref = reference.solve(x0)
        solver.reset()
        solver.solve(x0)
        y_star = np.linalg.solve(solver.Lc.T, solver.lam)  # y = P^T lam, P = Lc^-1
        for scale in (0.0, 1e-6, 1e-4, 1e-2, 1.0):
            y = y_star + scale * np.abs(y_star).max() * rng.standard_normal(problem.neq)
            w, bound = cert.certify(x0, y)
            assert np.all(np.abs(w[: problem.nu] - ref.u0) <= bound + REFERENCE_A)
            assert np.all(bound <= problem.ub[: problem.nu] - problem.lb[: problem.nu])


@pytest.mark.parametrize("max_iter", [1, 2, 5, 10, 20, 40])
def test_bound_holds_at_every_iterate_of_algorithm_1(problem, reference, max_iter):
    # early iterates (residual far above the tolerance) are certified correctly too
    solver = FastDualGradient(problem, "full", stop="u0", u0_tol=1e-12, tol=1e9,
                              max_iter=max_iter, warm_start="cold")
    for x0 in states(problem, np.random.default_rng(11), 3, 1.5):
        r = solver.solve(x0)
        assert np.isfinite(r.u0_bound)  # evaluated at the last iterate (tol 1e9)
        # (a saturated u0 can be certified exactly at the bound: then it may stop early)
        assert error(r.u0, reference.solve(x0)) <= r.u0_bound + REFERENCE_A


def test_bound_is_the_error_when_no_input_is_clipped(problem, reference):
    # no clipped input: the Newton correction of the inputs is exact, so the bound is the
    # error itself (to float64 round-off of the O(1e-5) corrections)
    solver = FastDualGradient(problem, "factored", stop="u0", u0_tol=1e-12, tol=1e9,
                              max_iter=1, warm_start="cold")
    for x0 in states(problem, np.random.default_rng(5), 3, 0.05):
        r = solver.solve(x0)
        assert np.all(np.abs(r.z[problem.u_indices]) < 4.0)  # really nothing clipped
        err = error(r.u0, reference.solve(x0))
        assert err > 1e-6  # a real error after one iteration, not round-off
        assert r.u0_bound == pytest.approx(err, rel=1e-4)


# ------------------------------------------------------------------ the stop rule
@pytest.mark.parametrize("variant", ["full", "factored"])
def test_u0_rule_meets_its_tolerance_on_the_closed_loop(problem, reference, variant):
    u0_tol = 2e-5
    solver = FastDualGradient(problem, variant, stop="u0", u0_tol=u0_tol)
    thesis = FastDualGradient(problem, variant)
    x = offset_state(problem.nx)
    extra = 0
    for _ in range(125):
        r, t = solver.solve(x), thesis.solve(x)
        ref = reference.solve(x)
        assert r.status == CONVERGED and r.residual <= 1e-5
        assert error(r.u0, ref) <= r.u0_bound + REFERENCE_A <= u0_tol + REFERENCE_A
        extra += r.iterations - t.iterations
        x = problem.A @ x + problem.B @ ref.u0
    assert extra >= 0  # the rule only adds iterations to the thesis' (same warm start path)


def test_u0_rule_reports_the_cap_when_it_cannot_certify(problem):
    solver = FastDualGradient(problem, "factored", stop="u0", u0_tol=1e-15, max_iter=30,
                              warm_start="cold")
    r = solver.solve(offset_state(problem.nx))
    assert r.status == MAX_ITER and not r.converged
    assert r.iterations == 30


def test_residual_rule_reports_no_bound(problem):
    r = FastDualGradient(problem, "factored").solve(offset_state(problem.nx))
    assert np.isnan(r.u0_bound)


def test_bad_options_and_problems(model, problem):
    with pytest.raises(ProblemError, match="stop = 'sometimes'"):
        FastDualGradient(problem, stop="sometimes")
    with pytest.raises(ProblemError, match="u0_tol = 0"):
        FastDualGradient(problem, stop="u0", u0_tol=0)
    bounded = build_problem(model, x_max=np.full(model.nx, 1.0))
    with pytest.raises(ProblemError, match="bounds on the inputs only"):
        FastDualGradient(bounded, stop="u0")
    FastDualGradient(bounded)  # the thesis' rule needs no certificate


# ------------------------------------------------------------------ float32 kernel
@needs_cc
@pytest.mark.parametrize("system", ["edge", "corner"])
def test_float_kernel_meets_u0_tolerance(system, cache_dir):
    # the float32 kernel with stop="u0": every solve converges at the thesis' residual
    # 1e-5 and its u0 is within u0_tol of the float64 reference; its certificate
    # carries a round-off allowance, so it is a bound on the float32 error too
    problem = build_problem(discrete_model(CubeParams(), system))
    reference = get_solver("reference", problem)
    u0_tol = 1e-4
    f = CompiledDualGradient(problem, dtype="float", stop="u0", u0_tol=u0_tol,
                             cache_dir=cache_dir)
    starts = [offset_state(problem.nx)] + states(problem, np.random.default_rng(2017), 3, 2.0)
    for x in starts:
        f.reset()
        for _ in range(40):
            ref = reference.solve(x)
            r = f.solve(x)
            assert r.converged and r.residual <= 1e-5
            assert error(r.u0, ref) <= r.u0_bound + REFERENCE_A
            assert r.u0_bound <= u0_tol
            x = problem.A @ x + problem.B @ ref.u0
