"""Reference QP solvers and the solver registry.

Every solver, the thesis' fast method included, is built once for an
:class:`~cubex_pin.mpc.problem.MPCProblem` and then called once per control
step with the measured state::

    solver = get_solver("osqp-warm", problem)        # build (setup, factorize)
    result = solver.solve(x0)                        # -> SolveResult
    solver.reset()                                   # forget warm starts

and judged by the same :func:`~cubex_pin.mpc.problem.score`.

Names
-----
``dual-gradient``            Algorithm 1, full P = Lc^-1, L = 1 (numpy)
``dual-gradient-factored``   the same through banded solves with Lc (numpy)
``dual-gradient-c``          the factored form compiled from generated C
``dual-gradient-banded-M``   m-banded P-hat (3.60) with the exact L; ``...-M:L``
                             to give L (e.g. the thesis' ``dual-gradient-banded-0:3.5``)
``osqp-warm``                persistent OSQP workspace, only l/u updated, warm start
``proxqp-warm``              persistent ProxQP (sparse) workspace, only b updated,
                             warm start from the previous result
``daqp-condensed``           DAQP on the condensed QP over the inputs
``quadprog-condensed``       quadprog on the condensed QP
``qpsolvers-BACKEND``        ``qpsolvers.solve_qp`` for every installed backend
                             (sparse matrices for the sparse backends), cold
``reference``                high-accuracy solution: quadprog's exact dual
                             active-set method on the condensed QP

Tolerances (chosen so that every solver is at least as accurate as the fast
method, which stops at ||D z - d||_inf <= 1e-5, the thesis' value):
OSQP eps_abs = eps_rel = 1e-6; ProxQP eps_abs = 1e-6 (eps_rel = 0); SCS
eps_abs = eps_rel = 1e-6; Clarabel, DAQP, quadprog their defaults (interior
point to 1e-8, active-set methods exact to round-off).  Pass options to
:func:`get_solver` to change them.
"""

from __future__ import annotations

import importlib
import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

from ..errors import CompilerNotFound, ProblemError, SolverNotFound
from .dual_gradient import FastDualGradient
from .problem import CONVERGED, FAILED, CondensedQP, MPCProblem, SolveResult, condense

#: pip package that provides a qpsolvers backend (default: the backend's name).
PIP_PACKAGES = {"proxqp": "proxsuite", "gurobi": "gurobipy", "highs": "highspy",
                "hpipm": "hpipm_python", "qpswift": "qpSWIFT", "pyqpmad": "pyqpmad",
                "qpoases": "qpoases", "kvxopt": "kvxopt"}
#: Default settings per qpsolvers backend (see the module docstring).
QPSOLVERS_DEFAULTS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6},
    "proxqp": {"eps_abs": 1e-6, "eps_rel": 0.0},
    "scs": {"eps_abs": 1e-6, "eps_rel": 1e-6},
}
#: Bandwidths listed by :func:`available_solvers` (any integer m >= 0 works).
DEFAULT_BANDS = (0, 1, 5, 10, 30)
_BANDED = re.compile(r"^dual-gradient-banded-(\d+)(?::([0-9.eE+-]+))?$")


@runtime_checkable
class QPSolver(Protocol):
    """What every registered solver offers."""

    name: str
    problem: MPCProblem

    def solve(self, x0: np.ndarray) -> SolveResult:
        """Solve (3.54) for the state x0 (warm-started where the solver can)."""

    def reset(self) -> None:
        """Forget warm starts."""

    def info(self) -> dict[str, Any]:
        """JSON-friendly settings."""


def _require(module: str, pip: str, solver: str):
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise SolverNotFound(f"solver {solver!r} needs the Python package {module!r}: "
                             f"pip install {pip}") from exc


def _timed_result(name: str, z: np.ndarray, nu: int, iterations: int, ok: bool,
                  detail: str, elapsed: float, residual: float = float("nan")) -> SolveResult:
    z = np.asarray(z, dtype=float)
    return SolveResult(z=z, u0=z[:nu].copy(), iterations=int(iterations),
                       status=CONVERGED if ok else FAILED, residual=residual,
                       solve_time_s=elapsed, solver=name, detail=str(detail))


