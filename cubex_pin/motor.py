"""Motor and driver model of Section 4.6: torque k_t i under the drivers' and the battery's limits.

The ESCON 36/3 drivers run a fast current loop, so the current follows its
reference, i ≈ i_ref (4.6.1), and the torque on the casing is T = k_t i (4.59)
(-T on the wheel).  Two limits bound the current that can actually flow:

* the driver's current limit, |i| <= i_max = 4 A (Section 6.3.2);
* the battery voltage: with the electrical dynamics (4.60) neglected, the
  motor voltage is V = R i + E with the back-EMF E = k_w ω_rel (4.61), and
  |V| <= V_bat (4.62).  Hence

      (-V_bat - k_w ω_rel) / R  <=  i  <=  (V_bat - k_w ω_rel) / R.

Here ω_rel is the rotor's speed relative to the stator (the casing),
**positive in the direction a positive current drives it**: with the thesis'
signs (Table 4.2) ω_rel,k = ω_wk + ω_ck, which is minus Pinocchio's wheel-joint
velocity v_k (see :mod:`cubex_pin.pinocchio_model`).  A wheel already spinning
at ω_rel leaves (V_bat - k_w ω_rel)/R of driving current: that shrinks below
i_max above (V_bat - R i_max)/k_w ≈ 531 rad/s and vanishes at the back-EMF
speed limit V_bat/k_w ≈ 596 rad/s, the failure mode of Chapter 7.

The limits are reported, never applied silently: :meth:`MotorModel.apply`
returns the applied current together with the bounds and a
:class:`Saturation` flag per motor.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .errors import DimensionError, ParameterError, StateError
from .params import CubeParams


class Saturation(enum.IntFlag):
    """Which limit bound a motor's current (bit flags, combinable).

    ``CURRENT``: the driver's ±i_max.  ``BACK_EMF``: the battery voltage
    (4.62).  Both set: the two limits cannot be met together (the back-EMF
    alone exceeds V_bat + R i_max); the current limit wins.
    """

    NONE = 0
    CURRENT = 1
    BACK_EMF = 2


class MotorOutput(NamedTuple):
    """What the drivers deliver for a current request (one entry per motor).

    Attributes
    ----------
    current_A : ndarray
        Applied current (A).
    torque_Nm : ndarray
        Motor torque k_t i on the casing (N m), (4.59).
    lower_A, upper_A : ndarray
        The achievable current interval (A) at this speed.
    saturation : ndarray of int
        :class:`Saturation` flags.
    """

    current_A: np.ndarray
    torque_Nm: np.ndarray
    lower_A: np.ndarray
    upper_A: np.ndarray
    saturation: np.ndarray


@dataclass(frozen=True)
class MotorModel:
    """The static motor/driver model (4.59)-(4.62) for one or more identical motors.

    Parameters
    ----------
    k_t : float
        Torque constant (N m/A), (4.59).
    k_w : float
        Back-EMF constant (V s/rad), (4.61).
    R : float
        Phase-to-phase resistance (ohm), (4.62).
    V_bat : float
        Battery voltage (V).
    i_max : float
        Driver current limit (A).

    Raises
    ------
    ParameterError
        If a constant is not finite and positive.
    """

    k_t: float
    k_w: float
    R: float
    V_bat: float
    i_max: float

    def __post_init__(self) -> None:
        for name in ("k_t", "k_w", "R", "V_bat", "i_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value)
                    and value > 0.0):
                raise ParameterError(f"{name} = {value!r}: expected a finite number > 0")

    @classmethod
    def from_params(cls, params: CubeParams) -> "MotorModel":
        """The motor model with the constants of ``params`` (Table D.4, Section 5.1.1, 6.3.2)."""
        return cls(params.k_t, params.k_w, params.R, params.V_bat, params.i_max)

    # ------------------------------------------------------------ derived
    @property
    def back_emf_speed_limit(self) -> float:
        """V_bat / k_w (rad/s): the relative speed at which no driving current is left."""
        return self.V_bat / self.k_w

    @property
    def full_current_speed(self) -> float:
        """(V_bat - R i_max) / k_w (rad/s): above it the back-EMF limit is below i_max."""
        return (self.V_bat - self.R * self.i_max) / self.k_w

    # ------------------------------------------------------------- limits
    def limits(self, omega_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-EMF current bounds (A) at relative speed ``omega_rel`` (rad/s), (4.62).

        Returns
        -------
        lower, upper : ndarray
            (-V_bat - k_w ω_rel)/R and (V_bat - k_w ω_rel)/R, not yet
            intersected with ±i_max.
        """
        emf = self.k_w * _finite(omega_rel, "relative wheel speed omega_rel (rad/s)")
        return (-self.V_bat - emf) / self.R, (self.V_bat - emf) / self.R

    def apply(self, current_request_A, omega_rel) -> MotorOutput:
        """The current the drivers deliver for a request, and which limit was active.

        Parameters
        ----------
        current_request_A : array_like
            Current references i_ref (A), one per motor.
        omega_rel : array_like
            Rotor speed relative to the casing (rad/s), positive in the
            direction a positive current drives it (ω_wk + ω_ck in the thesis'
            signs; minus Pinocchio's wheel-joint velocity).

        Returns
        -------
        MotorOutput

        Raises
        ------
        StateError
            If a request or a speed is not finite (NaN from a failed solver
            must not reach the motors unnoticed).
        DimensionError
            If the two arrays have different shapes.
        """
        request = _finite(current_request_A, "current request (A)")
        speed = _finite(omega_rel, "relative wheel speed omega_rel (rad/s)")
        if request.shape != speed.shape:
            raise DimensionError(f"current request has shape {request.shape} but omega_rel "
                                 f"has shape {speed.shape}: expected one speed per motor")
        return self._apply(request, speed)

    def _apply(self, request: np.ndarray, speed: np.ndarray) -> MotorOutput:
        """:meth:`apply` without input checks."""
        emf = self.k_w * speed
        v_low = (-self.V_bat - emf) / self.R
        v_high = (self.V_bat - emf) / self.R
        lower = np.maximum(v_low, -self.i_max)
        upper = np.minimum(v_high, self.i_max)
        # Both limits cannot hold (|E| > V_bat + R i_max): the driver's current limit wins,
        # at the side nearest the voltage-feasible interval.
        infeasible = lower > upper
        if infeasible.any():
            lower = np.where(infeasible, np.where(v_low > self.i_max, self.i_max, -self.i_max),
                             lower)
            upper = np.where(infeasible, lower, upper)
        current = np.minimum(np.maximum(request, lower), upper)
        saturation = np.zeros(request.shape, dtype=np.int8)
        low_hit = request < lower
        high_hit = request > upper
        if low_hit.any() or high_hit.any() or infeasible.any():
            # A bound is the driver's when it equals ±i_max, the battery's otherwise.
            saturation[(low_hit & (lower == -self.i_max))
                       | (high_hit & (upper == self.i_max))] |= _CURRENT
            saturation[(low_hit & (lower > -self.i_max))
                       | (high_hit & (upper < self.i_max))] |= _BACK_EMF
            saturation[infeasible] = _CURRENT | _BACK_EMF
        return MotorOutput(current, self.k_t * current, lower, upper, saturation)

    def held_current(self, request: np.ndarray, speed: np.ndarray,
                     clipped_request: np.ndarray) -> np.ndarray:
        """The applied current (A) only, for the simulator's integration steps.

        ``clipped_request`` is the request clipped to ±i_max; it is the answer
        whenever every |speed| <= :attr:`full_current_speed`, where the
        back-EMF bounds are looser than the driver's (the common case, two
        numpy calls instead of a dozen).
        """
        if np.abs(speed).max() <= self.full_current_speed:
            return clipped_request
        return self._apply(request, speed).current_A

    def torque(self, current_A) -> np.ndarray:
        """Motor torque T = k_t i (N m), (4.59)."""
        return self.k_t * _finite(current_A, "current (A)")


_CURRENT = int(Saturation.CURRENT)
_BACK_EMF = int(Saturation.BACK_EMF)


def _finite(value, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if not np.all(np.isfinite(arr)):
        raise StateError(f"{name} is not finite: {arr}")
    return arr
