"""``cubex sweep --plant-params`` and ``tilt_from = "plant"``: a design run on another cube,
from the same true states (issue 20, item 4: the identified design against the nominal
one on the drawn cube)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubex_pin.cli import main
from cubex_pin.kane import KaneCube
from cubex_pin.kinematics import rotation_from_euler
from cubex_pin.params import CubeParams
from cubex_pin.sim import Simulator
from cubex_pin.sweep import SpecError, expand, parse_spec, run_sweep
from cubex_pin.sweep.execute import build
from cubex_pin.sweep.runner import make_context
from cubex_pin.tomlfile import write_toml

#: a drawn-looking cube: heavier, another inertia, a 2 mm mass-centre offset off every axis
PLANT = CubeParams().replace(m_total=3.05, I_c0=0.0155, cog_offset=(0.0012, -0.0009, 0.0013))


def _spec(system: str, tilt_from: str = "plant", **grid) -> object:
    grid = grid or {"initial_tilt_deg": [2.0]}
    return parse_spec({"sweep": {"name": "t", "system": system, "duration_s": 0.4,
                                 "tilt_from": tilt_from}, "grid": grid})


def _true_tilt_deg(sim: Simulator, angles: tuple[float, ...], system: str) -> float:
    """The PLANT's mass centre's tilt from the vertical at the run's initial angles."""
    x_eq = np.asarray(sim.model.x_equilibrium, dtype=float)
    E = x_eq + np.asarray(angles) if system == "corner" else np.array([0.0, x_eq[0] + angles[0],
                                                                       0.0])
    c = rotation_from_euler(E) @ KaneCube(sim.plant_params).first_moment
    if system == "edge":  # the tilt in the plane across the edge; R_x(beta) takes z to -y
        return math.degrees(math.atan2(-c[1], c[2]))
    return math.degrees(math.acos(c[2] / np.linalg.norm(c)))


@pytest.mark.parametrize("system, tilt", [("corner", 2.0), ("corner", 0.0), ("edge", 2.0),
                                          ("edge", -1.5)])
def test_tilt_from_plant_tilts_the_true_mass_centre(system, tilt):
    """With the design on the nominal cube and the plant another, the start is ``tilt`` from
    the PLANT's balance point (to 1e-9 deg: rotations composed in double precision), while
    from the controller's equilibrium it is not (the two balance points differ by ~1 deg)."""
    grid = {"initial_tilt_deg": [tilt]}
    if system == "corner":
        grid["initial_azimuth_deg"] = [135.0]
    for tilt_from, expect_exact in (("plant", True), ("controller", False)):
        spec = _spec(system, tilt_from, **grid)
        context = make_context(spec, CubeParams(), PLANT)
        (run,) = expand(spec, PLANT)
        config, plant, design = build(context, run)
        assert plant == PLANT and design == CubeParams()
        sim = Simulator(config, plant, nominal=design)
        got = _true_tilt_deg(sim, config.initial_angles_rad, system)
        if expect_exact:
            assert got == pytest.approx(tilt, abs=1e-9)
        else:
            assert abs(abs(got) - abs(tilt)) > 0.05


@pytest.mark.parametrize("system", ["corner", "edge"])
def test_tilt_from_plant_with_an_offset_setting_and_design_on_plant(system):
    """The setting's offset moves the plant the Simulator builds, and under design_on_plant
    the model too: the start is still ``tilt`` from that plant's balance point."""
    grid = {"initial_tilt_deg": [1.5]}
    if system == "corner":
        grid["initial_azimuth_deg"] = [200.0]
    for extra in ({}, {"design_on_plant": True}):
        data = {"sweep": {"name": "t", "system": system, "duration_s": 0.4,
                          "tilt_from": "plant"}, "grid": grid,
                "base": {"cog_offset_mm": [0.0, 1.5, -1.0], **extra}}
        spec = parse_spec(data)
        (run,) = expand(spec, PLANT)
        config, plant, design = build(make_context(spec, CubeParams(), PLANT), run)
        sim = Simulator(config, plant, nominal=design)
        assert sim.plant_params.cog_offset == pytest.approx((0.0, 1.5e-3, -1.0e-3))
        assert _true_tilt_deg(sim, config.initial_angles_rad, system) == pytest.approx(
            1.5, abs=1e-9)


