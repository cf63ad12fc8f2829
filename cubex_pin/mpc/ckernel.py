"""Algorithm 1 as a self-contained C99 file, compiled at run time.

:func:`generate_c_source` writes one portable C99 translation unit from a
configured :class:`~cubex_pin.mpc.dual_gradient.FastDualGradient`: the problem
data as ``static const`` arrays (hexadecimal float literals, so the C data are
bit-identical to numpy's), the dual warm start in static arrays, no dynamic
memory, no I/O, only ``<math.h>`` (``fabs``) and ``<stdint.h>``.  ``real_t`` is
``double`` or ``float``.  The same file is meant for the cube's STM32F4
(Cortex-M4F: use ``dtype="float"``).

The factored form (default) exploits the MPC structure: the dynamics rows
x_{k+1} - A x_k - B u_k and D^T y are evaluated stage by stage with the
sparsity pattern of A and B unrolled, and P = Lc^-1 is applied by block
forward/back substitution over the block-bidiagonal Cholesky factor Lc with
its (stage-union) pattern unrolled, so an iteration costs O(N nx^2) (about
9,100 flops for the corner, against 67,200 of (9.2) for the explicit full P).
The explicit form (full or m-banded P) stores only the nonzeros of
G = -H^-1 D^T P^T and P / L (CSR).

Exported functions (``PREFIX`` defaults to ``cubex_fdpg``)::

    int  PREFIX_solve(const real_t x0[NX], real_t u0_out[NU], int *iters);
    void PREFIX_reset(void);
    void PREFIX_get_z(real_t z_out[NZ]);
    real_t PREFIX_residual(void);
    void PREFIX_dims(int dims[5]);   /* NX, NU, N, sizeof(real_t), variant */

``PREFIX_solve`` returns 0 (converged), 1 (iteration cap), 2 (diverged; the
dual is reset) or 3 (x0 not finite; nothing is changed).

:class:`CompiledDualGradient` builds, compiles (system ``cc``/``gcc``/``clang``
into a cache directory) and loads the kernel with cffi in ABI mode; it has the
same ``solve``/``reset`` interface as the numpy solver and the same iterates.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import CompilerNotFound, DivergenceError, ProblemError, SolverError, StateError
from .dual_gradient import CAP_GROWTH, FastDualGradient
from .problem import CONVERGED, DIVERGED, MAX_ITER, MPCProblem, SolveResult

RealType = Literal["double", "float"]

#: Flags for the run-time build: C99, optimized, no FMA contraction (keeps the
#: rounding of numpy's separate multiply and add), position independent.
DEFAULT_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared")
#: Return codes of PREFIX_solve.
STATUS_CODES = {0: CONVERGED, 1: MAX_ITER, 2: DIVERGED, 3: "bad_state"}
_VARIANT_CODES = {"factored": 0, "explicit": 1}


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


# ------------------------------------------------------------------ generator
def c_header(prefix: str = "cubex_fdpg", dtype: RealType = "double") -> str:
    """Prototypes of the generated kernel (also the cffi declarations)."""
    real = "double" if dtype == "double" else "float"
    return (f"int {prefix}_solve(const {real} x0[], {real} u0_out[], int *iters);\n"
            f"void {prefix}_reset(void);\n"
            f"void {prefix}_get_z({real} z_out[]);\n"
            f"{real} {prefix}_residual(void);\n"
            f"void {prefix}_dims(int dims[]);\n")


def _stage_code(problem: MPCProblem) -> tuple[str, str]:
    """Bodies of the residual r = D w - d and of v = H^-1 D^T y per stage.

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
    dty = []
    for j in range(nu):
        by = [f"B_[{i}][{j}] * yk[{i}]" for i in range(nx) if B[i, j] != 0.0]
        dty.append(f"        wk[{j}] = HINV[o + {j}] * ({_sum_terms(by)});")
    for i in range(nx):
        ay = [f"A_[{l}][{i}] * yn[{l}]" for l in range(nx) if A[l, i] != 0.0]
        dty.append(f"        t = yk[{i}];")
        if ay:
            dty.append(f"        if (yn) t -= {_sum_terms(ay)};")
        dty.append(f"        wk[{nu + i}] = -HINV[o + {nu + i}] * t;")
    return "\n".join(line for line in res if line), "\n".join(dty)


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


