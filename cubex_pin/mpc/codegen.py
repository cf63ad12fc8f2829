"""Algorithm 1 as one self-contained C99 file, generated from a template.

:func:`generate_c_source` fills ``templates/fdpg.c.in`` (and the variant's
sections of ``templates/fdpg_variants.c.in``) for a configured
:class:`~cubex_pin.mpc.dual_gradient.FastDualGradient`: the problem data as
``static const`` arrays (hexadecimal float literals, so the C data are
bit-identical to numpy's), the stage loops with the sparsity of A, B and Lc
unrolled, no dynamic memory, no I/O, only ``<math.h>`` (``fabs``),
``<stddef.h>`` and ``<stdint.h>``.  ``real_t`` is ``double`` or ``float``.
Everything that changes between calls (the dual warm start, the iterates)
lives in a workspace struct that the caller owns and passes to every call, so
any number of solvers can share one compiled library.  The same file is meant
for the cube's STM32F4 (Cortex-M4F: use ``dtype="float"``).

The factored form (default) exploits the MPC structure: the dynamics rows
x_{k+1} - A x_k - B u_k and D^T y are evaluated stage by stage, and P = Lc^-1
is applied by block forward/back substitution over the block-bidiagonal
Cholesky factor Lc, so an iteration costs O(N nx^2) (about 9,800 flops for
the corner, against 67,200 of (9.2) for the explicit full P).  Its dual is
kept as q = Z Lc^-T lam, q_k = y_k - A^T y_{k+1} (see
:mod:`cubex_pin.mpc.dual_gradient`): the state entries of w are then -H^-1 q,
not the difference of two multipliers of ~600, and float32 meets the thesis'
tol 1e-5 (measured ``python compare/u0_float32.py``: the same iterations as
double on all 525 QPs of ``cubex compare``; the former lam form stalled near
2e-5 on the corner).  The explicit form (full or m-banded P) stores only the
nonzeros of G = -H^-1 D^T P^T and P / L (CSR).

With ``stop="u0"`` (factored form only) the kernel also evaluates the u0
certificate of :class:`~cubex_pin.mpc.solution.U0Certificate` wherever the
residual test passes, and stops when it bounds max_j |u0_j - u0*_j| by
``u0_tol``; it adds Hc^-1 ((N nu)^2 constants) and about 4 (N nu) + 2 A_MAX^2
reals of workspace, and a round-off allowance (4 eps of the terms of
u = H^-1 B^T y and of r = D w - d, combined through Hc^-1) so that the float32
bound also covers float32's own error.

Exported functions (``PREFIX`` defaults to ``cubex_fdpg``)::

    size_t PREFIX_workspace_size(void);
    void   PREFIX_init(PREFIX_workspace *ws);          /* zero everything */
    int    PREFIX_solve(PREFIX_workspace *ws, const real_t x0[NX], real_t u0_out[NU],
                        int *iters);
    void   PREFIX_reset(PREFIX_workspace *ws);          /* forget the warm start */
    void   PREFIX_get_z(const PREFIX_workspace *ws, real_t z_out[NZ]);
    real_t PREFIX_residual(const PREFIX_workspace *ws);
    void   PREFIX_dims(int dims[5]);   /* NX, NU, N, sizeof(real_t), variant */
    real_t PREFIX_u0_bound(const PREFIX_workspace *ws);
        /* certified bound (A) on max_j |u0_j - u0*_j| of the last solve's u0 with
           stop="u0"; -1 when not evaluated (stop="residual", or the last iterate
           did not pass the residual test) */

``PREFIX_solve`` returns 0 (converged: by the stop rule, residual and, with
``stop="u0"``, certificate), 1 (iteration cap), 2 (diverged; the dual is
reset) or 3 (x0 not finite; nothing is changed).

Compiling and loading are :mod:`cubex_pin.mpc.compiled`'s.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from string import Template
from typing import Literal

import numpy as np

from ..errors import ProblemError
from .dual_gradient import CAP_GROWTH, FastDualGradient
from .preconditioner import dual_hessian
from .problem import MPCProblem

RealType = Literal["double", "float"]

_VARIANT_CODES = {"factored": 0, "explicit": 1}


@lru_cache(maxsize=None)
def template_text(name: str) -> str:
    """A file of ``cubex_pin/mpc/templates`` (package data)."""
    return resources.files("cubex_pin.mpc").joinpath("templates", name).read_text("utf-8")


@lru_cache(maxsize=None)
def template_sections(name: str) -> dict[str, str]:
    """The sections of a template file: a line ``//@ name`` starts section ``name``."""
    sections: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in template_text(name).splitlines(keepends=True):
        if line.startswith("//@ "):
            current = sections.setdefault(line[4:].strip(), [])
        elif current is not None:
            current.append(line)
    return {k: "".join(v) for k, v in sections.items()}


