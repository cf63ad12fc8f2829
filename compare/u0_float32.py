"""The u0 stop rule and the float32 kernel on `cubex compare`'s QP sequences: figures.

For each system, on the QP sequence of ``cubex compare`` (the thesis' 9.3.1 closed
loop plus the seeded random starts, driven by the reference solver), runs the fast
method (full P, warm start "previous", tol 1e-5) as

* numpy float64 (``dual-gradient-factored``) and the generated C kernel in float64 and
  float32 (``CompiledDualGradient``),
* with the thesis' stop rule ``residual`` and with ``u0`` (certified |u0 - u0*| <=
  u0_tol),

and prints a Markdown table: iterations (mean over 9.3.1, median / max over all QPs),
solves not converged, max |u0 - u0*| (A) against the reference, max certified bound,
and the number of QPs where the bound fell below the measured error (by more than the
reference's own 1e-9 A).

    python compare/u0_float32.py [--system edge|corner|both] [--u0-tol A]

Progress on stderr.  Needs a C compiler (else the C rows are skipped).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from cubex_pin.comparison import default_spec
from cubex_pin.comparison.run import build_comparison_problem
from cubex_pin.comparison.sequences import build_sequences
from cubex_pin.errors import CompilerNotFound
from cubex_pin.mpc import FastDualGradient, get_solver

#: The reference is exact to ~1e-10 A (cubex compare's cross-check): a bound below the
#: measured error by less than this is not a violation.
REFERENCE_A = 1e-9


def solvers(problem, u0_tol: float):
    """(label, factory(stop)) of the implementations measured."""
    from cubex_pin.mpc.compiled import CompiledDualGradient

    def c(dtype):
        return lambda stop: CompiledDualGradient(problem, dtype=dtype, stop=stop, u0_tol=u0_tol)

    yield "numpy float64", lambda stop: FastDualGradient(problem, "factored", stop=stop,
                                                         u0_tol=u0_tol)
    yield "C float64", c("double")
    yield "C float32", c("float")


def measure(solver, sequences) -> dict:
    its, err, bound, conv = [], [], [], []
    for seq in sequences:
        solver.reset()
        for x0, u_ref in zip(seq.x0, seq.u0_ref):
            r = solver.solve(x0)
            its.append(r.iterations)
            err.append(float(np.abs(r.u0 - u_ref).max()))
            bound.append(r.u0_bound)
            conv.append(r.converged)
    its, err, bound = np.array(its), np.array(err), np.array(bound)
    n = sequences[0].steps
    return {"mean_9_3_1": its[:n].mean(), "median": float(np.median(its)), "max": int(its.max()),
            "not_converged": int(len(conv) - sum(conv)), "max_err": err.max(),
            "max_bound": float(np.nanmax(bound)) if np.any(np.isfinite(bound)) else None,
            "violations": int(np.sum(bound < err - REFERENCE_A))}


def run(system: str, u0_tol: float) -> list[str]:
    spec = default_spec(system)
    problem = build_comparison_problem(spec)
    print(f"[{system}] reference closed loops ...", file=sys.stderr, flush=True)
    sequences, _ = build_sequences(problem, get_solver(spec.reference, problem), spec)
    steps = sum(s.steps for s in sequences)
    rows = [f"\n{system}: {steps} QPs ({sequences[0].steps} of 9.3.1 + "
            f"{len(sequences) - 1} random starts), tol {spec.tol:g}, u0_tol {u0_tol:g} A\n",
            "| implementation | stop | mean iter 9.3.1 | median | max | not converged "
            "| max abs(u0 - u0*) (A) | max bound (A) | bound < error |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    try:
        factories = list(solvers(problem, u0_tol))
    except CompilerNotFound as exc:
        print(f"[{system}] {exc}", file=sys.stderr)
        factories = []
    for label, make in factories:
        for stop in ("residual", "u0"):
            t0 = time.perf_counter()
            try:
                m = measure(make(stop), sequences)
            except CompilerNotFound as exc:
                print(f"[{system}] skipping {label}: {exc}", file=sys.stderr)
                break
            print(f"[{system}] {label} {stop}: {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr, flush=True)
            bound = "—" if m["max_bound"] is None else f"{m['max_bound']:.3g}"
            rows.append(f"| {label} | {stop} | {m['mean_9_3_1']:.3f} | {m['median']:g} | "
                        f"{m['max']} | {m['not_converged']} | {m['max_err']:.3g} | {bound} | "
                        f"{m['violations'] if stop == 'u0' else '—'} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--system", choices=("edge", "corner", "both"), default="both")
    parser.add_argument("--u0-tol", type=float, default=1e-4, metavar="A",
                        help="u0_tol of the u0 stop rule (A, default 1e-4)")
    args = parser.parse_args(argv)
    if not 0.0 < args.u0_tol < 4.0:
        parser.error(f"--u0-tol {args.u0_tol}: expected 0 < A < 4")
    for system in (("edge", "corner") if args.system == "both" else (args.system,)):
        print("\n".join(run(system, args.u0_tol)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
