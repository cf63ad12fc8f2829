"""Nonlinear closed-loop simulation of the cube (Section 4.8, Chapters 7 and 9).

The plant is the whole cube in Pinocchio (ABA forward dynamics), its
orientation kept as the quaternion in q and advanced with ``pin.integrate``,
so the singularity of (4.71) never enters the dynamics.  Once per control
period Ts (16 ms) the controller reads the deviation state of its
:class:`~cubex_pin.linearize.LinearModel` through a
:class:`~cubex_pin.sim.sensors.Sensor`, and its current requests are held
(zero-order hold) for the period; the drivers' limits (4.59)-(4.62) are
applied at every integration step, so the back-EMF limit follows the wheel
speed within the period.

Integration: RKMK4 (see :mod:`cubex_pin.sim.plant`) with ``substeps`` = 8
steps per period by default, h = Ts/8 = 2 ms.  Why 2 ms: the global error is
O(h^4) (halving h divides it by 16, ``tests/test_simulate.py``); for a
friction-free cube tumbling with spinning wheels, ~10 J exchanged between
potential and kinetic energy, the energy error is 1.6e-8 J over 3 s at 2 ms
(2.6e-7 J at 4 ms, 1.1e-9 J at 1 ms), far below anything a controller can
notice.  The step also resolves what changes within a control period: the
LQR's closed-loop time constants are 75-120 ms, and the back-EMF limit, which
is re-evaluated at every step, moves by k_w Δω/R < 0.03 A per step (the wheel
speed changes by < 0.4 rad/s per 2 ms at the motors' full 4 A).  1 ms would
double the cost for nothing; 4 ms would still do, at 16 times the error.

Falling: the run stops when a casing vertex other than the pivot reaches the
floor (:meth:`~cubex_pin.sim.state.StateMap.floor_contact`): for the edge at
beta = ±45 deg, for the corner at a tilt between 35.3 deg (toward an edge) and
54.7 deg (toward a face).  There the pivoted model (no floor) stops being
valid, so no smaller, arbitrary angle is needed; and the ±4 A motors can only
recover tilts of about 2.5 deg (edge and corner, measured with the LQR), so a
lower threshold would change the reported fall time only by the last few
hundred milliseconds of an unstoppable fall.  ``fall_tilt_deg`` adds a tilt
threshold for those who want one.

Truth and model: the plant uses ``params`` with ``cog_offset_m`` (the true mass
centre, (7.4)); the controller is designed on ``params`` as given (the nominal
cube).  With an offset and no offset finder the controller asks for a constant
current, the wheels spin up to the back-EMF limit and the cube falls
(Chapter 7): the scenarios ``edge-cog-fall`` and ``corner-cog-fall``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from .controller import Controller, LQRController, NoController
from .errors import DimensionError, ParameterError, SolverNotFound, StateError
from .kinematics import Q_matrix
from .linearize import LinearModel, discrete_model
from .params import CubeParams
from .pinocchio_model import SYSTEMS, PinocchioCube
from .sim.plant import Plant
from .sim.result import SimulationResult
from .sim.sensors import NoiseLevels, NoisyLaggedSensor, PerfectSensor, Sensor
from .sim.state import StateMap, euler_zxz, wrap_angle

#: controller names accepted by :func:`make_controller`
CONTROLLERS: tuple[str, ...] = ("lqr", "none", "mpc")

#: where the MPC controller lives (written in a separate issue), imported lazily
MPC_MODULE = "cubex_pin.mpc.controller"

__all__ = ["CONTROLLERS", "Push", "SimulationConfig", "Simulator", "SimulationResult",
           "ConservationTrace", "simulate", "make_controller", "conservation_trace",
           "corner_tilt_deviation", "NoiseLevels"]


def _vector(value, n: int, name: str, unit: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DimensionError(f"{name} = {value!r}: expected {n} numbers in {unit}") from None
    if arr.shape != (n,):
        raise DimensionError(f"{name} = {value!r}: expected {n} numbers in {unit}, "
                             f"got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} = {value!r}: expected finite numbers in {unit}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class Push:
    """A push: an external torque on the casing, constant over a short interval.

    Parameters
    ----------
    time_s : float
        Start (s), >= 0.
    torque_world_Nm : tuple of 3 float
        Torque in the world frame A (N m).  For the edge only its X component
        (the edge axis) acts.
    duration_s : float
        Length (s), > 0.  The push is applied on the integration steps that
        start inside [time_s, time_s + duration_s), so the impulse is
        quantized to the step h (2 ms by default).

    Raises
    ------
    ParameterError, DimensionError
    """

    time_s: float
    torque_world_Nm: tuple[float, float, float]
    duration_s: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_s) and self.time_s >= 0.0):
            raise ParameterError(f"push time = {self.time_s} s: expected a finite number >= 0")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ParameterError(f"push duration = {self.duration_s} s: expected > 0")
        object.__setattr__(self, "torque_world_Nm",
                           _vector(self.torque_world_Nm, 3, "push torque", "N m"))

    @property
    def angular_impulse_Nms(self) -> np.ndarray:
        """Nominal angular impulse M * duration (N m s), world frame."""
        return np.asarray(self.torque_world_Nm) * self.duration_s

    def active(self, t: float) -> bool:
        """Whether an integration step starting at t (s) is pushed."""
        eps = 1e-9  # time is accumulated in floating point; don't miss an aligned edge
        return self.time_s - eps <= t < self.time_s + self.duration_s - eps


@dataclass(frozen=True)
class SimulationConfig:
    """What to simulate.

    Parameters
    ----------
    system : {"corner", "edge"}
    controller : {"lqr", "none", "mpc"} or Controller
        A name, or a ready controller (its model must be of ``system``).
    solver : str, optional
        The MPC's QP solver name (``controller="mpc"`` only).
    duration_s : float
        Simulated time (s), > 0.
    initial_angles_rad : sequence, optional
        Initial deviation from the controller's equilibrium: (beta,) edge,
        (dphi, dtheta, dpsi) corner (rad).  Default zero.
    initial_rates_rad_s : sequence, optional
        theta_dot or dE/dt at t = 0 (rad/s).  Default zero.
    initial_wheel_speeds_rad_s : sequence, optional
        Absolute wheel spins ω_w (Table 4.2 sign, rad/s).  Default zero.
    cog_offset_m : sequence of 3, optional
        The plant's TRUE mass-centre offset Δr (m, body frame), (7.4); the
        controller keeps the nominal ``params``.  ``None``: the plant uses
        ``params.cog_offset``.
    design_on_plant : bool
        Design the controller on the plant's true parameters instead (what a
        perfect offset finder of Chapter 7 would achieve).
    push : Push, optional
    noise : NoiseLevels, optional
        White measurement noise (seeded by ``seed``); ``None``: none.
    sensor_lag_s : float, optional
        First-order lag time constant on the measured state (s), Section 7.1.
    seed : int
        Noise seed.
    sensor : Sensor, optional
        A custom measurement hook (e.g. an estimator); replaces noise and lag.
    substeps : int
        Integration steps per control period (default 8: h = 2 ms).
    wheel_states : bool
        Design the controller on the model with wheel speeds in the state.
    linear_method : {"analytic", "pinocchio", "printed"}
        How the controller's linear model is obtained
        (:func:`~cubex_pin.linearize.discrete_model`).
    stop_on_fall : bool
        Stop when the cube falls (default).  ``False`` keeps integrating the
        pivoted model through the floor (for mechanics tests).
    fall_tilt_deg : float, optional
        Also count as fallen when the true tilt exceeds this (deg).
    settle_band_deg : float
        Band of the settling time (deg).
    """

    system: str = "corner"
    controller: str | Controller = "lqr"
    solver: str | None = None
    duration_s: float = 5.0
    initial_angles_rad: tuple[float, ...] | None = None
    initial_rates_rad_s: tuple[float, ...] | None = None
    initial_wheel_speeds_rad_s: tuple[float, ...] | None = None
    cog_offset_m: tuple[float, float, float] | None = None
    design_on_plant: bool = False
    push: Push | None = None
    noise: NoiseLevels | None = None
    sensor_lag_s: float | None = None
    seed: int = 0
    sensor: Sensor | None = field(default=None, compare=False)
    substeps: int = 8
    wheel_states: bool = False
    linear_method: str = "analytic"
    stop_on_fall: bool = True
    fall_tilt_deg: float | None = None
    settle_band_deg: float = 0.5

    def __post_init__(self) -> None:
        if self.system not in SYSTEMS:
            raise ParameterError(f"system = {self.system!r}: expected one of {SYSTEMS}")
        if isinstance(self.controller, str) and self.controller not in CONTROLLERS:
            raise ParameterError(f"controller = {self.controller!r}: expected one of "
                                 f"{CONTROLLERS} or a Controller")
        if self.solver is not None and self.controller != "mpc":
            raise ParameterError(f"solver = {self.solver!r} applies to controller 'mpc' only")
        if not (isinstance(self.duration_s, (int, float)) and math.isfinite(self.duration_s)
                and self.duration_s > 0.0):
            raise ParameterError(f"duration = {self.duration_s!r} s: expected a finite number > 0")
        n = 3 if self.system == "corner" else 1
        for name, size, unit in (("initial_angles_rad", n, "rad"),
                                 ("initial_rates_rad_s", n, "rad/s"),
                                 ("initial_wheel_speeds_rad_s", n, "rad/s"),
                                 ("cog_offset_m", 3, "m")):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _vector(value, size, name, unit))
        if self.sensor_lag_s is not None and not (math.isfinite(self.sensor_lag_s)
                                                  and self.sensor_lag_s >= 0.0):
            raise ParameterError(f"sensor lag = {self.sensor_lag_s} s: expected >= 0")
        if self.sensor is not None and (self.noise is not None or self.sensor_lag_s):
            raise ParameterError("give either a custom sensor or noise/sensor_lag_s, not both")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) \
                or self.substeps < 1:
            raise ParameterError(f"substeps = {self.substeps!r}: expected an integer >= 1")
        if self.fall_tilt_deg is not None and not (0.0 < self.fall_tilt_deg < 180.0):
            raise ParameterError(f"fall_tilt_deg = {self.fall_tilt_deg}: expected in (0, 180)")
        if not (math.isfinite(self.settle_band_deg) and self.settle_band_deg > 0.0):
            raise ParameterError(f"settle_band_deg = {self.settle_band_deg}: expected > 0")

    def replace(self, **changes: Any) -> "SimulationConfig":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (the controller by name)."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "controller" and not isinstance(value, str):
                value = getattr(value, "name", type(value).__name__)
            elif f.name == "sensor":
                value = None if value is None else type(value).__name__
            elif isinstance(value, Push):
                value = dataclasses.asdict(value)
            elif isinstance(value, NoiseLevels):
                value = dataclasses.asdict(value)
            out[f.name] = value
        return out


def make_controller(name: str, model: LinearModel, solver: str | None = None) -> Controller:
    """A controller by name for a discrete linear model with current inputs.

    Parameters
    ----------
    name : {"lqr", "none", "mpc"}
    model : LinearModel
    solver : str, optional
        QP solver of the MPC (its default when ``None``).

    Raises
    ------
    ParameterError
        On an unknown name.
    SolverNotFound
        If ``"mpc"`` is asked for but :mod:`cubex_pin.mpc.controller` is not
        part of this installation.
    """
    if name == "lqr":
        return LQRController(model)
    if name == "none":
        return NoController(model)
    if name == "mpc":
        try:
            module = importlib.import_module(MPC_MODULE)
        except ModuleNotFoundError as exc:
            if exc.name is not None and MPC_MODULE.startswith(exc.name):
                raise SolverNotFound(
                    f"controller 'mpc' needs {MPC_MODULE} (MPCController), which is not part "
                    "of this installation of cubex_pin; use --controller lqr or none") from None
            raise SolverNotFound(
                f"controller 'mpc': {MPC_MODULE} needs the package {exc.name!r}, which is not "
                f"installed (pip install {exc.name})") from exc
        mpc_class = module.MPCController
        return mpc_class(model) if solver is None else mpc_class(model, solver)
    raise ParameterError(f"controller = {name!r}: expected one of {CONTROLLERS}")


def corner_tilt_deviation(E0: np.ndarray, tilt_rad: float,
                          azimuth_rad: float = 0.0) -> np.ndarray:
    """Euler-angle deviation E - E_0 that tilts the corner equilibrium by ``tilt_rad``.

    The equilibrium orientation R(E_0) is rotated by ``tilt_rad`` about the
    horizontal world axis (cos a, sin a, 0), so the mass centre that was
    straight above the corner tilts by exactly that angle.

    Returns
    -------
    ndarray, shape (3,)
        (dphi, dtheta, dpsi) in rad.
    """
    axis = np.array([np.cos(azimuth_rad), np.sin(azimuth_rad), 0.0])
    R = Rotation.from_rotvec(tilt_rad * axis) * Rotation.from_euler("ZXZ", E0)
    return wrap_angle(euler_zxz(R) - np.asarray(E0, dtype=float))


class Simulator:
    """A configured closed loop: build once, :meth:`run` as often as needed.

    Parameters
    ----------
    config : SimulationConfig
    params : CubeParams, optional
        The nominal parameters (default: thesis defaults).  The controller is
        designed on them; the plant uses them with ``config.cog_offset_m``.

    Attributes
    ----------
    controller : Controller
    plant : Plant
    params, plant_params, design_params : CubeParams
        Nominal, true (with the offset) and the controller's parameters.
    state_map : StateMap
    Ts, step_s : float
        Control period and integration step (s).

    Raises
    ------
    ParameterError, DimensionError, SolverNotFound
        On an inconsistent configuration.
    """

    def __init__(self, config: SimulationConfig, params: CubeParams | None = None) -> None:
        self.config = config
        self.params = CubeParams() if params is None else params
        self.plant_params = (self.params if config.cog_offset_m is None
                             else self.params.replace(cog_offset=config.cog_offset_m))
        system = config.system
        #: the parameters the controller is designed on (and believes in)
        self.design_params = self.plant_params if config.design_on_plant else self.params
        if isinstance(config.controller, str):
            model = discrete_model(self.design_params, system, method=config.linear_method,
                                   wheel_states=config.wheel_states)
            self.controller = make_controller(config.controller, model, config.solver)
        else:
            self.controller = config.controller
            model = self.controller.model
        self.model = model
        if model.Ts is None:
            raise ParameterError("the controller's model is continuous: a discrete model "
                                 "(Ts = control period) is needed")
        if model.system != system:
            raise ParameterError(f"the controller's model is for the {model.system!r} system, "
                                 f"the simulation for {system!r}")
        self.Ts = float(model.Ts)
        self.substeps = config.substeps
        self.step_s = self.Ts / self.substeps
        self.plant = Plant(self.plant_params, system, self.step_s)
        n = self.plant.n
        if model.nu != n:
            raise DimensionError(f"the controller has {model.nu} inputs: expected {n} currents")
        self.state_map = StateMap(self.plant.cube, model.x_equilibrium, model.state_names,
                                  self.plant_params.com, self.design_params.com)
        if self.state_map.nx != model.nx:
            raise DimensionError(f"controller state {model.state_names}: not a state the "
                                 "simulator can measure")
        if config.sensor is not None:
            self.sensor: Sensor = config.sensor
        elif config.noise is not None or config.sensor_lag_s:
            self.sensor = NoisyLaggedSensor(model.state_names, self.Ts, noise=config.noise,
                                            lag_s=config.sensor_lag_s, seed=config.seed)
        else:
            self.sensor = PerfectSensor()
        self.n_steps = max(1, math.ceil(config.duration_s / self.Ts - 1e-9))
        self.q0, self.v0 = self.initial_state()

    # ------------------------------------------------------------ set-up
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v) of the configured initial condition."""
        cfg = self.config
        cube = self.plant.cube
        n = self.plant.n
        x_eq = np.asarray(self.model.x_equilibrium, dtype=float)
        angles = x_eq + (np.zeros(n) if cfg.initial_angles_rad is None
                         else np.asarray(cfg.initial_angles_rad))
        rates = (np.zeros(n) if cfg.initial_rates_rad_s is None
                 else np.asarray(cfg.initial_rates_rad_s))
        wheels = (np.zeros(n) if cfg.initial_wheel_speeds_rad_s is None
                  else np.asarray(cfg.initial_wheel_speeds_rad_s))
        if cfg.system == "corner":
            q = cube.q_from_euler(angles)
            omega_c = Q_matrix(angles) @ rates  # (4.7)
        else:
            q = cube.q_from_euler(np.array([0.0, angles[0], 0.0]))
            omega_c = rates
        v = cube.v_from_u(np.concatenate([omega_c, wheels]))
        return q, v

    # --------------------------------------------------------------- run
    def run(self) -> SimulationResult:
        """Simulate from the initial state; the controller and sensor are reset first.

        Raises
        ------
        StateError
            If the controller returns a non-finite current, or the state stops
            being finite.
        """
        cfg = self.config
        plant, smap, sensor, controller = self.plant, self.state_map, self.sensor, self.controller
        motor = plant.motor
        n, nx = plant.n, smap.nx
        rows = self.n_steps + 1
        rec = _Recorder(rows, plant.cube.nq, plant.nv, n, nx)
        q, v = self.q0.copy(), self.v0.copy()
        controller.reset()
        obs = smap.observe(q, v)
        sensor.reset(smap.deviation(obs))
        push = cfg.push
        h, k_t, substeps = self.step_s, plant._k_t, self.substeps
        fall_tilt = None if cfg.fall_tilt_deg is None else math.radians(cfg.fall_tilt_deg)
        fell, fall_time = False, None
        k = 0
        while True:
            t = k * self.Ts
            if k > 0:
                obs = smap.observe(q, v)
            x = smap.deviation(obs)
            if not np.all(np.isfinite(x)):
                raise StateError(f"the simulated state is not finite at t = {t:.3f} s: {x}")
            x_meas = sensor(t, x, obs)
            request = np.asarray(controller(x_meas), dtype=float).reshape(-1)
            if request.shape != (n,):
                raise DimensionError(f"controller {controller.name!r} returned shape "
                                     f"{request.shape}: expected ({n},) currents")
            out = motor.apply(request, obs.wheel_rel)  # checks for NaN requests
            tilt = smap.tilt(obs)
            rec.store(k, t, q, v, obs, x, x_meas, request, out, tilt, smap.setpoint_error(obs))
            if not fell and (smap.floor_contact(obs)
                             or (fall_tilt is not None and tilt > fall_tilt)):
                fell, fall_time = True, t
                if cfg.stop_on_fall:
                    break
            if k == self.n_steps:
                break
            current = out.current_A
            clipped = np.clip(request, -motor.i_max, motor.i_max)
            for j in range(substeps):
                if j > 0:  # the drivers track the held request under the moving limit
                    current = motor.held_current(request, -v[n:], clipped)
                root_force = None
                if push is not None and push.active(t + j * h):
                    root_force = plant.root_force(q, np.asarray(push.torque_world_Nm))
                q, v = plant.step(q, v, k_t * current, root_force)
            k += 1
        info = dict(controller.info())
        info.setdefault("controller", controller.name)
        info["model"] = {"method": self.model.method, "state_names": list(self.model.state_names),
                         "Ts_s": self.Ts,
                         "designed_on_cog_offset_m": list(self.design_params.cog_offset)}
        metadata = cfg.describe()
        metadata["plant_cog_offset_m"] = list(self.plant_params.cog_offset)
        metadata["integration_step_s"] = self.step_s
        return rec.result(k + 1, system=cfg.system, fell=fell, fall_time_s=fall_time,
                          controller_info=info, state_names=tuple(self.model.state_names),
                          Ts=self.Ts, step_s=self.step_s, i_max_A=motor.i_max,
                          back_emf_speed_rad_s=motor.back_emf_speed_limit,
                          full_current_speed_rad_s=motor.full_current_speed,
                          settle_band_deg=cfg.settle_band_deg, metadata=metadata)

    def timed_run(self) -> tuple[SimulationResult, float]:
        """:meth:`run` and its wall-clock time (s)."""
        start = time.perf_counter()
        result = self.run()
        return result, time.perf_counter() - start


