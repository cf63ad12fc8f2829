"""The thesis' hand-derived model (Section 4.5, 4.7), as printed and as corrected.

Speeds u = (omega_c, omega_w): the casing rate in B and the ABSOLUTE wheel
spins with the sign of Table 4.2.  Every function takes ``form``:

``"printed"``
    the equations exactly as printed: gyroscopic coefficient (I_wz - I_w0) in
    (4.54)/(4.58), wheel friction on the absolute spin without reaction on the
    casing (4.55), and for the edge model (4.70) I_2D = M l^2 + I_c0 with the
    friction sign of (4.70).
``"corrected"``
    the forms the cross-check with Pinocchio supports: gyroscopic coefficient
    I_wz (the wheels' angular momentum rate must be taken in the casing frame,
    in which their inertia is constant; see :func:`kane_matrix_form`), friction
    b on the wheel's speed relative to the casing acting on both bodies.

The corner equations are

    I_3D dω_c/dt + ω_c × (Ĩ_3D ω_c) - c_gyro ω_c × ω_w = T + τ_f,c + (m_c r_1 + m_w r̃_w) × g   (4.54)
    Θ_wz dω_w/dt = T + τ_f,w                                                              (4.55)

with the inertias of (4.53).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .errors import ParameterError
from .kinematics import Q_dot, Q_matrix, gravity_in_body, rotation_from_euler, skew
from .params import CubeParams

Form = Literal["printed", "corrected"]
FORMS: tuple[str, ...] = ("printed", "corrected")


def _check_form(form: str) -> None:
    if form not in FORMS:
        raise ParameterError(f"form = {form!r}: expected one of {FORMS}")


@dataclass(frozen=True)
class KaneCube:
    """The corner-balancing model of Section 4.5.5.

    Parameters
    ----------
    params : CubeParams
    form : {"printed", "corrected"}
    """

    params: CubeParams
    form: Form = "corrected"

    def __post_init__(self) -> None:
        _check_form(self.form)

    # ------------------------------------------------------------- (4.53)
    @property
    def I_tilde_3D(self) -> np.ndarray:
        """Ĩ_3D = Σ -m_k S(r_k)^2 (kg m^2), (4.53)."""
        p = self.params
        total = -p.m_c * skew(p.r_casing) @ skew(p.r_casing)
        for r_k in p.r_wheels:
            total = total - p.m_w * skew(r_k) @ skew(r_k)
        return total

    @property
    def I_3D(self) -> np.ndarray:
        """I_3D = Ĩ_3D + I_1 + Θ_w0 (kg m^2), (4.53)."""
        p = self.params
        return self.I_tilde_3D + p.I_casing + 2.0 * p.I_w0 * np.eye(3)

    @property
    def first_moment(self) -> np.ndarray:
        """m_c r_1 + m_w r̃_w (kg m), the gravity lever of (4.54)."""
        p = self.params
        return p.m_c * p.r_casing + p.m_w * p.r_wheels.sum(axis=0)

    @property
    def gyroscopic_coefficient(self) -> float:
        """c_gyro of (4.54): I_wz - I_w0 printed, I_wz corrected (kg m^2)."""
        p = self.params
        return p.I_wz - p.I_w0 if self.form == "printed" else p.I_wz

    # ------------------------------------------------------------- pieces
    def gravity_torque(self, R: np.ndarray) -> np.ndarray:
        """T_G = (m_c r_1 + m_w r̃_w) × g_B (N m) for orientation R_B^A."""
        return np.cross(self.first_moment, gravity_in_body(R, self.params.g))

    def mass_matrix(self) -> np.ndarray:
        """6x6 mass matrix in u: blockdiag(I_3D, Θ_wz) (the same in both forms)."""
        M = np.zeros((6, 6))
        M[:3, :3] = self.I_3D
        M[3:, 3:] = self.params.I_wz * np.eye(3)
        return M

    def bias(self, R: np.ndarray, omega_c: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        """Bias h with M du/dt + h = Q(T): gyroscopic terms minus gravity torque."""
        casing = (np.cross(omega_c, self.I_tilde_3D @ omega_c)
                  - self.gyroscopic_coefficient * np.cross(omega_c, omega_w)
                  - self.gravity_torque(R))
        return np.concatenate([casing, np.zeros(3)])

    def friction_forces(self, omega_c: np.ndarray, omega_w: np.ndarray) -> np.ndarray:
        """Generalized wheel-friction forces in u (N m)."""
        b = self.params.b
        if self.form == "printed":
            return np.concatenate([np.zeros(3), -b * omega_w])  # (4.55) as printed
        relative = -b * (omega_w + omega_c)  # = b v_rel: friction acts on the bearing
        return np.concatenate([relative, relative])

    @staticmethod
    def input_forces(torque: np.ndarray) -> np.ndarray:
        """Generalized forces of the motor torques T: T on the casing rows and wheel rows."""
        torque = np.asarray(torque, dtype=float)
        return np.concatenate([torque, torque])

    def accelerations(self, R: np.ndarray, omega_c, omega_w, torque,
                      friction: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(dω_c/dt, dω_w/dt) (rad/s^2) from (4.54)-(4.55)."""
        omega_c = np.asarray(omega_c, dtype=float)
        omega_w = np.asarray(omega_w, dtype=float)
        rhs = self.input_forces(torque) - self.bias(R, omega_c, omega_w)
        if friction:
            rhs = rhs + self.friction_forces(omega_c, omega_w)
        du = np.linalg.solve(self.mass_matrix(), rhs)
        return du[:3], du[3:]

    # -------------------------------------------------------- Euler form
    def euler_accelerations(self, E, E_dot, omega_w, torque, friction: bool = True) -> np.ndarray:
        """d²E/dt² by the Euler-angle form (4.58).

        Ë = (I_3D Q)^-1 (T + T_G + c_gyro QĖ × ω_w - QĖ × (Ĩ_3D QĖ) - I_3D Q̇ Ė)
        (+ friction on the casing in the corrected form).
        """
        E = np.asarray(E, dtype=float)
        E_dot = np.asarray(E_dot, dtype=float)
        omega_w = np.asarray(omega_w, dtype=float)
        Q = Q_matrix(E)
        omega_c = Q @ E_dot
        R = rotation_from_euler(E)
        rhs = (np.asarray(torque, dtype=float) + self.gravity_torque(R)
               + self.gyroscopic_coefficient * np.cross(omega_c, omega_w)
               - np.cross(omega_c, self.I_tilde_3D @ omega_c)
               - self.I_3D @ Q_dot(E, E_dot) @ E_dot)
        if friction:
            rhs = rhs + self.friction_forces(omega_c, omega_w)[:3]
        return np.linalg.solve(self.I_3D @ Q, rhs)


