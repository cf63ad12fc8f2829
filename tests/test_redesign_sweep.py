"""The redesign study's sweeps (cubex_pin/ident/redesign_sweep.py): its specs are valid
``cubex sweep`` specs, its figures are what its docstring defines, and the published
study reruns (slow)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cubex_pin.errors import ParameterError
from cubex_pin.ident import redesign_sweep as rs
from cubex_pin.sweep import load_spec

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "docs" / "identify_redesign" / "redesign_sweep.json"
CASES = ROOT / "docs" / "identify_coverage" / "cases"


def test_specs_are_sweep_specs_from_the_plant(tmp_path):
    files = rs.write_specs(tmp_path)
    assert set(files) == {(s, c) for s in rs.SYSTEMS for c in rs.CONTROLLERS}
    for (system, controller), path in files.items():
        spec = load_spec(path)
        assert (spec.system, spec.controller, spec.tilt_from) == (system, controller, "plant")
        assert spec.duration_s == rs.DURATION_S
        tilts = sorted({abs(t) for t in spec.grid["initial_tilt_deg"]})
        assert tilts == sorted(rs.TILTS_DEG[system])
        if system == "edge":  # both signs of the one angle
            assert spec.n_runs == 2 * len(rs.TILTS_DEG["edge"])
        else:
            assert spec.grid["initial_azimuth_deg"] == rs.DIRECTIONS_DEG["corner"]


def _row(tilt, fell, status="ok", balanced=False, final=0.1):
    return {"initial_tilt_deg": tilt, "fell": fell, "status": status, "balanced": balanced,
            "final_tilt_deg": final}


def test_region_is_the_largest_tilt_every_direction_recovers():
    t = rs.TILTS_DEG["edge"]
    rows = [_row(t[0], False, final=0.2), _row(-t[0], False, balanced=True, final=0.4),
            _row(t[1], False, final=0.3), _row(-t[1], True),
            _row(t[2], False),  # recovered, but beyond a tilt that did not
            _row(-t[2], False, final=rs.RECOVERED_TILT_DEG + 0.1)]  # still falling at the end
    g = rs.summarize_group(rows, "edge")
    assert g["roa_deg"] == t[0]
    assert (g["runs"], g["recovered"], g["settled"], g["failed"]) == (6, 4, 1, 0)
    assert g["lean_deg"] == pytest.approx(0.25)  # the median of 0.1, 0.2, 0.3, 0.4
    assert rs.RECOVERED_TILT_DEG == 3.0  # the arming gate (hardware/safety.py)
    # a failed run is never a recovered one, and breaks the region at its tilt
    g = rs.summarize_group([_row(t[0], False, status="failed")], "edge")
    assert (g["roa_deg"], g["recovered"], g["failed"], g["lean_deg"]) == (None, 0, 1, None)


def test_cases_folder_checked(tmp_path):
    with pytest.raises(ParameterError, match="cases folder of a coverage study"):
        rs.case_dirs(tmp_path / "none")
    (tmp_path / "00").mkdir()
    (tmp_path / "00" / "plant.toml").write_text("")
    with pytest.raises(ParameterError, match="identified.toml|nominal.toml"):
        rs.case_dirs(tmp_path)


@pytest.mark.parametrize("module", ["cubex_pin.ident.redesign_sweep",
                                    "cubex_pin.ident.coverage"])
def test_studies_refuse_a_bad_worker_count_before_any_work(tmp_path, module):
    """``--workers 0`` is an error (exit 2, naming the value), not "every CPU"; nothing is
    written."""
    import subprocess
    import sys

    out = tmp_path / "out"
    argv = ["--cases", str(CASES) if module.endswith("sweep") else "1", "--workers", "0",
            "--out", str(out)]
    done = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert "--workers 0" in done.stderr and "expected an integer" in done.stderr
    assert not out.exists()


@pytest.mark.skipif(not PUBLISHED.is_file(), reason="the study has not been published")
def test_published_study_is_complete():
    """Every case of the coverage study, every system, controller and design, no failed run:
    the published tables stand on all their runs."""
    record = json.loads(PUBLISHED.read_text())
    cases = sorted(p.name for p in CASES.iterdir() if p.is_dir())
    groups = record["groups"]
    assert sorted({g["case"] for g in groups.values()}) == cases
    per_case = sum(len(rs.TILTS_DEG[s]) * (2 if s == "edge" else len(rs.DIRECTIONS_DEG[s]))
                   for s in rs.SYSTEMS) * len(rs.CONTROLLERS) * len(rs.DESIGNS)
    assert record["runs"] == per_case * len(cases)
    for key, per in record["summary"].items():
        for design in rs.DESIGNS:
            assert per[design]["failed"] == 0, (key, design)
            assert per[design]["cases"] == len(cases)


@pytest.mark.slow
def test_published_case_reruns(tmp_path):
    """Case 00 of the published study, rerun from its files: the same recovered and settled
    counts and region, the lean within 2 % (true-state runs: only a BLAS kernel's last bits
    move them, and a run at the region's edge may flip, so one run of slack)."""
    if not PUBLISHED.is_file():
        pytest.skip("the study has not been published")
    shutil.copytree(CASES / "00", tmp_path / "cases" / "00")
    record = rs.study(tmp_path / "cases", tmp_path / "out", workers=2)
    published = json.loads(PUBLISHED.read_text())["groups"]
    for key, group in record["groups"].items():
        got, want = group["result"], published[key]["result"]
        assert abs(got["recovered"] - want["recovered"]) <= 1, key
        assert abs(got["settled"] - want["settled"]) <= 1, key
        assert got["lean_deg"] == pytest.approx(want["lean_deg"], rel=0.02), key
