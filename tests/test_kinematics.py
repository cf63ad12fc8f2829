"""ZXZ Euler angles (4.4), rate map (4.7)/(4.71), equilibria (4.10)-(4.12)."""

import numpy as np
import pytest

from cubex_pin.errors import DimensionError, StateError
from cubex_pin.kinematics import (Q_dot, Q_inverse, Q_matrix, equilibrium_euler,
                                  euler_from_rotation, rotation_from_euler, rotation_printed,
                                  tilt_from_vertical)


def test_scipy_zxz_is_the_printed_matrix(rng):
    for _ in range(200):
        E = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(rotation_from_euler(E), rotation_printed(E), atol=1e-15)


def test_euler_round_trip(rng):
    for _ in range(200):
        E = np.array([rng.uniform(-3, 3), rng.uniform(0.1, 3.0), rng.uniform(-3, 3)])
        np.testing.assert_allclose(euler_from_rotation(rotation_from_euler(E)), E, atol=1e-12)


def test_Q_is_the_body_rate_map(rng):
    # finite difference of R along E + t Ė, central, h = 1e-6: error O(h^2) ~ 1e-12
    h = 1e-6
    for _ in range(50):
        E = np.array([rng.uniform(-3, 3), rng.uniform(0.2, 2.9), rng.uniform(-3, 3)])
        Ed = rng.normal(size=3)
        R = rotation_from_euler(E)
        dR = (rotation_from_euler(E + h * Ed) - rotation_from_euler(E - h * Ed)) / (2 * h)
        W = R.T @ dR
        np.testing.assert_allclose(Q_matrix(E) @ Ed, [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)
        np.testing.assert_allclose(Q_inverse(E) @ Q_matrix(E), np.eye(3), atol=1e-12)
        Qd = (Q_matrix(E + h * Ed) - Q_matrix(E - h * Ed)) / (2 * h)
        np.testing.assert_allclose(Q_dot(E, Ed), Qd, atol=1e-8)


def test_Q_inverse_singular_at_theta_zero():
    with pytest.raises(StateError, match="singular"):
        Q_inverse([0.0, 0.0, 0.3])


def test_corner_equilibrium_4_12():
    E0 = equilibrium_euler([0.09, 0.09, 0.09])
    np.testing.assert_allclose(E0, [0.0, np.arctan(np.sqrt(2)), np.pi / 4], atol=1e-15)
    assert tilt_from_vertical(rotation_from_euler(E0), [1, 1, 1]) < 1e-15


def test_offset_equilibrium_is_vertical(rng):
    for _ in range(100):
        c = np.array([0.09, 0.09, 0.09]) + rng.uniform(-0.03, 0.03, 3)
        E0 = equilibrium_euler(c, phi=rng.uniform(-3, 3))
        assert tilt_from_vertical(rotation_from_euler(E0), c) < 1e-14


def test_printed_second_form_of_4_11_wrong_for_negative_rx():
    c = np.array([-0.02, 0.05, 0.08])
    good = equilibrium_euler(c)
    bad = equilibrium_euler(c, printed_theta=True)
    assert tilt_from_vertical(rotation_from_euler(good), c) < 1e-14
    assert tilt_from_vertical(rotation_from_euler(bad), c) > 1.0  # the mass centre ends up low
    # for r_x > 0 both printed forms agree
    c = np.array([0.08, 0.1, 0.09])
    np.testing.assert_allclose(equilibrium_euler(c, printed_theta=True), equilibrium_euler(c),
                               atol=1e-15)


def test_shape_errors():
    with pytest.raises(DimensionError, match=r"E has shape \(2,\)"):
        Q_matrix([0.1, 0.2])