# ------------------------------------------------------------------ (3.35)
@dataclass(frozen=True)
class KaneVariant:
    """Choices in evaluating Kane's matrix form (3.35) body by body.

    Attributes
    ----------
    star_sign : +1 or -1
        (3.35) is printed with (T_k - T_k*), (F_k - F_k*) while (3.25) defines
        the inertia forces with the minus sign included; Kane's equations (3.22)
        need (T_k + T_k*).  -1 reproduces the print.
    wheel_axis_sign : +1 or -1
        The wheel rows of (4.28)-(4.30) print ∂ω_k/∂ω_wk = +1, while Table 4.2
        gives ω_k = -ω_wk along the axis: -1 is correct.
    gyroscopic_frame : "body" or "casing"
        (3.25b) T* = -I ω̇ - ω_k × (I ω_k) holds in the body's own frame; the
        thesis uses it with I_k and ω̇_k in the casing frame B ("body", printed,
        (4.47)); in B the rate is ω_c × (I_k ω_k) ("casing", correct).
    """

    star_sign: int = 1
    wheel_axis_sign: int = -1
    gyroscopic_frame: str = "casing"


PRINTED_VARIANT = KaneVariant(star_sign=-1, wheel_axis_sign=1, gyroscopic_frame="body")
CORRECTED_VARIANT = KaneVariant()
#: The print with only the sign slips of (3.35) and (4.28) fixed: isolates (4.47).
PRINTED_DYNAMICS_VARIANT = KaneVariant(star_sign=1, wheel_axis_sign=-1, gyroscopic_frame="body")


def kane_jacobians(wheel_axis_sign: int = -1) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """Angular-velocity Jacobians J_ωk (3x6) of (4.27)-(4.30), k = casing, wheel 1..3."""
    jac = [np.hstack([np.eye(3), np.zeros((3, 3))])]
    for k in range(3):
        J = np.zeros((3, 6))
        J[:, :3] = np.eye(3)
        J[k, k] = 0.0
        J[k, 3 + k] = float(wheel_axis_sign)
        jac.append(J)
    return jac


def kane_matrix_form(params: CubeParams, R: np.ndarray, u: np.ndarray, u_dot: np.ndarray,
                     torque: np.ndarray, variant: KaneVariant = CORRECTED_VARIANT) -> np.ndarray:
    """Residual of Kane's equations in matrix form (3.35), body by body.

    Σ_k J_ωk^T (T_k ± T_k*) + J_vk^T (F_k ± F_k*) with J_vk = [-S(r_k), 0] (4.31),
    a_k by (3.7), T_k* and F_k* by (3.25) and the motor torque T acting on the
    casing (+T) and on wheel k (-T_k e_k).  No friction.  The residual is zero
    along the true motion; it is affine in u_dot, so the model's mass matrix is
    -∂residual/∂u_dot.
    """
    p = params
    u = np.asarray(u, dtype=float)
    u_dot = np.asarray(u_dot, dtype=float)
    torque = np.asarray(torque, dtype=float)
    omega_c, omega_c_dot = u[:3], u_dot[:3]
    g_body = gravity_in_body(R, p.g)
    bodies = [(p.m_c, p.r_casing, p.I_casing, torque)]
    for k in range(3):
        bodies.append((p.m_w, p.r_wheels[k], p.I_wheel(k), -torque[k] * np.eye(3)[k]))
    residual = np.zeros(6)
    # the motion itself follows Table 4.2 (J_true); the variant's J_w only projects
    for (mass, r_k, I_k, T_k), J_w, J_true in zip(bodies, kane_jacobians(variant.wheel_axis_sign),
                                                   kane_jacobians(-1)):
        omega_k = J_true @ u
        omega_k_dot = J_true @ u_dot  # component rates in B (J is constant in B)
        frame_rate = omega_k if variant.gyroscopic_frame == "body" else omega_c
        T_star = -I_k @ omega_k_dot - np.cross(frame_rate, I_k @ omega_k)
        a_k = np.cross(omega_c_dot, r_k) + np.cross(omega_c, np.cross(omega_c, r_k))
        F_star = -mass * a_k
        J_v = np.hstack([-skew(r_k), np.zeros((3, 3))])
        residual += J_w.T @ (T_k + variant.star_sign * T_star)
        residual += J_v.T @ (mass * g_body + variant.star_sign * F_star)
    return residual


