"""Floating point operations per iteration of Algorithm 1, (9.1)-(9.2).

The thesis counts, per iteration with an m-banded preconditioner P-hat,

    c_m = 4 M + 6 N n                                              (9.2)

with M = nnz(P-hat D), N the horizon and n the number of states, and compares
the total work of a banded variant with the full P by

    theta_m = (c_m i_avg,m) / (c_full i_avg,full)                  (9.1).

nnz counts *structural* nonzeros: entries below 1e-12 of the largest are
cancellation round-off (the corner's P D has ~5000 entries of 1e-18 where the
decoupled tilt dynamics make it exactly zero) and are not counted; with that,
(9.2) reproduces every c_m of Tables 9.1 and 9.2 for this project's models.

:func:`implementation_flops` counts what the implementations here actually
execute, including the stopping test ||D w - d||_inf and the mid() step that
(9.2) leaves out, for the explicit and the factored forms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ProblemError
from .preconditioner import STRUCTURAL_ZERO, band, cholesky_factor, full_preconditioner
from .problem import MPCProblem

#: Table 9.1 (edge): m -> (L, i_avg,m, c_m, theta_m); m = None is the full P.
THESIS_TABLE_9_1: dict[int | None, tuple[float, float, int, float]] = {
    None: (1.0, 5.08, 11400, 1.0), 50: (1.0, 7.62, 11224, 1.48),
    40: (1.3, 8.43, 10464, 1.52), 30: (1.5, 9.67, 9104, 1.52),
    20: (1.8, 13.30, 7144, 1.63), 10: (2.3, 21.75, 4584, 1.72),
    5: (2.65, 42.00, 3076, 2.23), 1: (3.0, 64.66, 1764, 1.97),
    0: (3.0, 62.82, 1304, 1.41),
}
#: Table 9.2 (corner): m -> (L, i_avg,m, c_m, theta_m); m = None is the full P.
THESIS_TABLE_9_2: dict[int | None, tuple[float, float, int, float]] = {
    None: (1.0, 19.75, 67200, 1.0), 150: (1.0, 20.19, 66016, 1.01),
    120: (1.0, 20.94, 61296, 0.97), 90: (1.0, 21.22, 52976, 0.85),
    60: (1.59, 27.09, 41056, 0.84), 30: (2.6, 49.38, 25536, 0.95),
    15: (2.65, 76.62, 16412, 0.95), 0: (3.5, 146.20, 5460, 0.6),
}


def structural_nnz(M, rel_tol: float = STRUCTURAL_ZERO) -> int:
    """Number of entries with |M_ij| > rel_tol max|M| (round-off zeros excluded)."""
    M = np.asarray(M.toarray() if hasattr(M, "toarray") else M, dtype=float)
    scale = np.abs(M).max(initial=0.0)
    return int(np.count_nonzero(np.abs(M) > rel_tol * scale))


def thesis_flops_per_iteration(problem: MPCProblem, P: np.ndarray) -> int:
    """c_m = 4 M + 6 N n of (9.2), M = nnz(P D) (structural)."""
    return 4 * structural_nnz(P @ problem.D) + 6 * problem.N * problem.nx


def thesis_flops_for_band(problem: MPCProblem, m: int | None) -> int:
    """c_m (9.2) for the m-banded P-hat (3.60); ``m=None`` for the full P."""
    P = full_preconditioner(problem)
    return thesis_flops_per_iteration(problem, P if m is None else band(P, m))


def theta(c_m: float, i_avg_m: float, c_full: float, i_avg_full: float) -> float:
    """theta_m (9.1): work of a banded variant relative to the full P (< 1 is cheaper)."""
    return (c_m * i_avg_m) / (c_full * i_avg_full)


@dataclass(frozen=True)
class FlopCount:
    """Flops of one iteration, by step of Algorithm 1.

    Counting rule: 2 per stored nonzero of a matrix-vector product
    (multiply + add; a product with a diagonal inverse 1), 1 per element of a
    vector operation, 1 per comparison of mid() or of the norm.

    Attributes
    ----------
    steps : dict of str to int
        Flops per step (line numbers of Algorithm 1).
    """

    variant: str
    steps: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """Sum over the steps."""
        return int(sum(self.steps.values()))


def _bounded_sides(problem: MPCProblem) -> int:
    return int(np.isfinite(problem.lb).sum() + np.isfinite(problem.ub).sum())


def implementation_flops(problem: MPCProblem, variant: str = "factored",
                         P: np.ndarray | None = None) -> FlopCount:
    """Flops per iteration as implemented (sparse storage, as the C kernel runs it).

    Parameters
    ----------
    variant : {"explicit", "factored", "thesis-appendix-b"}
        ``"explicit"``: w = mid(G mu) with G = -H^-1 D^T P^T, r = D w - d,
        lam = mu + P r / L, with only the nonzeros of G and P.
        ``"factored"``: the full P applied by two banded triangular solves with
        Lc, on the dual q = Z Lc^-T lam.  ``"thesis-appendix-b"``: the thesis' listing, with
        ``LPD * w`` and ``miHDtPt * mu`` and its own stopping test.
    P : ndarray, optional
        Preconditioner for ``"explicit"`` and ``"thesis-appendix-b"``
        (default: the full P).

    Notes
    -----
    numpy's explicit variant multiplies dense arrays (BLAS), so it executes
    2 nz neq flops per product; the counts here are the sparse ones.
    """
    neq, nz = problem.neq, problem.nz
    nnz_D = structural_nnz(problem.D)
    steps = {"mu (14)": 3 * neq}
    if variant in ("explicit", "thesis-appendix-b"):
        P = full_preconditioner(problem) if P is None else P
        M = structural_nnz(P @ problem.D)
        steps["w = mid(G mu) (15)"] = 2 * M + _bounded_sides(problem)
        steps["r = D w - d (16)"] = 2 * nnz_D + problem.nx
        steps["||r||_inf (16)"] = 2 * neq
        if variant == "explicit":
            steps["lam = mu + P r / L (17)"] = 2 * structural_nnz(P) + neq
        else:
            steps["lam = mu + LPD w - LP d (17)"] = 2 * M + 2 * neq
    elif variant == "factored":
        # the dual as q = Z Lc^-T lam (dual_gradient): y = Z^-1 q and Z dy cost a stage
        # recursion with A^T each (2 per nonzero of A per stage but the last), and both
        # triangular solves act on r; u from y (2 per nonzero of B), x from q (1 each)
        nnz_L = structural_nnz(cholesky_factor(problem))
        nnz_A, nnz_B = structural_nnz(problem.A), structural_nnz(problem.B)
        # a triangular solve: 2 per off-diagonal nonzero, 1 per (inverse) diagonal
        solve = 2 * (nnz_L - neq) + neq
        recursion = 2 * nnz_A * (problem.N - 1)
        steps["y = Z^-1 mu (15)"] = recursion
        steps["w = mid(-H^-1 D^T y) (15)"] = (2 * nnz_B * problem.N + nz
                                               + _bounded_sides(problem))
        steps["r = D w - d (16)"] = 2 * nnz_D + problem.nx
        steps["||r||_inf (16)"] = 2 * neq
        steps["q = mu + Z Lc^-T Lc^-1 r (17)"] = 2 * solve + recursion + 2 * neq
    else:
        raise ProblemError(f"variant = {variant!r}: expected 'explicit', 'factored' or "
                           "'thesis-appendix-b'")
    return FlopCount(variant, steps)


def flops_table(problem: MPCProblem, ms: list[int | None]) -> list[dict]:
    """(9.2) and the implementation's count for a list of bandwidths.

    Returns
    -------
    list of dict
        One row per m with keys ``m``, ``M`` (nnz(P-hat D)), ``c_m`` (9.2),
        ``explicit`` (flops as implemented, explicit form) and ``nnz_P``.
    """
    P = full_preconditioner(problem)
    rows = []
    for m in ms:
        Pm = P if m is None else band(P, m)
        rows.append({"m": m, "M": structural_nnz(Pm @ problem.D),
                     "c_m": thesis_flops_per_iteration(problem, Pm),
                     "explicit": implementation_flops(problem, "explicit", Pm).total,
                     "nnz_P": structural_nnz(Pm)})
    return rows
