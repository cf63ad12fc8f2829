"""The thesis' Kane model against Pinocchio at a few hundred seeded random states.

Tolerances: relative to the largest reference magnitude over the states (see
cubex_pin.tolerances): 1e-12 for direct evaluations (round-off is ~1e-15),
1e-10 through a 6x6 solve (mass-matrix condition ~1e2), 1e-9 through Q^-1 at
sin(theta) >= 0.1.
"""

import numpy as np
import pytest

from cubex_pin.kane import (CORRECTED_VARIANT, PRINTED_DYNAMICS_VARIANT, EdgeModel, KaneCube,
                            kane_matrix_form, kane_matrix_form_model)
from cubex_pin.kinematics import Q_dot, Q_inverse, Q_matrix, euler_from_rotation
from cubex_pin.pinocchio_model import PinocchioCube, speed_map
from cubex_pin.sampling import corner_states, edge_states

N_STATES = 300


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.fixture(scope="module")
def setup():
    from cubex_pin.params import CubeParams

    p = CubeParams()
    return p, PinocchioCube(p, "corner"), corner_states(p, N_STATES, seed=7)


def friction_tau(cube, p, u):
    v = cube.v_from_u(u)
    tau = np.zeros(cube.nv)
    tau[cube.n_wheels:] = -p.b * v[cube.n_wheels:]
    return tau


def test_speed_map_is_involutory():
    for n in (1, 3):
        T = speed_map(n)
        np.testing.assert_array_equal(T @ T, np.eye(2 * n))


def test_mass_gravity_bias_match_pinocchio(setup):
    p, cube, states = setup
    kane = KaneCube(p, "corrected")
    M_k, M_p, g_k, g_p, h_k, h_p = [], [], [], [], [], []
    for s in states:
        q = cube.q_from_rotation(s.R, s.wheel_angles)
        M_k.append(kane.mass_matrix())
        M_p.append(cube.mass_matrix_u(q))
        g_k.append(-kane.gravity_torque(s.R))
        g_p.append(cube.gravity_u(q)[:3])
        h_k.append(kane.bias(s.R, s.omega_c, s.omega_w))
        h_p.append(cube.bias_u(q, s.u))
        assert np.all(cube.gravity_u(q)[3:] == 0.0) or np.max(np.abs(cube.gravity_u(q)[3:])) < 1e-15
    assert rel_err(M_k, M_p) < 1e-12
    assert rel_err(g_k, g_p) < 1e-12
    assert rel_err(h_k, h_p) < 1e-12


def test_accelerations_match_aba_with_friction(setup):
    p, cube, states = setup
    kane = KaneCube(p, "corrected")
    a_k, a_p = [], []
    for s in states:
        q = cube.q_from_rotation(s.R, s.wheel_angles)
        a_k.append(np.concatenate(kane.accelerations(s.R, s.omega_c, s.omega_w, s.torque)))
        a_p.append(cube.accelerations_u(q, s.u, s.torque, friction_tau(cube, p, s.u)))
    assert rel_err(a_k, a_p) < 1e-10


def test_printed_gyroscopic_term_is_wrong_and_grows_with_wheel_speed(setup):
    # Erratum (4.54): the printed coefficient I_wz - I_w0 misses I_w0 ω_c × ω_w.
    p, cube, states = setup
    printed = KaneCube(p, "printed")
    for s in states[:50]:
        q = cube.q_from_rotation(s.R, s.wheel_angles)
        err = printed.bias(s.R, s.omega_c, s.omega_w) - cube.bias_u(q, s.u)
        expected = np.concatenate([p.I_w0 * np.cross(s.omega_c, s.omega_w), np.zeros(3)])
        np.testing.assert_allclose(err, expected, rtol=1e-9, atol=1e-13)
    # and with the wheels at rest the printed form is exact
    s = states[0]
    q = cube.q_from_rotation(s.R)
    u = np.concatenate([s.omega_c, np.zeros(3)])
    assert rel_err(printed.bias(s.R, s.omega_c, np.zeros(3)), cube.bias_u(q, u)) < 1e-12


