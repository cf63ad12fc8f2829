"""Does ``cubex identify`` find a truth it does not know, within its stated intervals?

For each case: a plant drawn away from the nominal cube (:func:`drawn_plant`: masses,
inertias, b, k_t and a mass-centre offset), its own sensor seed (noise, biases, drift),
the four experiments run on the virtual cube through the whole serial path (``cubex run
--experiment NAME --backend virtual --lockstep --plant-params PLANT.toml``), ``cubex
identify`` on the logs with the plant's k_t and mass supplied (a bench-measured k_t and a
scale, as a builder would), and every identified parameter compared with the truth
(:func:`truth_values`).  The coverage of the 95 % intervals over many cases and
parameters should be 95 %; :func:`summarize` counts it per parameter and overall.

Directions are compared in the calibrated IMU frame, the frame the estimator and every
controller use: identified from the accelerometers, the balance point carries the
calibration's residual mounting error (0.002-0.010 deg on the virtual cube), which is far
below what a controller notices and far above the statistical intervals (~0.001 deg):
:func:`calibrated_frame` gives the rotation M with f_calibrated = M f_B.

With ``--redesign`` each case then balances its plant with the controllers designed on
the nominal and on the identified cube (:mod:`.redesign`): what identification buys.

Run as ``python -m cubex_pin.ident.coverage --cases N --workers W --out DIR [--redesign]``
(progress on stderr): DIR/coverage.json (every case's rows), DIR/coverage.md (the
tables), DIR/coverage.png (every interval's normalized error) and DIR/cases/NN/ (each
case's plant.toml and identified.toml, to rerun a case by hand).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..params import CubeParams
from ..sensor_params import SensorParams, load_sensor_params, rotation_zyx_deg
from ..tomlfile import write_toml
from .regressors import truth_base_parameters

#: relative standard deviations of the drawn plants' parameters (normal, clipped at 3 sigma)
DRAW_RELATIVE = {"m_total": 0.05, "m_w": 0.05, "I_c0": 0.10, "I_wz": 0.05, "I_w0": 0.05,
                 "b": 0.20, "k_t": 0.05}
#: standard deviation of each component of the drawn mass-centre offset (m)
OFFSET_STD_M = 0.001
#: the draws' seed (case i uses SeedSequence(SEED, spawn_key=(i,)))
SEED = 20
#: the experiments every case runs
EXPERIMENTS = ("spin-coast", "edge-multisine", "corner-rest", "corner-multisine")


def drawn_plant(case: int, nominal: CubeParams | None = None) -> CubeParams:
    """Case ``case``'s plant: the nominal cube with the module's draws."""
    nominal = CubeParams() if nominal is None else nominal
    rng = np.random.default_rng(np.random.SeedSequence(SEED, spawn_key=(case,)))
    changes = {}
    for key in sorted(DRAW_RELATIVE):
        z = float(np.clip(rng.standard_normal(), -3.0, 3.0))
        changes[key] = getattr(nominal, key) * (1.0 + DRAW_RELATIVE[key] * z)
    offset = np.clip(rng.standard_normal(3), -3.0, 3.0) * OFFSET_STD_M
    return nominal.replace(**changes, cog_offset=tuple(float(v) for v in offset))


def calibrated_frame(sensors: SensorParams) -> np.ndarray:
    """M with f_calibrated = M f_B: the fused mounting the virtual cube's start-up procedure
    (:func:`~cubex_pin.sim.calibration_run.calibrate_simulated`, as ``cubex run`` runs it)
    estimates, against the true one: M = sum_i w_i R̂_i R_i^T."""
    from ..sim.calibration_run import calibrate_simulated

    result = calibrate_simulated(sensors, seed=sensors.seed)
    truth = [rotation_zyx_deg(a) for a in sensors.imu_rotations_deg]
    return sum(w * imu.rotation @ R.T for w, imu, R in
               zip(result.fusion_weights, result.imus, truth))


def truth_values(plant: CubeParams, M: np.ndarray, coulomb_Nm: float = 0.0) -> dict[str, float]:
    """The plant's value of every parameter ``cubex identify`` reports (its names)."""
    t = truth_base_parameters(plant)
    k_t = plant.k_t
    from ..kane import KaneCube
    from ..kinematics import equilibrium_euler

    kane = KaneCube(plant)
    c = M @ kane.first_moment
    I3 = M @ kane.I_3D @ M.T
    c_edge = M @ np.array([0.0, kane.first_moment[1], kane.first_moment[2]])
    E0 = equilibrium_euler(c)
    out = {"k_t/I_wz": t["alpha"], "b/I_wz": t["beta"], "tau_c/I_wz": coulomb_Nm / plant.I_wz,
           "I_wz/k_t": plant.I_wz / k_t, "b/k_t": plant.b / k_t, "I_wz": plant.I_wz,
           "b": plant.b, "tau_c": coulomb_Nm, "V_bat/R": t["V_over_R"], "k_w/R": t["kw_over_R"],
           "back_emf_speed": t["back_emf_speed"], "k_w": plant.k_w, "R": plant.R,
           "I_2D": float(I3[0, 0]), "c_y_edge": float(c_edge[1]), "c_z_edge": float(c_edge[2]),
           "theta_balance_edge": float(math.atan2(c_edge[1], c_edge[2])),
           "gravity_stiffness_edge": plant.g * float(math.hypot(c_edge[1], c_edge[2])),
           "c_x": float(c[0]), "c_y": float(c[1]), "c_z": float(c[2]),
           "theta_balance_corner": float(E0[1]), "psi_balance_corner": float(E0[2])}
    for name, (i, j) in (("xx", (0, 0)), ("yy", (1, 1)), ("zz", (2, 2)), ("xy", (0, 1)),
                         ("xz", (0, 2)), ("yz", (1, 2))):
        out[f"I_3D_{name}"] = float(I3[i, j])
    for name in [n for n in out if n.startswith(("I_3D_", "c_", "I_2D", "gravity_stiffness"))]:
        out[f"{name}/k_t"] = out[name] / k_t
    return out


