"""``cubex sweep``: spec checks, local and Dask runners, failed rows, Monte-Carlo determinism."""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cubex_pin.errors import IntegrationError
from cubex_pin.params import CubeParams
from cubex_pin.sweep import SpecError, expand, load_spec, parse_spec, run_sweep, summarize
from cubex_pin.sweep.output import table_csv, write_outputs
from cubex_pin.sweep.plots import plot_all
from cubex_pin.sweep.runner import make_context
from cubex_pin.sweep.execute import check_settings

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "sweeps"

#: a small corner grid: 2 tilts x 2 directions x a valid and an invalid mass = 8 short runs;
#: m_total = 0.5 kg leaves no casing mass beside three 0.273 kg wheels (a failed row); a fall
#: counts from 10 deg, so that 6 deg falls within the 0.5 s
SMALL = {"sweep": {"name": "small", "system": "corner", "duration_s": 0.5},
         "base": {"fall_tilt_deg": 10.0},
         "grid": {"initial_tilt_deg": [1.0, 6.0], "initial_azimuth_deg": [0, 180],
                  "m_total": [2.9, 0.5]}}

#: a small edge Monte-Carlo set: 4 draws of 0.3 s
MONTE_CARLO = {"sweep": {"name": "mc", "system": "edge", "duration_s": 0.3,
                         "mode": "monte-carlo", "samples": 4, "seed": 7},
               "uncertainty": {"k_t": 0.05, "I_wz": {"relative_range": 0.1},
                               "initial_tilt_deg": {"range": [0.0, 2.0]}}}


def _with(base: dict, table: str, **changes) -> dict:
    spec = copy.deepcopy(base)
    spec.setdefault(table, {}).update(changes)
    return spec


# --------------------------------------------------------------------- spec checks
@pytest.mark.parametrize("data, words", [
    ({"grid": {}}, ["missing table [sweep]"]),
    (_with(SMALL, "sweep", colour="red"), ["[sweep]", "unknown key 'colour'"]),
    (_with(SMALL, "extra", x=1), ["unknown table or key 'extra'"]),
    (_with(SMALL, "sweep", system="cube"), ["system = 'cube'", "'corner'"]),
    (_with(SMALL, "sweep", duration_s=-1.0), ["duration_s = -1.0", "0 < s <= 600"]),
    (_with(SMALL, "sweep", duration_s=True), ["duration_s = True"]),
    (_with(SMALL, "sweep", samples=3), ["samples = 3", "'monte-carlo' only"]),
    (_with(SMALL, "sweep", mode="random"), ["mode = 'random'", "'monte-carlo'"]),
    (_with(SMALL, "sweep", solver="osqp"), ["solver = 'osqp'", "'mpc' only"]),
    (_with(SMALL, "grid", wobble=[1]), ["[grid] wobble", "unknown key 'wobble'", "m_total"]),
    (_with(SMALL, "grid", initial_tilt_deg=[]), ["[grid] initial_tilt_deg = []",
                                                 "non-empty list"]),
    (_with(SMALL, "grid", initial_tilt_deg=[1.0, 50.0]), ["initial_tilt_deg[1] = 50.0",
                                                          "|x| < 45"]),
    (_with(SMALL, "grid", initial_tilt_deg=[1.0, 1.0]), ["a value repeats"]),
    (_with(SMALL, "grid", cog_offset_mm=[[1, 2]]), ["cog_offset_mm[0] = [1, 2]", "3 numbers"]),
    (_with(SMALL, "grid", k_t=[0.0369, 50.0]), ["k_t[1] = 50.0", "<= 10"]),
    (_with(SMALL, "base", initial_tilt_deg=1.0), ["in both [base] and [grid]"]),
    (_with(SMALL, "base", noise="yes"), ["[base] noise = 'yes'", "true or false"]),
    (_with(SMALL, "base", cog_gain=1.0), ["cog_gain has no effect without cog_finder"]),
    (_with(SMALL, "uncertainty", k_t=0.05), ["[uncertainty]", "'monte-carlo' only"]),
    (_with(MONTE_CARLO, "uncertainty", k_t=0.9), ["relative_std = 0.9", "0 < x <= 0.3"]),
    (_with(MONTE_CARLO, "uncertainty", k_t={"sigma": 0.1}), ["[uncertainty] k_t",
                                                            "relative_range"]),
    (_with(MONTE_CARLO, "uncertainty", initial_tilt_deg={"range": [2, 1]}),
     ["initial_tilt_deg", "lo < hi"]),
    (_with(MONTE_CARLO, "uncertainty", noise={"range": [0, 1]}), ["'noise' cannot be drawn"]),
    (_with(MONTE_CARLO, "uncertainty", initial_azimuth_deg={"range": [0, 90]}),
     ["initial_azimuth_deg", "the corner"]),
    ({"sweep": {"name": "mc", "system": "edge", "duration_s": 1.0, "mode": "monte-carlo"}},
     ["needs samples = N"]),
    ({"sweep": {"name": "mc", "system": "edge", "duration_s": 1.0, "mode": "monte-carlo",
                "samples": 2}}, ["empty [uncertainty]"]),
    (_with(SMALL, "grid", k_t=list(np.linspace(0.01, 1.0, 20_000).tolist())),
     ["160000 runs", "at most 100000"]),
])
def test_spec_errors_name_the_key_and_the_value(data, words):
    with pytest.raises(SpecError) as info:
        parse_spec(data)
    for word in words:
        assert word in str(info.value)


