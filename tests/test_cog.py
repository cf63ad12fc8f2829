"""Centre-of-gravity finders (Chapter 7): their algebra, their convergence, and the loop."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cubex_pin.cli import main
from cubex_pin.cog import FINDERS, FinderModel, make_finder
from cubex_pin.cog.convergence import loop_model, rest_current, spectrum, stable_range
from cubex_pin.cog.finders import (GradientFinder, Orthogonal716Finder, OrthogonalFinder,
                                   ProjectionFinder, body_down)
from cubex_pin.cog.offset_free import OffsetFreeFinder, offset_free_gain_check
from cubex_pin.cog.study import OFFSETS_M, simulate_finder
from cubex_pin.errors import ParameterError
from cubex_pin.linearize import discrete_model
from cubex_pin.lqr import design_lqr
from cubex_pin.params import CubeParams
from cubex_pin.sim import SimulationConfig, Simulator

P = CubeParams()
TS = 0.016
#: double-precision algebra on vectors of ~0.1 m: a few ulps of 0.1 m
ALGEBRA_TOL_M = 1e-15


def _model(system: str = "corner") -> FinderModel:
    return FinderModel.from_params(P, system, TS)


def _steady_current(model: FinderModel, r_true: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The current whose torque balances the gravity torque of r_true: T = -m_t r x g_B (7.5)."""
    g_body = model.g0 * body_down(model.system, angles)
    return -model.m_t * np.cross(r_true, g_body) / model.k_t


def test_7_14_recovers_the_perpendicular_part_of_the_offset_at_a_steady_state():
    model = _model()
    rng = np.random.default_rng(7)
    angles = np.array([0.3, 0.9, 0.8])
    e_g = body_down("corner", angles)
    for _ in range(20):
        r_hat = model.r_cb_nominal + rng.normal(scale=2e-3, size=3)
        r_true = model.r_cb_nominal + rng.normal(scale=2e-3, size=3)
        i = _steady_current(model, r_true, angles)
        diff = r_true - r_hat
        expected = diff - (diff @ e_g) * e_g
        got = OrthogonalFinder(model).delta_perp(r_hat, angles, i)
        assert np.abs(got - expected).max() < ALGEBRA_TOL_M
        # (7.16): the TRUE vector's perpendicular part, whatever r_hat is
        got_716 = Orthogonal716Finder(model).delta_perp(r_hat, angles, i)
        assert np.abs(got_716 - (r_true - (r_true @ e_g) * e_g)).max() < ALGEBRA_TOL_M


def test_orthogonal_waits_until_the_cube_is_still():
    model = _model()
    finder = OrthogonalFinder(model, 0.1)
    s = model.r_cb_nominal
    angles, current = np.array([0.0, 0.95, 0.78]), np.array([1.0, -1.0, 0.5])
    fast = np.full(3, math.sqrt(0.2 / 3) * 1.01)   # ||dE/dt||^2 just above E_tres
    slow = np.full(3, math.sqrt(0.2 / 3) * 0.99)
    assert np.array_equal(finder.update(s, angles, fast, current), s)
    assert not np.array_equal(finder.update(s, angles, slow, current), s)


def test_projection_keeps_the_length_and_turns_toward_gravity():
    model = _model()
    finder = ProjectionFinder(model, 0.05)
    angles = np.array([0.0, 0.97, 0.80])
    e_g = body_down("corner", angles)
    s = model.r_cb_nominal
    new = finder.update(s, angles, np.zeros(3), np.zeros(3))
    # (7.7): |r| kept to round-off; (7.6): the angle to the gravity line shrinks
    assert abs(np.linalg.norm(new) - np.linalg.norm(s)) < ALGEBRA_TOL_M
    def angle(v):
        return np.arccos(abs(v @ e_g) / np.linalg.norm(v))
    assert angle(new) < angle(s)