def kane_matrix_form_model(params: CubeParams, R: np.ndarray, u: np.ndarray,
                           variant: KaneVariant = CORRECTED_VARIANT
                           ) -> tuple[np.ndarray, np.ndarray]:
    """(M, h) extracted from :func:`kane_matrix_form`: residual = Q(T) - M u̇ - h.

    With torque zero, residual(u̇) = -M u̇ - h; M by unit accelerations.
    """
    zero = np.zeros(6)
    h = -kane_matrix_form(params, R, u, zero, np.zeros(3), variant)
    M = np.column_stack([-kane_matrix_form(params, R, u, e, np.zeros(3), variant) - h
                         for e in np.eye(6)])
    return M, h


# ------------------------------------------------------------- (4.70) 2D
@dataclass(frozen=True)
class EdgeModel:
    """Edge balancing about X_B with wheel 1, Section 4.7.

    State (theta, theta_dot, omega_w), theta the ZXZ angle with phi = psi = 0;
    beta = theta - pi/4 is the tilt of the geometric centre (4.67).

    ``printed``: (4.70) with I_2D = M l^2 + I_c0, l = sqrt(2) r, gravity M g l
    sin(beta) (all masses at the centre) and q̈_2 = T/I_wz + b q̇_2/I_wz.
    ``corrected``: the same bodies as the corner model: I_2D = e_x^T I_3D e_x
    (wheel centres at (4.1), the non-axial inertia 2 I_w0 of wheels 2 and 3
    included), gravity from the true first moment, relative-speed friction.
    """

    params: CubeParams
    form: Form = "corrected"

    def __post_init__(self) -> None:
        _check_form(self.form)

    @property
    def I_2D(self) -> float:
        """Moment of inertia about the balancing edge (kg m^2), (4.69)."""
        p = self.params
        if self.form == "printed":
            return p.m_total * 2.0 * p.r**2 + p.I_c0
        return float(KaneCube(p, "corrected").I_3D[0, 0])

    def gravity_torque(self, theta: float) -> float:
        """Gravity torque about the edge (N m), positive along +theta."""
        p = self.params
        if self.form == "printed":
            l = np.sqrt(2.0) * p.r
            return p.m_total * p.g * l * np.sin(theta - np.pi / 4.0)
        R = rotation_from_euler([0.0, theta, 0.0])
        return float(KaneCube(p, "corrected").gravity_torque(R)[0])

    def gravity_stiffness(self, theta: float) -> float:
        """d(gravity torque)/d theta (N m/rad), analytic."""
        p = self.params
        if self.form == "printed":
            l = np.sqrt(2.0) * p.r
            return p.m_total * p.g * l * np.cos(theta - np.pi / 4.0)
        R = rotation_from_euler([0.0, theta, 0.0])
        g_world = np.array([0.0, 0.0, -p.g])
        dR = R @ skew(np.array([1.0, 0.0, 0.0]))  # d R_x(theta) / d theta
        return float(np.cross(KaneCube(p, "corrected").first_moment, dR.T @ g_world)[0])

    def mass_matrix(self) -> np.ndarray:
        """2x2 mass matrix in (theta_dot, omega_w1)."""
        return np.diag([self.I_2D, self.params.I_wz])

    def accelerations(self, theta: float, theta_dot: float, omega_w: float, torque: float,
                      friction: bool = True) -> tuple[float, float]:
        """(theta_ddot, omega_w_dot) (rad/s^2), (4.70)."""
        p = self.params
        b = p.b if friction else 0.0
        if self.form == "printed":
            theta_ddot = self.gravity_torque(theta) / self.I_2D + torque / self.I_2D
            omega_dot = torque / p.I_wz + b * omega_w / p.I_wz  # sign as printed
            return float(theta_ddot), float(omega_dot)
        tau_f = -b * (omega_w + theta_dot)
        theta_ddot = (self.gravity_torque(theta) + torque + tau_f) / self.I_2D
        omega_dot = (torque + tau_f) / p.I_wz
        return float(theta_ddot), float(omega_dot)
