"""README.md's identification section: every number in it is the committed study's.

The study is docs/identify_coverage (``python -m cubex_pin.ident.coverage --cases 10
--workers 2 --out docs/identify_coverage --redesign``); tests/test_identify_end_to_end.py
(slow) reruns its case 0 and finds the same estimates and verdicts, and
tests/test_identify_study.py checks the study's verdicts against its own numbers.  Here
the README's sentences and tables are rebuilt from the study's JSON and must appear
verbatim; the experiments' durations are the definitions'.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cubex_pin.ident.coverage import DRAW_RELATIVE, OFFSET_STD_M, truth_values
from cubex_pin.ident.experiments import EXPERIMENTS
from cubex_pin.params import CubeParams

ROOT = Path(__file__).resolve().parents[1]
HEADING = "## The model of your cube: identification"

#: the parameters of the README's table of case 0, with their units
TABLE = (("k_t/I_wz", "1/(A s²)"), ("I_wz", "kg m²"), ("b", "N m s/rad"),
         ("tau_c", "N m"), ("back_emf_speed", "rad/s"), ("k_w", "V s/rad"), ("R", "Ω"),
         ("I_2D", "kg m²"), ("gravity_stiffness_edge", "N m/rad"),
         ("I_3D_xx", "kg m²"), ("I_3D_yy", "kg m²"), ("I_3D_zz", "kg m²"),
         ("I_3D_xy", "kg m²"), ("I_3D_xz", "kg m²"), ("I_3D_yz", "kg m²"),
         ("c_x", "kg m"), ("c_y", "kg m"), ("c_z", "kg m"),
         ("theta_balance_corner", "rad"), ("psi_balance_corner", "rad"))


def study() -> dict:
    return json.loads((ROOT / "docs" / "identify_coverage" / "coverage.json").read_text())


def section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert HEADING in text, ("README.md has no identification section: paste "
                             "readme_identify.md (issue 20)")
    start = text.index(HEADING)
    end = text.find("\n## ", start + len(HEADING))
    return text[start:end if end > 0 else None]


#: what each experiment gives (the README's table; the numbers are the definitions')
GIVES = {"spin-coast": "k_t/I_wz, b/I_wz, dry friction, the back-EMF line (k_w, R)",
         "edge-multisine": "I_2D, the first moment across the edge (m l of (4.70)), "
                           "the edge's balance angle",
         "corner-rest": "the mass centre's direction (two angles)",
         "corner-multisine": "I_3D (six components), the first moment m c (three)"}


def experiment_row(name: str) -> str:
    e = EXPERIMENTS[name]
    a = e.amplitudes()
    if e.program is not None:
        does = (f"lying on face y_B = 0: each wheel held at ±{a['plateaus_rad_s'][0]:g} and "
                f"±{a['plateaus_rad_s'][1]:g} rad/s (speed loop within "
                f"{a['speed_loop_limit_A']:g} A), spun up at {a['spinup_A']:g} A to "
                f"{a['top_speed_rad_s']:g} rad/s, coasting, braked at {a['brake_A']:g} A")
    elif e.excitation is not None:
        does = (f"balancing, {e.settle_s:g} s to settle, then {a['periods']} periods of "
                f"{a['period_s']:.2f} s: {a['lines_per_input']}-line multisine(s) of "
                f"{a['multisine_rms_A'][0]:g} A RMS (peak {a['multisine_peak_A']:.2f} A, "
                f"{a['band_Hz'][0]:.2f}-{a['band_Hz'][1]:.1f} Hz) on "
                + ("the current" if e.system == "edge" else "each of the three currents"))
    else:
        does = f"balancing, {e.settle_s:g} s to settle, then at rest"
    return f"| `{name}` | {e.duration_s:.1f} s | {does} | {GIVES[name]} |"


def draws_sentence() -> str:
    parts = ", ".join(f"{k} {100 * v:g} %" for k, v in sorted(DRAW_RELATIVE.items()))
    return (f"relative standard deviations {parts}; a mass-centre offset of "
            f"{1e3 * OFFSET_STD_M:g} mm per axis")


def limits_sentence() -> str:
    """The safety layer's limits, the experiments' LQR, the regressors' ranks, the data
    sheet's k_t, the redesign's run length: the section's other numbers."""
    from cubex_pin.hardware.safety import SafetyLimits
    from cubex_pin.ident.experiments import WHEEL_SPEED_RANGE_RAD_S
    from cubex_pin.ident.redesign import DURATION_S
    from cubex_pin.ident.regressors import identifiable_parameters

    lim = SafetyLimits()
    return (f"±{lim.current_A:g} A clamp, {lim.wheel_speed_rad_s:g} rad/s wheel latch, arming "
            f"within {lim.arm_tilt_deg:g}° and {lim.arm_rate_rad_s:g} rad/s, "
            f"{lim.fall_tilt_deg:g}° fall latch; Bryson range {WHEEL_SPEED_RANGE_RAD_S:g} "
            f"rad/s; regressor rank {identifiable_parameters('corner').rank} on the corner, "
            f"{identifiable_parameters('edge').rank} on the edge; data sheet "
            f"{1e3 * CubeParams().k_t:g} mN m/A; {DURATION_S:g} s")