def test_tilt_from_plant_is_the_old_tilt_when_plant_and_design_agree():
    """On the nominal cube both references are the same equilibrium: the same start to
    1e-12 rad (the same rotation, composed differently)."""
    for system, grid in (("corner", {"initial_tilt_deg": [2.5], "initial_azimuth_deg": [60.0]}),
                         ("edge", {"initial_tilt_deg": [2.5]})):
        starts = []
        for tilt_from in ("plant", "controller"):
            spec = _spec(system, tilt_from, **grid)
            (run,) = expand(spec)
            config, _, _ = build(make_context(spec, PLANT), run)
            starts.append(np.asarray(config.initial_angles_rad))
        np.testing.assert_allclose(starts[0], starts[1], rtol=0, atol=1e-12)


def test_plant_params_equal_to_params_is_the_plain_sweep(tmp_path):
    """``--plant-params P --params P`` runs the controller built outside the Simulator on the
    same cube: the same rows as ``--params P`` alone (the same arithmetic; 1e-9 relative
    allows only a different order of the same sums)."""
    spec = _spec("edge", "controller", initial_tilt_deg=[1.0, -2.0])
    plain = run_sweep(spec, PLANT, workers=1).rows
    same = run_sweep(spec, PLANT, workers=1, plant=PLANT).rows
    for a, b in zip(plain, same, strict=True):
        assert a["status"] == b["status"] == "ok"
        for key in ("max_tilt_deg", "final_tilt_deg", "max_abs_current_A"):
            assert b[key] == pytest.approx(a[key], rel=1e-9)


def test_the_identified_design_balances_where_the_nominal_leans(tmp_path, capsys):
    """The CLI end to end on the edge: the plant is PLANT; designed on PLANT itself (what a
    perfect identification gives) the cube ends at its balance point, designed on the
    nominal cube it ends leaning by about the balance points' difference (> 0.3 deg, while
    the perfect design is within 0.05 deg after 1.5 s)."""
    plant = write_toml(tmp_path / "plant.toml", PLANT.to_dict())
    nominal = write_toml(tmp_path / "nominal.toml", CubeParams().to_dict())
    spec = tmp_path / "spec.toml"
    spec.write_text("[sweep]\nname = 'id'\nsystem = 'edge'\nduration_s = 1.5\n"
                    "tilt_from = 'plant'\n[grid]\ninitial_tilt_deg = [-1.0, 1.0]\n")
    leans = {}
    for design, params in (("nominal", nominal), ("perfect", plant)):
        out = tmp_path / design
        assert main(["sweep", "--spec", str(spec), "--params", str(params), "--plant-params",
                     str(plant), "--workers", "1", "--no-plots", "--out", str(out)]) == 0
        import json

        record = json.loads((out / "sweep.json").read_text())
        assert record["cubes"] == {"params": str(params), "plant_params": str(plant)}
        assert all(r["status"] == "ok" and not r["fell"] for r in record["rows"])
        leans[design] = max(abs(r["final_tilt_deg"]) for r in record["rows"])
    assert leans["perfect"] < 0.05 < 0.3 < leans["nominal"]


@pytest.mark.parametrize("text, words", [
    ("[sweep]\nname = 't'\nsystem = 'edge'\nduration_s = 0.2\ncontroller_params = 'plant'\n",
     ["--plant-params", "controller_params = 'plant' would ignore --params"]),
    ("[sweep]\nname = 't'\nsystem = 'free'\nduration_s = 0.2\n",
     ["--plant-params", "not to a jump sweep"]),
])
def test_plant_params_refused_where_it_means_nothing(tmp_path, capsys, text, words):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    plant = write_toml(tmp_path / "plant.toml", PLANT.to_dict())
    assert main(["sweep", "--spec", str(spec), "--plant-params", str(plant), "--out",
                 str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("sweep, words", [
    ({"tilt_from": "floor"}, ["tilt_from = 'floor'", "'controller'", "'plant'"]),
    ({"system": "free", "tilt_from": "plant"}, ["tilt_from = 'plant'", "balancing systems"]),
])
def test_tilt_from_checked(sweep, words):
    data = {"sweep": {"name": "t", "system": "edge", "duration_s": 0.2, **sweep}}
    with pytest.raises(SpecError) as exc:
        parse_spec(data)
    assert all(w in str(exc.value) for w in words), str(exc.value)