# ------------------------------------------------------------------ fast method
class _DualGradientAdapter:
    """Registry wrapper of the numpy or C fast method (adds ``info``)."""

    def __init__(self, name: str, impl) -> None:
        self.name = name
        self.impl = impl
        self.problem = impl.problem

    def solve(self, x0: np.ndarray) -> SolveResult:
        result = self.impl.solve(x0)
        result.solver = self.name
        return result

    def reset(self) -> None:
        self.impl.reset()

    def info(self) -> dict[str, Any]:
        ref = getattr(self.impl, "reference", self.impl)
        out = {"solver": self.name, "variant": ref.variant, "m": ref.m, "L": ref.L,
               "tol": ref.tol, "max_iter": ref.max_iter, "warm_start": ref.warm_start}
        if hasattr(self.impl, "dtype"):
            out["dtype"] = self.impl.dtype
        return out


def _dual_gradient(variant: str, name: str) -> Callable[..., QPSolver]:
    def factory(problem: MPCProblem, **options) -> QPSolver:
        return _DualGradientAdapter(name, FastDualGradient(problem, variant, **options))
    return factory


def _dual_gradient_c(problem: MPCProblem, **options) -> QPSolver:
    _require("cffi", "cffi", "dual-gradient-c")
    from .ckernel import CompiledDualGradient  # lazy: needs cffi and a compiler

    options.setdefault("variant", "factored")
    return _DualGradientAdapter("dual-gradient-c", CompiledDualGradient(problem, **options))


# ------------------------------------------------------------------ OSQP
class OSQPWarm:
    """OSQP with one persistent workspace; per step only l, u change.

    The equality rows D z = d(x0) enter as l = u = d, the box as identity rows.
    OSQP keeps its last primal/dual iterate (``warm_starting=True``).
    Defaults eps_abs = eps_rel = 1e-6, polishing off (OSQP's default), and
    max_iter = 20000 instead of OSQP's 4000: a cold first solve with active state
    bounds needs ~4700 iterations here, and a user picking the strongest OSQP
    setup would not stop it early.
    """

    name = "osqp-warm"

    def __init__(self, problem: MPCProblem, **settings) -> None:
        osqp = _require("osqp", "osqp", self.name)
        self.problem = problem
        # OSQP >= 1.0 renamed warm_start -> warm_starting and wants raise_error
        modern = int(str(getattr(osqp, "__version__", "1")).split(".")[0]) >= 1
        warm_key = "warm_starting" if modern else "warm_start"
        self.settings = {"eps_abs": 1e-6, "eps_rel": 1e-6, warm_key: True,
                         "max_iter": 20000, "verbose": False, **settings}
        self._solve_kwargs = {"raise_error": False} if modern else {}
        self._P = sp.triu(sp.csc_matrix(problem.H), format="csc")
        self._A = sp.vstack([problem.D_sparse, sp.eye(problem.nz)], format="csc")
        self._l = np.concatenate([np.zeros(problem.neq), problem.lb])
        self._u = np.concatenate([np.zeros(problem.neq), problem.ub])
        self._osqp = osqp
        self._setup()

    def _setup(self) -> None:
        self._solver = self._osqp.OSQP()
        self._solver.setup(self._P, self.problem.h, self._A, self._l, self._u, **self.settings)

    def solve(self, x0: np.ndarray) -> SolveResult:
        x0 = self.problem.check_state(x0)
        start = time.perf_counter()
        d = self.problem.E @ x0
        self._l[: self.problem.neq] = d
        self._u[: self.problem.neq] = d
        self._solver.update(l=self._l, u=self._u)
        res = self._solver.solve(**self._solve_kwargs)
        elapsed = time.perf_counter() - start
        status = str(res.info.status)
        ok = status.lower() == "solved"
        z = res.x if res.x is not None else np.full(self.problem.nz, np.nan)
        prim = getattr(res.info, "prim_res", getattr(res.info, "pri_res", float("nan")))
        return _timed_result(self.name, z, self.problem.nu, res.info.iter, ok, status,
                             elapsed, float(prim))

    def reset(self) -> None:
        self._setup()

    def info(self) -> dict[str, Any]:
        return {"solver": self.name, **{k: v for k, v in self.settings.items()}}


