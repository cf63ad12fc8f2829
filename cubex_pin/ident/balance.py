"""The balancing cube's inertia and mass centre from the edge and corner experiments.

Edge (``edge-multisine``): the parameters (I_2D, c_y, c_z) -- the inertia about the edge
of (4.69)-(4.70) as the thesis' absolute-speed model has it (I_2D = I_3D[0, 0]) and the
first moment's components across the edge (kg m); the balance angle atan2(c_y, c_z) and
the gravity stiffness follow.  Corner (``corner-multisine``, ``corner-rest``): the whole
I_3D and c, in the log-Cholesky parametrization of the pseudo-inertia (physically
consistent by construction, :mod:`.consistency`).

Each fit is two steps:

1. **linear**: Pinocchio's regressor of the lumped pivot model (:mod:`.regressors`),
   linearized at the mean pose, applied at every excited bin with the continuous-time
   approximation of the zero-order hold (the current's spectrum times
   e^(j ω Ts/2) sinc(f Ts)), solved by least squares for the identifiable columns: the
   initial estimate;
2. **exact**: the frequency-domain residuals with the exact ZOH response and the noise
   pooled from the periods' spread (:mod:`.frequency`), plus the statics of every log
   (:class:`Statics`), by :func:`cubex_pin.ident.fit.weighted_fit`.

**The statics** c × ḡ_B + k_t ū_eff = 0 (gravity's torque held by the wheels' reaction,
on the mean over a log's periods or rest window) fix the direction of c to ~0.02 mrad, far
finer than the dynamics, so their noise decides the balance direction's interval.  It is
estimated from the samples, not from the spread of the few period or window means: with
3-4 degrees of freedom per axis (4 rest windows, 5 periods) a sample variance is often a
third of the truth (chi^2_3: 1 in 6 below 0.35), and the fit then believes, and weights up,
the axis whose scatter happened to be small (Student's t_3 in place of a normal: the
intervals of the balance direction covered the truth in 7 of 10 drawn cubes, RMS of the
normalized error 2.7).  :meth:`Statics.residuals` whitens the mean with its full 3 x 3
covariance, from the batch means of :data:`STATICS_BATCH` samples of the per-sample terms
(g_t, u_t) (the periods' common waveform removed first: it is the excitation's response,
not noise), 63 degrees of freedom in a 16 s rest window, 128 in five periods.

The accelerometers are not at the pivot: they read the specific force a_r - g_B, and while
a multisine turns the casing the mean of the centripetal part ω × (ω × r̄) is not zero
(of order ω_rms^2 |r̄| / g ~ 0.02 mrad for the corner's 0.03 rad/s, as large as the statics'
noise; the tangential part ω̇ × r̄ averages out over whole periods).  It is removed sample
by sample, with the fused accelerometers' lever arm r̄ estimated from the same log
(:func:`accelerometer_lever_arm`: the tangential response at the excited bins), so no
mounting position needs to be supplied.  At rest the casing turns ~100 times slower and the
term is below 1e-6 of g: not corrected.

Everything is in SI with the supplied k_t (the scale: the data fix I/k_t and c/k_t only);
b/k_t and I_wz come from ``spin-coast`` (or the nominal parameters, said so in the report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg

from ..errors import ParameterError
from .consistency import from_log_cholesky, to_log_cholesky
from .data import ExperimentLog, check_window, wheel_speed_mean
from .fit import FitResult, weighted_fit
from .frequency import (
    Spectra,
    complex_residuals,
    edge_matrices,
    periodic_spectra,
    plant_matrices,
    zoh_response,
)
from .regressors import configuration, linearized_regressors, lumped_pivot_model

#: Rest windows: samples per window whose means are reported (the statics use the whole
#: rest phase; the windows' count is what ``identify.json`` lists).
REST_WINDOW = 256
#: Samples per batch of the statics' noise estimate (batch means): 0.256 s at 16 ms, longer
#: than the accelerometers' 20 Hz filter correlates (3 samples); on the virtual cube the
#: batch means' spread is the same for batches of 1 to 128 samples (white noise), so 16
#: loses nothing and leaves 63 degrees of freedom in a 16 s rest window.
STATICS_BATCH = 16


@dataclass
class Statics:
    """One log's statics c × ḡ_B + k_t ū_eff = 0 (module docstring), with their noise.

    Attributes
    ----------
    gravity_body : ndarray, shape (W, 3)
        Gravity in B per rest window or period (m/s^2), magnitude g.
    u_mean : ndarray, shape (W, n)
        u_eff per window or period (A).
    path : str
    moments : ndarray, shape (3 + n, 3 + n)
        Covariance of the log's mean of (g_t, u_t) (per-sample gravity in B and u_eff), from
        the batch means of :data:`STATICS_BATCH` samples.
    dof : int
        Degrees of freedom of ``moments``.
    centripetal : ndarray, shape (3,)
        The mean centripetal specific force removed from the accelerometers (m/s^2; zero
        where not corrected, module docstring).
    lever_arm : ndarray or None
        The fused accelerometers' lever arm r̄ from the pivot (m, B), when estimated.
    """

    gravity_body: np.ndarray
    u_mean: np.ndarray
    path: str
    moments: np.ndarray | None = None
    dof: int = 0
    centripetal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lever_arm: np.ndarray | None = None

    @property
    def P(self) -> int:
        return len(self.gravity_body)

    def _torque_map(self, c: np.ndarray, k_t: float) -> np.ndarray:
        """A with (c × g + k_t E u) = A (g, u): E puts the motors on their axes (X_B for
        the edge's one motor, X, Y, Z for the corner's three)."""
        n = self.u_mean.shape[1]
        cx, cy, cz = np.asarray(c, dtype=float)
        A = np.zeros((3, 3 + n))
        A[:, :3] = [[0.0, -cz, cy], [cz, 0.0, -cx], [-cy, cx, 0.0]]
        A[:n, 3:] = k_t * np.eye(n)
        return A

    def residuals(self, c: np.ndarray, k_t: float, axes=slice(None)) -> np.ndarray:
        """The log's mean torque c × ḡ_B + k_t ū_eff on ``axes``, whitened by its covariance
        A S A^T (S = :attr:`moments`): independent, unit-variance residuals."""
        A = self._torque_map(c, k_t)[axes]
        mean = np.concatenate([self.gravity_body.mean(axis=0), self.u_mean.mean(axis=0)])
        cov = A @ self.moments @ A.T
        L = np.linalg.cholesky(cov + 1e-30 * np.eye(len(cov)) * max(np.trace(cov), 1e-300))
        return linalg.solve_triangular(L, A @ mean, lower=True)


def _mean_moments(z: np.ndarray, period: int | None) -> tuple[np.ndarray, int]:
    """Covariance of mean(z) over the rows of ``z`` (n, k) by batch means, and its dof.

    ``period``: the rows are whole periods of that many samples, and each phase's mean over
    the periods is removed first (the periodic response is signal); the batch means then
    have zero mean and (period / B)(P - 1) degrees of freedom, and the variance of a raw
    batch mean is their mean square times P/(P - 1) (removing the phase means took 1/P of
    the noise's variance).
    """
    B = STATICS_BATCH
    if period is None:
        nb = len(z) // B
        if nb < 3:
            raise ParameterError(f"{len(z)} samples make {nb} batches of {B}: the statics' "
                                 "noise needs at least 3")
        means = z[:nb * B].reshape(nb, B, -1).mean(axis=1)
        cov, dof = np.cov(means, rowvar=False, ddof=1), nb - 1
        return np.atleast_2d(cov) / nb, dof
    P = len(z) // period
    zz = z[:P * period].reshape(P, period, -1)
    zz = zz - zz.mean(axis=0, keepdims=True)
    per = period // B
    means = zz[:, :per * B].reshape(P, per, B, -1).mean(axis=2).reshape(P * per, -1)
    dof = per * (P - 1)
    cov = means.T @ means / dof   # the variance of one batch mean of the raw samples
    return cov / (P * per), dof


def _statics(accel: np.ndarray, u: np.ndarray, g: float, windows: int, period: int | None,
             path: str, centripetal: np.ndarray | None = None,
             lever_arm: np.ndarray | None = None) -> Statics:
    """Statics from per-sample fused specific force (n, 3) and u_eff (n, nw), ``windows``
    equal windows of the n rows (the periods, or the rest windows)."""
    if centripetal is not None:
        accel = accel - centripetal
    scale = g / np.linalg.norm(accel.mean(axis=0))
    gravity = -scale * accel   # mean: -g ā/|ā|, the direction of the mean specific force
    z = np.concatenate([gravity, u], axis=1)
    moments, dof = _mean_moments(z, period)
    W = windows
    n = len(z) // W * W
    mean_c = np.zeros(3) if centripetal is None else centripetal.mean(axis=0)
    return Statics(gravity[:n].reshape(W, -1, 3).mean(axis=1),
                   u[:n].reshape(W, -1, u.shape[1]).mean(axis=1), path, moments, dof,
                   mean_c, lever_arm)


def rest_statics(log: ExperimentLog, b_over_kt: float, g: float) -> Statics:
    """The statics of a ``corner-rest`` log's rest phase (after its settling time), in
    :data:`REST_WINDOW` windows; gravity of magnitude ``g`` along the accelerometers' mean
    direction.

    Raises
    ------
    ParameterError
        Fewer than two complete windows, gaps, saturated sensors or currents.
    """
    rows = log.phase_rows("rest")
    check_window(log, rows, f"{log.name}'s rest window", min_rows=2 * REST_WINDOW,
                 current_limit_A=4.0)
    W = len(rows) // REST_WINDOW
    rows = rows[:W * REST_WINDOW]
    speed = wheel_speed_mean(log)[rows]
    u = log.current_A[rows] - b_over_kt * speed
    return _statics(log.body_accel()[rows], u, g, W, None, str(log.path))


def accelerometer_lever_arm(log: ExperimentLog, spectra: Spectra) -> np.ndarray:
    """The fused accelerometers' position r̄ from the pivot (m, B), from a multisine log.

    At an excited bin k the specific force's spectrum is F = (jω Ω) × r̄ - g_0 × Ω/(jω)
    (tangential acceleration, and gravity turning in B: dg_B/dt = g_B × ω), Ω the body
    rate's; the centripetal part is second order and lands elsewhere.  Least squares over
    the excited bins' period means.  Only the components of r̄ across the excited rotation
    axes are determined (the edge's: y and z), and only those enter ω × (ω × r̄); the
    minimum-norm solution sets the others to zero.
    """
    rows = spectra.rows
    P, N = spectra.P, spectra.N
    k = spectra.excited
    acc = np.fft.fft(log.body_accel()[rows].reshape(P, N, 3), axis=1)[:, k, :].mean(axis=0) / N
    gyro = log.body_gyro()[rows]
    if log.experiment.system != "corner":
        gyro = gyro * np.array([1.0, 0.0, 0.0])  # the edge turns about X_B only
    Om = np.fft.fft(gyro.reshape(P, N, 3), axis=1)[:, k, :].mean(axis=0) / N
    w = 2.0 * math.pi * k / (N * spectra.Ts)
    g0 = spectra.gravity_body.mean(axis=0)
    rows_A, rhs = [], []
    for i in range(len(k)):
        a = 1j * w[i] * Om[i]
        skew = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        target = acc[i] + np.cross(g0, Om[i]) / (1j * w[i])
        for part in (np.real, np.imag):
            rows_A.append(part(skew))
            rhs.append(part(target))
    sol, *_ = np.linalg.lstsq(np.vstack(rows_A), np.concatenate(rhs), rcond=1e-8)
    return sol


def period_statics(log: ExperimentLog, spectra: Spectra, b_over_kt: float, g: float
                   ) -> Statics:
    """The statics of a multisine log's averaged periods (module docstring), the mean
    centripetal specific force removed."""
    rows = spectra.rows
    arm = accelerometer_lever_arm(log, spectra)
    gyro = log.body_gyro()[rows]
    if log.experiment.system != "corner":
        gyro = gyro * np.array([1.0, 0.0, 0.0])
    centripetal = np.cross(gyro, np.cross(gyro, arm))
    u = log.current_A[rows] - b_over_kt * wheel_speed_mean(log)[rows]
    return _statics(log.body_accel()[rows], u, g, spectra.P, spectra.N, str(log.path),
                    centripetal, arm)


@dataclass
class BalanceFit:
    """A converged edge or corner fit and what it explains."""

    system: str
    result: FitResult
    spectra: list[Spectra]
    statics: list[Statics] = field(default_factory=list)
    initial: dict = field(default_factory=dict)
    k_t: float = 0.0
    mass: float = 0.0
    I_wz: float = 0.0
    #: the multisine logs' statics (``statics`` holds the rest logs')
    period_statics: list[Statics] = field(default_factory=list)

    def base(self, x: np.ndarray | None = None) -> np.ndarray:
        """The base parameters (SI): edge (I_2D, c_y, c_z); corner (I_3D xx, yy, zz, xy,
        xz, yz, c_x, c_y, c_z)."""
        x = self.result.x if x is None else x
        if self.system == "edge":
            return np.asarray(x, dtype=float)
        I_full, c = from_log_cholesky(x[:6], x[6:], self.mass)
        I3 = I_full - self.I_wz * np.eye(3)
        return np.array([I3[0, 0], I3[1, 1], I3[2, 2], I3[0, 1], I3[0, 2], I3[1, 2], *c])


def _linear_initial(system: str, spectra: list[Spectra], k_t: float, I_wz: float,
                    g: float) -> np.ndarray:
    """Step 1 (module docstring): least squares on the linearized Pinocchio regressor.

    Returns the identifiable lumped parameters in Pinocchio's order: edge (mc_y, mc_z,
    I_xx) about the edge, corner (mc (3), I_xx, I_xy, I_yy, I_xz, I_yz, I_zz).
    """
    model, data = lumped_pivot_model(system, g)
    rows, rhs = [], []
    for s in spectra:
        up = -s.gravity_body.mean(axis=0)
        Ya, Yd = linearized_regressors(model, data, configuration(system, up))
        mask = s.excited_mask()
        f = s.frequencies_Hz[mask]
        w = 2.0 * math.pi * f
        Y = s.Y.mean(axis=0)[mask]          # body rates (rad/s)
        U = s.U.mean(axis=0)[mask] * (np.exp(1j * w * s.Ts / 2.0) * np.sinc(f * s.Ts))[:, None]
        nv = Ya.shape[0]
        omega = Y[:, :nv]
        acc = 1j * w[:, None] * omega
        angle = omega / (1j * w[:, None])
        for k in range(len(w)):
            reg = np.einsum("j,jrp->rp", acc[k], Ya) + np.einsum("j,jrp->rp", angle[k], Yd)
            known = I_wz * acc[k]  # the wheels' axial inertia is not the casing's (4.53)
            if system == "corner":
                ww = s.wheel_speed_mean
                known = known + I_wz * np.cross(omega[k], ww)
            target = k_t * U[k, :nv] + known
            for part in (np.real, np.imag):
                rows.append(part(reg))
                rhs.append(part(target))
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    cols = [2, 3, 4] if system == "edge" else [1, 2, 3, 4, 5, 6, 7, 8, 9]
    sol, *_ = np.linalg.lstsq(A[:, cols], b, rcond=None)
    return sol


def fit_edge(logs: list[ExperimentLog], k_t: float, b_over_kt: float, I_wz: float,
             g: float, nominal: np.ndarray) -> BalanceFit:
    """(I_2D, c_y, c_z) from ``edge-multisine`` logs (module docstring).

    ``nominal`` (I_2D, c_y, c_z) is the fallback start should the linear step fail.

    Raises
    ------
    ParameterError, FitFailed
    """
    spectra = [periodic_spectra(log, b_over_kt, g) for log in logs]
    periods = [period_statics(log, s, b_over_kt, g) for log, s in zip(logs, spectra)]
    try:
        mc_y, mc_z, I_xx = _linear_initial("edge", spectra, k_t, I_wz, g)
        x0 = np.array([I_xx - I_wz, mc_y, mc_z])
        if not (x0[0] > 0.0 and np.all(np.isfinite(x0))):
            raise ValueError
    except (ValueError, np.linalg.LinAlgError):
        x0 = np.asarray(nominal, dtype=float)
    initial = {"I_2D": float(x0[0]), "c_y": float(x0[1]), "c_z": float(x0[2])}

    def residuals(x):
        out = []
        for s in spectra:
            A, B, C = edge_matrices(x[0], x[1:3], s.gravity_body.mean(axis=0), k_t)
            out.append(complex_residuals(s, zoh_response(A, B, C, s.Ts, s.z)))
        for st in periods:
            out.append(st.residuals(np.array([0.0, x[1], x[2]]), k_t, slice(0, 1)))
        return np.concatenate(out)

    groups, start = {}, 0
    for s in spectra:
        n = 2 * len(s.excited)
        groups[f"frequency response ({len(groups) + 1})"] = slice(start, start + n)
        start += n
    groups["statics"] = slice(start, start + len(spectra))
    result = weighted_fit(residuals, x0, ("I_2D", "c_y", "c_z"), what="edge-multisine fit",
                          x_scale=np.abs(x0) + 1e-6, groups=groups)
    if not result.x[0] > 0.0:
        raise ParameterError(f"edge fit: I_2D = {result.x[0]:.4g} kg m^2 <= 0: the data do "
                             "not describe an inverted pendulum (a log of the wrong pose?)")
    return BalanceFit("edge", result, spectra, [], initial, k_t, 0.0, I_wz, periods)


def fit_corner(logs: list[ExperimentLog], rest_logs: list[ExperimentLog], k_t: float,
               b_over_kt: float, I_wz: float, mass: float, g: float,
               nominal_I3D: np.ndarray, nominal_c: np.ndarray) -> BalanceFit:
    """I_3D and c from ``corner-multisine`` logs (and the statics of ``corner-rest`` logs).

    The fit's parameters are the log-Cholesky factor of the pseudo-inertia's second
    moment about the mass centre (6) and c (3), with the mass fixed at ``mass`` (it is not
    identifiable on a pivot: :mod:`.regressors`); I_3D = I_full - I_wz 1.

    Raises
    ------
    ParameterError, FitFailed
    """
    spectra = [periodic_spectra(log, b_over_kt, g) for log in logs]
    statics = [rest_statics(log, b_over_kt, g) for log in rest_logs]
    periods = [period_statics(log, s, b_over_kt, g) for log, s in zip(logs, spectra)]
    I_full0 = np.asarray(nominal_I3D, dtype=float) + I_wz * np.eye(3)
    c0 = np.asarray(nominal_c, dtype=float)
    try:
        lumped = _linear_initial("corner", spectra, k_t, I_wz, g)
        c_lin = lumped[:3]
        xx, xy, yy, xz, yz, zz = lumped[3:]
        I_lin = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        theta0 = to_log_cholesky(I_lin, c_lin, mass)
        I_full0, c0 = I_lin, c_lin
    except (ValueError, np.linalg.LinAlgError):
        theta0 = to_log_cholesky(I_full0, c0, mass)
    initial = {"I_full": I_full0.tolist(), "c": np.asarray(c0).tolist()}
    x0 = np.concatenate([theta0, c0])

    def residuals(x):
        I_full, c = from_log_cholesky(x[:6], x[6:], mass)
        I3 = I_full - I_wz * np.eye(3)
        out = []
        for s in spectra:
            A, B, C = plant_matrices(I3, c, s.gravity_body.mean(axis=0), k_t, I_wz,
                                     s.wheel_speed_mean)
            out.append(complex_residuals(s, zoh_response(A, B, C, s.Ts, s.z)))
        for st in (*periods, *statics):
            out.append(st.residuals(c, k_t))
        return np.concatenate(out)

    groups, start = {}, 0
    for j, s in enumerate(spectra):
        n = 2 * 3 * len(s.excited)
        groups[f"frequency response ({j + 1})"] = slice(start, start + n)
        start += n
    n_static = 3 * (len(spectra) + len(statics))
    groups["statics"] = slice(start, start + n_static)
    names = ("log_d1", "log_d2", "log_d3", "l21", "l31", "l32", "c_x", "c_y", "c_z")
    result = weighted_fit(residuals, x0, names, what="corner-multisine fit", groups=groups)
    return BalanceFit("corner", result, spectra, statics, initial, k_t, mass, I_wz, periods)


__all__ = [
    "REST_WINDOW",
    "STATICS_BATCH",
    "BalanceFit",
    "Statics",
    "accelerometer_lever_arm",
    "fit_corner",
    "fit_edge",
    "period_statics",
    "rest_statics",
]
