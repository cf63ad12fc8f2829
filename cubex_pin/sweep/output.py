"""The files of a sweep: the table (sweep.csv, sweep.json), the wall times (timing.csv).

``sweep.csv`` and the ``rows`` of ``sweep.json`` hold what a run computed and
nothing about how it was computed, so a sweep on local processes and on a Dask
cluster writes byte-identical ``sweep.csv`` files.  The wall time of each run
is in ``timing.csv`` (index, wall_time_s), the runner and the totals in
``sweep.json``'s ``timing``.

CSV cells: empty for None (a run that failed, a settling time that never came),
``true``/``false`` for booleans, numbers in Python's shortest round-trip form
(``repr``), vectors as space-separated numbers (``2.0 -2.0 0.0``).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from ..jsonable import jsonable
from .execute import OUTCOMES
from .spec import SweepSpec

#: the table files every sweep writes (the plots are listed in sweep.plots)
TABLE_FILES: tuple[str, ...] = ("sweep.csv", "sweep.json", "timing.csv")
#: columns that say how a row was computed, kept out of the table
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s",)


def columns(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[str]:
    """The table's columns: run, inputs, status, outcomes, then any ``cog_*`` outcomes."""
    head = ["index", "point"] + (["sample"] if spec.mode == "monte-carlo" else [])
    inputs = list(spec.grid) + sorted(spec.uncertainty)
    if spec.system == "free":
        from ..jump.study import JUMP_OUTCOMES

        return head + inputs + ["status", "error", *JUMP_OUTCOMES]
    cog = sorted({k for row in rows for k in row if k.startswith("cog_")} - set(inputs))
    return head + inputs + ["status", "error", *OUTCOMES, *cog]


def cell(value: Any) -> str:
    """One CSV cell (see the module docstring)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return " ".join(cell(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def table_csv(spec: SweepSpec, rows: list[dict[str, Any]]) -> str:
    """sweep.csv's text."""
    names = columns(spec, rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        writer.writerow([cell(row.get(name)) for name in names])
    return buffer.getvalue()


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts of the outcomes.

    ``ok``: completed and upright at the end; ``fell``: completed and fell;
    ``failed``: raised (``failed_integration`` of them: an unstable step);
    ``balanced``: upright, settled and every solve converged; ``cog_converged``:
    runs whose COG finder converged (only when a finder ran).
    """
    done = [r for r in rows if r["status"] == "ok"]
    summary = {"runs": len(rows), "ok": sum(not r.get("fell") for r in done),
               "fell": sum(bool(r.get("fell")) for r in done),
               "failed": len(rows) - len(done),
               "failed_integration": sum(r["status"] == "failed: integration" for r in rows),
               "balanced": sum(bool(r.get("balanced")) for r in done)}
    if any("cog_converged" in r for r in rows):
        summary["cog_converged"] = sum(bool(r.get("cog_converged")) for r in done)
    if any("success" in r for r in rows):  # a jump sweep: fell = failed, balanced = jumped
        summary["jumped"] = sum(bool(r.get("success")) for r in done)
    return summary


def write_outputs(out: Path, spec: SweepSpec, rows: list[dict[str, Any]],
                  timing: dict[str, Any], cubes: dict[str, str | None] | None = None
                  ) -> list[str]:
    """Write sweep.csv, sweep.json and timing.csv into ``out``; the names written.

    Parameters
    ----------
    timing : dict
        How the sweep ran (runner, workers, wall time), for sweep.json.
    cubes : dict, optional
        The parameter files the sweep read (``params``, ``plant_params``; None for the
        thesis values or the same cube), for sweep.json.
    """
    (out / "sweep.csv").write_text(table_csv(spec, rows), encoding="utf-8")
    names = columns(spec, rows)
    table = [{name: row.get(name) for name in names} for row in rows]
    record = {"spec": spec.echo(), "summary": summarize(rows), "columns": names,
              "rows": table, "timing": timing}
    if cubes is not None:
        record["cubes"] = cubes
    (out / "sweep.json").write_text(json.dumps(jsonable(record), indent=1, allow_nan=False)
                                    + "\n", encoding="utf-8")
    with (out / "timing.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["index", *TIMING_COLUMNS])
        for row in rows:
            writer.writerow([row["index"], *(cell(row.get(c)) for c in TIMING_COLUMNS)])
    return list(TABLE_FILES)
