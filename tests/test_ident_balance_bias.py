"""The balance direction's statics (issue 20): their noise and the accelerometers' lever arm.

The corner's balance azimuth covered the truth in 7 of 10 drawn cubes (RMS of the
normalized error 2.7): the statics were weighted by a per-axis variance from 4 rest windows
or 5 periods (3-4 degrees of freedom), and the multisine periods' accelerometer means kept
the centripetal acceleration.  These tests check, on synthetic data with a known answer,
that the statics' noise now comes from the samples (the whitened residuals are unit
normal, where the old per-window estimate gives Student's t_3 tails), that a periodic
response is not taken for noise, and that the centripetal part is removed with a lever arm
estimated from the log.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import stats
from scipy.spatial.transform import Rotation

from cubex_pin.ident.balance import (
    REST_WINDOW,
    STATICS_BATCH,
    _mean_moments,
    _statics,
    accelerometer_lever_arm,
    period_statics,
)
from cubex_pin.ident.data import ExperimentLog
from cubex_pin.ident.experiments import EXPERIMENTS
from cubex_pin.ident.frequency import NOISE_HALF_WIDTH, Spectra

G = 9.81
K_T = 0.0369
C = np.array([0.226, 0.227, 0.228])   # a corner's first moment (kg m)
SIGMA_A = 0.0093                       # fused accelerometer noise per sample (m/s^2)
SIGMA_U = 0.02                         # current noise per sample (A)


def _rest_samples(rng, n=4 * REST_WINDOW):
    """Specific force and u_eff of a cube at rest on its balance point, white noise."""
    up = C / np.linalg.norm(C)
    accel = G * up + SIGMA_A * rng.standard_normal((n, 3))
    u = SIGMA_U * rng.standard_normal((n, 3))
    return accel, u


def _outside_fraction(residuals):
    r = np.concatenate(residuals)
    return float(np.mean(np.abs(r) > 1.96)), r.size


def test_whitened_statics_are_unit_normal_where_the_window_spread_is_not():
    """At the true c the whitened statics of many rest logs are N(0, 1): about 5 % beyond
    1.96.  The per-axis spread of 4 window means (what the fit used before) gives t_3
    tails, 14.5 % beyond 1.96: the test tells the two apart."""
    rng = np.random.default_rng(20)
    new, old = [], []
    for _ in range(300):
        accel, u = _rest_samples(rng)
        st = _statics(accel, u, G, 4, None, "synthetic")
        new.append(st.residuals(C, K_T))
        total = np.cross(np.broadcast_to(C, st.gravity_body.shape), st.gravity_body) \
            + K_T * st.u_mean
        se = total.std(axis=0, ddof=1) / math.sqrt(st.P)
        old.append(total.mean(axis=0) / se)
    frac_new, m = _outside_fraction(new)
    frac_old, _ = _outside_fraction(old)
    # the binomial's 0.999 interval about 5 % for m = 900 residuals is 2.9-7.6 %; the
    # batch-means estimate's own 63 degrees of freedom widen 5 % to 5.4 % (t_63)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], m, 0.054) / m
    assert lo <= frac_new <= hi
    assert frac_old > 0.10  # t_3: P(|t| > 1.96) = 0.145
    # and the variance is 1: chi^2 of m unit normals, 0.999 two-sided bounds; whitening by
    # a covariance estimated with 63 degrees of freedom raises E[r^2] by 63/(63 - 3 - 1)
    chi2 = float(np.sum(np.concatenate(new) ** 2))
    assert stats.chi2.ppf(0.0005, m) <= chi2 <= stats.chi2.ppf(0.9995, m) * 63 / 59


def test_batch_means_do_not_take_the_periodic_response_for_noise():
    """Five periods of a large common waveform plus white noise: the variance of the mean
    is the noise's sigma^2/n (the waveform removed); taken as one stretch it is not."""
    rng = np.random.default_rng(7)
    P, N, sigma = 5, 512, 0.01
    phase = np.arange(N)
    wave = 0.5 * np.sin(2 * math.pi * 3 * phase / N) + 0.3 * np.cos(2 * math.pi * 11 * phase / N)
    z = (np.tile(wave, P) + sigma * rng.standard_normal(P * N))[:, None]
    cov, dof = _mean_moments(z, N)
    assert dof == (N // STATICS_BATCH) * (P - 1)
    ratio = float(cov[0, 0]) / (sigma ** 2 / (P * N))
    # the estimate is chi^2_dof / dof times the truth: its 0.999 two-sided interval
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof) / dof
    assert lo <= ratio <= hi
    cov_flat, _ = _mean_moments(z, None)
    assert float(cov_flat[0, 0]) > 100 * float(cov[0, 0])