def _fill(text: str, **values: object) -> str:
    # substitute, not safe_substitute: a placeholder without a value is a bug, not C
    return Template(text).substitute({k: str(v) for k, v in values.items()})


# ------------------------------------------------------------------ literals
def _lit(value: float) -> str:
    """Exact C literal of a double (hexadecimal float, C99 6.4.4.2)."""
    value = float(value)
    if value == np.inf:
        return "INFINITY"
    if value == -np.inf:
        return "(-INFINITY)"
    return value.hex()


def _array(name: str, values: np.ndarray, ctype: str = "real_t") -> str:
    """A static const array definition with nested braces (C99, -Wmissing-braces clean)."""
    values = np.asarray(values)
    fmt = (lambda v: f"R({_lit(v)})") if ctype == "real_t" else (lambda v: str(int(v)))

    def nested(a: np.ndarray, indent: str) -> str:
        if a.ndim == 1:
            items = [fmt(v) for v in a] or ["0"]
            rows = [", ".join(items[i:i + 6]) for i in range(0, len(items), 6)]
            return "{" + (",\n" + indent + " ").join(rows) + "}"
        return "{" + (",\n" + indent + " ").join(nested(b, indent + " ") for b in a) + "}"

    dims = "".join(f"[{n}]" for n in values.shape)
    return f"static const {ctype} {name}{dims} =\n{nested(values, '')};\n"


def _index_type(max_value: int) -> str:
    return "uint16_t" if max_value < 2**16 else "uint32_t"


def _sum_terms(terms: list[str]) -> str:
    return " + ".join(terms) if terms else "R(0)"


def _stage_code(problem: MPCProblem) -> dict[str, str]:
    """Unrolled stage bodies: the residual r = D w - d, y = Z^-1 q, q = Z y, the primal
    step from (y, q), the inputs of -H^-1 D^T y and the rollout of the certificate.

    Uses the constant sparsity of A and B: the compiler sees fixed indices into
    the static const arrays A_ and B_.
    """
    nx, nu = problem.nx, problem.nu
    A, B = problem.A, problem.B
    res = []
    for i in range(nx):
        bu = [f"B_[{i}][{j}] * u[{j}]" for j in range(nu) if B[i, j] != 0.0]
        ax = [f"A_[{i}][{j}] * xp[{j}]" for j in range(nx) if A[i, j] != 0.0]
        res.append(f"        t = x[{i}] - ({_sum_terms(bu)});")
        res.append(f"        t -= {_sum_terms(ax)};" if ax else "")
        res.append(f"        rk[{i}] = t;")
        res.append("        t = fabs(t); if (!(t <= res)) res = t;")
    def by(j: int) -> str:
        return _sum_terms([f"B_[{i}][{j}] * yk[{i}]" for i in range(nx) if B[i, j] != 0.0])

    def adjoint(src: str, dst: str, sign: str) -> list[str]:  # dst_k = src_k -+ A^T yn
        out = []
        for i in range(nx):
            ay = [f"A_[{l}][{i}] * yn[{l}]" for l in range(nx) if A[l, i] != 0.0]
            out.append(f"        t = {src}[{i}];")
            if ay:
                out.append(f"        if (yn) t {sign}= {_sum_terms(ay)};")
            out.append(f"        {dst}[{i}] = t;")
        return out

    primal = [f"        wk[{j}] = HINV[o + {j}] * ({by(j)});" for j in range(nu)]
    primal += [f"        wk[{nu + i}] = -HINV[o + {nu + i}] * qk[{i}];" for i in range(nx)]
    rollout = [f"        tot += HD[o + {j}] * mk[{j}] * mk[{j}];" for j in range(nu)]
    for i in range(nx):
        terms = [f"A_[{i}][{l}] * x[{l}]" for l in range(nx) if A[i, l] != 0.0]
        terms += [f"B_[{i}][{j}] * mk[{j}]" for j in range(nu) if B[i, j] != 0.0]
        rollout.append(f"        xn[{i}] = {_sum_terms(terms)};")
    return {"residual_body": "\n".join(line for line in res if line),
            "y_from_q_body": "\n".join(adjoint("qk", "yk", "+")),
            "stage_difference_body": "\n".join(adjoint("yk", "qk", "-")),
            "primal_body": "\n".join(primal),
            "inputs_body": "\n".join(f"        ok[{j}] = HINV[o + {j}] * ({by(j)});"
                                     for j in range(nu)),
            "rollout_body": "\n".join(rollout)}


