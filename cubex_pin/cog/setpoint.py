"""A centre-of-gravity finder as the loop's setpoint stage (:class:`~cubex_pin.loop.Setpoint`)."""

from __future__ import annotations

import numpy as np

from ..backend import Estimate, Readings
from ..errors import StateError
from .finders import CogFinder


def applied_current(readings: Readings, n: int) -> np.ndarray:
    """The current the drivers applied over the last period (A): zero before the first request.

    The drivers' output (what a current sensor measures) when the backend
    reports it, else the request it was handed.
    """
    if readings.applied is not None:
        return np.asarray(readings.applied.current_A, dtype=float)
    if readings.current_request_A is not None:
        return np.asarray(readings.current_request_A, dtype=float)
    return np.zeros(n)


class FinderSetpoint:
    """The equilibrium of a :class:`~cubex_pin.cog.finders.CogFinder`, updated every period.

    Parameters
    ----------
    finder : CogFinder
    gravity_error_rad : array_like, optional
        An error of the gravity direction the finder is given (rad, added to the
        angles it sees, not to the controller's): the gravity vector g of
        Algorithm 2 measured by an accelerometer that is not aligned with the
        frame the controller regulates in.  For studies of (7.14) against (7.16).

    Attributes
    ----------
    history : list of ndarray
        The finder's state after each period's update (one per period).
    """

    def __init__(self, finder: CogFinder, gravity_error_rad: np.ndarray | None = None) -> None:
        self.finder = finder
        self.gravity_error = (None if gravity_error_rad is None
                              else np.asarray(gravity_error_rad, dtype=float))
        self.name = finder.name
        self.reset()

    def reset(self) -> None:
        self.state = self.finder.initial_state()
        self.started = False
        self.history: list[np.ndarray] = []

    def __call__(self, readings: Readings, estimate: Estimate) -> np.ndarray:
        finder = self.finder
        if not self.started:
            self.state = finder.start(self.state, estimate.angles, estimate.rates)
            self.started = True
        else:
            current = applied_current(readings, len(readings.wheel_speed_rad_s))
            angles = (estimate.angles if self.gravity_error is None
                      else estimate.angles + self.gravity_error)
            self.state = finder.update(self.state, angles, estimate.rates, current)
        if not np.all(np.isfinite(self.state)):
            raise StateError(f"finder {finder.name!r} at t = {readings.t_s:.4g} s: its state "
                             f"{self.state} is not finite (gain {finder.gain:g} "
                             f"{finder.gain_unit})")
        self.history.append(self.state.copy())
        return finder.equilibrium(self.state)

    def r_cb_history(self) -> np.ndarray:
        """r̂_cb after each period (m, body frame), shape (periods, 3)."""
        return np.array([self.finder.r_cb(s) for s in self.history])