def test_gradient_moves_the_setpoint_toward_the_torque():
    model = _model("edge")
    finder = GradientFinder(model, 0.5)
    s = finder.update(finder.initial_state(), np.zeros(1), np.zeros(1), np.array([1.0]))
    # alpha_{k+1} = alpha_k - C_n Ts M with M = k_t i: exactly -0.5 * 0.016 * 0.0369
    assert s[0] == pytest.approx(-0.5 * TS * P.k_t, rel=1e-15)
    assert finder.equilibrium(s)[0] > finder.equilibrium(finder.initial_state())[0]


def test_offset_free_target_is_current_free_at_every_steady_state():
    """(I - A)[Delta; 0] lies in range(B) for the ZOH model: the proof in offset_free.py."""
    for system in ("corner", "edge"):
        linear = discrete_model(P, system)
        finder = OffsetFreeFinder(FinderModel.from_params(P, system, TS), linear)
        n = len(linear.x_equilibrium)
        for k in range(n):
            x = np.zeros(2 * n)
            x[k] = 0.01
            r = (np.eye(2 * n) - linear.A) @ x
            out_of_range = r - linear.B @ (np.linalg.pinv(linear.B) @ r)
            # least squares in double precision on entries ~1e-5: round-off ~1e-20
            assert np.abs(out_of_range).max() < 1e-15 * max(1.0, np.abs(r).max())
        K = design_lqr(linear).K
        assert offset_free_gain_check(K, finder) > 0.1


@pytest.mark.parametrize("system,name", [("corner", "orthogonal"), ("corner", "orthogonal-7.16"),
                                         ("corner", "offset-free"), ("edge", "gradient"),
                                         ("edge", "offset-free")])
def test_default_gains_converge_in_the_linearized_loop(system, name):
    offset = OFFSETS_M[system]
    r_true = np.asarray(P.replace(cog_offset=offset).com)
    sp = spectrum(loop_model(name, P, system, offset), r_true, TS)
    assert sp.stable
    assert np.abs(sp.rest_current_A).max() < 1e-9  # at rest the motors apply no current


def test_projection_diverges_with_the_thesis_pd_lqr():
    """The LQR on (E, dE/dt) leaves the cube tipped toward the offset, so (7.6) turns r̂ away."""
    offset = OFFSETS_M["corner"]
    r_true = np.asarray(P.replace(cog_offset=offset).com)
    for gain in (1e-3, 1e-2, 0.1):
        assert spectrum(loop_model("projection", P, "corner", offset, gain=gain),
                        r_true, TS).rho > 1.0


def test_linearized_range_agrees_with_simulation():
    """(7.16) on the edge: the largest stable gain, checked at half and twice it."""
    rng = stable_range("orthogonal-7.16", P, "edge", OFFSETS_M["edge"])
    assert rng.low is not None and rng.high < 0.2
    inside = simulate_finder("edge", "orthogonal-7.16", 0.5 * rng.high, P, duration_s=20.0)
    outside = simulate_finder("edge", "orthogonal-7.16", 2.0 * rng.high, P, duration_s=20.0)
    assert inside.converged and not inside.fell
    assert not outside.converged


@pytest.mark.slow
@pytest.mark.parametrize("system", ["corner", "edge"])
def test_every_linearized_range_agrees_with_simulation(system):
    from cubex_pin.cog.study import finders_for
    for name in finders_for(system):
        rng = stable_range(name, P, system, OFFSETS_M[system])
        if rng.high is None:
            assert not simulate_finder(system, name, None, P).converged
            continue
        assert simulate_finder(system, name, 0.5 * rng.high, P).converged
        if rng.high < type(make_finder(name, P, discrete_model(P, system))).max_gain:
            assert not simulate_finder(system, name, 2.0 * rng.high, P).converged


