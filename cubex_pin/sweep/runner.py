"""Run a sweep's runs on local worker processes or on a dask.distributed cluster.

Both runners execute the same :func:`~cubex_pin.sweep.execute.execute` on the
same (context, run) pairs and sort the rows by run index, so they give the
same table; only the wall times differ.  Library code does not print: progress
goes to a ``progress(done, total, failed)`` callback.

Local processes are started with the ``spawn`` method: a forked child of a
process that runs threads (a Dask client, a BLAS pool) can deadlock, and spawn
behaves the same on every platform.  Warnings inside the workers are not shown
(a parameter draw can make each of thousands of runs warn); what they would
say that matters for the table is in the rows (``substeps_used``, ``status``).

Dask is an optional extra, imported only for ``dask=...``:
``pip install "cubex_pin[sweep]"``.
"""

from __future__ import annotations

import multiprocessing
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Callable

from ..errors import ParameterError, SolverNotFound
from ..params import CubeParams
from .execute import Context, _message, check_settings, execute
from .runs import Run, expand
from .spec import SweepSpec

#: progress(done, total, failed): called after each finished run
Progress = Callable[[int, int, int], None]
#: task(context, run) -> row: one run's row, with ``index`` and ``status`` ("ok" or a failure);
#: a module-level function, so that it pickles to a worker process or a Dask worker
Task = Callable[[Any, Run], dict[str, Any]]

#: the most local worker processes (each holds a Pinocchio model, ~100 MB)
MAX_WORKERS = 256
#: how long to wait for a Dask scheduler to answer (s)
DASK_CONNECT_TIMEOUT_S = 20.0
DASK_HINT = 'pip install "cubex_pin[sweep]" (or: pip install "dask[distributed]")'


@dataclass
class SweepRun:
    """The rows of a finished sweep and how they were computed.

    Attributes
    ----------
    rows : list of dict
        One per run, sorted by index (:func:`~cubex_pin.sweep.execute.execute`).
    runner : str
        ``"local"`` or ``"dask"``.
    workers : int
        Worker processes (local) or the cluster's worker threads (Dask).
    wall_time_s : float
        The whole sweep's wall-clock time (s).
    """

    rows: list[dict[str, Any]]
    runner: str
    workers: int
    wall_time_s: float


def make_context(spec: SweepSpec, params: CubeParams | None = None,
                 plant: CubeParams | None = None) -> Context:
    """What every run of ``spec`` shares, with the nominal ``params`` and, when it is
    another cube, the true ``plant``."""
    params = CubeParams() if params is None else params
    return Context(system=spec.system, controller=spec.controller, solver=spec.solver,
                   duration_s=spec.duration_s, controller_params=spec.controller_params,
                   params=params.to_dict(), plant=None if plant is None else plant.to_dict(),
                   tilt_from=spec.tilt_from)