class _Recorder:
    """Preallocated arrays for a run (no per-step allocation beyond numpy's row copies)."""

    def __init__(self, rows: int, nq: int, nv: int, n: int, nx: int) -> None:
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

    def store(self, k, t, q, v, obs, x, x_meas, request, out, tilt, error) -> None:
        n = self.n
        self.t[k] = t
        self.q[k], self.v[k] = q, v
        self.angles[k], self.rates[k], self.omega_c[k] = obs.angles, obs.rates, obs.omega_c
        self.dev[k] = x[:n]
        self.w_abs[k], self.w_rel[k] = obs.wheel_abs, obs.wheel_rel
        self.x[k], self.xm[k] = x, x_meas
        self.i_req[k], self.i_app[k] = request, out.current_A
        self.i_lo[k], self.i_hi[k], self.sat[k] = out.lower_A, out.upper_A, out.saturation
        self.tilt[k], self.err[k] = tilt, error

    def result(self, rows: int, **meta: Any) -> SimulationResult:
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


def simulate(config: SimulationConfig, params: CubeParams | None = None) -> SimulationResult:
    """Build a :class:`Simulator` and run it once.

    Examples
    --------
    >>> from cubex_pin.simulate import SimulationConfig, simulate
    >>> import math
    >>> r = simulate(SimulationConfig("edge", duration_s=2.0,
    ...                               initial_angles_rad=(math.radians(2.0),)))
    >>> r.fell
    False
    """
    return Simulator(config, params).run()