def _factored_code(problem: MPCProblem, Lc: np.ndarray) -> tuple[str, str]:
    """Data and the two block substitutions with the block-bidiagonal Lc."""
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

    fwd0 = "\n".join(line for i in range(nx) for line in forward_row(i, False))
    fwd = "\n".join(line for i in range(nx) for line in forward_row(i, True))
    bwd_last = "\n".join(line for i in reversed(range(nx)) for line in backward_row(i, False))
    bwd = "\n".join(line for i in reversed(range(nx)) for line in backward_row(i, True))
    code = f"""
/* s = Lc^-1 r: block forward substitution, Lc block lower bidiagonal */
static void lower_solve(const real_t *rhs, real_t *out)
{{
    int k, o;
    real_t t;
    {{  /* block 0: no sub-diagonal block */
        k = 0; o = 0;
{fwd0}
    }}
    for (k = 1; k < N; ++k) {{
        o = k * NX;
{fwd}
    }}
}}

/* y = Lc^-T b: block back substitution */
static void upper_solve(const real_t *rhs, real_t *out)
{{
    int k, o;
    real_t t;
    {{  /* block N-1: no super-diagonal block */
        k = N - 1; o = k * NX;
{bwd_last}
    }}
    for (k = N - 2; k >= 0; --k) {{
        o = k * NX;
{bwd}
    }}
}}
"""
    return data, code


def _csr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(M)
    ptr = np.zeros(M.shape[0] + 1, dtype=np.int64)
    np.add.at(ptr, rows + 1, 1)
    return M[rows, cols], cols, np.cumsum(ptr)