def _clip_code(problem: MPCProblem, has_c: bool) -> str:
    ns = problem.stage_size
    lb, ub = problem.lb.reshape(problem.N, ns), problem.ub.reshape(problem.N, ns)
    lines = []
    for j in range(ns):
        parts = []
        if has_c:
            parts.append(f"wk[{j}] += C0[o + {j}];")
        if np.any(np.isfinite(lb[:, j])):
            parts.append(f"if (wk[{j}] < LB[o + {j}]) wk[{j}] = LB[o + {j}];")
        if np.any(np.isfinite(ub[:, j])):
            parts.append(f"if (wk[{j}] > UB[o + {j}]) wk[{j}] = UB[o + {j}];")
        lines += ["        " + part for part in parts]
    return "\n".join(lines)


def _block_patterns(Lc: np.ndarray, N: int, nx: int) -> tuple[np.ndarray, np.ndarray]:
    diag = np.zeros((nx, nx), bool)
    sub = np.zeros((nx, nx), bool)
    for k in range(N):
        blk = slice(k * nx, (k + 1) * nx)
        diag |= Lc[blk, blk] != 0.0
        if k > 0:
            sub |= Lc[blk, slice((k - 1) * nx, k * nx)] != 0.0
    return np.tril(diag, -1), sub


def _factored_code(problem: MPCProblem, Lc: np.ndarray) -> tuple[str, dict[str, str]]:
    """Data and the bodies of the two block substitutions with the block-bidiagonal Lc."""
    N, nx = problem.N, problem.nx
    LD = np.zeros((N, nx, nx))
    LS = np.zeros((N, nx, nx))
    for k in range(N):
        blk = slice(k * nx, (k + 1) * nx)
        LD[k] = Lc[blk, blk]
        if k > 0:
            LS[k] = Lc[blk, slice((k - 1) * nx, k * nx)]
    rest = Lc.copy()
    for k in range(N):
        blk = slice(k * nx, (k + 1) * nx)
        rest[blk, blk] = 0.0
        if k > 0:
            rest[blk, slice((k - 1) * nx, k * nx)] = 0.0
    if np.any(rest):
        raise ProblemError("the Cholesky factor of D H^-1 D^T is not block bidiagonal")
    LDI = 1.0 / np.array([np.diag(LD[k]) for k in range(N)])
    dpat, spat = _block_patterns(Lc, N, nx)
    data = _array("LD", LD) + _array("LS", LS) + _array("LDI", LDI)

    def forward_row(i: int, with_sub: bool) -> list[str]:
        out = [f"        t = rhs[o + {i}];"]
        if with_sub:
            out += [f"        t -= LS[k][{i}][{j}] * out[o - NX + {j}];"
                    for j in range(nx) if spat[i, j]]
        out += [f"        t -= LD[k][{i}][{j}] * out[o + {j}];" for j in range(i) if dpat[i, j]]
        out.append(f"        out[o + {i}] = t * LDI[k][{i}];")
        return out

    def backward_row(i: int, with_sup: bool) -> list[str]:
        out = [f"        t = rhs[o + {i}];"]
        out += [f"        t -= LD[k][{j}][{i}] * out[o + {j}];"
                for j in range(i + 1, nx) if dpat[j, i]]
        if with_sup:
            out += [f"        t -= LS[k + 1][{j}][{i}] * out[o + NX + {j}];"
                    for j in range(nx) if spat[j, i]]
        out.append(f"        out[o + {i}] = t * LDI[k][{i}];")
        return out

    return data, {
        "forward_first": "\n".join(line for i in range(nx) for line in forward_row(i, False)),
        "forward": "\n".join(line for i in range(nx) for line in forward_row(i, True)),
        "backward_last": "\n".join(line for i in reversed(range(nx))
                                   for line in backward_row(i, False)),
        "backward": "\n".join(line for i in reversed(range(nx))
                              for line in backward_row(i, True)),
    }


