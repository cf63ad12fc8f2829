"""``cubex sweep``: a grid or Monte-Carlo set of closed-loop simulations from a TOML spec.

Writes DIR/sweep.csv and DIR/sweep.json (the spec, one row per run, the
summary), DIR/timing.csv (each run's wall time) and the PNG figures that fit
the spec's axes; a progress bar on stderr.  The spec format is documented in
:mod:`cubex_pin.sweep.spec`; examples are in examples/sweeps/.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from .. import validate
from ..errors import ParameterError
from ..plausibility import load_params_and_warn
from ..sweep.output import TABLE_FILES, summarize, write_outputs
from ..sweep.plots import PLOT_FILES, plot_all
from ..sweep.runner import check_workers, make_context, run_sweep
from ..sweep.execute import check_settings
from ..sweep.spec import load_spec
from . import connect_dask, inputs_checked

#: every file `cubex sweep` may write into --out
SWEEP_FILES = (*TABLE_FILES, *PLOT_FILES)
#: width of the progress bar (characters)
BAR_WIDTH = 30


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep", help="many closed-loop simulations: a grid or Monte-Carlo set, in parallel",
        description="Run the closed-loop simulations of a sweep spec (a grid of settings, "
                    "or seeded Monte-Carlo draws of parameters) on local worker processes "
                    "or a Dask cluster; write sweep.csv, sweep.json, timing.csv and plots.",
        epilog="spec format: see cubex_pin/sweep/spec.py; examples in examples/sweeps/")
    parser.add_argument("--spec", required=True, metavar="FILE", help="sweep spec (TOML)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory: new, empty, or an earlier `cubex sweep` "
                             "output, whose files are replaced")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local worker processes (default: the number of CPUs)")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help="run on this dask.distributed scheduler (tcp://host:8786) "
                             "instead of local processes (pip install \"cubex_pin[sweep]\")")
    parser.add_argument("--params", metavar="FILE",
                        help="TOML parameter file: the nominal cube, which the controllers "
                             "are designed on (default: thesis values)")
    parser.add_argument("--plant-params", metavar="FILE",
                        help="TOML parameter file: the true cube the runs simulate, when it "
                             "is not --params (e.g. a drawn cube, --params what `cubex "
                             "identify` made of it); the spec's changes apply to it")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.set_defaults(func=run)


class ProgressBar:
    """``[#####-----] done/total runs, failed, elapsed, left`` on stderr.

    On a terminal one line is redrawn; otherwise (a log file) a line is printed
    at every tenth of the runs.
    """

    def __init__(self, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.start = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last_tenth = -1

    def __call__(self, done: int, total: int, failed: int) -> None:
        tenth = 10 * done // max(total, 1)
        if not self.tty and tenth == self.last_tenth and done != total:
            return
        self.last_tenth = tenth
        elapsed = time.perf_counter() - self.start
        left = elapsed / done * (total - done) if done else float("nan")
        fill = BAR_WIDTH * done // max(total, 1)
        line = (f"cubex sweep: [{'#' * fill}{'-' * (BAR_WIDTH - fill)}] {done}/{total} runs"
                + (f", {failed} failed" if failed else "")
                + f", {elapsed:.0f} s elapsed" + (f", ~{left:.0f} s left" if done < total else ""))
        end = "\n" if (not self.tty or done == total) else ""
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def run(args: argparse.Namespace) -> int:
    with inputs_checked():
        spec = load_spec(args.spec)
        params = load_params_and_warn(args.params)
        plant = None if args.plant_params is None else load_params_and_warn(args.plant_params)
        if plant is not None and spec.system == "free":
            raise ParameterError(f"--plant-params {args.plant_params}: applies to the "
                                 "balancing systems ('corner', 'edge'), not to a jump sweep "
                                 "(system 'free')")
        if plant is not None and spec.controller_params == "plant":
            raise ParameterError(f"--plant-params {args.plant_params} with controller_params "
                                 "= 'plant' would ignore --params: expected "
                                 "controller_params = 'nominal' (design on --params)")
        check_settings(make_context(spec, params, plant), spec)
        workers = None if args.workers is None else check_workers(args.workers)
        if args.workers is not None and args.dask is not None:
            raise ParameterError("--workers applies to local processes: with --dask "
                                          "the cluster's workers run the sweep")
        out = validate.output_dir(args.out, "sweep", SWEEP_FILES)
        with out:  # the scheduler, before the first progress line (a refusal leaves no --out)
            client = None if args.dask is None else connect_dask(args.dask)
    try:
        with out:
            print(f"cubex sweep: {spec.name}: {spec.n_runs} runs of {spec.duration_s:g} s "
                  f"({spec.system}, controller {spec.controller}) on "
                  + (f"dask {args.dask}" if args.dask else
                     f"{workers or os.cpu_count()} local worker process(es)"),
                  file=sys.stderr)
            result = run_sweep(spec, params, workers=workers, dask=client,
                               progress=ProgressBar(), plant=plant)
            note = out.clear_stale()
            timing = {"runner": result.runner, "workers": result.workers,
                      "wall_time_s": result.wall_time_s,
                      "run_wall_time_s_total": sum(r.get("wall_time_s") or 0.0
                                                   for r in result.rows)}
            written = write_outputs(out.path, spec, result.rows, timing,
                                    {"params": args.params, "plant_params": args.plant_params})
            if not args.no_plots:
                written += [p.name for p in plot_all(spec, result.rows, out.path)]
    finally:
        if client is not None:
            client.close()
    if note:
        print(f"cubex: note: {note}", file=sys.stderr)
    s = summarize(result.rows)
    plural = "s" if result.workers > 1 else ""
    print(f"cubex sweep: {spec.name}: {s['runs']} runs in {result.wall_time_s:.1f} s "
          f"({result.runner}, {result.workers} worker{plural}): {s['ok']} upright "
          f"({s['balanced']} balanced), {s['fell']} fell, {s['failed']} failed"
          + (f" ({s['failed_integration']} integration)" if s["failed_integration"] else "")
          + (f"; COG finder converged in {s['cog_converged']}" if "cog_converged" in s else ""))
    print(f"  wrote {', '.join(written)} to {out.path}")
    return 0
