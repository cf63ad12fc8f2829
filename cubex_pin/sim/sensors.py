"""The measurement hook between the plant and the controller.

A :class:`Sensor` turns the true deviation state (and, if it wants, the
plant's true configuration, to synthesize raw IMU or encoder readings) into
the state the controller sees, once per control period.  The estimators of a
later issue (Madgwick, gyro bias, COG offset) plug in as Sensors; this module
provides the true state and a noisy, lagged one.

Order in :class:`NoisyLaggedSensor`: white noise is added to the true state,
then a first-order lag filters it, as the thesis' 0.1 s low pass on the rates
(Section 6.4) and its sensor lag on the tilt (Section 7.1) do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import DimensionError, ParameterError
from .state import Observation


@runtime_checkable
class Sensor(Protocol):
    """True state in, measured state out (the controller's convention and units)."""

    def reset(self, x0: np.ndarray) -> None:
        """Start a run; ``x0`` is the true initial deviation state."""

    def __call__(self, t: float, x_true: np.ndarray, plant: Observation) -> np.ndarray:
        """The measured deviation state at time t (s)."""


class PerfectSensor:
    """The true state, unchanged."""

    def reset(self, x0: np.ndarray) -> None:
        pass

    def __call__(self, t: float, x_true: np.ndarray, plant: Observation) -> np.ndarray:
        return x_true


@dataclass(frozen=True)
class NoiseLevels:
    """Standard deviations of white measurement noise, per kind of state.

    The thesis does not quantify its sensor noise (Section 9.1.2).  The
    defaults are choices of the order of an MPU-class IMU behind a Madgwick
    filter and the motors' encoders.

    Attributes
    ----------
    angle_rad : float
        Euler angles or beta (default 0.1 deg).
    rate_rad_s : float
        Their rates (default 0.01 rad/s, ~0.6 deg/s).
    wheel_rad_s : float
        Wheel speeds (default 0.1 rad/s, encoder quantization over 16 ms).
    """

    angle_rad: float = math.radians(0.1)
    rate_rad_s: float = 0.01
    wheel_rad_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("angle_rad", "rate_rad_s", "wheel_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"noise {name} = {value}: expected a finite number >= 0")

    def std_for(self, state_names: tuple[str, ...]) -> np.ndarray:
        """Standard deviation of each named state."""
        std = []
        for name in state_names:
            if name.startswith("omega_w"):
                std.append(self.wheel_rad_s)
            elif name.endswith("_dot"):
                std.append(self.rate_rad_s)
            else:
                std.append(self.angle_rad)
        return np.array(std)


class NoisyLaggedSensor:
    """Seeded white noise, then a first-order lag of time constant ``lag_s``.

    The lag is discretized exactly for the sampling period:
    y_k = y_{k-1} + (1 - exp(-Ts/tau)) (x_k + n_k - y_{k-1}), with y
    starting at the true initial state (a settled sensor).

    Parameters
    ----------
    state_names : tuple of str
        The controller model's state names.
    Ts : float
        Sampling period (s).
    noise : NoiseLevels, optional
        ``None``: no noise.
    lag_s : float, optional
        Time constant (s); ``None`` or 0: no lag.
    seed : int
        Seed of the noise generator; every :meth:`reset` restarts it, so
        repeated runs are identical.
    """

    def __init__(self, state_names: tuple[str, ...], Ts: float, *,
                 noise: NoiseLevels | None = None, lag_s: float | None = None,
                 seed: int = 0) -> None:
        if lag_s is not None and not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise ParameterError(f"sensor lag = {lag_s} s: expected a finite number >= 0")
        if not (math.isfinite(Ts) and Ts > 0.0):
            raise ParameterError(f"Ts = {Ts} s: expected > 0")
        self.nx = len(state_names)
        self.std = noise.std_for(state_names) if noise is not None else np.zeros(self.nx)
        self.alpha = 1.0 if not lag_s else 1.0 - math.exp(-Ts / lag_s)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._y = np.zeros(self.nx)

    def reset(self, x0: np.ndarray) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.nx,):
            raise DimensionError(f"initial state has shape {x0.shape}: expected ({self.nx},)")
        self._rng = np.random.default_rng(self.seed)
        self._y = x0.copy()

    def __call__(self, t: float, x_true: np.ndarray, plant: Observation) -> np.ndarray:
        sample = x_true + self.std * self._rng.standard_normal(self.nx)
        self._y = self._y + self.alpha * (sample - self._y)
        return self._y.copy()
