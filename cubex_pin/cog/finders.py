"""The thesis' centre-of-gravity finders (Chapter 7), as pure update maps.

A finder keeps a small state s (an angle, or the vector r̂_cb from the balancing
corner to the estimated mass centre) and, once per control period, updates it
from what the loop knows: the estimated angles and rates, and the currents i
the drivers applied during the last period (the torque on the casing is
T = k_t i, (4.59), with the nominal k_t).  The
equilibrium the controller then regulates to follows from s through
(4.10)-(4.11) (corner) or theta_eq = atan2(r_y, r_z) (edge).

Every finder here is a pure function ``update(s, angles, rates, current_A) -> s``
plus ``equilibrium(s) -> angles``; :class:`~cubex_pin.cog.setpoint.FinderSetpoint`
makes one a setpoint stage of the loop, and :mod:`cubex_pin.cog.convergence`
linearizes the very same functions to find the gains for which the closed loop
converges.

Signs: g_B = R^T (0, 0, -g0) points down, r_cb up; T is the torque ON the
casing, so at a steady state T = -m_t r_cb x g_B (7.5).  With these signs the
printed updates are used as printed (checked by the convergence analysis and
by simulation, ``tests/test_cog.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..kinematics import equilibrium_euler, rotation_from_euler
from ..params import CubeParams

#: The stillness threshold E_tres of Algorithm 2 (Section 7.2.2.2): the update runs only
#: while ||dE/dt||^2 < E_tres, in (rad/s)^2 (Euler-angle rates), i.e. ||dE/dt|| < 0.45 rad/s.
E_TRES_RAD2_S2 = 0.2


def body_down(system: str, angles: np.ndarray) -> np.ndarray:
    """Unit vector e_g of gravity in the body frame B for the estimated angles."""
    E = angles if system == "corner" else np.array([0.0, angles[0], 0.0])
    return rotation_from_euler(E).T @ np.array([0.0, 0.0, -1.0])


def equilibrium_of(system: str, r_cb: np.ndarray, phi: float = 0.0) -> np.ndarray:
    """Angles at which r_cb points straight up: (4.10)-(4.11), or atan2(r_y, r_z) (edge)."""
    if system == "corner":
        return equilibrium_euler(r_cb, phi=phi)
    return np.array([math.atan2(r_cb[1], r_cb[2])])


def r_cb_up_at(model: "FinderModel", angles: np.ndarray) -> np.ndarray:
    """The vector of the nominal r_cb's size that points straight up at ``angles`` (m, B).

    For the finders that estimate an equilibrium rather than r_cb: it is what the
    equilibrium says of r_cb (its length along gravity is never observable).  The
    edge keeps the nominal x component and turns the Y_B-Z_B part, the plane it
    tips in.
    """
    up = -body_down(model.system, angles)
    r = model.r_cb_nominal
    if model.system == "corner":
        return float(np.linalg.norm(r)) * up
    scale = float(np.hypot(r[1], r[2]) / np.hypot(up[1], up[2]))
    return np.array([r[0], scale * up[1], scale * up[2]])


def torque_on_casing(model: "FinderModel", current_A: np.ndarray) -> np.ndarray:
    """T = k_t i on the casing as a body vector (N m), (4.59): the edge's wheel is about X_B."""
    torque = model.k_t * np.asarray(current_A, dtype=float)
    return torque if model.system == "corner" else np.array([torque[0], 0.0, 0.0])


@dataclass(frozen=True)
class FinderModel:
    """What a finder knows of the cube (the NOMINAL parameters).

    Attributes
    ----------
    system : {"corner", "edge"}
    Ts : float
        Control period (s).
    r_cb_nominal : ndarray, shape (3,)
        Nominal corner-to-mass-centre vector (m), the finder's start (7.4).
    m_t : float
        Total mass (kg).
    g0 : float
        Gravitational acceleration (m/s^2).
    k_t : float
        Motor torque constant (N m/A): T = k_t i (4.59) with the measured current.
    phi : float
        The heading of the equilibrium (rad): phi of E_0, kept by the finders.
    """

    system: str
    Ts: float
    r_cb_nominal: np.ndarray
    m_t: float
    g0: float
    k_t: float
    phi: float = 0.0

    @classmethod
    def from_params(cls, params: CubeParams, system: str, Ts: float,
                    phi: float = 0.0) -> "FinderModel":
        return cls(system, float(Ts), np.array(params.com, dtype=float), float(params.m_total),
                   float(params.g), float(params.k_t), float(phi))