def _synthetic_multisine_log(arm, P=5, N=512, Ts=0.016):
    """A corner-multisine log of an ideal IMU at ``arm`` on a casing swaying with three
    multisines, and its Spectra: specific force = ω̇ × r + ω × (ω × r) - g_B exactly."""
    t = np.arange(P * N) * Ts
    bins = [(5, 9, 14, 23, 31), (6, 11, 17, 26, 37), (7, 13, 19, 29, 41)]
    rng = np.random.default_rng(3)
    delta = np.zeros((len(t), 3))
    omega = np.zeros((len(t), 3))
    omega_dot = np.zeros((len(t), 3))
    for axis, ks in enumerate(bins):
        for k in ks:
            w = 2 * math.pi * k / (N * Ts)
            a, ph = 0.006 / (k / 5), rng.uniform(0, 2 * math.pi)  # rates ~0.03 rad/s
            omega[:, axis] += a * w * np.cos(w * t + ph)
            omega_dot[:, axis] += -a * w ** 2 * np.sin(w * t + ph)
            delta[:, axis] += a * np.sin(w * t + ph)
    up = C / np.linalg.norm(C)
    gravity = Rotation.from_rotvec(delta).inv().apply(-G * up)   # g_B as the casing sways
    accel = (np.cross(omega_dot, arm) + np.cross(omega, np.cross(omega, arm)) - gravity)
    n = len(t)
    log = ExperimentLog(
        path=Path("synthetic.mcap"), experiment=EXPERIMENTS["corner-multisine"],
        definition={}, config={}, seq=np.arange(n), t_s=t, gyro_rad_s=omega[:, None, :],
        accel_m_s2=accel[:, None, :], imu_saturated=np.zeros(n, bool),
        wheel_angle_rad=np.zeros((n, 3)), current_A=np.zeros((n, 3)),
        sensor_to_body=np.eye(3)[None], weights=np.array([1.0]),
        gyro_bias_rad_s=np.zeros((1, 3)), Ts=Ts)
    excited = np.array(sorted(k for ks in bins for k in ks))
    keep = np.array(sorted({k + d for k in excited for d in range(-NOISE_HALF_WIDTH,
                                                                   NOISE_HALF_WIDTH + 1)}))
    g_periods = -G * accel.reshape(P, N, 3).mean(axis=1)
    g_periods /= np.linalg.norm(g_periods, axis=1, keepdims=True) / G
    spectra = Spectra(excited, keep, np.zeros((P, len(keep), 3), complex),
                      np.zeros((P, len(keep), 3), complex), g_periods, np.zeros((P, 3)),
                      np.zeros(3), N, P, Ts, np.arange(n))
    return log, spectra, gravity


def test_the_centripetal_acceleration_is_removed_with_the_lever_arm_from_the_log():
    arm = np.array([0.1475, 0.09, 0.1175])   # the two default IMUs' weighted mean (m)
    log, spectra, gravity = _synthetic_multisine_log(arm)
    estimate = accelerometer_lever_arm(log, spectra)
    # the tilt term is linearized (g_B turned by δ to first order): the fit's error is
    # second order in the 5 mrad sway, ~0.5 % of |r|
    assert np.linalg.norm(estimate - arm) < 2e-3
    st = period_statics(log, spectra, 0.0, G)

    def angle(a, b):
        return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b))

    truth = gravity.mean(axis=0)
    raw = spectra.gravity_body.mean(axis=0)
    fixed = st.gravity_body.mean(axis=0)
    # uncorrected, the mean centripetal acceleration tilts gravity by ~1e-5 rad (the
    # statics' noise level); corrected, what is left is the lever arm's error times it
    assert angle(raw, truth) > 5e-6
    assert angle(fixed, truth) < 0.05 * angle(raw, truth)
    assert st.lever_arm is not None and np.allclose(st.lever_arm, estimate)
    assert np.linalg.norm(st.centripetal) > 0.0
