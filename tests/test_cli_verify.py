"""`cubex verify`: report files, schema, exit status, overrides, clear errors."""

import json
import subprocess
import sys

import pytest

from cubex_pin.cli import main


def run_cli(*args):
    """The installed entry point, as a user runs it (a fresh interpreter)."""
    return subprocess.run([sys.executable, "-m", "cubex_pin.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def default_report(default_verify):
    """The default ``cubex verify`` of the session (conftest: the golden test reads it too)."""
    status, out, _ = default_verify
    return status, out


def test_default_verify_passes_and_writes_schema(default_report):
    status, out = default_report
    assert status == 0
    data = json.loads((out / "report.json").read_text())
    assert data["passed"] is True
    assert {"checks", "errata", "warnings", "params"} <= set(data)
    for check in data["checks"]:
        assert {"name", "max_abs_error", "max_rel_error", "tolerance", "states", "passed"} <= set(check)
        assert check["passed"] is (check["max_rel_error"] <= check["tolerance"])
    for erratum in data["errata"]:
        assert {"equation", "printed", "correct", "evidence"} <= set(erratum)
    equations = " ".join(e["equation"] for e in data["errata"])
    for eq in ("(4.54)", "(4.55)", "(3.35)", "(4.70)", "(6.3)"):
        assert eq in equations
    assert any("triangle inequality" in w for w in data["warnings"])
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<script" not in html  # self-contained, offline
    assert "Errata" in html and "Parameters" in html


def test_verify_with_overrides(tmp_path):
    f = tmp_path / "cube.toml"
    f.write_text("m_total = 3.2\nm_w = 0.3\nr = 0.1\nr_wheel = 0.065\nmu = 0.85\n"
                 "I_c0 = 0.021\n")
    out = tmp_path / "rep"
    assert main(["verify", "--params", str(f), "--out", str(out), "--states", "40"]) == 0
    data = json.loads((out / "report.json").read_text())
    assert data["params"]["mu"] == 0.85 and data["params"]["r"] == 0.1
    changed = {row["name"] for row in data["param_table"] if row["changed"]}
    assert changed == {"m_total", "m_w", "r", "r_wheel", "mu", "I_c0"}


@pytest.mark.parametrize("toml, message", [
    ("mu = 1.5\n", "mu = 1.5: expected 0 < mu < 1"),
    ("m_w = [\n", "not valid TOML"),
    ("spin = 3\n", "unknown parameter 'spin'"),
])
def test_bad_params_file_is_one_clear_line(tmp_path, toml, message):
    f = tmp_path / "bad.toml"
    f.write_text(toml)
    result = run_cli("verify", "--params", str(f), "--out", str(tmp_path / "r"))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cubex: error:") and message in lines[0]


def test_help_lists_commands():
    result = run_cli("--help")
    assert result.returncode == 0 and "verify" in result.stdout