def run_sentence(s: dict) -> str:
    return f"`{s['command']}`, {s['wall_time_s'] / 60:.0f} minutes on this 2-core machine"


def psi_sentence(s: dict) -> str:
    row = next(r for r in s["rows"] if r["index"] == 0)
    lo, hi = row["checks"]["psi_balance_corner"]["ci95"]
    return f"half-width {np.degrees(hi - lo) / 2:.4f}° in case 0"


def coverage_sentence(s: dict) -> str:
    summary = s["summary"]
    return (f"**{summary['inside']} of {summary['checks']}** 95 % intervals contained the "
            f"truth ({100 * summary['coverage']:.1f} %) over {summary['cases']} drawn cubes")


def spread_sentence(s: dict) -> str:
    """The parameters whose stated standard errors are off: the RMS of their normalized
    errors above 1.5 (intervals too narrow) or below 0.3 (too wide)."""
    per = {n: v for n, v in s["summary"]["per_parameter"].items()
           if not n.endswith("/k_t") and v["rms_z"] is not None}
    narrow = sorted((n for n, v in per.items() if v["rms_z"] > 1.5), key=str.lower)
    wide = sorted((n for n, v in per.items() if v["rms_z"] < 0.3), key=str.lower)

    def fmt(names):
        return ", ".join(f"`{n}` (inside {per[n]['inside']} of {per[n]['of']}, RMS of z "
                         f"{per[n]['rms_z']:.2f})" for n in names) or "none"

    return f"too narrow: {fmt(narrow)}; too wide: {fmt(wide)}"


def case_rows(s: dict, index: int = 0) -> list[str]:
    """The table of one case: truth, nominal, estimate and interval, at 4 digits."""
    row = next(r for r in s["rows"] if r["index"] == index)
    nominal = truth_values(CubeParams(), np.eye(3))
    lines = []
    for name, unit in TABLE:
        c = row["checks"][name]
        lo, hi = c["ci95"]
        f = ".6g" if unit == "rad" else ".4g"  # angles: their intervals are ~1e-5 rad
        lines.append(f"| `{name}` | {unit} | {nominal[name]:{f}} | {c['truth']:{f}} | "
                     f"{c['estimate']:{f}} | {lo:{f}} … {hi:{f}} | "
                     f"{'yes' if c['inside'] else '**no**'} |")
    return lines


def redesign_lines(s: dict) -> list[str]:
    """The redesign table's rows, as docs/identify_coverage/coverage.md has them."""
    md = (ROOT / "docs" / "identify_coverage" / "coverage.md").read_text()
    start = md.index("| controller | design |")
    out = []
    for line in md[start:].splitlines():
        if not line.startswith("|"):
            break
        out.append(line)
    return out


def redesign_sweep_lines() -> list[str]:
    """The swept redesign's table (docs/identify_redesign/redesign_sweep.md, written by
    ``python -m cubex_pin.ident.redesign_sweep``) and its command."""
    md = (ROOT / "docs" / "identify_redesign" / "redesign_sweep.md").read_text()
    start = md.index("| system | controller | design |")
    out = [md.splitlines()[2]]  # the "Command: `...`" line
    for line in md[start:].splitlines():
        if not line.startswith("|"):
            break
        out.append(line)
    return out


