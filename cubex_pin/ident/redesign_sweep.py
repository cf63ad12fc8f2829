"""What identification buys, swept: the regions of attraction of the nominal and the
identified designs on the drawn cubes.

For every case the coverage study kept (``DIR/cases/NN/`` with ``plant.toml``,
``nominal.toml`` and ``identified.toml``: :mod:`.coverage`), on the edge and on the corner,
with the LQR and the MPC, this runs the sweep

    cubex sweep --spec SPECS/SYSTEM-CONTROLLER.toml --params cases/NN/DESIGN.toml \\
                --plant-params cases/NN/plant.toml --out ...

for both designs (``nominal``, ``identified``): the plant is the drawn cube, the
controller is designed on ``--params``, every run starts at rest tilted by
``initial_tilt_deg`` from the PLANT's balance point (``tilt_from = "plant"``, so both
designs start from the same states) towards ``initial_azimuth_deg`` (corner), on the true
state (no sensors: what the model buys, not what the estimator does), for
:data:`DURATION_S` seconds.  The spec files are written to ``OUT/specs/``, so every cell of
the tables can be rerun with ``cubex sweep`` by hand; the study calls the same run
function (:func:`cubex_pin.sweep.execute.execute`) for all of them in one pool of worker
processes, instead of one pool per sweep.

Per case, system, controller and design (:func:`summarize_group`):

* ``recovered``: the runs that did not fall and ended upright, within
  :data:`RECOVERED_TILT_DEG` of the vertical (the safety layer's arming gate), of ``runs``
  (a run still falling slowly when the run ends has not reached the floor, and has not
  recovered either);
* ``roa_deg``: the largest grid tilt from which every run with this tilt or less recovered,
  in every direction (None when the smallest did not: counted as 0 in the medians);
* ``settled``: the runs the simulator calls balanced (did not fall, settled within
  0.5 deg of the controller's setpoint, held still);
* ``lean_deg``: the median over the recovered runs of the true mass centre's tilt from the
  vertical at the end: a design on the wrong balance point holds the cube leaning, on a
  steady wheel torque (the wheels accelerate; the 30 s runs of :mod:`.redesign` show where
  that ends).

A run that failed (a worker error, an unstable integration) is counted in ``failed``,
never as recovered.

Run as ``python -m cubex_pin.ident.redesign_sweep --cases DIR/cases --workers W --out OUT``
(progress on stderr): OUT/redesign_sweep.json (every row), OUT/redesign_sweep.md (the
tables), OUT/redesign_sweep.png and OUT/specs/.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

#: the systems, controllers and designs compared
SYSTEMS = ("edge", "corner")
CONTROLLERS = ("lqr", "mpc")
DESIGNS = ("nominal", "identified")
#: simulated time of every run (s): a fall from the region's edge reaches the floor within
#: 1 s, and a recovered run settles within 1 s (examples/sweeps/corner-roa.toml)
DURATION_S = 3.0
#: the initial tilts (deg): around both designs' region edge (2.5-3 deg on the corner and
#: on the edge for these cubes), with a quarter-degree resolution below it
TILTS_DEG = {"edge": (2.0, 2.25, 2.5, 2.625, 2.75, 2.875, 3.0),
             "corner": (2.0, 2.25, 2.5, 2.625, 2.75, 2.875, 3.0)}
#: the directions (deg): both signs on the edge (its one angle), eight on the corner
DIRECTIONS_DEG = {"edge": (-1.0, 1.0), "corner": tuple(float(a) for a in range(0, 360, 45))}


def _arming_tilt_deg() -> float:
    from ..hardware.safety import SafetyLimits

    return float(SafetyLimits().arm_tilt_deg)


#: a run that ends within this tilt of the vertical (deg) has recovered: the safety layer's
#: arming gate, the tilt from which it would let a balancing run start
RECOVERED_TILT_DEG = _arming_tilt_deg()


#: what the record keeps of each run's row (the sweep's full row has every setting and
#: outcome; these are the ones the figures are made of, and what a rerun is compared on)
ROW_KEYS = ("index", "initial_tilt_deg", "initial_azimuth_deg", "status", "error", "fell",
            "fall_time_s", "max_tilt_deg", "final_tilt_deg", "settling_time_s", "balanced",
            "max_abs_current_A")


def spec_text(system: str, controller: str) -> str:
    """The sweep spec of one system and controller (module docstring)."""
    tilts = ", ".join(f"{t:g}" for t in TILTS_DEG[system])
    lines = ["# What identification buys: this system's region of attraction on a drawn cube,",
             "# from its true balance point, the controller designed on --params",
             "# (python -m cubex_pin.ident.redesign_sweep wrote this file)",
             "[sweep]", f'name = "redesign-{system}-{controller}"', f'system = "{system}"',
             f'controller = "{controller}"', f"duration_s = {DURATION_S:g}",
             'tilt_from = "plant"', "", "[grid]"]
    if system == "edge":
        signed = sorted({s * t for t in TILTS_DEG[system] for s in DIRECTIONS_DEG[system]})
        lines.append("initial_tilt_deg = [" + ", ".join(f"{t:g}" for t in signed) + "]")
    else:
        lines.append(f"initial_tilt_deg = [{tilts}]")
        lines.append("initial_azimuth_deg = [" + ", ".join(
            f"{a:g}" for a in DIRECTIONS_DEG[system]) + "]")
    return "\n".join(lines) + "\n"


def write_specs(out: Path) -> dict[tuple[str, str], Path]:
    """OUT/specs/SYSTEM-CONTROLLER.toml for every system and controller."""
    folder = out / "specs"
    folder.mkdir(parents=True, exist_ok=True)
    files = {}
    for system in SYSTEMS:
        for controller in CONTROLLERS:
            path = folder / f"{system}-{controller}.toml"
            path.write_text(spec_text(system, controller), encoding="utf-8")
            files[(system, controller)] = path
    return files


def case_dirs(cases: Path) -> list[Path]:
    """The case folders of a coverage study's ``cases`` (each with the three TOML files).

    Raises
    ------
    ParameterError
        When there is none, or one lacks a file.
    """
    from ..errors import ParameterError

    dirs = sorted(p for p in Path(cases).iterdir() if p.is_dir()) if Path(cases).is_dir() else []
    if not dirs:
        raise ParameterError(f"--cases {cases}: expected the cases folder of a coverage study "
                             "(python -m cubex_pin.ident.coverage --out DIR writes DIR/cases)")
    for d in dirs:
        for name in ("plant.toml", *(f"{design}.toml" for design in DESIGNS)):
            if not (d / name).is_file():
                raise ParameterError(f"--cases {cases}: {d / name} is missing (each case needs "
                                     "plant.toml, nominal.toml and identified.toml)")
    return dirs


def _task(context: dict[str, Any], run) -> dict[str, Any]:
    """One run of one group's sweep (a :func:`cubex_pin.sweep.runner.run_tasks` task)."""
    from ..sweep.execute import execute

    key = context["key_of"][run.index]
    row = execute(context["contexts"][key], run)
    return {**row, "group": key}