def _cubex(argv: list[str]) -> int:
    """``cubex ARGV`` in its own process, as a user runs it (the library imports no
    command, so the study drives the CLI from outside); its exit status."""
    return subprocess.run([sys.executable, "-m", "cubex_pin", *argv],
                          stdout=subprocess.DEVNULL).returncode


def run_case(context: dict, run) -> dict[str, Any]:
    """One case (module docstring), as a :func:`cubex_pin.sweep.runner.run_tasks` task."""
    case = run.index
    start = time.perf_counter()
    row: dict[str, Any] = {"index": case, "status": "ok"}
    with tempfile.TemporaryDirectory(prefix=f"cubex-ident-{case}-") as tmp:
        tmp = Path(tmp)
        plant = drawn_plant(case)
        seed = 1000 + case
        nominal_file = write_toml(tmp / "nominal.toml", {**CubeParams().to_dict(),
                                                         "sensors": {"seed": seed}})
        # the sensors exactly as `cubex run` reads them (placed in the nominal cube)
        sensors = load_sensor_params(nominal_file, cube=CubeParams())
        plant_file = write_toml(tmp / "plant.toml", plant.to_dict())
        logs = []
        for name in context.get("experiments", EXPERIMENTS):
            log = tmp / f"{name}.mcap"
            status = _cubex(["run", "--backend", "virtual", "--experiment", name, "--lockstep",
                           "--quiet", "--params", str(nominal_file), "--plant-params",
                           str(plant_file), "--log", str(log), "--out", str(tmp / name)])
            if status != 0:
                return {**row, "status": f"cubex run --experiment {name} failed ({status})"}
            logs += ["--log", str(log)]
        status = _cubex(["identify", *logs, "--params", str(nominal_file), "--k-t",
                       repr(plant.k_t), "--mass", repr(plant.m_total), "--out",
                       str(tmp / "id")])
        if status != 0:
            return {**row, "status": f"cubex identify failed ({status})"}
        report = json.loads((tmp / "id" / "identify.json").read_text())
        keep = context.get("keep")
        if keep:
            case_dir = Path(keep) / f"{case:02d}"
            case_dir.mkdir(parents=True, exist_ok=True)
            for name, src in (("plant.toml", plant_file), ("nominal.toml", nominal_file),
                              ("identified.toml", tmp / "id" / "identified.toml")):
                (case_dir / name).write_bytes(Path(src).read_bytes())
        if context.get("redesign"):
            from .redesign import compare_designs

            row["redesign"] = compare_designs(
                _cubex, tmp, plant_file, {"nominal": nominal_file,
                                          "identified": tmp / "id" / "identified.toml"},
                duration_s=context.get("duration_s", 30.0))
    truth = truth_values(plant, calibrated_frame(sensors))
    checks = {}
    for name, entry in report["parameters"].items():
        if name not in truth:
            continue
        if not entry.get("identifiable"):
            checks[name] = {"identifiable": False, "reason": entry.get("reason")}
            continue
        lo, hi = entry["ci95"]
        value = truth[name]
        checks[name] = {"estimate": entry["estimate"], "std_error": entry["std_error"],
                        "ci95": [lo, hi], "truth": value, "inside": bool(lo <= value <= hi),
                        "z": (entry["estimate"] - value) / entry["std_error"]
                        if entry["std_error"] > 0 else None}
    return {**row, "plant": {k: plant.to_dict()[k] for k in (*DRAW_RELATIVE, "cog_offset")},
            "sensor_seed": sensors.seed, "checks": checks,
            "wall_time_s": time.perf_counter() - start}