# ------------------------------------------------------------------ ProxQP
class ProxQPWarm:
    """ProxQP with a persistent workspace; per step only b = d(x0) changes.

    Parameters
    ----------
    backend : {"sparse", "dense"}
        proxsuite's sparse backend (default: faster here, ~200 us against ~300 us
        for the corner problem) or the dense one with native box constraints.
    eps_abs, eps_rel : float
        1e-6 and 0 by default.

    Warm start: ``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT``.
    """

    name = "proxqp-warm"

    def __init__(self, problem: MPCProblem, backend: str = "sparse", eps_abs: float = 1e-6,
                 eps_rel: float = 0.0, max_iter: int | None = None) -> None:
        self._px = _require("proxsuite", "proxsuite", self.name)
        if backend not in ("sparse", "dense"):
            raise ProblemError(f"backend = {backend!r}: expected 'sparse' or 'dense'")
        self.problem = problem
        self.backend = backend
        self.eps_abs, self.eps_rel, self.max_iter = eps_abs, eps_rel, max_iter
        self._setup()

    def _setup(self) -> None:
        p, proxqp = self.problem, self._px.proxqp
        d0 = np.zeros(p.neq)
        if self.backend == "dense":
            qp = proxqp.dense.QP(p.nz, p.neq, 0, True)
        else:
            qp = proxqp.sparse.QP(p.nz, p.neq, p.nz)
        qp.settings.eps_abs = self.eps_abs
        qp.settings.eps_rel = self.eps_rel
        qp.settings.verbose = False
        if self.max_iter is not None:
            qp.settings.max_iter = int(self.max_iter)
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        if self.backend == "dense":
            qp.init(p.H, p.h, p.D, d0, None, None, None, p.lb, p.ub)
        else:
            qp.init(sp.csc_matrix(p.H), p.h, p.D_sparse.tocsc(), d0,
                    sp.eye(p.nz, format="csc"), p.lb, p.ub)
        self._qp = qp

    def solve(self, x0: np.ndarray) -> SolveResult:
        x0 = self.problem.check_state(x0)
        start = time.perf_counter()
        self._qp.update(b=self.problem.E @ x0)
        self._qp.solve()
        elapsed = time.perf_counter() - start
        info = self._qp.results.info
        ok = info.status == self._px.proxqp.PROXQP_SOLVED
        return _timed_result(self.name, self._qp.results.x.copy(), self.problem.nu, info.iter,
                             ok, str(info.status), elapsed, float(info.pri_res))

    def reset(self) -> None:
        self._setup()

    def info(self) -> dict[str, Any]:
        return {"solver": self.name, "backend": self.backend, "eps_abs": self.eps_abs,
                "eps_rel": self.eps_rel}


# ------------------------------------------------------------------ condensed
class _CondensedSolver:
    """Shared part of the dense active-set solvers on the condensed QP."""

    name = "condensed"

    def __init__(self, problem: MPCProblem, condensed: CondensedQP | None = None) -> None:
        self.problem = problem
        self.condensed = condense(problem) if condensed is None else condensed

    def reset(self) -> None:
        pass  # cold: nothing persists

    def info(self) -> dict[str, Any]:
        return {"solver": self.name, "n": self.condensed.n,
                "n_state_rows": int(self.condensed.G.shape[0])}

    def _result(self, U, x0, iterations, ok, detail, elapsed) -> SolveResult:
        U = np.asarray(U, dtype=float)
        z = self.condensed.z_from_u(U, x0)  # after the clock: only u0 is needed online
        return _timed_result(self.name, z, self.problem.nu, iterations, ok, detail, elapsed)