def build_runs(cases: list[Path], specs: dict[tuple[str, str], Path]
               ) -> tuple[dict[str, Any], list, dict[str, dict[str, Any]]]:
    """The pool's context, its runs (renumbered across groups) and each group's inputs."""
    from dataclasses import replace

    from ..plausibility import load_params_and_warn
    from ..sweep.runner import make_context
    from ..sweep.runs import expand
    from ..sweep.spec import load_spec

    contexts: dict[str, Any] = {}
    key_of: list[str] = []
    runs: list = []
    groups: dict[str, dict[str, Any]] = {}
    loaded: dict[Path, Any] = {}

    def params(path: Path):
        if path not in loaded:
            loaded[path] = load_params_and_warn(str(path))
        return loaded[path]

    for case in cases:
        plant = params(case / "plant.toml")
        for (system, controller), spec_file in specs.items():
            spec = load_spec(spec_file)
            for design in DESIGNS:
                key = f"{case.name}/{system}/{controller}/{design}"
                design_file = case / f"{design}.toml"
                contexts[key] = make_context(spec, params(design_file), plant)
                groups[key] = {"case": case.name, "system": system, "controller": controller,
                               "design": design, "command": (
                                   f"cubex sweep --spec {spec_file} --params {design_file} "
                                   f"--plant-params {case / 'plant.toml'} --out OUT")}
                for run in expand(spec, plant):
                    key_of.append(key)
                    runs.append(replace(run, index=len(runs)))
    return {"contexts": contexts, "key_of": key_of}, runs, groups


def _recovered(row: dict[str, Any]) -> bool:
    return not row["fell"] and abs(row["final_tilt_deg"]) <= RECOVERED_TILT_DEG


def summarize_group(rows: list[dict[str, Any]], system: str) -> dict[str, Any]:
    """One group's figures (module docstring) from its rows."""
    ok = [r for r in rows if r["status"] == "ok"]
    recovered = [r for r in ok if _recovered(r)]
    roa = None
    for tilt in TILTS_DEG[system]:
        at = [r for r in rows if abs(abs(r["initial_tilt_deg"]) - tilt) < 1e-9]
        if at and all(r["status"] == "ok" and _recovered(r) for r in at):
            roa = tilt
        else:
            break
    return {"runs": len(rows), "failed": len(rows) - len(ok), "recovered": len(recovered),
            "roa_deg": roa, "settled": sum(bool(r.get("balanced")) for r in ok),
            "lean_deg": float(np.median([r["final_tilt_deg"] for r in recovered]))
            if recovered else None}