def generate_c_source(solver: FastDualGradient, *, dtype: RealType = "double",
                      prefix: str = "cubex_fdpg") -> str:
    """C99 source of Algorithm 1 for the configuration of a numpy solver.

    Parameters
    ----------
    solver : FastDualGradient
        Supplies the problem, the preconditioner (``factored`` -> block
        substitution; ``full``/``banded``/``custom`` -> explicit CSR), L, tol,
        the iteration cap, the warm start and the divergence rule.
    dtype : {"double", "float"}
        ``real_t``.  Data are rounded once from the double values.
    prefix : str
        Prefix of the exported functions (a C identifier).

    Returns
    -------
    str
        One self-contained C99 translation unit.
    """
    if dtype not in ("double", "float"):
        raise ProblemError(f"dtype = {dtype!r}: expected 'double' or 'float'")
    if not prefix.isidentifier():
        raise ProblemError(f"prefix = {prefix!r}: expected a C identifier")
    problem = solver.problem
    data = solver.kernel_data()
    nx, nu, N = problem.nx, problem.nu, problem.N
    factored = solver.variant == "factored"
    has_c = bool(np.any(data["c"]))
    residual_body, dty_body = _stage_code(problem)
    clip_body = _clip_code(problem, has_c)

    arrays = _array("A_", problem.A) + _array("B_", problem.B)
    if factored:  # the explicit form has H^-1 folded into G
        arrays += _array("HINV", data["hinv"])
    arrays += _array("LB", data["lb"]) + _array("UB", data["ub"])
    if has_c:
        arrays += _array("C0", data["c"])
    if factored:
        fdata, solves = _factored_code(problem, data["Lc"])
        arrays += fdata
        inv_l = 1.0 / data["L"]
        scale = "" if inv_l == 1.0 else f"            s_[j] *= R({_lit(inv_l)});\n"
        primal = """        upper_solve(mu_, y_);
        dual_to_primal(y_);"""
        dual = f"""        lower_solve(r_, s_);
        for (j = 0; j < NEQ; ++j) {{
{scale}            lam[j] = mu_[j] + s_[j];
        }}"""
    else:
        gv, gc, gp = _csr(data["G"])
        pv, pc, pp = _csr(data["PL"])
        ti = _index_type(max(problem.neq, problem.nz, len(gv), len(pv)))
        arrays += (_array("GV", gv) + _array("GC", gc, ti) + _array("GP", gp, ti)
                   + _array("PV", pv) + _array("PC", pc, ti) + _array("PP", pp, ti))
        solves = ""
        primal = """        for (j = 0; j < NZ; ++j) {
            real_t acc = R(0);
            uint32_t p;
            for (p = GP[j]; p < GP[j + 1]; ++p) acc += GV[p] * mu_[GC[p]];
            w_[j] = acc;
        }
        clip_w();"""
        dual = """        for (j = 0; j < NEQ; ++j) {
            real_t acc = R(0);
            uint32_t p;
            for (p = PP[j]; p < PP[j + 1]; ++p) acc += PV[p] * r_[PC[p]];
            lam[j] = mu_[j] + acc;
        }"""

    warm = solver.warm_start
    warm_code = {"previous": "",
                 "cold": "    reset_dual();\n",
                 "shift": ("    for (j = 0; j < NEQ - NX; ++j) lam[j] = lam[j + NX];\n"
                           "    for (j = 0; j < NEQ; ++j) lam_old[j] = lam[j];\n")}[warm]
    work = "static real_t s_[NEQ], y_[NEQ];\n" if factored else ""
    dual_to_primal = "" if not factored else """
/* w = -H^-1 D^T y by the stages of (3.55), then mid(lb, ub, .) */
static void dual_to_primal(const real_t *yv)
{
    int k, o;
    real_t t;
    for (k = 0; k < N; ++k) {
        const real_t *yk = yv + k * NX;
        const real_t *yn = (k + 1 < N) ? yk + NX : 0;
        real_t *wk = w_ + k * NS;
        o = k * NS;
DTY_BODY
    }
    clip_w();
}
""".replace("DTY_BODY", dty_body)
    real = "double" if dtype == "double" else "float"
    variant_code = _VARIANT_CODES["factored" if factored else "explicit"]
    src = f"""/* Fast dual proximal gradient method (Algorithm 1, Palm & Wall 2017).
 * Generated by cubex_pin.mpc.ckernel -- do not edit.
 * variant: {solver.name} ({'factored Lc' if factored else 'explicit P'}), L = {data['L']!r},
 * tol = {solver.tol!r}, max_iter = {solver.max_iter}, warm start: {warm}.
 * Portable C99, no dynamic memory; state in static arrays.
 */
#include <math.h>
#include <stdint.h>

typedef {real} real_t;
#define R(x) ((real_t)(x))
#define NX {nx}
#define NU {nu}
#define N {N}
#define NS (NX + NU)
#define NZ (N * NS)
#define NEQ (N * NX)
#define MAX_ITER {solver.max_iter}

static const real_t TOL = R({_lit(solver.tol)});
static const real_t DIV_FACTOR = R({_lit(solver.divergence_factor)});
static const real_t CAP_GROWTH = R({_lit(CAP_GROWTH)});

{arrays}
static real_t buf_a[NEQ], buf_b[NEQ];
static real_t *lam = buf_a, *lam_old = buf_b;
static real_t mu_[NEQ], r_[NEQ], w_[NZ];
{work}
static real_t last_res = R(0);

static void reset_dual(void)
{{
    int j;
    for (j = 0; j < NEQ; ++j) {{ buf_a[j] = R(0); buf_b[j] = R(0); }}
}}

static void clip_w(void)
{{
    int k, o;
    for (k = 0; k < N; ++k) {{
        real_t *wk = w_ + k * NS;
        o = k * NS;
{clip_body}
    }}
}}

{dual_to_primal}
/* r = D w - d (x_{{k+1}} - A x_k - B u_k, x_0 the measured state); returns ||r||_inf */
static real_t dynamics_residual(const real_t *x0)
{{
    int k;
    real_t t, res = R(0);
    for (k = 0; k < N; ++k) {{
        const real_t *u = w_ + k * NS;
        const real_t *x = u + NU;
        const real_t *xp = (k == 0) ? x0 : u - NX;
        real_t *rk = r_ + k * NX;
{residual_body}
    }}
    return res;
}}
{solves}
int {prefix}_solve(const real_t x0[NX], real_t u0_out[NU], int *iters)
{{
    int i = 0, j, status = 1;
    real_t res = INFINITY, first = INFINITY;
    for (j = 0; j < NX; ++j) {{
        if (!(fabs((double)x0[j]) < HUGE_VAL)) {{ if (iters) *iters = 0; return 3; }}
    }}
{warm_code}    while (i < MAX_ITER) {{
        real_t beta = (R(i) - R(1)) / (R(i) + R(2));
        real_t *swap;
        for (j = 0; j < NEQ; ++j) mu_[j] = lam[j] + beta * (lam[j] - lam_old[j]);
{primal}
        res = dynamics_residual(x0);
        swap = lam_old; lam_old = lam; lam = swap;
{dual}
        ++i;
        if (i == 1) first = res;
        if (res <= TOL || !(res <= DIV_FACTOR * first)) break;
    }}
    if (res <= TOL) status = 0;
    else if (!(res <= DIV_FACTOR * first) || (i >= MAX_ITER && res > CAP_GROWTH * first)) status = 2;
    for (j = 0; j < NEQ; ++j) lam_old[j] = lam[j];  /* Algorithm 1 line 20 */
    if (status == 2) reset_dual();
    for (j = 0; j < NU; ++j) u0_out[j] = w_[j];
    last_res = res;
    if (iters) *iters = i;
    return status;
}}

void {prefix}_reset(void) {{ reset_dual(); }}

void {prefix}_get_z(real_t z_out[NZ])
{{
    int j;
    for (j = 0; j < NZ; ++j) z_out[j] = w_[j];
}}

real_t {prefix}_residual(void) {{ return last_res; }}

void {prefix}_dims(int dims[5])
{{
    dims[0] = NX; dims[1] = NU; dims[2] = N; dims[3] = (int)sizeof(real_t);
    dims[4] = {variant_code};
}}
"""
    return src