def test_euler_form_4_58_matches_pinocchio(params):
    cube = PinocchioCube(params)
    kane = KaneCube(params)
    got, ref = [], []
    for s in corner_states(params, N_STATES, seed=8, min_sin_theta=0.1):
        E = euler_from_rotation(s.R)
        E_dot = Q_inverse(E) @ s.omega_c
        got.append(kane.euler_accelerations(E, E_dot, s.omega_w, s.torque))
        du = cube.accelerations_u(cube.q_from_euler(E), s.u, s.torque,
                                  friction_tau(cube, params, s.u))
        ref.append(Q_inverse(E) @ (du[:3] - Q_dot(E, E_dot) @ E_dot))
        np.testing.assert_allclose(Q_matrix(E) @ E_dot, s.omega_c, atol=1e-12)
    assert rel_err(got, ref) < 1e-9


def test_kane_matrix_form_body_by_body(setup):
    p, cube, states = setup
    for s in states[:100]:
        q = cube.q_from_rotation(s.R, s.wheel_angles)
        M, h = kane_matrix_form_model(p, s.R, s.u, CORRECTED_VARIANT)
        assert rel_err(M, cube.mass_matrix_u(q)) < 1e-12
        assert rel_err(h, cube.bias_u(q, s.u)) < 1e-12
        # the residual vanishes along Pinocchio's motion (frictionless)
        du = cube.accelerations_u(q, s.u, s.torque)
        res = kane_matrix_form(p, s.R, s.u, du, s.torque, CORRECTED_VARIANT)
        assert np.max(np.abs(res)) < 1e-10 * np.max(np.abs(h))
        # (4.47)'s frame slip reproduces the printed (4.54) exactly
        _, h_print = kane_matrix_form_model(p, s.R, s.u, PRINTED_DYNAMICS_VARIANT)
        assert rel_err(h_print, KaneCube(p, "printed").bias(s.R, s.omega_c, s.omega_w)) < 1e-12


def test_edge_model_matches_pinocchio(params):
    cube = PinocchioCube(params, "edge")
    model = EdgeModel(params, "corrected")
    a_k, a_p, M_p = [], [], []
    for s in edge_states(params, N_STATES, seed=9):
        q = cube.q_from_euler([0.0, s.theta, 0.0])
        u = np.array([s.theta_dot, s.omega_w])
        M_p.append(cube.mass_matrix_u(q))
        a_k.append(model.accelerations(s.theta, s.theta_dot, s.omega_w, s.torque))
        a_p.append(cube.accelerations_u(q, u, np.array([s.torque]), friction_tau(cube, params, u)))
    assert rel_err([model.mass_matrix()] * len(M_p), M_p) < 1e-12
    assert rel_err(a_k, a_p) < 1e-10
    # the printed I_2D of (4.69) is off by several percent (erratum)
    assert abs(EdgeModel(params, "printed").I_2D / M_p[0][0, 0] - 1.0) > 0.01


@pytest.mark.parametrize("changes", [
    {"m_w": 0.35, "r": 0.1, "mu": 0.85},
    {"m_total": 3.5, "I_c0": 0.02, "I_wz": 0.4e-3, "I_w0": 0.21e-3},
    {"cog_offset": (0.004, -0.003, 0.002)},
])
def test_overrides_keep_agreement(params, changes):
    p = params.replace(**changes)
    cube = PinocchioCube(p)
    kane = KaneCube(p)
    for s in corner_states(p, 40, seed=10):
        q = cube.q_from_rotation(s.R, s.wheel_angles)
        assert rel_err(kane.mass_matrix(), cube.mass_matrix_u(q)) < 1e-12
        assert rel_err(kane.bias(s.R, s.omega_c, s.omega_w), cube.bias_u(q, s.u)) < 1e-12
    assert cube.total_mass() == pytest.approx(p.m_total, rel=1e-14)