def summarize(groups: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per system, controller and design over the cases: the totals, the median region and
    lean, and the cases where the identified design's region is smaller or larger."""
    out: dict[str, Any] = {}
    for system in SYSTEMS:
        for controller in CONTROLLERS:
            per: dict[str, Any] = {}
            for design in DESIGNS:
                g = [v["result"] for v in groups.values() if v["system"] == system
                     and v["controller"] == controller and v["design"] == design]
                roas = [0.0 if x["roa_deg"] is None else x["roa_deg"] for x in g]
                leans = [x["lean_deg"] for x in g if x["lean_deg"] is not None]
                per[design] = {
                    "cases": len(g), "runs": sum(x["runs"] for x in g),
                    "failed": sum(x["failed"] for x in g),
                    "recovered": sum(x["recovered"] for x in g),
                    "settled": sum(x["settled"] for x in g),
                    "median_roa_deg": float(np.median(roas)) if roas else None,
                    "no_region_cases": sum(x["roa_deg"] is None for x in g),
                    "median_lean_deg": float(np.median(leans)) if leans else None,
                    "max_lean_deg": max(leans) if leans else None}
            pairs = {}
            for v in groups.values():
                if v["system"] == system and v["controller"] == controller:
                    pairs.setdefault(v["case"], {})[v["design"]] = v["result"]["roa_deg"]
            per["identified_region_larger"] = sorted(
                c for c, p in pairs.items() if (p.get("identified") or 0) > (p.get("nominal") or 0))
            per["identified_region_smaller"] = sorted(
                c for c, p in pairs.items() if (p.get("identified") or 0) < (p.get("nominal") or 0))
            out[f"{system}/{controller}"] = per
    return out


def markdown(summary: dict[str, Any], groups: dict[str, dict[str, Any]], command: str) -> str:
    """redesign_sweep.md: the totals and the per-case regions and leans."""
    def fmt(v, f):
        return "" if v is None else format(v, f)

    cases = sorted({v["case"] for v in groups.values()})
    lines = ["# The redesigned controllers' regions of attraction on the drawn cubes", "",
             f"Command: `{command}`", "",
             f"Every run: {DURATION_S:g} s at rest from a tilt away from the plant's true "
             "balance point, on the true state; the controller designed on the nominal or "
             "on the identified cube (`cubex sweep --spec specs/SYSTEM-CONTROLLER.toml "
             "--params cases/NN/DESIGN.toml --plant-params cases/NN/plant.toml`).", "",
             f"Recovered: did not fall and ended within {RECOVERED_TILT_DEG:g}° of the vertical "
             "(the safety layer's arming gate); settled: the simulator's verdict balanced "
             "(within 0.5° of the controller's setpoint, held still); region: the largest tilt "
             "from which every direction recovered (0 when the smallest did not); lean: the "
             "true mass centre's tilt from the vertical at the end, median over the recovered "
             "runs.", "",
             "| system | controller | design | recovered | settled | failed | median region "
             "(deg) | cases without a region | median lean (deg) | largest lean (deg) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for key, per in summary.items():
        system, controller = key.split("/")
        for design in DESIGNS:
            d = per[design]
            lines.append(f"| {system} | {controller} | {design} | {d['recovered']} / "
                         f"{d['runs']} | {d['settled']} / {d['runs']} | {d['failed']} | "
                         f"{fmt(d['median_roa_deg'], 'g')} | {d['no_region_cases']} | "
                         f"{fmt(d['median_lean_deg'], '.3f')} | {fmt(d['max_lean_deg'], '.3f')} |")
    lines += ["", "Per case: region (deg) and lean (deg), nominal → identified:", "",
              "| case | " + " | ".join(summary) + " |", "|---|" + "---|" * len(summary)]
    for case in cases:
        cells = []
        for key in summary:
            system, controller = key.split("/")
            r = {d: groups[f"{case}/{system}/{controller}/{d}"]["result"] for d in DESIGNS}
            cells.append(" → ".join(f"{fmt(r[d]['roa_deg'], 'g') or 'none'}, "
                                    f"{fmt(r[d]['lean_deg'], '.3f')}" for d in DESIGNS))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(groups: dict[str, dict[str, Any]], path: Path) -> Path:
    """redesign_sweep.png: per system and controller, each case's region and lean, nominal
    against identified."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [(s, c) for s in SYSTEMS for c in CONTROLLERS]
    fig, axes = plt.subplots(2, len(keys), figsize=(12.0, 5.6), squeeze=False)
    for j, (system, controller) in enumerate(keys):
        cases = sorted({v["case"] for v in groups.values()})
        x = np.arange(len(cases))
        for k, (design, color) in enumerate((("nominal", "tab:red"),
                                             ("identified", "tab:blue"))):
            res = [groups[f"{c}/{system}/{controller}/{design}"]["result"] for c in cases]
            roa = [np.nan if r["roa_deg"] is None else r["roa_deg"] for r in res]
            lean = [np.nan if r["lean_deg"] is None else r["lean_deg"] for r in res]
            axes[0, j].bar(x + (k - 0.5) * 0.4, roa, 0.4, color=color, label=design)
            axes[1, j].bar(x + (k - 0.5) * 0.4, lean, 0.4, color=color, label=design)
        axes[0, j].set_title(f"{system}, {controller}", fontsize=9)
        axes[0, j].set_ylim(0.0, max(TILTS_DEG[system]) * 1.1)
        axes[1, j].set_yscale("log")
        for row in (0, 1):
            axes[row, j].set_xticks(x, cases, fontsize=7)
        axes[1, j].set_xlabel("drawn cube", fontsize=8)
    axes[0, 0].set_ylabel("region: every direction\nrecovers up to (deg)", fontsize=8)
    axes[1, 0].set_ylabel("lean at the end (deg)", fontsize=8)
    axes[0, -1].legend(fontsize=7, loc="lower right")
    fig.suptitle("Designed on the nominal cube (red) or on what cubex identify found "
                 "(blue), on the drawn cube itself", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def study(cases: Path, out: Path, workers: int, progress=None) -> dict[str, Any]:
    """Run every group's sweep (module docstring); write and return the record."""
    from ..sweep.runner import run_tasks

    out.mkdir(parents=True, exist_ok=True)
    dirs = case_dirs(cases)
    specs = write_specs(out)
    context, runs, groups = build_runs(dirs, specs)
    result = run_tasks(_task, context, runs, workers=workers, progress=progress)
    by_group: dict[str, list[dict[str, Any]]] = {}
    for row in result.rows:
        by_group.setdefault(row.get("group") or context["key_of"][row["index"]], []).append(row)
    for key, info in groups.items():
        info["rows"] = [{k: row.get(k) for k in ROW_KEYS if k in row}
                        for row in by_group.get(key, [])]
        info["result"] = summarize_group(info["rows"], info["system"])
    return {"summary": summarize(groups), "groups": groups,
            "runs": len(runs), "wall_time_s": result.wall_time_s, "workers": result.workers}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cubex_pin.ident.redesign_sweep")
    parser.add_argument("--cases", required=True,
                        help="the cases folder of a coverage study (DIR/cases)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from ..errors import CubexError
    from ..sweep.runner import check_workers

    try:  # before any work: run_tasks would take 0 for "every CPU"
        check_workers(args.workers)
    except CubexError as exc:
        parser.error(str(exc))

    def progress(done, total, failed):
        if done == total or done % max(total // 20, 1) == 0:
            print(f"redesign sweep: {done}/{total} runs ({failed} failed)", file=sys.stderr,
                  flush=True)

    out = Path(args.out)
    try:
        record = study(Path(args.cases), out, args.workers, progress)
    except CubexError as exc:
        print(f"redesign sweep: error: {exc}", file=sys.stderr)
        return 2
    record["command"] = (f"python -m cubex_pin.ident.redesign_sweep --cases {args.cases} "
                         f"--workers {args.workers} --out {args.out}")
    print(write(record, out))
    return 0


def write(record: dict[str, Any], out: Path) -> str:
    """OUT/redesign_sweep.json, .md and .png of a study's record (its summaries computed
    again from its rows, so a changed definition needs no rerun); the markdown."""
    for info in record["groups"].values():
        info["rows"] = [{k: row.get(k) for k in ROW_KEYS if k in row} for row in info["rows"]]
        info["result"] = summarize_group(info["rows"], info["system"])
    record["summary"] = summarize(record["groups"])
    (out / "redesign_sweep.json").write_text(json.dumps(record, default=float) + "\n")
    text = markdown(record["summary"], record["groups"], record["command"])
    (out / "redesign_sweep.md").write_text(text)
    figure(record["groups"], out / "redesign_sweep.png")
    return text


__all__ = ["CONTROLLERS", "DESIGNS", "DIRECTIONS_DEG", "DURATION_S", "RECOVERED_TILT_DEG",
           "ROW_KEYS", "SYSTEMS", "TILTS_DEG",
           "build_runs", "case_dirs", "figure", "markdown", "spec_text", "study",
           "summarize", "summarize_group", "write", "write_specs"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