class DAQPCondensed(_CondensedSolver):
    """DAQP (dual active set) on the condensed QP, called as ``daqp.solve`` each step.

    The input bounds are DAQP's simple bounds; finite state bounds are rows of
    G.  DAQP's default tolerances (active set: exact up to round-off).
    """

    name = "daqp-condensed"

    def __init__(self, problem: MPCProblem, condensed: CondensedQP | None = None,
                 **settings) -> None:
        self._daqp = _require("daqp", "daqp", self.name)
        super().__init__(problem, condensed)
        c = self.condensed
        self.settings = settings
        self._H = np.ascontiguousarray(c.Hc)
        self._A = np.ascontiguousarray(c.G) if c.G.shape[0] else np.zeros((0, c.n))
        self._sense = np.zeros(c.n + c.G.shape[0], dtype=np.int32)

    def solve(self, x0: np.ndarray) -> SolveResult:
        x0 = self.problem.check_state(x0)
        c = self.condensed
        start = time.perf_counter()
        f = c.linear_term(x0)
        g_lo, g_hi = c.inequality_bounds(x0)
        upper = np.concatenate([c.ub_u, g_hi])
        lower = np.concatenate([c.lb_u, g_lo])
        U, _, flag, info = self._daqp.solve(self._H, f, self._A, upper, lower, self._sense,
                                            **self.settings)
        elapsed = time.perf_counter() - start
        return self._result(U, x0, info.get("iterations", -1), flag == 1, f"exitflag {flag}",
                            elapsed)


class QuadprogCondensed(_CondensedSolver):
    """quadprog (Goldfarb-Idnani dual active set) on the condensed QP.

    Constraints as C^T U >= b: U >= lb, -U >= -ub and the finite state rows.
    """

    name = "quadprog-condensed"

    def __init__(self, problem: MPCProblem, condensed: CondensedQP | None = None) -> None:
        self._quadprog = _require("quadprog", "quadprog", self.name)
        super().__init__(problem, condensed)
        c = self.condensed
        lo_u, hi_u = np.isfinite(c.lb_u), np.isfinite(c.ub_u)
        lo_g, hi_g = np.isfinite(c.g_lb), np.isfinite(c.g_ub)
        eye = np.eye(c.n)
        self._masks = (lo_u, hi_u, lo_g, hi_g)
        self._C = np.ascontiguousarray(np.vstack([eye[lo_u], -eye[hi_u],
                                                  c.G[lo_g], -c.G[hi_g]]).T)

    def solve(self, x0: np.ndarray) -> SolveResult:
        x0 = self.problem.check_state(x0)
        c = self.condensed
        lo_u, hi_u, lo_g, hi_g = self._masks
        start = time.perf_counter()
        f = c.linear_term(x0)
        g_lo, g_hi = c.inequality_bounds(x0)
        b = np.concatenate([c.lb_u[lo_u], -c.ub_u[hi_u], g_lo[lo_g], -g_hi[hi_g]])
        try:
            out = self._quadprog.solve_qp(c.Hc, -f, self._C, b)
        except ValueError as exc:  # quadprog reports infeasibility as ValueError
            elapsed = time.perf_counter() - start
            return _timed_result(self.name, np.full(self.problem.nz, np.nan), self.problem.nu,
                                 -1, False, str(exc), elapsed)
        elapsed = time.perf_counter() - start
        return self._result(out[0], x0, int(out[3][0]), True, "optimal", elapsed)


class ReferenceSolver(QuadprogCondensed):
    """High-accuracy reference: quadprog's exact active-set solution of the condensed QP.

    The dual active-set method terminates at the exact optimum (round-off
    aside, ~1e-12 in u here); the states follow from the dynamics, so
    ||D z - d||_inf is at round-off.  Accepts any convex H (also an LQR
    terminal cost).
    """

    name = "reference"


