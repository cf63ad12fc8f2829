"""From the plant's (q, v) to the thesis' quantities, the tilt and floor contact.

The simulator integrates Pinocchio's quaternion; Euler angles appear only
here, at the controller's input, because the linear models are written in
them: E from the rotation with scipy's intrinsic ``'ZXZ'`` (4.4), Ė = Q^-1 ω_c
(4.71).  Q^-1 is singular at sin θ = 0 (Section 4.8): there the cube lies on a
face, far outside the controller's domain, and the map floors |sin θ| at
:data:`SIN_THETA_FLOOR` so that a recorded trajectory through θ = 0 stays
finite.  The dynamics never use these angles.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..kinematics import euler_rates, wrap_angle
from ..pinocchio_model import PinocchioCube

#: A casing vertex counts as touching the floor below this height (m); a
#: femtometre-scale tolerance keeps the equilibrium itself from counting.
FLOOR_TOLERANCE_M = 1e-12


def euler_zxz(rotation: Rotation) -> np.ndarray:
    """ZXZ Euler angles (phi, theta, psi) in rad, theta in [0, pi], (4.4).

    scipy warns at gimbal lock (theta = 0 or pi) and sets psi = 0; the
    warning is expected there and silenced.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return rotation.as_euler("ZXZ")


@dataclass(frozen=True)
class Observation:
    """The plant's true state in the thesis' terms at one instant.

    Attributes
    ----------
    R : ndarray, shape (3, 3)
        Casing orientation R_B^A.
    angles : ndarray
        E = (phi, theta, psi) (corner) or (theta,) (edge), rad.
    rates : ndarray
        dE/dt or (theta_dot,), rad/s.
    omega_c : ndarray
        Casing angular velocity in B (corner, 3) or about the edge (1), rad/s.
    wheel_abs : ndarray
        Absolute wheel spins ω_w with the sign of Table 4.2 (rad/s).
    wheel_rel : ndarray
        Motor speeds relative to the casing, ω_w + ω_c = -v_wheel (rad/s), (4.61).
    q, v : ndarray
        Pinocchio's configuration and velocity (for sensors that synthesize raw
        IMU or encoder readings).
    """

    R: np.ndarray
    angles: np.ndarray
    rates: np.ndarray
    omega_c: np.ndarray
    wheel_abs: np.ndarray
    wheel_rel: np.ndarray
    q: np.ndarray
    v: np.ndarray


class StateMap:
    """Maps (q, v) to :class:`Observation`, the tilt and floor contact.

    Parameters
    ----------
    cube : PinocchioCube
        The plant model (gives the system and the coordinate layout).
    com_true, com_nominal : ndarray, shape (3,)
        Corner-to-mass-centre vectors in B (m) of the plant and of the
        controller's model: the tilt uses the first, the setpoint error the
        second.
    """

    def __init__(self, cube: PinocchioCube, com_true: np.ndarray,
                 com_nominal: np.ndarray) -> None:
        self.system = cube.system
        self.n = cube.n_wheels
        self.com_true = np.asarray(com_true, dtype=float)
        self.com_nominal = np.asarray(com_nominal, dtype=float)
        # edge: angle of the mass centre about the edge, theta at which it is above the edge
        self.theta_true = float(np.arctan2(self.com_true[1], self.com_true[2]))
        self.theta_nominal = float(np.arctan2(self.com_nominal[1], self.com_nominal[2]))

    # ------------------------------------------------------------ observe
    def observe(self, q: np.ndarray, v: np.ndarray) -> Observation:
        """The thesis' quantities of the plant state (q, v)."""
        n = self.n
        if self.system == "corner":
            rotation = Rotation.from_quat(q[:4])
            R = rotation.as_matrix()
            E = euler_zxz(rotation)
            omega_c = v[:3].copy()
            rates = euler_rates(E, omega_c)
            angles = E
        else:
            theta = float(q[0])
            c, s = np.cos(theta), np.sin(theta)
            R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
            angles = np.array([theta])
            omega_c = v[:1].copy()
            rates = omega_c.copy()
        wheel_rel = -v[n:]
        wheel_abs = wheel_rel - omega_c
        return Observation(R, angles, rates, omega_c, wheel_abs, wheel_rel, q, v)

    # ---------------------------------------------------------- geometry
    def tilt(self, obs: Observation) -> float:
        """Tilt of the plant's true mass centre from the upward vertical (rad).

        Corner: the angle between R r_com and e_z.  Edge: the angle of the
        mass centre about the edge, |theta - theta_0,true| (an offset along the
        edge does not tilt it).
        """
        return self._tilt(obs, self.com_true, self.theta_true)

    def setpoint_error(self, obs: Observation, equilibrium: np.ndarray | None = None) -> float:
        """Tilt from the controller's setpoint (rad): 0 at its setpoint.

        Without ``equilibrium``: the tilt of the controller's model mass centre
        from the vertical.  With the setpoint's angles (a centre-of-gravity
        finder moves them): the angle between the vertical as the body sees it
        now and at the setpoint, which is the same number for the nominal
        equilibrium, where the model's mass centre is straight up.
        """
        if equilibrium is None:
            return self._tilt(obs, self.com_nominal, self.theta_nominal)
        if self.system == "edge":
            return float(abs(wrap_angle(obs.angles[0] - float(equilibrium[0]))))
        up_at_setpoint = Rotation.from_euler("ZXZ", equilibrium).as_matrix()[2]
        return float(np.arccos(np.clip(obs.R[2] @ up_at_setpoint, -1.0, 1.0)))

    def _tilt(self, obs: Observation, com: np.ndarray, theta0: float) -> float:
        if self.system == "edge":
            return float(abs(wrap_angle(obs.angles[0] - theta0)))
        up = obs.R[2] @ com
        return float(np.arccos(np.clip(up / np.linalg.norm(com), -1.0, 1.0)))

    def floor_contact(self, obs: Observation) -> bool:
        """Whether a casing vertex other than the pivot is at or below the floor.

        Corner: the adjacent vertices 2r e_k have height 2r (R e_k)_z, and every
        other vertex's height is a sum of theirs, so contact <=> min_k R[2, k] < 0;
        for the ideal cube this first happens at a tilt of atan(1/sqrt 2) =
        35.26 deg (toward an edge).  Edge: vertices (0, 2r, 0) and (0, 0, 2r)
        at heights 2r sin theta and 2r cos theta, i.e. beta = ±45 deg.
        """
        if self.system == "corner":
            return bool(obs.R[2].min() < -FLOOR_TOLERANCE_M)
        return bool(min(obs.R[2, 1], obs.R[2, 2]) < -FLOOR_TOLERANCE_M)
