"""The golden outputs of issue 7: the layout change moved no result.

`tests/golden/golden.py` recorded `cubex verify`, `cubex simulate` (every preset
scenario, the MPC and a noisy run) and `cubex compare` (edge, corner); these
tests rerun the commands as a user would and compare every quantity by the rule
``golden.RULES`` gives it, at a tolerance sized by how the quantity depends on
round-off (``golden.TOLERANCES``, issue 21: the suite must pass whatever BLAS
kernel the CPU gets).  The last tests show that the rules still see a small
change of behaviour, not only that they forgive round-off.
"""

from __future__ import annotations

import json
import warnings

import pytest

from golden import golden


def _golden(part: str) -> dict:
    return json.loads(golden.golden_path(part).read_text())


def test_verify_unchanged(default_verify):
    status, out, stderr = default_verify  # golden.run_verify's command, run once (conftest)
    assert status == 0, stderr
    new = golden.extract_verify(json.loads((out / "report.json").read_text()))
    assert golden.differences(_golden("verify"), new, "verify") == []


def test_simulate_unchanged(tmp_path):
    assert golden.differences(_golden("simulate"), golden.run_simulate(tmp_path),
                              "simulate") == []


@pytest.mark.slow
@pytest.mark.parametrize("system", golden.COMPARE_SYSTEMS)
def test_compare_unchanged(tmp_path, system):
    part = f"compare_{system}"
    recorded, new = _golden(part), golden.run_compare(tmp_path, system)
    for name, why in golden.version_skips(recorded, new).items():
        warnings.warn(f"{part}: {name} not compared ({', '.join(why)})", stacklevel=1)
    assert golden.differences(recorded, new, part) == []


@pytest.mark.parametrize("part", golden.all_parts())
def test_every_recorded_quantity_has_a_rule(part):
    paths = golden.leaves(_golden(part), part)
    assert len(paths) > 20
    assert [p for p in paths if golden.rule_for(p) is None] == []


@pytest.mark.parametrize("part", golden.all_parts())
def test_discrete_quantities_are_compared_exactly(part):
    # an integer, a flag or a name under a tolerance with slack would hide a changed count
    def changed(value):
        if isinstance(value, bool):
            return not value
        return value + 1 if isinstance(value, int) else value + "x"

    discrete = [(p, v) for p, v in golden.quantities(_golden(part), part)
                if isinstance(v, (bool, int, str))]
    assert discrete
    for path, value in discrete:
        assert not golden.TOLERANCES[golden.rule_for(path)].equal(value, changed(value)), path


def test_differences_sees_a_change():
    # the comparison itself must fail on what it guards
    base = {"fell": False, "fall_time_s": 1.504, "controller_iterations_max": 4,
            "max_tilt_deg": 2.5, "controller_iterations_mean": 2.4}
    where = "simulate"
    assert golden.differences({"x": base}, {"x": dict(base)}, where) == []
    for key, value in (("fell", True), ("controller_iterations_max", 5),
                       ("fall_time_s", 1.504 + 2 * golden.TS), ("max_tilt_deg", 2.5 * (1 + 1e-7)),
                       ("controller_iterations_mean", 2.42)):
        assert golden.differences({"x": base}, {"x": {**base, key: value}}, where), key
    # round-off is forgiven, by each rule's own measure
    for key, value in (("fall_time_s", 1.504 + golden.TS), ("max_tilt_deg", 2.5 * (1 + 1e-11)),
                       ("controller_iterations_mean", 2.405)):
        assert golden.differences({"x": base}, {"x": {**base, key: value}}, where) == [], key
    assert golden.differences({"x": base}, {"x": {k: v for k, v in base.items()
                                                  if k != "max_tilt_deg"}}, where)
    errors = {"checks": {"corner_bias": {"max_abs_error": 1e-15, "max_rel_error": 1e-16,
                                         "passed": True, "states": 300}}}
    at_roundoff = {"checks": {"corner_bias": {"max_abs_error": 3e-15, "max_rel_error": 4e-16,
                                              "passed": True, "states": 300}}}
    assert golden.differences(errors, at_roundoff, "verify") == []


def test_third_party_figures_are_compared_only_at_the_recorded_release():
    recorded = _golden("compare_edge")
    moved = json.loads(json.dumps(recorded))
    moved["solvers"]["qpsolvers-scs"]["mean_iterations"] += 5.0
    assert golden.differences(recorded, moved, "compare_edge")  # same release: a change
    moved["versions"]["scs"] = "0.0-other"
    assert golden.differences(recorded, moved, "compare_edge") == []
    assert list(golden.version_skips(recorded, moved)) == ["qpsolvers-scs"]
    moved["solvers"]["dual-gradient"]["mean_iterations"] += 0.05  # ours: always compared
    assert golden.differences(recorded, moved, "compare_edge")


# ------------------------------------------------------------------ a real small change
def test_a_one_percent_friction_change_is_seen(tmp_path):
    """The simulate rules see a modelling change far smaller than any erratum."""
    params = tmp_path / "b.toml"
    params.write_text("b = 1.3635e-5  # 1 % above the default 1.35e-5 N m s\n")
    name = "edge-2deg"
    new = golden.run_simulate(tmp_path, [(name, ["--scenario", name, "--params", str(params)])])
    recorded = {name: _golden("simulate")[name]}
    changed = golden.differences(recorded, new, "simulate")
    assert any("max_abs_wheel_speed_rad_s" in d for d in changed), changed


def test_a_looser_solver_tolerance_is_seen(monkeypatch):
    """The iterative-error rule sees verify's Algorithm 1 stopped at 1.5x its tolerance."""
    from cubex_pin.params import CubeParams
    from cubex_pin.report import checks_mpc
    from cubex_pin.report.context import ReportContext

    monkeypatch.setattr(checks_mpc, "CHECK_TOL", 1.5 * checks_mpc.CHECK_TOL)
    checks, _ = checks_mpc._system_checks(ReportContext(CubeParams()), "edge", "MPC")
    (check,) = [c for c in checks if c.name == "mpc_edge_fast_vs_reference"]
    path = "verify.checks.mpc_edge_fast_vs_reference.max_abs_error"
    recorded = _golden("verify")["checks"]["mpc_edge_fast_vs_reference"]["max_abs_error"]
    assert golden.rule_for(path) == "iterative_error"
    assert not golden.TOLERANCES["iterative_error"].equal(recorded, check.max_abs_error)


def test_a_ten_percent_looser_mpc_tolerance_moves_the_mean_iterations():
    """The iteration-mean rule sees the thesis' tol 1e-5 changed to 1.1e-5 (edge, 9.3.1)."""
    from cubex_pin.comparison import default_spec
    from cubex_pin.comparison.metrics import summarize
    from cubex_pin.comparison.run import run_comparison

    spec = default_spec("edge").replace(random__count=0, timing__repeats=1, mpc__tol=1.1e-5)
    (row,) = summarize(run_comparison(spec, None, ["dual-gradient"], tables=False))
    recorded = _golden("compare_edge")["solvers"]["dual-gradient"]
    tol = golden.TOLERANCES["iteration_mean"]
    assert not tol.equal(recorded["mean_iterations_9_3_1"], row.mean_iterations_9_3_1)
    assert not golden.TOLERANCES["iterative_error"].equal(recorded["max_abs_u0_error_A"],
                                                          row.max_abs_u0_error_A)