@pytest.mark.parametrize("base, words", [
    ({"estimator": "kalman"}, ["[base]", "estimator = 'kalman'"]),
    ({"push": [5.0, 1.0, 0.0, 0.0]}, ["[base]", "after the end of the run"]),
])
def test_settings_no_configuration_accepts_are_errors_before_any_run(base, words):
    spec = parse_spec(_with(SMALL, "base", **base))
    with pytest.raises(SpecError) as info:
        check_settings(make_context(spec), spec)
    for word in words:
        assert word in str(info.value)


def test_a_spec_file_error_names_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[sweep]\nname = "x"\nsystem = "edge"\nduration_s = 1.0\n[grid]\nq = [1]\n',
                    encoding="utf-8")
    with pytest.raises(SpecError, match=r"bad\.toml: \[grid\] q"):
        load_spec(path)


def test_the_published_examples_are_valid_specs():
    names = sorted(p.name for p in EXAMPLES.glob("*.toml"))
    assert len(names) >= 3
    for name in names:
        try:
            spec = load_spec(EXAMPLES / name)
        except SpecError as exc:  # the COG example needs the finders of cubex_pin.cog
            assert "cog_finder" in str(exc) and "no COG finders" in str(exc)
            continue
        check_settings(make_context(spec), spec)
        assert spec.n_runs == len(expand(spec))
    roa = load_spec(EXAMPLES / "corner-roa.toml")
    assert roa.n_runs >= 200  # the task: a region of attraction of >= 200 runs


# ------------------------------------------------------------------ runs and rows
def test_grid_runs_are_the_cartesian_product_in_order():
    runs = expand(parse_spec(SMALL))
    assert [r.index for r in runs] == list(range(8))
    # the last axis varies fastest
    assert [r.inputs["m_total"] for r in runs[:2]] == [2.9, 0.5]
    assert [r.inputs["initial_tilt_deg"] for r in runs] == [1.0] * 4 + [6.0] * 4


def test_monte_carlo_draws_depend_on_seed_and_sample_only():
    spec = parse_spec(MONTE_CARLO)
    first = [r.inputs for r in expand(spec)]
    assert first == [r.inputs for r in expand(spec)]
    more = parse_spec(_with(MONTE_CARLO, "sweep", samples=6))
    # draw j is the same whatever the number of samples
    assert [r.inputs for r in expand(more)][:4] == first
    other = parse_spec(_with(MONTE_CARLO, "sweep", seed=8))
    assert [r.inputs for r in expand(other)] != first
    nominal = CubeParams()
    for inputs in first:
        # relative_range 0.1: within +-10 % of the nominal value; the range: [0, 2] deg
        assert abs(inputs["I_wz"] / nominal.I_wz - 1.0) <= 0.1
        assert 0.0 <= inputs["initial_tilt_deg"] <= 2.0