# ------------------------------------------------------------------ building
def find_compiler(compiler: str | None = None) -> str:
    """Path of a C compiler: ``compiler``, else $CC, else cc, gcc, clang.

    Raises
    ------
    CompilerNotFound
        If none is found on PATH.
    """
    candidates = [compiler] if compiler else [os.environ.get("CC"), "cc", "gcc", "clang"]
    for name in candidates:
        if name:
            path = shutil.which(name)
            if path:
                return path
    tried = ", ".join(c for c in candidates if c) or "(none)"
    raise CompilerNotFound(
        f"no C compiler found (tried {tried}): install one (e.g. 'apt-get install gcc') "
        "or set CC, or use the numpy solver 'dual-gradient-factored'")


def default_cache_dir() -> Path:
    """$CUBEX_CACHE_DIR, else $XDG_CACHE_HOME/cubex_pin/ckernel, else ~/.cache/..."""
    env = os.environ.get("CUBEX_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cubex_pin" / "ckernel"


def compile_source(source: str, *, compiler: str | None = None,
                   flags: tuple[str, ...] = DEFAULT_FLAGS,
                   cache_dir: str | Path | None = None) -> Path:
    """Compile C source to a shared library in the cache (reused when unchanged).

    Returns
    -------
    Path
        The shared library, named by the SHA-256 of source, compiler and flags.

    Raises
    ------
    CompilerNotFound
        If no compiler is found.
    SolverError
        If the compiler fails (its output is in the message).
    """
    cc = find_compiler(compiler)
    key = hashlib.sha256("\0".join([source, cc, *flags]).encode()).hexdigest()[:20]
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    lib = cache / f"fdpg_{key}.so"
    if lib.exists():
        return lib
    src = cache / f"fdpg_{key}.c"
    src.write_text(source)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=cache)
    os.close(fd)
    cmd = [cc, *flags, "-o", tmp, str(src), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise SolverError(f"compiling the C kernel failed ({' '.join(cmd)}):\n"
                          f"{proc.stderr.strip()}")
    os.replace(tmp, lib)  # atomic: concurrent builders never load a partial file
    return lib


class CompiledDualGradient:
    """Algorithm 1 in compiled C, same interface and iterates as the numpy solver.

    Parameters
    ----------
    problem : MPCProblem
    variant : {"factored", "full", "banded", "custom"}
        As :class:`~cubex_pin.mpc.dual_gradient.FastDualGradient`; ``factored``
        (default) is the structured kernel.
    dtype : {"double", "float"}
        Arithmetic of the kernel.
    compiler, flags, cache_dir
        See :func:`compile_source`.
    **options
        ``m``, ``P``, ``L``, ``tol``, ``max_iter``, ``warm_start``,
        ``on_divergence``, ``divergence_factor`` as for the numpy solver.

    Raises
    ------
    CompilerNotFound
        If no C compiler is available (callers fall back to numpy).

    Notes
    -----
    Each instance loads its own copy of the library, so two controllers never
    share the static warm-start arrays.
    """

    def __init__(self, problem: MPCProblem, variant: str = "factored", *,
                 dtype: RealType = "double", compiler: str | None = None,
                 flags: tuple[str, ...] = DEFAULT_FLAGS, cache_dir: str | Path | None = None,
                 prefix: str = "cubex_fdpg", **options) -> None:
        import cffi  # lazy: only the compiled solver needs it

        self.reference = FastDualGradient(problem, variant, **options)  # data and checks
        self.problem = problem
        self.variant = variant
        self.dtype = dtype
        self.on_divergence = self.reference.on_divergence
        self.source = generate_c_source(self.reference, dtype=dtype, prefix=prefix)
        self.library_path = compile_source(self.source, compiler=compiler, flags=flags,
                                           cache_dir=cache_dir)
        self._ffi = cffi.FFI()
        self._ffi.cdef(c_header(prefix, dtype))
        self._lib = self._load_private_copy()
        self._solve = getattr(self._lib, f"{prefix}_solve")
        self._reset = getattr(self._lib, f"{prefix}_reset")
        self._get_z = getattr(self._lib, f"{prefix}_get_z")
        self._residual = getattr(self._lib, f"{prefix}_residual")
        np_dtype = np.float64 if dtype == "double" else np.float32
        ctype = "double[]" if dtype == "double" else "float[]"
        self._x0 = np.zeros(problem.nx, dtype=np_dtype)
        self._u0 = np.zeros(problem.nu, dtype=np_dtype)
        self._z = np.zeros(problem.nz, dtype=np_dtype)
        self._x0_c = self._ffi.from_buffer(ctype, self._x0)
        self._u0_c = self._ffi.from_buffer(ctype, self._u0)
        self._z_c = self._ffi.from_buffer(ctype, self._z)
        self._iters = self._ffi.new("int *")
        dims = self._ffi.new("int[5]")
        getattr(self._lib, f"{prefix}_dims")(dims)
        expected = [problem.nx, problem.nu, problem.N, np.dtype(np_dtype).itemsize]
        if list(dims)[:4] != expected:
            raise SolverError(f"loaded kernel has dims {list(dims)[:4]}: expected {expected}")
        self._reset()
        self.last_result: SolveResult | None = None

    def _load_private_copy(self):
        fd, tmp = tempfile.mkstemp(suffix=".so", prefix="fdpg_inst_",
                                   dir=self.library_path.parent)
        os.close(fd)
        shutil.copyfile(self.library_path, tmp)
        try:
            return self._ffi.dlopen(tmp)
        finally:
            try:
                os.unlink(tmp)  # the mapping stays valid (POSIX); nothing is left behind
            except OSError:
                pass  # e.g. Windows keeps loaded files: leave the copy in the cache

    @property
    def name(self) -> str:
        """Registry-style name."""
        return "dual-gradient-c" if self.variant == "factored" else \
            f"{self.reference.name}-c"

    @property
    def L(self) -> float:
        """Lipschitz constant used."""
        return self.reference.L

    def reset(self) -> None:
        """Zero the kernel's dual warm start."""
        self._reset()

    def solve(self, x0: np.ndarray) -> SolveResult:
        """Solve (3.54) for x0 in C; see :meth:`FastDualGradient.solve`."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != self._x0.shape:
            self.problem.check_state(x0)  # raises DimensionError
        start = time.perf_counter()
        self._x0[:] = x0
        code = self._solve(self._x0_c, self._u0_c, self._iters)
        elapsed = time.perf_counter() - start
        if code == 3:  # the kernel refused a non-finite state: say which entries
            self.problem.check_state(x0)
            raise StateError(f"x0 = {x0} is not finite in {self.dtype}")
        status = STATUS_CODES.get(code, f"code {code}")
        iters = int(self._iters[0])
        res = float(self._residual())
        self._get_z(self._z_c)
        if status == DIVERGED and self.on_divergence == "raise":
            raise DivergenceError(
                f"{self.name}: Algorithm 1 diverged after {iters} iterations "
                f"(||Dw - d||_inf = {res:.3g}) with L = {self.L:.4g}; the exact Lipschitz "
                f"constant of this preconditioner is {self.reference.exact_lipschitz():.4g}")
        result = SolveResult(z=self._z.astype(np.float64), u0=self._u0.astype(np.float64),
                             iterations=iters, status=status, residual=res,
                             solve_time_s=elapsed, solver=self.name, detail=status)
        self.last_result = result
        return result
