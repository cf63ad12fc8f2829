"""Balancing with a multisine: the closed loop's spectra, period by period, and the plant's
frequency response (the edge as ETH did, the corner's three axes at once).

The cube balances under its controller while a periodic multisine is added to the current
(:mod:`.experiments`).  After the first (transient) period every period of the response is
the same up to noise, so the spectra of P periods (:func:`periodic_spectra`) give at each
excited bin k the means Ȳ(k), Ū(k) and, from their spread, the noise.  The plant relation
between the measured current and the measured body rate holds whatever the controller did
(closed loop or not): the residual of a model G,

    E(k) = Ȳ(k) - G(z_k) Ū(k),     z_k = exp(2 pi j k / N),

is the measurement noise only, whose variance at k is estimated from the P periods at the
2M + 1 bins around k (excited or not: the noise spectrum is smooth, and this pools
2 (2M + 1)(P - 1) degrees of freedom instead of 2 (P - 1)), with the same G
(:func:`noise_variance`).  The feedback correlates the current with the measured noise,
which biases this "direct" estimate by the noise-to-excitation power at the excited bins,
reduced P-fold by the averaging: negligible at the signal-to-noise ratios of the
experiments (Pintelon & Schoukens 2012, sec. 9.2).

The model (:func:`zoh_response`): sample j carries the gyro read at t_j and the current
measured over [t_{j-1}, t_j] (docs/protocol.md 5.3; the virtual cube), so with the
zero-order-hold discretization x_j = Φ x_{j-1} + Γ u_j of the continuous linear plant,
G(z) = z C (zI - Φ)^-1 Γ: exact for a piecewise-constant current, no half-sample delay or
sinc approximation.  The continuous plant is the linearized casing row (4.54)/(4.70) at
the mean pose (:mod:`.regressors`): I_3D dω/dt = K_g δ + k_t u_eff + I_wz ω × ω̄_w, with
u_eff = i - (b/k_t) ω_rel (the wheels' friction on the casing, (4.55) corrected) and
K_g = g_0 c^T - (c · g_0) 1 the gravity stiffness (g_0: gravity in B at the mean pose, from
the accelerometers).  The statics of every period, c × ḡ_B + k_t ū_eff = 0, fix the
components of c across gravity, the dynamics the rest.

``python-control`` gives the same responses (``control.c2d``, evaluated on the unit
circle; a test checks the two agree to 1e-12) and the measured frequency response data
of the plots (``control.FrequencyResponseData``); the fits' inner loop computes
Φ, Γ with one matrix exponential, 100 times faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from ..errors import ParameterError
from .data import ExperimentLog, check_window, wheel_speed_mean
from .experiments import MULTISINE_PERIODS
from .signals import Multisine

#: Bins on each side of an excited bin whose period spread estimates its noise.
NOISE_HALF_WIDTH = 3
#: Fewest averaged periods a fit accepts (their spread is the noise estimate).
MIN_PERIODS = 2


@dataclass
class Spectra:
    """Per-period spectra of one log's measured window.

    Attributes
    ----------
    excited : ndarray of int
        The excited bins k (all inputs).
    bins : ndarray of int
        The bins kept: every excited bin and :data:`NOISE_HALF_WIDTH` on each side.
    Y, U : ndarray, complex, shape (P, len(bins), n)
        DFT of the body rate (rad/s) and of u_eff (A) per period at ``bins``.
    gravity_body : ndarray, shape (P, 3)
        Each period's mean gravity in B, -mean(specific force) (m/s^2).
    u_mean : ndarray, shape (P, n)
        Each period's mean u_eff (A).
    wheel_speed_mean : ndarray, shape (n,)
        The wheels' mean relative speed over the window (rad/s).
    N, P : int
    Ts : float
    rows : ndarray of int
        The window's rows in the log.
    """

    excited: np.ndarray
    bins: np.ndarray
    Y: np.ndarray
    U: np.ndarray
    gravity_body: np.ndarray
    u_mean: np.ndarray
    wheel_speed_mean: np.ndarray
    N: int
    P: int
    Ts: float
    rows: np.ndarray

    @property
    def z(self) -> np.ndarray:
        return np.exp(2j * math.pi * self.bins / self.N)

    @property
    def frequencies_Hz(self) -> np.ndarray:
        return self.bins / (self.N * self.Ts)

    def excited_mask(self) -> np.ndarray:
        return np.isin(self.bins, self.excited)


def measured_window(log: ExperimentLog, excitation: Multisine) -> tuple[np.ndarray, int]:
    """(rows, P): the samples of the periods after the transient one, P of them.

    The command answering sample s with excitation index n is measured in sample s + 1;
    period p starts at index n = p N.
    """
    N = excitation.period_samples
    starts = [int(r["sample_seq"]) + 1 for r in log.periods
              if r.get("phase") == "excite" and int(r.get("n", -1)) == N]
    if not starts:
        done = max((int(r.get("n", -1)) for r in log.periods if r.get("phase") == "excite"),
                   default=-1)
        raise ParameterError(
            f"{log.path}: the excitation never completed its transient period ({done + 1} of "
            f"{N} samples excited): the log is too short (expected {MULTISINE_PERIODS} "
            f"periods of {N * log.Ts:.4g} s)")
    first = int(np.searchsorted(log.seq, starts[0]))
    available = (len(log.seq) - first) // N
    excited_n = max(int(r.get("n", -1)) for r in log.periods if r.get("phase") == "excite")
    P = min(available, (excited_n + 1) // N - 1)
    if P < MIN_PERIODS:
        raise ParameterError(
            f"{log.path}: {max(P, 0)} complete excited period(s) after the transient one: "
            f"expected at least {MIN_PERIODS} (of {MULTISINE_PERIODS - 1}); the log is too "
            "short")
    return np.arange(first, first + P * N), P


def periodic_spectra(log: ExperimentLog, b_over_kt: float, g: float,
                     current_limit_A: float = 4.0) -> Spectra:
    """The spectra of a multisine log's measured window (module docstring).

    ``g`` (m/s^2) is the local gravity: the accelerometers give its direction in B, not its
    magnitude (their scale is specified to ±3 %, and calibration fixes the mounting only).

    Raises
    ------
    ParameterError
        No excitation in the log, too few periods, gaps, saturated sensors or currents.
    """
    excitation = log.excitation()
    if excitation is None:
        raise ParameterError(f"{log.path}: experiment {log.name!r} has no excitation: its "
                             "log cannot give a frequency response")
    rows, P = measured_window(log, excitation)
    check_window(log, rows, f"{log.name}'s excited periods", min_rows=MIN_PERIODS *
                 excitation.period_samples, current_limit_A=current_limit_A)
    N = excitation.period_samples
    n = log.n_wheels
    gyro = log.body_gyro()[rows]
    y = gyro if log.experiment.system == "corner" else gyro[:, :1]
    speed = wheel_speed_mean(log)[rows]
    u = log.current_A[rows] - b_over_kt * speed
    excited = np.array(sorted({k for b in excitation.bins for k in b}))
    bins = np.array(sorted({int(k + d) for k in excited
                            for d in range(-NOISE_HALF_WIDTH, NOISE_HALF_WIDTH + 1)
                            if 0 < k + d < N // 2}))
    Y = np.fft.fft(y.reshape(P, N, -1), axis=1)[:, bins, :] / N
    U = np.fft.fft(u.reshape(P, N, -1), axis=1)[:, bins, :] / N
    accel = log.body_accel()[rows].reshape(P, N, 3).mean(axis=1)
    gravity = -g * accel / np.linalg.norm(accel, axis=1, keepdims=True)
    return Spectra(excited, bins, Y, U, gravity, u.reshape(P, N, n).mean(axis=1),
                   speed.mean(axis=0), N, P, log.Ts, rows)


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ = e^(A Ts), Γ = ∫_0^Ts e^(A s) ds B by one matrix exponential (Van Loan)."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def zoh_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, Ts: float,
                 z: np.ndarray) -> np.ndarray:
    """G(z) = z C (zI - Φ)^-1 Γ at the points z (module docstring), shape (len(z), ny, nu)."""
    Phi, Gamma = zoh(A, B, Ts)
    n = A.shape[0]
    out = np.empty((len(z), C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for i, zi in enumerate(z):
        out[i] = zi * (C @ np.linalg.solve(zi * eye - Phi, Gamma))
    return out


def plant_matrices(I_3D: np.ndarray, c: np.ndarray, gravity_body: np.ndarray, k_t: float,
                   I_wz: float = 0.0, wheel_speed: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the linearized corner (module docstring): state (δ, ω), output ω."""
    g0 = np.asarray(gravity_body, dtype=float)
    K = np.outer(g0, c) - float(c @ g0) * np.eye(3)
    Iinv = np.linalg.inv(I_3D)
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, :3] = Iinv @ K
    if wheel_speed is not None and I_wz:
        w = np.asarray(wheel_speed, dtype=float)
        S = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        A[3:, 3:] = -I_wz * Iinv @ S  # I_wz ω × ω̄_w = -I_wz S(ω̄_w) ω
    B = np.zeros((6, 3))
    B[3:] = Iinv * k_t
    C = np.zeros((3, 6))
    C[:, 3:] = np.eye(3)
    return A, B, C