def _csr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(M)
    ptr = np.zeros(M.shape[0] + 1, dtype=np.int64)
    np.add.at(ptr, rows + 1, 1)
    return M[rows, cols], cols, np.cumsum(ptr)


def c_header(prefix: str = "cubex_fdpg", dtype: RealType = "double") -> str:
    """Prototypes of the generated kernel as cffi declarations (the workspace opaque)."""
    return _fill(template_text("cffi.h.in"), prefix=prefix,
                 real="double" if dtype == "double" else "float")


def generate_c_source(solver: FastDualGradient, *, dtype: RealType = "double",
                      prefix: str = "cubex_fdpg") -> str:
    """C99 source of Algorithm 1 for the configuration of a numpy solver.

    Parameters
    ----------
    solver : FastDualGradient
        Supplies the problem, the preconditioner (``factored`` -> block
        substitution; ``full``/``banded``/``custom`` -> explicit CSR), L, tol,
        the iteration cap, the warm start, the divergence rule and the stop rule
        (``stop="u0"``: factored only; its ``u0_tol`` and the certificate's
        ``a_max``).
    dtype : {"double", "float"}
        ``real_t``.  Data are rounded once from the double values.
    prefix : str
        Prefix of the exported functions and the workspace type (a C identifier).

    Returns
    -------
    str
        One self-contained C99 translation unit; the same inputs give the same text.

    Raises
    ------
    ProblemError
        For a bad dtype or prefix, or ``stop="u0"`` with an explicit variant.
    """
    if dtype not in ("double", "float"):
        raise ProblemError(f"dtype = {dtype!r}: expected 'double' or 'float'")
    if not prefix.isidentifier():
        raise ProblemError(f"prefix = {prefix!r}: expected a C identifier")
    problem = solver.problem
    data = solver.kernel_data()
    factored = solver.variant == "factored"
    form = "factored" if factored else "explicit"
    u0 = getattr(solver, "stop", "residual") == "u0"
    if u0 and not factored:
        raise ProblemError(f"stop='u0' in the C kernel needs the factored variant (it reuses "
                           f"its Lc solves), not {solver.variant!r}")
    has_c = bool(np.any(data["c"]))
    bodies = _stage_code(problem)
    arrays, sections = _variant_data(solver, data, factored, has_c)
    variants = template_sections("fdpg_variants.c.in")
    cert = _certificate_parts(solver, variants, bodies, has_c, dtype, prefix) if u0 else {}
    warm = solver.warm_start + ("_factored" if factored and solver.warm_start == "shift" else "")
    functions = _fill(variants[f"{form}_functions"], **bodies, **sections,
                      cert_functions=cert.get("functions", ""),
                      shift_functions=variants["shift_functions"] if warm == "shift_factored"
                      else "") if factored else variants[f"{form}_functions"]
    return _fill(
        template_text("fdpg.c.in"),
        variant_name=solver.name, variant_form="factored Lc" if factored else "explicit P",
        L_repr=repr(data["L"]), tol_repr=repr(solver.tol), max_iter=solver.max_iter,
        warm_start=solver.warm_start, prefix=prefix,
        stop_text=(f"||D w - d||_inf <= tol and certified max|u0 - u0*| <= "
                   f"{solver.u0_tol!r} A" if u0 else "||D w - d||_inf <= tol (9.3)"),
        real="double" if dtype == "double" else "float",
        nx=problem.nx, nu=problem.nu, N=problem.N, tol=_lit(solver.tol),
        divergence_factor=_lit(solver.divergence_factor), cap_growth=_lit(CAP_GROWTH),
        cert_defs=cert.get("defs", ""), arrays=arrays + cert.get("arrays", ""),
        clip_body=_clip_code(problem, has_c), residual_body=bodies["residual_body"],
        work_members=_fill(variants[f"{form}_members"], cert_members=cert.get("members", ""))
        if factored else variants[f"{form}_members"],
        variant_functions=functions,
        warm_start_code=variants[f"warm_{warm}"],
        primal_step=variants[f"{form}_primal"].rstrip("\n"),
        dual_step=_fill(variants[f"{form}_dual"], **sections).rstrip("\n"),
        certify_step=CERTIFY_STEP if u0 else RESIDUAL_STEP,
        save_x0="    for (j = 0; j < NX; ++j) ws->x0[j] = x0[j];\n" if u0 else "",
        variant_code=_VARIANT_CODES[form])