def test_a_misaligned_gravity_vector_leaves_7_14_with_a_current_and_not_7_16():
    """Why (7.16) works on the real cube: its rest point needs only T = 0 (Section 7.2.2.1)."""
    offset, error = OFFSETS_M["corner"], np.radians([0.0, 0.5, 0.0])
    u_714 = rest_current("orthogonal", P, "corner", offset, gravity_bias_rad=error)
    u_716 = rest_current("orthogonal-7.16", P, "corner", offset, gravity_bias_rad=error)
    assert np.linalg.norm(u_714) > 1.0          # amps: it spins the wheels up
    assert np.linalg.norm(u_716) < 1e-9         # round-off of the rest point


@pytest.mark.slow
def test_a_misaligned_gravity_vector_fells_7_14_and_not_7_16_in_simulation():
    error = (0.0, math.radians(0.5), 0.0)
    fell = simulate_finder("corner", "orthogonal", None, P, duration_s=40.0,
                           gravity_error_rad=error)
    kept = simulate_finder("corner", "orthogonal-7.16", None, P, duration_s=40.0,
                           gravity_error_rad=error)
    assert fell.fell and kept.converged and not kept.fell


@pytest.mark.parametrize("argv", [
    ["--system", "corner", "--cog-offset-mm", "2,-2,0", "--cog-finder", "orthogonal"],
    ["--system", "edge", "--cog-offset-mm", "0,2,0", "--cog-finder", "gradient"],
])
def test_done_when_two_minutes_up_with_bounded_wheels(tmp_path, argv):
    out = tmp_path / "run"
    assert main(["simulate", *argv, "--duration", "120", "--no-plots", "--out", str(out)]) == 0
    record = json.loads((out / "result.json").read_text())
    cog = record["cog"]
    assert not record["fell"] and cog["converged"]
    assert set(cog) >= {"finder", "gain", "r_cb_true_m", "r_cb_estimated_m", "converged",
                        "converged_time_s", "mean_abs_current_last_10s_A",
                        "max_abs_wheel_speed_rad_s"}
    # "well below the back-EMF limit" (596 rad/s): under a third of it
    assert cog["max_abs_wheel_speed_rad_s"] < record["back_emf_speed_limit_rad_s"] / 3
    assert cog["mean_abs_current_last_10s_A"] < 0.02


def test_every_converging_finder_keeps_the_fall_scenarios_up():
    for system, names in (("corner", ("orthogonal", "orthogonal-7.16", "offset-free")),
                          ("edge", ("gradient", "orthogonal", "orthogonal-7.16",
                                    "offset-free"))):
        for name in names:
            config = SimulationConfig(system, duration_s=20.0, cog_offset_m=OFFSETS_M[system],
                                      cog_finder=name)
            result = Simulator(config, P).run()
            assert not result.fell and result.cog["converged"], (system, name)
        none = Simulator(SimulationConfig(system, duration_s=20.0,
                                          cog_offset_m=OFFSETS_M[system]), P).run()
        assert none.fell  # the scenario the finders fix


@pytest.mark.parametrize("changes,match", [
    ({"cog_gain": 0.1}, "no effect without a cog finder"),
    ({"cog_finder": "gradient"}, "defined for"),
    ({"cog_finder": "orthogonal", "cog_gain": -1.0}, "expected a finite number > 0"),
    ({"cog_finder": "orthogonal", "cog_gain": float("nan")}, "gain = nan"),
    ({"cog_finder": "offset-free", "cog_gain": 1.5}, "<= 1"),
    ({"cog_finder": "magic"}, "expected one of"),
    ({"cog_gravity_error_rad": (0, 0, 0)}, "no effect without a cog finder"),
])
def test_bad_finder_configuration_is_named(changes, match):
    with pytest.raises(ParameterError, match=match):
        SimulationConfig("corner", **changes)


def test_cli_rejects_a_bad_gain_in_one_line(tmp_path, capsys):
    code = main(["simulate", "--system", "edge", "--cog-finder", "gradient", "--cog-gain", "0",
                 "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "cubex: error:" in err and "gain = 0.0" in err


def test_finder_names_are_the_registry():
    assert FINDERS == ("none", "gradient", "projection", "orthogonal", "orthogonal-7.16",
                       "offset-free")
