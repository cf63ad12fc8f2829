"""When the finders converge: the closed loop of plant, controller and finder, linearized.

The thesis could not say whether its finders converge, or for which gain
(Sections 7.2.2, 9.5).  Here the plant, the controller and the finder are
written as ONE discrete-time map, one control period long::

    z_k = (x_k, s_{k-1}, u_{k-1})
    s_k     = F(s_{k-1}, E_true + x_angles + b, x_rates, u_{k-1})   the finder's update
    u_k     = -K [E_true + x_angles + b - E_set(s_k); x_rates (; omega_w)]
    x_{k+1} = A x_k + B u_k                                        the plant

x is the plant's state relative to its TRUE equilibrium (the model of
:func:`~cubex_pin.linearize.discrete_model` on the parameters with the
offset), K the controller designed on the nominal ones, F and E_set the very
functions the setpoint stage runs (:mod:`cubex_pin.cog.finders`), b an
optional constant error of the estimated angles (an IMU misalignment).
:func:`fixed_point` finds the closed loop's rest point z* (Newton's method;
the finders' neutral directions make I - J singular, so each step is a least
squares one), and :func:`loop_jacobian` linearizes the map there by central
differences.  The loop converges to z* iff the spectral radius of the
Jacobian, without the finder's ``neutral_directions`` eigenvalues at exactly
1 (a component of r̂ that no measurement moves and that does not move the
setpoint), is below 1; -Ts / ln(rho) is the slowest time constant.

:func:`stable_range` scans the gain and bisects the edges of the stable
interval.  :func:`rest_current` gives the current the loop comes to rest with
under an angle error b or a wrong k_t: zero for the finders that integrate
the torque ((7.1), (7.16), offset-free), not zero for (7.14), which trusts
its model of r̂ x e_g — the reason (7.16) works on a real cube where (7.14)
did not (Section 7.2.2.1).

The estimator's own dynamics are not in this model (the true state is
measured); the simulations of :mod:`cubex_pin.cog.study` check the ranges
with the nonlinear plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ProblemError
from ..kinematics import wrap_angle
from ..linearize import discrete_model
from ..lqr import design_lqr
from ..params import CubeParams
from . import make_finder
from .finders import CogFinder, body_down

#: Central-difference step of the Jacobian: h = 1e-6 (rad, m, A) makes the truncation
#: error O(h^2 |F'''|) ~ 1e-12 and the round-off ~ eps / h ~ 1e-10, so eigenvalues are
#: good to ~1e-9, far finer than the 1e-3 margins the ranges are stated with.
STEP = 1e-6
#: A neutral eigenvalue must lie this close to 1 (it is exactly 1 up to the Jacobian's 1e-9).
NEUTRAL_TOL = 1e-6


@dataclass
class LoopModel:
    """The pieces of the one-period map (see the module docstring)."""

    finder: CogFinder
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    E_true: np.ndarray
    bias: np.ndarray
    gravity_bias: np.ndarray

    @property
    def n(self) -> int:
        return len(self.E_true)

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, nu = self.A.shape[0], self.B.shape[1]
        return z[:nx], z[nx:-nu], z[-nu:]

    def step(self, z: np.ndarray) -> np.ndarray:
        """z_{k+1} from z_k."""
        x, s, u_prev = self.split(z)
        n = self.n
        angles = self.E_true + x[:n] + self.bias
        s = self.finder.update(s, angles + self.gravity_bias, x[n:2 * n], u_prev)
        x_c = x.copy()
        x_c[:n] = wrap_angle(angles - self.finder.equilibrium(s))
        u = -self.K @ x_c
        return np.concatenate([self.A @ x + self.B @ u, s, u])


def loop_model(finder_name: str, params: CubeParams, system: str, offset_m, *,
               gain: float | None = None, wheel_states: bool = False,
               bias_rad=None, gravity_bias_rad=None,
               plant_changes: dict | None = None) -> LoopModel:
    """The map for a finder on the nominal ``params`` and a plant with the offset ``offset_m``.

    Parameters
    ----------
    offset_m : sequence of 3
        The plant's mass-centre offset Δr (m, body frame), (7.4).
    bias_rad : sequence, optional
        Constant error of the estimated angles (rad), seen by finder and controller.
    gravity_bias_rad : sequence, optional
        An error the FINDER alone sees (rad, added to the angles it is given): the
        gravity vector g of Algorithm 2 measured in a frame other than the one the
        controller regulates in (an accelerometer's mounting error, Section 8).
    plant_changes : dict, optional
        Other true parameters that differ from the nominal ones (e.g. ``{"k_t": ...}``).
    """
    nominal = discrete_model(params, system, wheel_states=wheel_states)
    true_params = params.replace(cog_offset=tuple(offset_m), **(plant_changes or {}))
    plant = discrete_model(true_params, system, wheel_states=wheel_states)
    K = design_lqr(nominal).K
    finder = make_finder(finder_name, params, nominal, gain)
    n = len(plant.x_equilibrium)
    bias = np.zeros(n) if bias_rad is None else np.asarray(bias_rad, dtype=float)
    g_bias = (np.zeros(n) if gravity_bias_rad is None
              else np.asarray(gravity_bias_rad, dtype=float))
    return LoopModel(finder, plant.A, plant.B, K, np.asarray(plant.x_equilibrium, float), bias,
                     g_bias)


def _guess(loop: LoopModel, r_true: np.ndarray) -> np.ndarray:
    """A start for Newton's method: the finder's state that puts the setpoint at E_true."""
    finder = loop.finder
    nx, nu = loop.A.shape[0], loop.B.shape[1]
    s = finder.initial_state()
    if finder.name == "gradient":
        s = np.array([float(finder.equilibrium(np.zeros(1))[0] - loop.E_true[0])])
    elif finder.name == "offset-free":
        s = finder.start(s, loop.E_true + loop.bias, np.zeros(loop.n))
    elif finder.name == "projection":
        # (7.7) keeps |r̂|; at rest r̂ points straight up
        s = -np.linalg.norm(s) * body_down(loop.finder.model.system, loop.E_true)
    else:
        s = r_true.copy()
    return np.concatenate([np.zeros(nx), s, np.zeros(nu)])


def jacobian(loop: LoopModel, z: np.ndarray) -> np.ndarray:
    """d step / d z at z, by central differences with :data:`STEP`."""
    J = np.empty((z.size, z.size))
    for j in range(z.size):
        dz = np.zeros(z.size)
        dz[j] = STEP
        J[:, j] = (loop.step(z + dz) - loop.step(z - dz)) / (2.0 * STEP)
    return J


def _newton(loop: LoopModel, z: np.ndarray, iterations: int) -> tuple[np.ndarray, float]:
    for _ in range(iterations):
        residual = loop.step(z) - z
        if np.abs(residual).max() < 1e-13:
            break
        J = jacobian(loop, z) - np.eye(z.size)
        z = z - np.linalg.lstsq(J, residual, rcond=1e-10)[0]
    return z, float(np.abs(loop.step(z) - z).max())


def fixed_point(loop: LoopModel, r_true: np.ndarray, iterations: int = 8,
                settle_periods: int = 20_000) -> np.ndarray:
    """The loop's rest point z* = step(z*), by least-squares Newton steps.

    Newton starts at the finder's state that puts the setpoint at E_true; if
    that is too far (a finder whose rest point is not at E_true, e.g. (7.14)
    with a gravity error), the map itself is iterated first, which converges
    where the loop is stable.

    Raises
    ------
    ProblemError
        If the residual does not fall below 1e-12 (no rest point found).
    """
    z, residual = _newton(loop, _guess(loop, r_true), iterations)
    if residual > 1e-12:
        z = _guess(loop, r_true)
        for _ in range(settle_periods):
            nxt = loop.step(z)
            done = np.abs(nxt - z).max() < 1e-11
            z = nxt
            if done or not np.all(np.isfinite(z)):
                break
        if np.all(np.isfinite(z)):
            z, residual = _newton(loop, z, iterations)
    if not residual <= 1e-12:
        raise ProblemError(f"finder {loop.finder.name!r}: no rest point of the closed loop "
                           f"found (residual {residual:.3g})")
    return z


@dataclass(frozen=True)
class Spectrum:
    """The linearized loop at its rest point.

    Attributes
    ----------
    rho : float
        Spectral radius without the neutral eigenvalues.
    time_constant_s : float
        -Ts / ln(rho): the slowest mode's time constant (inf if rho >= 1).
    eigenvalues : ndarray
        All eigenvalues, neutral ones included.
    rest_current_A : ndarray
        u* at the rest point (zero unless the measured angles are biased, or the
        finder trusts a wrong model).
    """

    rho: float
    time_constant_s: float
    eigenvalues: np.ndarray
    rest_current_A: np.ndarray

    @property
    def stable(self) -> bool:
        return self.rho < 1.0


def spectrum(loop: LoopModel, r_true: np.ndarray, Ts: float) -> Spectrum:
    """Eigenvalues at the rest point; the finder's neutral ones (|λ - 1| < 1e-6) set aside."""
    z = fixed_point(loop, r_true)
    lam = np.linalg.eigvals(jacobian(loop, z))
    order = np.argsort(np.abs(lam - 1.0))
    k = loop.finder.neutral_directions
    neutral, rest = lam[order[:k]], lam[order[k:]]
    if k and np.abs(neutral - 1.0).max() > NEUTRAL_TOL:
        raise ProblemError(f"finder {loop.finder.name!r}: expected {k} eigenvalue(s) at 1 "
                           f"(its neutral directions), found {neutral}")
    rho = float(np.abs(rest).max())
    tau = -Ts / math.log(rho) if rho < 1.0 else math.inf
    return Spectrum(rho, tau, lam, loop.split(z)[2])


@dataclass(frozen=True)
class GainRange:
    """The gains for which the linearized loop converges.

    Attributes
    ----------
    finder : str
    low, high : float or None
        Ends of the stable interval found by the scan (None: no stable gain).
    best_gain, best_rho, best_time_constant_s : float or None
        The scanned gain with the smallest spectral radius.
    scanned : list of (gain, rho)
    """

    finder: str
    low: float | None
    high: float | None
    best_gain: float | None
    best_rho: float | None
    best_time_constant_s: float | None
    scanned: list[tuple[float, float]]


def _rho(base: LoopModel, finder: CogFinder, r_true: np.ndarray, Ts: float) -> float:
    """rho of ``base`` with another finder (the plant and LQR are built once per scan)."""
    return spectrum(replace(base, finder=finder), r_true, Ts).rho


def stable_range(name: str, params: CubeParams, system: str, offset_m, *,
                 gains: np.ndarray | None = None, wheel_states: bool = False,
                 bisections: int = 24) -> GainRange:
    """Scan the gain on a log grid, then bisect the edges of the stable interval.

    The default grid has 6 gains per decade from 1e-4 to the finder's largest
    gain (or 10); 24 bisections of a grid cell (a factor 1.47) pin each edge to
    2e-8 relative.  One stable
    interval is assumed (the scan reports every gain's rho, so a second would show).
    """
    nominal = discrete_model(params, system, wheel_states=wheel_states)
    r_true = np.asarray(params.replace(cog_offset=tuple(offset_m)).com, dtype=float)
    Ts = float(nominal.Ts)
    base = loop_model(name, params, system, offset_m, wheel_states=wheel_states)

    def rho(gain: float) -> float:
        return _rho(base, make_finder(name, params, nominal, gain), r_true, Ts)

    top = min(type(base.finder).max_gain, 10.0)
    if gains is None:
        gains = np.logspace(-4, math.log10(top), 6 * int(math.ceil(math.log10(top) + 4)) + 1)
    scanned = [(float(g), rho(float(g))) for g in gains]
    stable = [g for g, rho in scanned if rho < 1.0]
    if not stable:
        return GainRange(name, None, None, None, None, None, scanned)
    best_gain, best_rho = min(scanned, key=lambda p: p[1])
    lo, hi = min(stable), max(stable)

    def edge(inside: float, outside: float) -> float:
        for _ in range(bisections):
            mid = math.sqrt(inside * outside)
            if rho(mid) < 1.0:
                inside = mid
            else:
                outside = mid
        return inside

    index = [g for g, _ in scanned]
    i_lo, i_hi = index.index(lo), index.index(hi)
    low = edge(lo, index[i_lo - 1]) if i_lo > 0 else lo
    high = edge(hi, index[i_hi + 1]) if i_hi + 1 < len(index) else hi
    return GainRange(name, low, high, best_gain, best_rho, -Ts / math.log(best_rho), scanned)


def rest_current(name: str, params: CubeParams, system: str, offset_m, *,
                 gain: float | None = None, bias_rad=None, gravity_bias_rad=None,
                 plant_changes: dict | None = None) -> np.ndarray:
    """The current (A) the loop comes to rest with, under an angle error or a wrong parameter."""
    loop = loop_model(name, params, system, offset_m, gain=gain, bias_rad=bias_rad,
                      gravity_bias_rad=gravity_bias_rad, plant_changes=plant_changes)
    r_true = np.asarray(params.replace(cog_offset=tuple(offset_m)).com, dtype=float)
    return loop.split(fixed_point(loop, r_true))[2]