class CogFinder:
    """Base of the finders: the state, its update and the equilibrium it implies.

    Parameters
    ----------
    model : FinderModel
    gain : float
        The tuning factor; its unit and default are the subclass's.
    """

    name = "finder"
    #: The unit of the gain (for messages and tables).
    gain_unit = "-"
    #: The default gain, inside the linearized stable range (cubex_pin.cog.convergence).
    default_gain = 0.0
    #: the largest gain the update is defined for (a filter factor is at most 1)
    max_gain = math.inf
    #: State directions that no measurement moves and that do not move the setpoint
    #: (eigenvalues exactly 1 of the linearized closed loop).
    neutral_directions = 0
    #: systems the finder is defined for
    systems: tuple[str, ...] = ("corner", "edge")

    def __init__(self, model: FinderModel, gain: float | None = None) -> None:
        if model.system not in self.systems:
            raise ParameterError(f"finder {self.name!r} is defined for {self.systems}, not the "
                                 f"{model.system!r} system")
        self.model = model
        self.gain = self.check_gain(self.default_gain if gain is None else gain)

    @classmethod
    def check_gain(cls, gain: object) -> float:
        """The gain as a float, or a ParameterError naming it and the range expected."""
        if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not (
                math.isfinite(gain) and 0.0 < gain <= cls.max_gain):
            upper = "" if math.isinf(cls.max_gain) else f" and <= {cls.max_gain:g}"
            raise ParameterError(f"finder {cls.name!r}: gain = {gain!r} {cls.gain_unit}: "
                                 f"expected a finite number > 0{upper}")
        return float(gain)

    def initial_state(self) -> np.ndarray:
        """The state at the start of a run: the nominal r_cb."""
        return self.model.r_cb_nominal.copy()

    def update(self, s: np.ndarray, angles: np.ndarray, rates: np.ndarray,
               current_A: np.ndarray) -> np.ndarray:
        """The next state from the estimate and the last period's motor currents (A)."""
        raise NotImplementedError

    def start(self, s: np.ndarray, angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """The state after the first sample of a run (no motor current applied yet)."""
        return s

    def equilibrium(self, s: np.ndarray) -> np.ndarray:
        """The angles the controller regulates to (rad)."""
        return equilibrium_of(self.model.system, s, self.model.phi)

    def r_cb(self, s: np.ndarray) -> np.ndarray:
        """The estimated corner-to-mass-centre vector (m, body frame)."""
        return np.array(s, dtype=float)


class GradientFinder(CogFinder):
    """The 2D gradient finder (7.1)-(7.3): alpha_{k+1} = alpha_k - C_n Ts M̄.

    The setpoint is theta_0 - alpha (Section 7.1: "setting a reference angle
    -alpha").  M̄ is the mean torque on the casing over the last period, which
    under the zero-order hold is the applied k_t i.  The gain is C_n of (7.3),
    normalized by Ts (rad per N m s), so that the rate of the estimate,
    d alpha/dt = -C_n M̄, does not depend on the sampling period.
    """

    name = "gradient"
    gain_unit = "rad/(N m s)"
    default_gain = 0.5
    systems = ("edge",)

    def initial_state(self) -> np.ndarray:
        return np.zeros(1)

    def update(self, s, angles, rates, current_A):
        return s - self.gain * self.model.Ts * torque_on_casing(self.model, current_A)[:1]

    def equilibrium(self, s):
        r = self.model.r_cb_nominal
        return np.array([math.atan2(r[1], r[2]) - float(s[0])])

    def r_cb(self, s):
        return r_cb_up_at(self.model, self.equilibrium(s))


class ProjectionFinder(CogFinder):
    """The vector projection approach (7.6)-(7.7), with the tuning factor mu << 1.

    r̂ is pulled toward its projection on the gravity direction, then rescaled
    to its old length, so only its direction is estimated.
    """

    name = "projection"
    gain_unit = "- (mu per period)"
    default_gain = 0.02
    neutral_directions = 1  # the length of r̂, kept by (7.7)

    def update(self, s, angles, rates, current_A):
        e_g = body_down(self.model.system, angles)
        mu = self.gain
        new = mu * float(s @ e_g) * e_g + (1.0 - mu) * s           # (7.6)
        return new * (np.linalg.norm(s) / np.linalg.norm(new))     # (7.7)


class OrthogonalFinder(CogFinder):
    """The orthogonal approach, Algorithm 2 with (7.14): r̂ += c Δr⊥ while the cube is still.

    (7.14) Δr⊥ = [T/(m_t g0) + r̂ x e_g] x e_g; at a steady state it is the part
    of r_cb - r̂ perpendicular to gravity, so the component of r̂ along gravity
    is never updated (one neutral direction).  The update runs only while
    ||dE/dt||^2 < E_tres (:data:`E_TRES_RAD2_S2`, (rad/s)^2).
    """

    name = "orthogonal"
    gain_unit = "- (c per period)"
    default_gain = 0.02
    crossed_out = False

    @property
    def neutral_directions(self) -> int:  # type: ignore[override]
        # the component of r̂ along gravity; on the edge also its x component, frozen
        return 1 if self.model.system == "corner" else 2

    def __init__(self, model: FinderModel, gain: float | None = None,
                 still_threshold: float = E_TRES_RAD2_S2) -> None:
        super().__init__(model, gain)
        if not (math.isfinite(still_threshold) and still_threshold > 0.0):
            raise ParameterError(f"still_threshold = {still_threshold!r} (rad/s)^2: expected > 0")
        self.still_threshold = float(still_threshold)

    def delta_perp(self, s: np.ndarray, angles: np.ndarray, current_A: np.ndarray) -> np.ndarray:
        """Δr⊥ (m): (7.14), or (7.16) without the r̂ x e_g term."""
        m = self.model
        e_g = body_down(m.system, angles)
        T = torque_on_casing(m, current_A) / (m.m_t * m.g0)
        if not self.crossed_out:
            T = T + np.cross(s, e_g)
        return np.cross(T, e_g)

    def update(self, s, angles, rates, current_A):
        if float(np.dot(rates, rates)) >= self.still_threshold:  # Algorithm 2, line 7
            return s
        step = self.gain * self.delta_perp(s, angles, current_A)
        if self.model.system == "edge":
            step[0] = 0.0  # the edge's mass centre moves only in the Y_B-Z_B plane it tips in
        return s + step


class Orthogonal716Finder(OrthogonalFinder):
    """Algorithm 2 with (7.16): Δr⊥ = T x m_t g / (m_t g0)^2, the r̂ x e_g term crossed out.

    At a steady state this is the part of the TRUE r_cb perpendicular to
    gravity, zero only where the motors apply no torque: the update integrates
    the torque, like (7.1), so its fixed point needs neither r̂ nor a model.
    """

    name = "orthogonal-7.16"
    crossed_out = True
