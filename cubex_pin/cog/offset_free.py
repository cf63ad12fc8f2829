"""An offset-free alternative: an input-disturbance estimate and a target calculation.

The offset-free MPC/LQR recipe (Pannocchia & Rawlings, AIChE J. 49(2), 2003;
Maeder, Borrelli & Morari, Automatica 45(10), 2009) models what the nominal
model misses as a constant input disturbance d (A, here the current that
would cancel the offset's gravity torque),

    x_{k+1} = A x_k + B (u_k + d_k),   d_{k+1} = d_k,

estimates d from the one-step prediction error of the nominal model, and
moves the target to the steady state that needs no current::

    r_k  = x_k - A x_{k-1} - B u_{k-1}          prediction error of (A, B)
    d̂_k  = d̂_{k-1} + lambda (B⁺ r_k - d̂_{k-1})   B⁺: least squares, lambda the gain
    x_s  = (I - A)^+ B d̂_k                        target with u_s = 0

The controller regulates to the angles of x_s.  Why it is offset-free by
design: at ANY steady state of the closed loop (x, u constant, zero rates),
r = (I - A) x - B u.  With the zero-order hold, I - A = -Γ A_c and B = Γ B_c
(Γ = ∫_0^Ts e^{A_c s} ds), so (I - A) x = -Γ [0; G Δ] lies in the range of B
(B_c's lower block is invertible), B B⁺ r = r, and x_s = x - (I - A)^+ B u (up to the
corner's heading, which gravity does not act on and the LQR regulates).
Then u = -K (x - x_s) = -K (I - A)^+ B u, so u = 0 unless
I + K (I - A)^+ B is singular (:func:`offset_free_gain_check`).  This holds
for the nonlinear plant too, whatever the offset, the mass or k_t errors:
the loop can only come to rest where the motors apply no torque.  The
thesis' finders need the model ((7.14)) or leave a constant current
((7.6)-(7.7) with an orientation error); see :mod:`cubex_pin.cog.convergence`.
"""

from __future__ import annotations

import numpy as np

from ..errors import DimensionError, ParameterError
from ..kinematics import wrap_angle
from ..linearize import LinearModel
from .finders import CogFinder, FinderModel, r_cb_up_at


class OffsetFreeFinder(CogFinder):
    """Disturbance estimate d̂ and zero-current target, for the controller's (A, B).

    The state is (d̂ (A), x_{k-1}); the gain is the filter factor lambda in (0, 1]
    per period.

    Parameters
    ----------
    model : FinderModel
    linear : LinearModel
        The controller's discrete model (x = (angles - E_0, rates), current inputs).
    gain : float, optional
    """

    name = "offset-free"
    gain_unit = "- (lambda per period)"
    default_gain = 0.05
    max_gain = 1.0

    def __init__(self, model: FinderModel, linear: LinearModel,
                 gain: float | None = None) -> None:
        super().__init__(model, gain)
        if linear.Ts is None:
            raise ParameterError("the offset-free finder needs the discrete model (Ts)")
        n = len(np.atleast_1d(linear.x_equilibrium))
        if linear.nx != 2 * n:
            raise DimensionError(f"controller state {linear.state_names}: the offset-free "
                                 "finder needs (angles, rates) without wheel speeds")
        self.A, self.B = np.asarray(linear.A, float), np.asarray(linear.B, float)
        self.E0 = np.asarray(linear.x_equilibrium, dtype=float)
        self.B_pinv = np.linalg.pinv(self.B)
        # target map X_s = (I - A)^+ B.  The corner's heading phi is a free direction
        # (gravity exerts no torque about the vertical), so I - A is singular there; the
        # minimum-norm solution leaves the heading alone, and an offset's gravity torque,
        # always horizontal, lies in the range of I - A.
        self.target = np.linalg.pinv(np.eye(linear.nx) - self.A) @ self.B
        self.nu, self.nx = linear.nu, linear.nx

    def _x(self, angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
        return np.concatenate([wrap_angle(np.asarray(angles) - self.E0), rates])

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.nu + self.nx)

    def start(self, s, angles, rates):
        out = np.array(s, dtype=float)
        out[self.nu:] = self._x(angles, rates)
        return out

    def update(self, s, angles, rates, current_A):
        d, x_prev = s[:self.nu], s[self.nu:]
        x = self._x(angles, rates)
        residual = x - self.A @ x_prev - self.B @ np.asarray(current_A, dtype=float)
        d = d + self.gain * (self.B_pinv @ residual - d)
        return np.concatenate([d, x])

    def equilibrium(self, s):
        return self.E0 + (self.target @ s[:self.nu])[:len(self.E0)]

    def r_cb(self, s):
        return r_cb_up_at(self.model, self.equilibrium(s))


def offset_free_gain_check(K: np.ndarray, finder: OffsetFreeFinder) -> float:
    """Smallest singular value of I + K (I - A)^+ B: > 0 makes every steady state current-free."""
    M = np.eye(finder.nu) + K @ finder.target
    return float(np.linalg.svd(M, compute_uv=False).min())


