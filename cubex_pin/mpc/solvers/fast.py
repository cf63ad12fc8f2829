"""The thesis' fast method (Algorithm 1) in the registry: numpy (full, factored, banded) and C."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..dual_gradient import FastDualGradient
from ...errors import ProblemError
from ..problem import MPCProblem
from ..solution import SolveResult
from .base import QPSolver, require


class DualGradientAdapter:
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
               "tol": ref.tol, "max_iter": ref.max_iter, "warm_start": ref.warm_start,
               "stop": ref.stop}
        if ref.stop == "u0":
            out["u0_tol_A"] = ref.u0_tol
        if hasattr(self.impl, "dtype"):
            out["dtype"] = self.impl.dtype
        return out


def dual_gradient(variant: str, name: str) -> Callable[..., QPSolver]:
    def factory(problem: MPCProblem, **options) -> QPSolver:
        return DualGradientAdapter(name, FastDualGradient(problem, variant, **options))
    return factory


def dual_gradient_c(problem: MPCProblem, **options) -> QPSolver:
    require("cffi", "cffi", "dual-gradient-c")
    from ..compiled import CompiledDualGradient  # lazy: needs cffi and a compiler

    options.setdefault("variant", "factored")
    return DualGradientAdapter("dual-gradient-c", CompiledDualGradient(problem, **options))




def banded(name: str, problem: MPCProblem, m: int, L_in_name: float | None,
           **options) -> QPSolver:
    """``dual-gradient-banded-<m>[:<L>]``: the m-banded preconditioner (3.60)."""
    if L_in_name is not None:
        if "L" in options:
            raise ProblemError(f"{name!r} gives L and options give L = {options['L']}")
        options["L"] = L_in_name
    return DualGradientAdapter(name, FastDualGradient(problem, "banded", m=m, **options))
