"""The loop's recorder for simulated runs: preallocated arrays that become a SimulationResult."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..backend import Estimate, Readings
from ..loop import deviation
from .estimators import true_estimate
from .result import SimulationResult
from .state import StateMap


class SimRecorder:
    """One row per control instant (no per-step allocation beyond numpy's row copies).

    Parameters
    ----------
    rows : int
        Rows to allocate (the most periods a run can have).
    nq, nv, n, nx : int
        Pinocchio's coordinate sizes, the number of wheels, the controller's state size.
    state_map : StateMap
        Gives the setpoint error (tilt of the controller's model mass centre).
    wheel_states : bool
        Whether the controller's state includes the wheel speeds.
    moving_setpoint : bool
        The setpoint stage moves the equilibrium (a centre-of-gravity finder).
    """

    def __init__(self, rows: int, nq: int, nv: int, n: int, nx: int, state_map: StateMap,
                 wheel_states: bool, moving_setpoint: bool = False) -> None:
        z = np.zeros
        self.t = z(rows)
        self.q, self.v = z((rows, nq)), z((rows, nv))
        self.angles, self.dev, self.rates, self.omega_c = (z((rows, n)) for _ in range(4))
        self.w_abs, self.w_rel = z((rows, n)), z((rows, n))
        self.x, self.xm = z((rows, nx)), z((rows, nx))
        self.i_req, self.i_app, self.i_lo, self.i_hi = (z((rows, n)) for _ in range(4))
        self.sat = np.zeros((rows, n), dtype=np.int8)
        self.tilt, self.err = z(rows), z(rows)
        self.n = n
        self.state_map = state_map
        self.wheel_states = wheel_states
        #: a setpoint stage that moves the equilibrium (a centre-of-gravity finder): the
        #: setpoint error is then measured from the live setpoint
        self.moving_setpoint = moving_setpoint

    def record(self, k: int, readings: Readings, estimate: Estimate,
               equilibrium: np.ndarray, x: np.ndarray, request: np.ndarray) -> None:
        obs = readings.truth.observation
        x_true = deviation(true_estimate(readings), equilibrium, self.wheel_states)
        self.t[k] = readings.t_s
        self.q[k], self.v[k] = obs.q, obs.v
        self.angles[k], self.rates[k], self.omega_c[k] = obs.angles, obs.rates, obs.omega_c
        self.dev[k] = x_true[:self.n]
        self.w_abs[k], self.w_rel[k] = obs.wheel_abs, obs.wheel_rel
        self.x[k], self.xm[k] = x_true, x
        self.i_req[k] = request
        self.tilt[k] = readings.truth.tilt_rad
        self.err[k] = self.state_map.setpoint_error(
            obs, equilibrium if self.moving_setpoint else None)

    def record_outcome(self, k: int, readings: Readings) -> None:
        out = readings.applied
        self.i_app[k] = out.current_A
        self.i_lo[k], self.i_hi[k], self.sat[k] = out.lower_A, out.upper_A, out.saturation

    def result(self, rows: int, **meta: Any) -> SimulationResult:
        """The first ``rows`` rows as a :class:`SimulationResult` with metadata ``meta``."""
        s = slice(0, rows)
        return SimulationResult(
            t=self.t[s], q=self.q[s], v=self.v[s], angles=self.angles[s],
            angle_deviation=self.dev[s], rates=self.rates[s], omega_c=self.omega_c[s],
            wheel_speed_absolute=self.w_abs[s], wheel_speed_relative=self.w_rel[s],
            x_true=self.x[s], x_measured=self.xm[s], current_request=self.i_req[s],
            current_applied=self.i_app[s], current_lower=self.i_lo[s],
            current_upper=self.i_hi[s], saturation=self.sat[s],
            tilt_deg=np.degrees(self.tilt[s]), setpoint_error_deg=np.degrees(self.err[s]),
            **meta)
