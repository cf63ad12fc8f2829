"""The motor and driver model of Section 4.6: torque k_t i, ±i_max, back-EMF limit (4.62)."""

from __future__ import annotations

import numpy as np
import pytest

from cubex_pin.errors import CubexError, DimensionError, ParameterError, StateError
from cubex_pin.motor import MotorModel, Saturation
from cubex_pin.params import CubeParams

# Limits are computed from the same float formulas the test restates; 1e-12 A / V
# covers the rounding of one multiply-add at currents of ~40 A and voltages of ~25 V.
ATOL = 1e-12


@pytest.fixture
def motor() -> MotorModel:
    return MotorModel.from_params(CubeParams())


def test_constants_from_params(motor):
    p = CubeParams()
    assert (motor.k_t, motor.k_w, motor.R, motor.V_bat, motor.i_max) == (
        p.k_t, p.k_w, p.R, p.V_bat, p.i_max)
    # V_bat / k_w = 22 / 0.0369 and (22 - 0.6 * 4) / 0.0369 (Table D.4, Section 5.1.1)
    assert motor.back_emf_speed_limit == pytest.approx(596.2059620596206, rel=1e-12)
    assert motor.full_current_speed == pytest.approx(531.1653116531165, rel=1e-12)


def test_unsaturated_request_passes_through(motor):
    out = motor.apply([1.0, -2.5, 0.0], [0.0, 100.0, -300.0])
    np.testing.assert_array_equal(out.current_A, [1.0, -2.5, 0.0])
    np.testing.assert_allclose(out.torque_Nm, motor.k_t * np.array([1.0, -2.5, 0.0]), atol=ATOL)
    assert (out.saturation == Saturation.NONE).all()


def test_driver_limit_at_rest(motor):
    # at rest the back-EMF bounds are ±V_bat/R = ±36.7 A, so ±4 A binds
    out = motor.apply([10.0, -7.0], [0.0, 0.0])
    np.testing.assert_array_equal(out.current_A, [4.0, -4.0])
    assert (out.saturation == Saturation.CURRENT).all()
    np.testing.assert_allclose(out.lower_A, [-4.0, -4.0])
    np.testing.assert_allclose(out.upper_A, [4.0, 4.0])


def test_back_emf_limit_near_the_speed_limit(motor):
    omega = 590.0
    out = motor.apply([2.0], [omega])
    expected = (motor.V_bat - motor.k_w * omega) / motor.R  # (4.62) with |V| = V_bat
    assert out.current_A[0] == pytest.approx(expected, abs=ATOL)
    assert out.saturation[0] == Saturation.BACK_EMF
    # the motor voltage is exactly at the battery voltage
    assert motor.R * out.current_A[0] + motor.k_w * omega == pytest.approx(motor.V_bat, abs=ATOL)
    # braking (regenerative) current stays available at that speed
    brake = motor.apply([-3.0], [omega])
    assert brake.current_A[0] == -3.0 and brake.saturation[0] == Saturation.NONE


def test_back_emf_limit_is_symmetric(motor):
    plus = motor.apply([3.0], [570.0])
    minus = motor.apply([-3.0], [-570.0])
    assert minus.current_A[0] == pytest.approx(-plus.current_A[0], abs=ATOL)
    assert minus.saturation[0] == plus.saturation[0] == Saturation.BACK_EMF


def test_both_limits_infeasible_beyond_the_speed_limit(motor):
    # at 700 rad/s the back-EMF alone is 25.8 V > V_bat + R i_max = 24.4 V
    out = motor.apply([0.0, 0.0], [700.0, -700.0])
    np.testing.assert_array_equal(out.current_A, [-4.0, 4.0])
    assert (out.saturation == (Saturation.CURRENT | Saturation.BACK_EMF)).all()


def test_random_requests_respect_every_limit(motor):
    rng = np.random.default_rng(7)
    request = rng.uniform(-20.0, 20.0, 2000)
    speed = rng.uniform(-650.0, 650.0, 2000)  # inside the feasible range (< 661 rad/s)
    out = motor.apply(request, speed)
    assert np.all(np.abs(out.current_A) <= motor.i_max)
    voltage = motor.R * out.current_A + motor.k_w * speed
    assert np.all(np.abs(voltage) <= motor.V_bat + ATOL)
    free = out.saturation == Saturation.NONE
    np.testing.assert_array_equal(out.current_A[free], request[free])
    # every clipped request is flagged, and with the limit that bound it
    clipped = out.current_A != request
    assert np.array_equal(clipped, ~free)
    at_driver = np.isclose(np.abs(out.current_A), motor.i_max, rtol=0.0, atol=ATOL)
    flagged_driver = (out.saturation & Saturation.CURRENT) != 0
    assert np.array_equal(flagged_driver, clipped & at_driver)


def test_held_current_matches_full_model(motor):
    rng = np.random.default_rng(3)
    for _ in range(200):
        request = rng.uniform(-8.0, 8.0, 3)
        speed = rng.uniform(-600.0, 600.0, 3)
        clipped = np.clip(request, -motor.i_max, motor.i_max)
        np.testing.assert_array_equal(motor.held_current(request, speed, clipped),
                                      motor.apply(request, speed).current_A)


@pytest.mark.parametrize("request_A, speed", [([np.nan], [0.0]), ([1.0], [np.inf])])
def test_non_finite_inputs_raise_state_error(motor, request_A, speed):
    with pytest.raises(StateError, match="not finite"):
        motor.apply(request_A, speed)


def test_shape_mismatch(motor):
    with pytest.raises(DimensionError, match="one speed per motor"):
        motor.apply([1.0, 2.0], [0.0])


@pytest.mark.parametrize("field", ["k_t", "k_w", "R", "V_bat", "i_max"])
def test_bad_constants(field):
    values = dict(k_t=0.0369, k_w=0.0369, R=0.6, V_bat=22.0, i_max=4.0)
    values[field] = -1.0
    with pytest.raises(ParameterError, match=field):
        MotorModel(**values)
    assert issubclass(ParameterError, CubexError)