def check_workers(value: object) -> int:
    """A worker count 1 <= N <= :data:`MAX_WORKERS`."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_WORKERS:
        raise ParameterError(f"--workers {value!r}: expected an integer 1 <= N <= "
                             f"{MAX_WORKERS}")
    return value


def run_sweep(spec: SweepSpec, params: CubeParams | None = None, *, workers: int | None = None,
              dask: Any = None, progress: Progress | None = None,
              plant: CubeParams | None = None) -> SweepRun:
    """Run every run of ``spec``; the rows sorted by run index.

    Parameters
    ----------
    params : CubeParams, optional
        The nominal parameters (default: the thesis values).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``, at most the number
        of runs); 1 runs in this process.  Ignored with ``dask``.
    dask : str or distributed.Client, optional
        A scheduler address (``"tcp://host:8786"``) or a connected client: the
        runs go to that cluster instead.
    progress : callable, optional
        ``progress(done, total, failed)`` after each run.
    plant : CubeParams, optional
        The true cube, when it is not ``params`` (``cubex sweep --plant-params``): the
        runs' plants start from it (Monte-Carlo draws around it), the controllers are
        designed on ``params``.

    Raises
    ------
    SpecError
        For a setting no configuration accepts (:func:`~cubex_pin.sweep.execute.check_settings`).
    SolverNotFound
        For ``dask`` without the dask.distributed package.
    """
    context = make_context(spec, params, plant)
    check_settings(context, spec)
    return run_tasks(execute, context, expand(spec, params if plant is None else plant),
                     workers=workers, dask=dask, progress=progress)


def run_tasks(task: Task, context: Any, runs: list[Run], *, workers: int | None = None,
              dask: Any = None, progress: Progress | None = None) -> SweepRun:
    """``task(context, run)`` for every run, on local processes or Dask; rows sorted by index.

    The engine of :func:`run_sweep`, for every study of many runs (a sweep, a
    benchmark suite, a map of jumps): the same runners, the same ordering, the
    same failed row when a worker process dies, so a study gives the same table
    on any runner.

    Parameters
    ----------
    task : callable
        ``task(context, run) -> row``: a module-level function (it is pickled to the
        workers) that never raises; each row has ``index`` and ``status``.
    context : picklable
        What every run shares.
    runs : list of Run
    workers, dask, progress
        As for :func:`run_sweep`.
    """
    report = progress or (lambda done, total, failed: None)
    start = time.perf_counter()
    if dask is not None:
        rows, count = _run_dask(task, context, runs, dask, report)
        runner = "dask"
    else:
        # None is "every CPU"; any other value, 0 included, is checked as given
        count = min(check_workers((os.cpu_count() or 1) if workers is None else workers),
                    max(len(runs), 1))
        rows = _run_local(task, context, runs, count, report)
        runner = "local"
    rows.sort(key=lambda row: row["index"])
    return SweepRun(rows, runner, count, time.perf_counter() - start)


def _quiet() -> None:
    """Worker initializer: no warnings on the workers' stderr (see the module docstring)."""
    warnings.simplefilter("ignore")


def _run_local(task: Task, context: Any, runs: list[Run], workers: int,
               report: Progress) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    failed = 0
    if workers == 1:
        with warnings.catch_warnings():
            _quiet()
            for run in runs:
                rows.append(task(context, run))
                failed += rows[-1]["status"] != "ok"
                report(len(rows), len(runs), failed)
        return rows
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_quiet) as pool:
        futures = {pool.submit(task, context, run): run for run in runs}
        try:
            for future in as_completed(futures):
                rows.append(_row_of(future, futures[future]))
                failed += rows[-1]["status"] != "ok"
                report(len(rows), len(runs), failed)
        except BaseException:
            for future in futures:  # Ctrl-C: do not start the runs still queued
                future.cancel()
            raise
    return rows


def _row_of(future, run: Run) -> dict[str, Any]:
    """The row of a finished future; a failed row if its worker process died."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - e.g. BrokenProcessPool: a worker crashed
        return {"index": run.index, "point": run.point, "sample": run.sample, **run.inputs,
                "status": "failed", "error": _message(exc), "wall_time_s": None}


def _import_distributed():
    try:
        import distributed
    except ModuleNotFoundError as exc:
        raise SolverNotFound(f"--dask needs the package {exc.name!r}: {DASK_HINT}") from None
    return distributed


def _run_dask(task: Task, context: Any, runs: list[Run], dask: Any,
              report: Progress) -> tuple[list[dict[str, Any]], int]:
    """The rows computed on a dask.distributed cluster, and its worker thread count."""
    distributed = _import_distributed()
    own = isinstance(dask, str)
    if own:
        try:
            client = distributed.Client(dask, timeout=f"{DASK_CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ParameterError(f"--dask {dask!r}: cannot connect to a dask scheduler there: "
                                 f"{exc}") from None
    else:
        client = dask
    try:
        threads = sum(client.nthreads().values()) or 1
        futures = client.map(task, [context] * len(runs), runs, pure=False)
        rows: list[dict[str, Any]] = []
        failed = 0
        try:
            for _, row in distributed.as_completed(futures, with_results=True):
                rows.append(row)
                failed += row["status"] != "ok"
                report(len(rows), len(runs), failed)
        except BaseException:
            client.cancel(futures)
            raise
        return rows, threads
    finally:
        if own:
            client.close()