def edge_matrices(I_2D: float, c_yz: np.ndarray, gravity_body: np.ndarray,
                  k_t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the linearized edge (4.70): state (δθ, θ̇), output θ̇.

    Stiffness dτ/dθ = -(g_y c_y + g_z c_z) with g = gravity in B (g_z < 0 upright):
    the derivative of (c × g_B)_x = c_y g_z - c_z g_y along the rotation about X_B.
    """
    g = np.asarray(gravity_body, dtype=float)
    stiffness = -(g[1] * c_yz[0] + g[2] * c_yz[1])
    A = np.array([[0.0, 1.0], [stiffness / I_2D, 0.0]])
    B = np.array([[0.0], [k_t / I_2D]])
    C = np.array([[0.0, 1.0]])
    return A, B, C


def noise_variance(spectra: Spectra, G: np.ndarray) -> np.ndarray:
    """Per excited bin and output, the variance of E(k) = Ȳ - G Ū (module docstring).

    ``G`` at ``spectra.bins``, shape (nb, ny, nu).  Returns shape (n_excited, ny): the
    period spread of Y_p - G U_p, pooled over the bins within :data:`NOISE_HALF_WIDTH`,
    divided by P (the mean of P periods).
    """
    E = spectra.Y - np.einsum("bij,pbj->pbi", G, spectra.U)
    P = spectra.P
    per_bin = np.sum(np.abs(E - E.mean(axis=0)) ** 2, axis=0) / (P - 1)  # (nb, ny)
    out = []
    for k in spectra.excited:
        near = np.abs(spectra.bins - k) <= NOISE_HALF_WIDTH
        out.append(per_bin[near].mean(axis=0))
    return np.array(out) / P


def complex_residuals(spectra: Spectra, G: np.ndarray) -> np.ndarray:
    """The weighted residuals of the excited bins: Re and Im of E(k) / sqrt(var / 2)."""
    mask = spectra.excited_mask()
    var = noise_variance(spectra, G)
    E = spectra.Y.mean(axis=0)[mask] - np.einsum("bij,bj->bi", G[mask],
                                                 spectra.U.mean(axis=0)[mask])
    scale = np.sqrt(np.maximum(var, 1e-300) / 2.0)
    return np.concatenate([(E.real / scale).ravel(), (E.imag / scale).ravel()])


def measured_frf(spectra: Spectra) -> np.ndarray:
    """The nonparametric response at the excited bins, per input's bins: Ȳ_i / Ū_j for the
    input j that bin excites (closed loop: biased by the noise only), shape (nk, ny)."""
    mask = spectra.excited_mask()
    U = spectra.U.mean(axis=0)[mask]
    Y = spectra.Y.mean(axis=0)[mask]
    j = np.argmax(np.abs(U), axis=1)
    return Y / U[np.arange(len(j)), j][:, None], j


__all__ = ["MIN_PERIODS", "NOISE_HALF_WIDTH", "Spectra", "complex_residuals", "edge_matrices",
           "measured_frf", "measured_window", "noise_variance", "periodic_spectra",
           "plant_matrices", "zoh", "zoh_response"]