#: The stop test of the thesis (9.3), and the one with the u0 certificate.
RESIDUAL_STEP = "        certified = res <= TOL;"
CERTIFY_STEP = """        certified = 0;
        ws->u0_bound = R(-1);
        if (res <= TOL) {  /* the certificate only where the residual test passes */
            ws->u0_bound = u0_certificate(ws);
            certified = ws->u0_bound <= U0_TOL;
        }"""


def _certificate_parts(solver: FastDualGradient, variants: dict[str, str],
                       bodies: dict[str, str], has_c: bool, dtype: str,
                       prefix: str) -> dict[str, str]:
    """Defines, data, workspace members and functions of the u0 certificate."""
    cert = solver.certificate
    problem = solver.problem
    eps = float(np.finfo(np.float64 if dtype == "double" else np.float32).eps)
    u0_round = 4.0 * eps  # per unit of sum_l |B_li| |y_kl| + H_ii |u_i|: see u0_certificate()
    defs = (f"#define NUT (N * NU)\n#define A_MAX {max(cert.a_max, 1)}\n"
            f"static const real_t U0_TOL = R({_lit(solver.u0_tol)});\n"
            f"static const real_t U0_ROUND = R({_lit(u0_round)});\n"
            f"static const real_t MROW = R({_lit(float(np.abs(cert.M).sum(axis=1).max()))});\n")
    hinv = 1.0 / problem.hessian_diagonal()
    sens = (hinv[:, None] * problem.D.T) @ np.linalg.inv(dual_hessian(problem))
    arrays = (_array("MINV", cert.M) + _array("HD", problem.hessian_diagonal())
              + _array("KU", np.abs(sens[: problem.nu])))
    functions = _fill(variants["cert_functions"], **bodies,
                      sqrt="sqrt" if dtype == "double" else "sqrtf",
                      c0_u="C0[zi]" if has_c else "R(0)", prefix=prefix)
    return {"defs": defs, "arrays": arrays, "members": variants["cert_members"].rstrip("\n"),
            "functions": functions}


def _variant_data(solver: FastDualGradient, data: dict, factored: bool,
                  has_c: bool) -> tuple[str, dict[str, str]]:
    """The static const arrays, and the unrolled code of the variant's sections."""
    problem = solver.problem
    arrays = _array("A_", problem.A) + _array("B_", problem.B)
    if factored:  # the explicit form has H^-1 folded into G
        arrays += _array("HINV", data["hinv"])
    arrays += _array("LB", data["lb"]) + _array("UB", data["ub"])
    if has_c:
        arrays += _array("C0", data["c"])
    if not factored:
        gv, gc, gp = _csr(data["G"])
        pv, pc, pp = _csr(data["PL"])
        ti = _index_type(max(problem.neq, problem.nz, len(gv), len(pv)))
        arrays += (_array("GV", gv) + _array("GC", gc, ti) + _array("GP", gp, ti)
                   + _array("PV", pv) + _array("PC", pc, ti) + _array("PP", pp, ti))
        return arrays, {}
    fdata, sections = _factored_code(problem, data["Lc"])
    inv_l = 1.0 / data["L"]
    sections["scale"] = "" if inv_l == 1.0 else f"            lam[j] *= R({_lit(inv_l)});\n"
    return arrays + fdata, sections