def summarize(rows: list[dict]) -> dict[str, Any]:
    """Coverage per parameter and overall, over the cases that ran; per parameter also the
    RMS of the normalized errors z = (estimate - truth)/std_error (about 1 when the stated
    standard errors are right)."""
    per: dict[str, list[bool]] = {}
    zs: dict[str, list[float]] = {}
    not_ident: dict[str, int] = {}
    for row in rows:
        for name, c in row.get("checks", {}).items():
            if "inside" in c:
                per.setdefault(name, []).append(c["inside"])
                if c.get("z") is not None:
                    zs.setdefault(name, []).append(float(c["z"]))
            else:
                not_ident[name] = not_ident.get(name, 0) + 1
    total = [v for vs in per.values() for v in vs]
    return {"cases": sum(r["status"] == "ok" for r in rows), "failed_cases":
            [r for r in rows if r["status"] != "ok"],
            "checks": len(total), "inside": int(sum(total)),
            "coverage": (sum(total) / len(total)) if total else None,
            "per_parameter": {n: {"inside": int(sum(v)), "of": len(v),
                                  "rms_z": float(np.sqrt(np.mean(np.square(zs[n]))))
                                  if zs.get(n) else None} for n, v in per.items()},
            "not_identifiable": not_ident}


def markdown(summary: dict, command: str, redesign: dict | None = None,
             rows: list[dict] | None = None) -> str:
    """coverage.md: the coverage table (and the redesign's, when it ran)."""
    lines = [f"# Identification coverage: {summary['cases']} drawn cubes", "",
             f"Command: `{command}`", "",
             f"95 % intervals containing the truth: {summary['inside']} of {summary['checks']}"
             f" ({100 * (summary['coverage'] or 0):.1f} %)", "",
             "| parameter | inside / cases | RMS of (estimate - truth)/std. error |",
             "|---|---|---|"]
    for name, v in sorted(summary["per_parameter"].items()):
        z = "" if v["rms_z"] is None else f"{v['rms_z']:.2f}"
        lines.append(f"| {name} | {v['inside']} / {v['of']} | {z} |")
    if summary["failed_cases"]:
        lines += ["", "Failed cases: " + "; ".join(f"{r['index']}: {r['status']}"
                                                   for r in summary["failed_cases"])]
    if redesign:
        from .redesign import offset_mm

        lines += ["", "## The controller redesigned from the identified model", "",
                  "Each drawn cube balanced on its corner for 30 s (`cubex run --backend "
                  "virtual --lockstep --plant-params plant.toml`), the controller designed on "
                  "the nominal cube (`--params nominal.toml`) or on the identified one "
                  "(`--params identified.toml`).", "",
                  "| controller | design | balanced 30 s | median held (s) | shortest (s) "
                  "| median current RMS (A) | median wheel drift (rad/s^2) | stops |",
                  "|---|---|---|---|---|---|---|---|"]

        def fmt(v, f):
            return "" if v is None else format(v, f)

        for controller, per in redesign.items():
            for design in ("nominal", "identified"):
                d = per[design]
                lines.append(f"| {controller} | {design} | {d['balanced']} / {d['runs']} | "
                             f"{fmt(d['median_held_s'], '.1f')} | {fmt(d['min_held_s'], '.1f')} "
                             f"| {fmt(d['median_current_rms_A'], '.3f')} | "
                             f"{fmt(d['median_wheel_drift_rad_s2'], '.2f')} | "
                             f"{', '.join(d['stops'])} |")
        if rows:
            lines += ["", "Per case (held s; current RMS A when it balanced):", "",
                      "| case | offset (mm) | " + " | ".join(
                          f"{c} {d}" for c in redesign for d in ("nominal", "identified"))
                      + " |", "|---|---|" + "---|" * (2 * len(redesign))]
            for row in rows:
                if not row.get("redesign"):
                    continue
                cells = []
                for c in redesign:
                    for d in ("nominal", "identified"):
                        x = row["redesign"][c][d]
                        if "error" in x:
                            cells.append("error")
                        elif x["balanced"]:
                            cells.append(f"{x['held_s']:.0f} s, {x['current_rms_A']:.3f} A")
                        else:
                            cells.append(f"{x['held_s']:.1f} s ({x['stop']})")
                lines.append(f"| {row['index']} | {offset_mm(row['plant']):.2f} | "
                             + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> Path:
    """coverage.png: every case's z = (estimate - truth)/std_error per parameter, with the
    95 % band (|z| <= 1.96, the t quantiles of the fits are at most a few % wider)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({n for r in rows for n, c in r.get("checks", {}).items()
                    if c.get("z") is not None and not n.endswith("/k_t")})
    fig, ax = plt.subplots(figsize=(11.0, 4.2))
    for j, name in enumerate(names):
        z = [r["checks"][name]["z"] for r in rows if name in r.get("checks", {})
             and r["checks"][name].get("z") is not None]
        inside = [r["checks"][name]["inside"] for r in rows if name in r.get("checks", {})
                  and r["checks"][name].get("z") is not None]
        x = j + np.linspace(-0.25, 0.25, len(z)) if len(z) > 1 else np.array([j])
        ax.scatter(x, z, s=10, c=["tab:blue" if i else "tab:red" for i in inside])
    ax.axhspan(-1.96, 1.96, color="0.9", zorder=0)
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xticks(range(len(names)), names, rotation=70, fontsize=7)
    ax.set_ylabel("(estimate - truth) / std. error")
    cases = sum(r["status"] == "ok" for r in rows)
    ax.set_title(f"cubex identify on {cases} drawn virtual cubes: each dot a case, red "
                 "outside its 95 % interval (ratios /k_t omitted: the same z)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    from ..errors import ParameterError
    from ..sweep.runner import Run, check_workers, run_tasks
    from .redesign import summarize as summarize_redesign

    parser = argparse.ArgumentParser(prog="python -m cubex_pin.ident.coverage")
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    parser.add_argument("--redesign", action="store_true",
                        help="balance each plant with the nominal and the identified design")
    args = parser.parse_args(argv)
    if args.cases < 1:
        parser.error(f"--cases {args.cases}: expected at least 1")
    try:  # before any work: run_tasks would take 0 for "every CPU"
        check_workers(args.workers)
    except ParameterError as exc:
        parser.error(str(exc))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [Run(i, i, None) for i in range(args.cases)]

    def progress(done, total, failed):
        print(f"coverage: {done}/{total} cases ({failed} failed)", file=sys.stderr, flush=True)

    context = {"experiments": EXPERIMENTS, "keep": str(out / "cases"),
               "redesign": args.redesign}
    sweep = run_tasks(run_case, context, runs, workers=args.workers, progress=progress)
    summary = summarize(sweep.rows)
    redesign = summarize_redesign(sweep.rows) if args.redesign else None
    command = (f"python -m cubex_pin.ident.coverage --cases {args.cases} --workers "
               f"{args.workers} --out {args.out}" + (" --redesign" if args.redesign else ""))
    (out / "coverage.json").write_text(json.dumps(
        {"command": command, "summary": summary, "redesign": redesign, "rows": sweep.rows,
         "wall_time_s": sweep.wall_time_s}, indent=1, default=float) + "\n")
    text = markdown(summary, command, redesign, sweep.rows)
    (out / "coverage.md").write_text(text)
    figure(sweep.rows, out / "coverage.png")
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