def test_a_failing_run_is_a_failed_row_never_dropped():
    spec = parse_spec(SMALL)
    result = run_sweep(spec, workers=1)
    assert len(result.rows) == spec.n_runs
    failed = [r for r in result.rows if r["status"] != "ok"]
    assert [r["m_total"] for r in failed] == [0.5] * 4
    assert all(r["status"] == "failed" and "m_total = 0.5" in r["error"] for r in failed)
    ok = [r for r in result.rows if r["status"] == "ok"]
    # 1 deg is well inside the LQR's ~2.5 deg region of attraction, 6 deg far outside
    assert [r["fell"] for r in ok] == [False, False, True, True]
    summary = summarize(result.rows)
    assert summary == {"runs": 8, "ok": 2, "fell": 2, "failed": 4, "failed_integration": 0,
                       "balanced": sum(bool(r["balanced"]) for r in ok)}


def test_an_integration_error_is_a_failed_integration_row(monkeypatch):
    from cubex_pin.sim import Simulator

    def unstable(self):
        raise IntegrationError("the integration became unstable (test)")

    monkeypatch.setattr(Simulator, "run", unstable)
    spec = parse_spec(_with(MONTE_CARLO, "sweep", samples=2))
    rows = run_sweep(spec, workers=1).rows  # in this process, where the patch holds
    assert [r["status"] for r in rows] == ["failed: integration"] * 2
    assert all("became unstable (test)" in r["error"] for r in rows)
    assert summarize(rows)["failed_integration"] == 2


def test_local_processes_give_the_same_monte_carlo_table_for_any_worker_count():
    spec = parse_spec(MONTE_CARLO)
    one = run_sweep(spec, workers=1)
    two = run_sweep(spec, workers=2)
    assert two.runner == "local" and two.workers == 2
    assert table_csv(spec, one.rows) == table_csv(spec, two.rows)
    assert all(r["status"] == "ok" for r in two.rows)