# ------------------------------------------------------------------ qpsolvers
def _qpsolvers_iterations(backend: str, extras: dict) -> int:
    info = extras.get("info")
    if info is not None and hasattr(info, "iter"):
        return int(info.iter)
    for key in ("iter", "iterations"):
        if key in extras:
            value = extras[key]
            return int(value[0] if np.ndim(value) else value)
    return -1


class QpsolversSolver:
    """``qpsolvers.solve_problem`` with one backend, as most users call it (cold).

    Sparse (CSC) matrices for the backends in ``qpsolvers.sparse_solvers``, dense
    otherwise; equality D z = d and box lb <= z <= ub of (3.54).
    """

    def __init__(self, problem: MPCProblem, backend: str, **settings) -> None:
        self._qps = _require("qpsolvers", "qpsolvers", f"qpsolvers-{backend}")
        if backend not in self._qps.available_solvers:
            pip = PIP_PACKAGES.get(backend, backend)
            raise SolverNotFound(f"qpsolvers backend {backend!r} is not installed: "
                                 f"pip install {pip}  (installed: "
                                 f"{', '.join(self._qps.available_solvers)})")
        self.name = f"qpsolvers-{backend}"
        self.problem = problem
        self.backend = backend
        self.sparse = backend in self._qps.sparse_solvers
        self.settings = {**QPSOLVERS_DEFAULTS.get(backend, {}), **settings}
        if self.sparse:
            self._P = sp.csc_matrix(problem.H)
            self._A = problem.D_sparse.tocsc()
        else:
            self._P, self._A = problem.H, problem.D
        self._lb = np.where(np.isfinite(problem.lb), problem.lb, -np.inf)
        self._ub = np.where(np.isfinite(problem.ub), problem.ub, np.inf)

    def solve(self, x0: np.ndarray) -> SolveResult:
        x0 = self.problem.check_state(x0)
        start = time.perf_counter()
        qp = self._qps.Problem(self._P, self.problem.h, A=self._A, b=self.problem.E @ x0,
                               lb=self._lb, ub=self._ub)
        sol = self._qps.solve_problem(qp, solver=self.backend, **self.settings)
        elapsed = time.perf_counter() - start
        ok = bool(sol.found) and sol.x is not None
        z = sol.x if sol.x is not None else np.full(self.problem.nz, np.nan)
        return _timed_result(self.name, z, self.problem.nu,
                             _qpsolvers_iterations(self.backend, sol.extras or {}), ok,
                             "found" if ok else "not found", elapsed)

    def reset(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {"solver": self.name, "sparse": self.sparse, **self.settings}


# ------------------------------------------------------------------ registry
@dataclass(frozen=True)
class SolverSpec:
    """A registry entry.

    Attributes
    ----------
    name : str
    factory : callable
        ``factory(problem, **options) -> QPSolver``.
    module : str or None
        Python module it needs (checked by :func:`available_solvers`).
    description : str
    """

    name: str
    factory: Callable[..., QPSolver]
    module: str | None
    description: str


_REGISTRY: dict[str, SolverSpec] = {}


def register_solver(name: str, factory: Callable[..., QPSolver], module: str | None = None,
                    description: str = "") -> None:
    """Add (or replace) a named solver."""
    _REGISTRY[name] = SolverSpec(name, factory, module, description)


register_solver("dual-gradient", _dual_gradient("full", "dual-gradient"), None,
                "Algorithm 1, full preconditioner P = Lc^-1, L = 1 (numpy)")
register_solver("dual-gradient-factored",
                _dual_gradient("factored", "dual-gradient-factored"), None,
                "Algorithm 1, P applied by banded solves with Lc (numpy)")
register_solver("dual-gradient-c", _dual_gradient_c, "cffi",
                "Algorithm 1, factored, generated C99 compiled at run time")
register_solver("osqp-warm", OSQPWarm, "osqp", "OSQP, persistent warm-started workspace")
register_solver("proxqp-warm", ProxQPWarm, "proxsuite",
                "ProxQP (sparse), persistent warm-started workspace")
register_solver("daqp-condensed", DAQPCondensed, "daqp", "DAQP on the condensed QP")
register_solver("quadprog-condensed", QuadprogCondensed, "quadprog",
                "quadprog on the condensed QP")
register_solver("reference", ReferenceSolver, "quadprog",
                "exact active-set solution of the condensed QP (for scoring)")


def _module_available(module: str | None) -> bool:
    if module is None:
        return True
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def _compiler_available() -> bool:
    from .ckernel import find_compiler

    try:
        find_compiler()
    except CompilerNotFound:
        return False
    return True


def _qpsolvers_backends() -> list[str]:
    try:
        import qpsolvers
    except ImportError:
        return []
    return list(qpsolvers.available_solvers)


def available_solvers(bands: tuple[int, ...] = DEFAULT_BANDS) -> list[str]:
    """Names :func:`get_solver` can build here.

    Parameters
    ----------
    bands : tuple of int
        Bandwidths listed as ``dual-gradient-banded-<m>`` (any m >= 0 is
        accepted by :func:`get_solver`, with an optional ``:<L>`` suffix).

    Returns
    -------
    list of str
        Registered solvers whose packages import (``dual-gradient-c`` only if a
        C compiler is found), the banded variants, and ``qpsolvers-<backend>``
        for each installed qpsolvers backend.
    """
    names = []
    for spec in _REGISTRY.values():
        if not _module_available(spec.module):
            continue
        if spec.name == "dual-gradient-c" and not _compiler_available():
            continue
        names.append(spec.name)
    names += [f"dual-gradient-banded-{m}" for m in bands]
    names += [f"qpsolvers-{b}" for b in _qpsolvers_backends()]
    return names


def describe_solver(name: str) -> str:
    """One-line description of a solver name."""
    if name in _REGISTRY:
        return _REGISTRY[name].description
    if _BANDED.match(name):
        return "Algorithm 1, m-banded preconditioner (3.60), exact or given L"
    if name.startswith("qpsolvers-"):
        return f"qpsolvers.solve_qp with backend {name[len('qpsolvers-'):]!r} (cold)"
    raise SolverNotFound(f"unknown solver {name!r}")


def get_solver(name: str, problem: MPCProblem, **options) -> QPSolver:
    """Build the named solver for a problem.

    Parameters
    ----------
    name : str
        A name from :func:`available_solvers` (module docstring for the list).
    problem : MPCProblem
    **options
        Passed to the solver's constructor: e.g. ``tol``, ``max_iter``,
        ``warm_start``, ``L`` for the fast method; ``dtype`` for
        ``dual-gradient-c``; solver settings (``eps_abs``, ...) for the others.

    Raises
    ------
    SolverNotFound
        For an unknown name or a missing package (the message says which
        ``pip install`` fixes it).
    CompilerNotFound
        For ``dual-gradient-c`` without a C compiler.
    ProblemError
        If the solver cannot handle the problem (e.g. a non-diagonal H for
        the fast method).
    """
    if name in _REGISTRY:
        return _REGISTRY[name].factory(problem, **options)
    match = _BANDED.match(name)
    if match:
        m = int(match.group(1))
        if match.group(2) is not None:
            if "L" in options:
                raise ProblemError(f"{name!r} gives L and options give L = {options['L']}")
            options["L"] = float(match.group(2))
        return _DualGradientAdapter(name.split(":")[0] if match.group(2) is None else name,
                                    FastDualGradient(problem, "banded", m=m, **options))
    if name.startswith("qpsolvers-"):
        return QpsolversSolver(problem, name[len("qpsolvers-"):], **options)
    raise SolverNotFound(f"unknown solver {name!r}: expected one of "
                         f"{', '.join(available_solvers())} (any dual-gradient-banded-<m>)")


__all__ = ["QPSolver", "SolverSpec", "OSQPWarm", "ProxQPWarm", "DAQPCondensed",
           "QuadprogCondensed", "ReferenceSolver", "QpsolversSolver", "register_solver",
           "available_solvers", "describe_solver", "get_solver"]