# ------------------------------------------------------------ conservation
class ConservationTrace(NamedTuple):
    """Energy and angular momentum along a run (at the control instants).

    Attributes
    ----------
    t : ndarray
        Time (s).
    kinetic, potential, total : ndarray
        Energies (J); potential zero at the pivot's height.
    angular_momentum_world : ndarray, shape (N+1, 3)
        About the pivot (the corner, or a point of the edge), world frame
        (kg m^2/s).  Without friction and control its vertical component is
        conserved for the corner (gravity's moment about the corner is horizontal).
    """

    t: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    total: np.ndarray
    angular_momentum_world: np.ndarray


def conservation_trace(result: SimulationResult, params: CubeParams) -> ConservationTrace:
    """Energies and angular momentum of a recorded run, for conservation checks.

    Parameters
    ----------
    result : SimulationResult
    params : CubeParams
        The PLANT's parameters (``Simulator.plant_params``).
    """
    cube = PinocchioCube(params, result.system)
    energies = np.array([cube.energy(q, v) for q, v in zip(result.q, result.v)])
    momentum = np.array([cube.angular_momentum_world(q, v) for q, v in zip(result.q, result.v)])
    return ConservationTrace(result.t, energies[:, 0], energies[:, 1], energies.sum(axis=1),
                             momentum)
