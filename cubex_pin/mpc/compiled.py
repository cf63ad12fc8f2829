"""Compile the generated C kernel and load it: :class:`CompiledDualGradient`.

:func:`compile_source` builds a shared library with the system's C compiler
(``cc``/``gcc``/``clang``, or $CC) into a cache directory, named by the hash of
source, compiler and flags, so an unchanged kernel is compiled once.
:class:`CompiledDualGradient` generates the source
(:func:`~cubex_pin.mpc.codegen.generate_c_source`), compiles it, loads it with
cffi in ABI mode and owns one workspace; it has the same ``solve``/``reset``
interface as the numpy solver and the same iterates.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import CompilerNotFound, DivergenceError, SolverError, StateError
from .codegen import RealType, c_header, generate_c_source
from .dual_gradient import FastDualGradient
from .problem import MPCProblem
from .solution import BUDGET, CONVERGED, DIVERGED, MAX_ITER, SolveResult

#: Flags for the run-time build: C99, optimized, no FMA contraction (keeps the
#: rounding of numpy's separate multiply and add), position independent.
DEFAULT_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared")
#: Return codes of PREFIX_solve.
STATUS_CODES = {0: CONVERGED, 1: MAX_ITER, 2: DIVERGED, 3: "bad_state", 4: BUDGET}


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


def run_probe(headers: dict[str, str], probe: str, failure: str) -> str:
    """Build a C99 program against ``headers`` on the host and run it; its stdout.

    Parameters
    ----------
    headers : dict
        File name -> text; the ``.h`` files are written beside the probe.
    probe : str
        The program's source (``main`` prints what is measured, e.g. sizeof values).
    failure : str
        What the error says when the probe does not build (``"cubex_jump.h does not
        compile"``); the command and the compiler's message follow.

    Raises
    ------
    CompilerNotFound
        If no compiler is found.
    SolverError
        If the probe does not compile (its message carries the compiler's).
    """
    cc = find_compiler()
    with tempfile.TemporaryDirectory(prefix="cubex_probe_") as tmp:
        folder = Path(tmp)
        for name, text in headers.items():
            if name.endswith(".h"):
                (folder / name).write_text(text)
        (folder / "probe.c").write_text(probe)
        exe = folder / "probe"
        cmd = [cc, "-std=c99", "-I", str(folder), "-o", str(exe), str(folder / "probe.c")]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise SolverError(f"{failure} ({' '.join(cmd)}):\n"
                              f"{proc.stderr.strip()}")
        return subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout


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
        ``m``, ``P``, ``L``, ``tol``, ``max_iter``, ``budget``, ``warm_start``,
        ``on_divergence``, ``divergence_factor``, ``stop``, ``u0_tol`` as for the
        numpy solver (``stop="u0"`` and a budget need the factored kernel).

    Raises
    ------
    CompilerNotFound
        If no C compiler is available (callers fall back to numpy).

    Notes
    -----
    Each instance owns its workspace (the kernel's whole mutable state), so two
    controllers on the same compiled library never share a warm start.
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
        self._lib = self._ffi.dlopen(str(self.library_path))
        self._solve = getattr(self._lib, f"{prefix}_solve")
        self._reset = getattr(self._lib, f"{prefix}_reset")
        self._get_z = getattr(self._lib, f"{prefix}_get_z")
        self._residual = getattr(self._lib, f"{prefix}_residual")
        self._u0_bound = getattr(self._lib, f"{prefix}_u0_bound")
        self._set_budget = getattr(self._lib, f"{prefix}_set_budget")
        self._prefix = prefix
        # this solver's own state: two solvers on one library never share a warm start
        size = int(getattr(self._lib, f"{prefix}_workspace_size")())
        self._ws = self._ffi.new("char[]", size)  # malloc-aligned, zeroed, owned here
        getattr(self._lib, f"{prefix}_init")(self._ws)
        np_dtype = np.float64 if dtype == "double" else np.float32
        ctype = "double[]" if dtype == "double" else "float[]"
        self._x0 = np.zeros(problem.nx, dtype=np_dtype)
        self._u0 = np.zeros(problem.nu, dtype=np_dtype)
        self._z = np.zeros(problem.nz, dtype=np_dtype)
        self._x0_c = self._ffi.from_buffer(ctype, self._x0)
        self._u0_c = self._ffi.from_buffer(ctype, self._u0)
        self._z_c = self._ffi.from_buffer(ctype, self._z)
        self._iters = self._ffi.new("int *")
        self._fallback = (getattr(self._lib, f"{prefix}_fallback")
                          if self.reference.certificate is not None else None)
        self._last: tuple[int, str, float] | None = None
        self._elapsed = math.nan
        dims = self._ffi.new("int[5]")
        getattr(self._lib, f"{prefix}_dims")(dims)
        expected = [problem.nx, problem.nu, problem.N, np.dtype(np_dtype).itemsize]
        if list(dims)[:4] != expected:
            raise SolverError(f"loaded kernel has dims {list(dims)[:4]}: expected {expected}")
        self.last_result: SolveResult | None = None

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
        self._reset(self._ws)

    def solve(self, x0: np.ndarray) -> SolveResult:
        """Solve (3.54) for x0 in C; see :meth:`FastDualGradient.solve`."""
        start = time.perf_counter()
        self.solve_lean(x0)
        self._elapsed = time.perf_counter() - start
        return self.result()

    def solve_lean(self, x0: np.ndarray) -> tuple[np.ndarray, str, int, float]:
        """The kernel call alone: (u0 (A, a new float64 array), status, iterations, u0_bound
        (nan when not evaluated)); :meth:`result` builds the SolveResult afterwards.

        Kept to the kernel call and a few reads (the controller's per-period path): the
        state is copied into the kernel's buffer as it is (a wrong size is refused there),
        the kernel itself refuses a non-finite one.
        """
        try:
            self._x0[:] = x0
        except (ValueError, TypeError):
            self.problem.check_state(x0)  # raises DimensionError or StateError
            raise
        code = self._solve(self._ws, self._x0_c, self._u0_c, self._iters)
        if code:
            return self._unusual(code, x0)
        bound = self._u0_bound(self._ws)
        self._last, self.last_result = (self._iters[0], CONVERGED, math.nan), None
        return (self._u0.astype(np.float64), CONVERGED, self._iters[0],
                bound if bound >= 0.0 else math.nan)

    def _unusual(self, code: int, x0) -> tuple[np.ndarray, str, int, float]:
        """solve_lean's tail for every status but converged."""
        if code == 3:  # the kernel refused a non-finite state: say which entries
            self.problem.check_state(np.asarray(x0, dtype=float))
            raise StateError(f"x0 = {x0} is not finite in {self.dtype}")
        status = STATUS_CODES.get(code, f"code {code}")
        iters = int(self._iters[0])
        bound = float(self._u0_bound(self._ws))  # -1: not evaluated for this iterate
        self._last, self.last_result = (iters, status, math.nan), None
        if status == DIVERGED and self.on_divergence == "raise":
            res = float(self._residual(self._ws))
            raise DivergenceError(
                f"{self.name}: Algorithm 1 diverged after {iters} iterations "
                f"(||Dw - d||_inf = {res:.3g}) with L = {self.L:.4g}; the exact Lipschitz "
                f"constant of this preconditioner is {self.reference.exact_lipschitz():.4g}")
        return (self._u0.astype(np.float64), status, iters,
                bound if bound >= 0.0 else math.nan)

    def result(self) -> SolveResult:
        """The :class:`SolveResult` of the last solve (built once, also ``last_result``)."""
        if self._last is None:
            raise SolverError(f"{self.name}: result() before any solve")
        if self.last_result is None:
            iters, status, _ = self._last
            elapsed, self._elapsed = self._elapsed, math.nan  # only a solve() times itself
            bound = float(self._u0_bound(self._ws))
            self._get_z(self._ws, self._z_c)
            self.last_result = SolveResult(
                z=self._z.astype(np.float64), u0=self._u0.astype(np.float64),
                iterations=iters, status=status, residual=float(self._residual(self._ws)),
                solve_time_s=elapsed, solver=self.name, detail=status,
                u0_bound=bound if bound >= 0.0 else float("nan"))
        return self.last_result

    def fallback(self, K: np.ndarray) -> tuple[np.ndarray, float]:
        """The saturated LQR's u0 at the last solve's state and its certified bound, in C
        (``PREFIX_fallback``); see :meth:`FastDualGradient.fallback`."""
        if self._fallback is None or self._last is None:
            raise SolverError(f"{self.name}: fallback() needs a solve with the certificate "
                              "(stop='u0' or a budget)")
        np_dtype = self._x0.dtype
        K = np.ascontiguousarray(K, dtype=np_dtype)
        if K.shape != (self.problem.nu, self.problem.nx):
            raise SolverError(f"K has shape {K.shape}: expected "
                              f"({self.problem.nu}, {self.problem.nx})")
        ctype = "double[]" if self.dtype == "double" else "float[]"
        out = np.zeros(self.problem.nu, dtype=np_dtype)
        bound = float(self._fallback(self._ws, self._ffi.from_buffer(ctype, K),
                                     self._ffi.from_buffer(ctype, out)))
        return out.astype(np.float64), bound

    def set_dual_q(self, q: np.ndarray) -> None:
        """``PREFIX_set_dual``: start the next solve from the dual q (factored form, as
        :meth:`FastDualGradient.set_dual_q`)."""
        if self.variant != "factored":
            raise SolverError(f"set_dual_q needs the factored kernel, not {self.variant!r}")
        q = np.ascontiguousarray(q, dtype=self._x0.dtype)
        if q.shape != (self.problem.neq,):
            raise SolverError(f"dual of shape {q.shape}: expected ({self.problem.neq},)")
        ctype = "double[]" if self.dtype == "double" else "float[]"
        self._lib_call("set_dual")(self._ws, self._ffi.from_buffer(ctype, q))

    def dual_from_lqr(self, x0: np.ndarray, K: np.ndarray) -> None:
        """``PREFIX_dual_from_lqr``: the saturated LQR's dual from x0 as the next first dual
        (:func:`cubex_pin.embedded.arming.lqr_dual`, in C; certificate kernels only)."""
        if self._fallback is None:
            raise SolverError(f"{self.name}: dual_from_lqr needs the certificate kernel "
                              "(stop='u0' or a budget)")
        dt = self._x0.dtype
        ctype = "double[]" if self.dtype == "double" else "float[]"
        x = np.ascontiguousarray(x0, dtype=dt)
        K = np.ascontiguousarray(K, dtype=dt)
        self._lib_call("dual_from_lqr")(self._ws, self._ffi.from_buffer(ctype, x),
                                        self._ffi.from_buffer(ctype, K))

    def _lib_call(self, name: str):
        return getattr(self._lib, f"{self._prefix}_{name}")

    def set_budget(self, max_iters: int, clock=None, max_ticks: int = 0) -> None:
        """``PREFIX_set_budget``: iterations per solve (<= max_iter), and optionally a tick
        clock (a cffi ``uint32_t (*)(void)`` callback) with the ticks the iterations may take.

        Raises
        ------
        SolverError
            If the kernel refuses the budget (max_iters outside 1..max_iter).
        """
        fn = self._ffi.NULL if clock is None else clock
        if self._set_budget(self._ws, int(max_iters), fn, int(max_ticks)) != 0:
            raise SolverError(f"budget {max_iters}: expected 1 <= iterations <= "
                              f"{self.reference.max_iter}")