def test_dask_gives_the_same_rows_as_local_processes(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = parse_spec(SMALL)
    local = run_sweep(spec, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = run_sweep(spec, dask=client)
        # the command's way: a scheduler address, the client is opened and closed for the run
        by_address = run_sweep(spec, dask=cluster.scheduler_address)
    assert remote.runner == "dask" and remote.workers == 2
    drop = lambda rows: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]
    assert drop(local.rows) == drop(remote.rows) == drop(by_address.rows)
    files = []
    for name, result in (("local", local), ("dask", remote)):
        out = tmp_path / name
        out.mkdir()
        write_outputs(out, spec, result.rows, {"runner": result.runner})
        files.append((out / "sweep.csv").read_bytes())
    assert files[0] == files[1]


def test_a_missing_dask_scheduler_is_a_clear_error(monkeypatch):
    pytest.importorskip("distributed")
    from cubex_pin.errors import ParameterError
    from cubex_pin.sweep import runner

    monkeypatch.setattr(runner, "DASK_CONNECT_TIMEOUT_S", 1.0)  # nothing listens on port 9

    with pytest.raises(ParameterError, match="cannot connect to a dask scheduler"):
        run_sweep(parse_spec(MONTE_CARLO), dask="tcp://127.0.0.1:9")


def test_dask_without_the_package_names_the_install(monkeypatch):
    from cubex_pin.errors import SolverNotFound

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    with pytest.raises(SolverNotFound, match=r"pip install .cubex_pin\[sweep\]"):
        run_sweep(parse_spec(MONTE_CARLO), dask="tcp://127.0.0.1:8786")


def test_cog_finder_settings_and_their_outcome_columns(tmp_path):
    cog = pytest.importorskip("cubex_pin.cog")
    with pytest.raises(SpecError, match=r"\[base\] cog_finder = 'magic': expected one of"):
        parse_spec(_with(SMALL, "base", cog_finder="magic"))
    if "gradient" in cog.FINDERS:  # (7.1)-(7.3) is defined for the edge only
        with pytest.raises(SpecError, match="for the edge only"):
            parse_spec(_with(SMALL, "base", cog_finder="gradient"))
    spec = parse_spec({"sweep": {"name": "cog", "system": "edge", "duration_s": 1.0},
                       "base": {"cog_finder": "orthogonal"},
                       "grid": {"cog_gain": [0.01, 0.02],
                                "cog_offset_mm": [[0, 0.5, 0], [0, 1, 0]]}})
    rows = run_sweep(spec, workers=1).rows
    assert all(r["status"] == "ok" for r in rows)
    # the gain given is what the finder used; the estimate error is a length in mm
    assert [r["cog_gain_used"] for r in rows] == [0.01, 0.01, 0.02, 0.02]
    assert all(isinstance(r["cog_converged"], bool) and r["cog_estimate_error_mm"] >= 0
               for r in rows)
    assert "cog_converged" in summarize(rows)
    assert [p.name for p in plot_all(spec, rows, tmp_path)] == ["heatmap.png"]


# ----------------------------------------------------------------- files and command
def test_outputs_and_plots_of_a_monte_carlo_sweep(tmp_path):
    spec = parse_spec(MONTE_CARLO)
    result = run_sweep(spec, workers=1)
    names = write_outputs(tmp_path, spec, result.rows, {"runner": "local"})
    names += [p.name for p in plot_all(spec, result.rows, tmp_path)]
    assert sorted(names) == sorted(p.name for p in tmp_path.iterdir())
    assert "histogram.png" in names
    record = json.loads((tmp_path / "sweep.json").read_text(encoding="utf-8"))
    assert record["summary"] == summarize(result.rows)
    assert len(record["rows"]) == 4 and "wall_time_s" not in record["columns"]
    assert record["spec"]["sweep"]["seed"] == 7
    timing = (tmp_path / "timing.csv").read_text(encoding="utf-8").splitlines()
    assert timing[0] == "index,wall_time_s" and len(timing) == 5


def test_the_command_writes_the_table_and_replaces_an_earlier_output(tmp_path, capsys):
    from cubex_pin.commands import sweep

    spec_path = tmp_path / "grid.toml"
    spec_path.write_text('[sweep]\nname = "g"\nsystem = "edge"\nduration_s = 0.3\n'
                         '[grid]\ninitial_tilt_deg = [1.0, -1.0]\n'
                         'cog_offset_mm = [[0, 0, 0], [0, 1, 0]]\n', encoding="utf-8")
    parser = argparse.ArgumentParser()
    sweep.register(parser.add_subparsers())
    out = tmp_path / "out"
    for _ in range(2):  # the second run replaces the first one's files
        args = parser.parse_args(["sweep", "--spec", str(spec_path), "--out", str(out),
                                  "--workers", "1"])
        assert args.func(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["heatmap.png", "sweep.csv", "sweep.json",
                                                     "timing.csv"]
    captured = capsys.readouterr()
    assert "4 runs" in captured.out and "4/4 runs" in captured.err
    (out / "mine.txt").write_text("x", encoding="utf-8")
    args = parser.parse_args(["sweep", "--spec", str(spec_path), "--out", str(out)])
    with pytest.raises(Exception, match="mine.txt"):
        args.func(args)


@pytest.mark.slow
def test_the_corner_region_of_attraction_example(tmp_path):
    spec = load_spec(EXAMPLES / "corner-roa.toml")
    result = run_sweep(spec, workers=2)
    assert len(result.rows) == spec.n_runs >= 200
    assert all(r["status"] == "ok" for r in result.rows)
    by_tilt = {}
    for r in result.rows:
        by_tilt.setdefault(r["initial_tilt_deg"], []).append(r)
    # the +-4 A motors recover about 2.5 deg (cubex_pin/sim/simulator.py): every direction
    # recovers from 0.5 deg and none from 3.5 deg
    assert all(r["balanced"] for r in by_tilt[0.5])
    assert all(r["fell"] for r in by_tilt[3.5])
    written = plot_all(spec, result.rows, tmp_path)
    assert [p.name for p in written] == ["region_of_attraction.png"]


# ------------------------------------------------------------------ jump sweeps (system free)
JUMP = {"sweep": {"name": "jump", "system": "free", "duration_s": 20.0},
        "base": {"move": "face-to-edge"},
        "grid": {"brake_torque": [8.0], "wheel_speed_factor": [0.96, 1.0]}}


@pytest.mark.parametrize("data, words", [
    (_with(JUMP, "sweep", controller="mpc"), ["controller = 'mpc'", "expected 'lqr'"]),
    (_with(JUMP, "base", initial_tilt_deg=1.0), ["'initial_tilt_deg'", "jump sweep"]),
    (_with(SMALL, "base", move="face-to-edge"), ["'move' is a setting of the jump",
                                                 "system = 'free'"]),
    (_with(JUMP, "base", move="cartwheel"), ["move = 'cartwheel'", "face-to-corner"]),
    (_with(JUMP, "grid", wheel_speed_factor=[3.0]), ["wheel_speed_factor[0] = 3.0"]),
])
def test_jump_spec_errors(data, words):
    with pytest.raises(SpecError) as info:
        parse_spec(data)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize("changes, words", [
    ({"base": {"move": "face-to-corner"}}, ["'face-to-corner'", "two speeds"]),
    ({"base": {"move": "face-to-edge", "wheel_speed_rad_s": 500.0}},
     ["wheel_speed_rad_s and wheel_speed_factor both set"]),
])
def test_jump_settings_checked_before_any_run(changes, words):
    data = copy.deepcopy(JUMP)
    for table, values in changes.items():
        data[table].update(values)
    spec = parse_spec(data)
    with pytest.raises(SpecError) as info:
        check_settings(make_context(spec), spec)
    for w in words:
        assert w in str(info.value)


def test_a_jump_beyond_the_back_emf_limit_is_a_failed_row():
    # a 4 N m brake needs 663 rad/s: beyond the 592.7 rad/s the wheel reaches at 22 V
    from cubex_pin.jump.study import jump_row

    spec = parse_spec(_with(JUMP, "grid", brake_torque=[4.0], wheel_speed_factor=[1.0]))
    row = jump_row(make_context(spec), expand(spec)[0])
    assert row["status"] == "failed" and "beyond the back-EMF limit" in row["error"]


@pytest.mark.slow
def test_a_jump_sweep_writes_its_table_and_map(tmp_path):
    spec = parse_spec(JUMP)
    result = run_sweep(spec, workers=1)
    a, b = result.rows
    assert a["status"] == b["status"] == "ok"
    assert not a["success"] and "undershoot" in a["reason"] and b["success"]
    assert b["wheel_speed_rad_s"] == pytest.approx(b["required_true_rad_s"])
    assert summarize(result.rows)["jumped"] == 1
    write_outputs(tmp_path, spec, result.rows, {})
    assert "success,failed_phase" in (tmp_path / "sweep.csv").read_text().splitlines()[0]
    assert [p.name for p in plot_all(spec, result.rows, tmp_path)] == ["jump_map.png"]


def test_run_tasks_reads_none_as_every_cpu_and_checks_any_count(monkeypatch):
    """workers=None is every CPU (at most one per run); 0 is refused, not taken for None."""
    import os

    from cubex_pin.errors import ParameterError
    from cubex_pin.sweep import runner
    from cubex_pin.sweep.runs import Run

    used = []
    monkeypatch.setattr(runner, "_run_local",
                        lambda task, context, runs, count, report: used.append(count) or [])
    runs = [Run(i, i, None) for i in range(300)]
    for workers in (1, 3, None):
        runner.run_tasks(None, None, runs, workers=workers)
    assert used == [1, 3, min(os.cpu_count() or 1, len(runs))]
    with pytest.raises(ParameterError, match="--workers 0"):
        runner.run_tasks(None, None, runs, workers=0)
