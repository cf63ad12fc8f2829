"""What a run with a centre-of-gravity finder achieved: the ``"cog"`` block of result.json."""

from __future__ import annotations

from typing import Any

import numpy as np

from .setpoint import FinderSetpoint

#: A finder has converged once the motors' mean current stays below this (A): 0.02 A is
#: 1.3 % of the ~1.5 A that a 2 mm offset needs (m_t g0 |Δr| / k_t at the corner), and
#: k_t 0.02 A = 0.74 mN m spins a wheel up by only 0.9 rad/s per second (I_wz 0.8 g m^2).
CONVERGED_CURRENT_A = 0.02
#: The mean is taken over this moving window (s): long enough to average the regulation's
#: oscillation (time constants 75-120 ms) and the noise, short against the finders' seconds.
CONVERGED_WINDOW_S = 1.0
#: The tail over which the mean absolute current is reported (s), as the issue asks.
TAIL_S = 10.0


def moving_mean(values: np.ndarray, rows: int) -> np.ndarray:
    """Mean over each window of ``rows`` consecutive rows (one row per full window)."""
    cs = np.cumsum(np.vstack([np.zeros((1, values.shape[1])), values]), axis=0)
    return (cs[rows:] - cs[:-rows]) / rows


def converged_time(t: np.ndarray, current: np.ndarray, Ts: float) -> float | None:
    """The first time after which every window's mean current stays below the threshold.

    The time is the end of the first window of that final run of quiet windows;
    ``None`` if the last window is not quiet.
    """
    rows = max(1, int(round(CONVERGED_WINDOW_S / Ts)))
    if len(t) < rows:
        return None
    quiet = np.abs(moving_mean(current, rows)).max(axis=1) < CONVERGED_CURRENT_A
    if not quiet[-1]:
        return None
    loud = np.flatnonzero(~quiet)
    first = 0 if loud.size == 0 else int(loud[-1]) + 1
    # rounded to the ns, as every time of result.json: t = k Ts summed in floats
    return round(float(t[first + rows - 1]), 9)


def direction_error_deg(a: np.ndarray, b: np.ndarray, system: str = "corner") -> float:
    """Angle between two vectors (deg), computed with atan2 (accurate near zero).

    The edge tips in the Y_B-Z_B plane, so only those components are compared
    (the x component of r_cb is not observable there).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if system == "edge":
        a, b = a[1:], b[1:]
        return float(np.degrees(np.arctan2(abs(a[0] * b[1] - a[1] * b[0]), float(a @ b))))
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), float(a @ b))))


def cog_summary(result, setpoint: FinderSetpoint, r_cb_true_m: np.ndarray) -> dict[str, Any]:
    """The ``"cog"`` block: the finder, its estimate against the truth, and whether it converged.

    ``converged`` needs a run that did not fall and whose motors' mean current
    (over :data:`CONVERGED_WINDOW_S`) stayed below :data:`CONVERGED_CURRENT_A`
    from ``converged_time_s`` to the end.
    """
    finder = setpoint.finder
    history = setpoint.r_cb_history()
    estimate = history[-1] if len(history) else finder.r_cb(finder.initial_state())
    t, current = result.t, result.current_applied
    settled = None if result.fell else converged_time(t, current, result.Ts)
    tail = t >= t[-1] - TAIL_S
    return {
        "finder": finder.name,
        "gain": finder.gain,
        "gain_unit": finder.gain_unit,
        "r_cb_true_m": [float(v) for v in r_cb_true_m],
        "r_cb_estimated_m": [float(v) for v in estimate],
        "r_cb_direction_error_deg": direction_error_deg(r_cb_true_m, estimate,
                                                        finder.model.system),
        "converged": settled is not None,
        "converged_time_s": settled,
        "converged_current_A": CONVERGED_CURRENT_A,
        "mean_abs_current_last_10s_A": float(np.abs(current[tail]).mean()),
        "mean_current_last_10s_A": [float(v) for v in current[tail].mean(axis=0)],
        "max_abs_wheel_speed_rad_s": float(np.abs(result.wheel_speed_relative).max()),
        "final_abs_wheel_speed_rad_s": float(np.abs(result.wheel_speed_relative[-1]).max()),
    }