def buys_sentence() -> str:
    """The swept redesign's reading: the leans, the settling, the one cube the nominal edge
    design loses, the cases whose region grows, the clamp in every fall."""
    from cubex_pin.ident.redesign import offset_mm

    rec = json.loads((ROOT / "docs" / "identify_redesign" / "redesign_sweep.json").read_text())
    summary, groups = rec["summary"], rec["groups"]
    nominal = [summary[k]["nominal"] for k in summary]
    identified = [summary[k]["identified"] for k in summary]
    assert all(d["recovered"] == d["settled"] for d in identified)  # "every recovered run"
    lost = sorted({g["case"] for g in groups.values() if g["design"] == "nominal"
                   and g["result"]["roa_deg"] is None})
    assert len(lost) == 1, lost  # the sentence names one cube
    case = lost[0]
    kept = {groups[k]["result"]["roa_deg"] for k in groups
            if k.startswith(f"{case}/") and groups[k]["design"] == "identified"
            and groups[k]["result"]["roa_deg"] is not None
            and groups[f"{k.rsplit('/', 1)[0]}/nominal"]["result"]["roa_deg"] is None}
    assert len(kept) == 1
    systems = sorted({groups[k]["system"] for k in groups if k.startswith(f"{case}/")
                      and groups[k]["result"]["roa_deg"] is None})
    offset = next(offset_mm(r["plant"]) for r in study()["rows"] if r["index"] == int(case))
    larger = {sys_: sorted({c for k, per in summary.items() if k.startswith(sys_ + "/")
                            for c in per["identified_region_larger"]}) for sys_ in ("corner",
                                                                                   "edge")}
    smaller = [c for per in summary.values() for c in per["identified_region_smaller"]]
    fell = [r for g in groups.values() for r in g["rows"] if r["fell"]]
    clamp = min(r["max_abs_current_A"] for r in fell)

    def cases(names):
        return " and ".join(names)

    return (f"Designed on the nominal cube the controllers hold the drawn cubes "
            f"{min(d['median_lean_deg'] for d in nominal):.1f}-"
            f"{max(d['median_lean_deg'] for d in nominal):.1f}° (median) off their balance "
            f"point (up to {max(d['max_lean_deg'] for d in nominal):.1f}°), on a steady "
            "current that spins the wheels up; designed on the identified cube they hold them "
            f"within {max(d['max_lean_deg'] for d in identified):.2f}°, and every recovered "
            f"run also settles. On one cube (case {case}, offset {offset:.2f} mm) the nominal "
            f"{' and '.join(systems)} design recovers from no tilt of the grid at all, the "
            f"identified one from {min(kept):g}°. Where it does not help: the region of "
            f"attraction. It is the current limit's, not the model's: every one of the "
            f"{len(fell)} runs that fell met the {clamp:g} A clamp, so the region is the same "
            "in most cases, a little larger with the identified design in a few (cases "
            f"{cases(larger['corner'])} on the corner, {cases(larger['edge'])} on the edge) "
            + ("and never smaller." if not smaller else f"and smaller in {cases(smaller)}."))


def test_the_swept_redesign_reading_is_the_studys():
    assert buys_sentence() in section()


def test_the_swept_redesign_constants_are_the_codes():
    from cubex_pin.ident.redesign_sweep import DURATION_S, RECOVERED_TILT_DEG

    text = section()
    assert f"{DURATION_S:g} s per run, the LQR and the MPC" in text
    assert f"within the safety layer's {RECOVERED_TILT_DEG:g}° arming gate" in text


def test_the_swept_redesign_table_is_the_studys():
    """The README's table of the regions and leans is the published study's, and the study
    ran on the cases of the published coverage study (tests/test_redesign_sweep.py checks
    that it is complete)."""
    text = section()
    lines = redesign_sweep_lines()
    assert lines[0].startswith("Command: `python -m cubex_pin.ident.redesign_sweep --cases "
                               "docs/identify_coverage/cases ")
    assert lines[0][len("Command: "):] in text
    for line in lines[1:]:
        assert line in text, line


def test_the_coverage_sentence_is_the_studys():
    assert coverage_sentence(study()) in section()


def test_the_run_and_its_other_numbers_are_the_studys():
    text = section()
    assert run_sentence(study()) in text and psi_sentence(study()) in text


def test_the_limits_are_the_definitions():
    """The section's limits and constants, in one parenthesis the helper rebuilds."""
    assert f"({limits_sentence()}: " in section()


def test_the_spread_sentence_is_the_studys():
    assert spread_sentence(study()) in section()


def test_the_conservative_back_emf_line_is_the_studys():
    per = study()["summary"]["per_parameter"]
    assert (f"V_bat/R and k_w/R (RMS of z {per['V_bat/R']['rms_z']:.2f} and "
            f"{per['k_w/R']['rms_z']:.2f}) remain conservative") in section()


def test_the_table_of_case_0_is_the_studys():
    text = section()
    for line in case_rows(study()):
        assert line in text, line


def test_the_redesign_table_is_the_studys():
    text = section()
    for line in redesign_lines(study()):
        assert line in text, line


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_the_experiments_rows_are_their_definitions(name):
    assert experiment_row(name) in section()


def test_the_draws_are_the_studys():
    assert draws_sentence() in section()
