"""Contact study: the LQR cube balancing on its corner as a FREE body on a floor with friction.

The joint-pivot models (``corner``, ``edge``) pin the corner to the floor: the
pivot can neither slip nor lift.  Here the exported ``free`` MJCF model
(:func:`cubex_pin.mjcf.export.mjcf_string`, eight vertex contact spheres on a
floor plane of friction coefficient μ) is driven by the same LQR controller
(:func:`cubex_pin.controllers.make_controller` on
:func:`cubex_pin.linearize.discrete_model` ``(params, "corner")``), and a push
(a world-frame torque on the casing through ``xfrc_applied``) shows when and
how the contact slips or lifts.

State read each control period Ts (the controller's deviation state):

* orientation: the free joint's world-frame quaternion qpos[3:7] = (w, x, y, z)
  of R_B^A, turned into ZXZ angles E with scipy (``"ZXZ"``) minus the
  equilibrium E_0 of :func:`cubex_pin.linearize.equilibrium`;
* angular velocity: MuJoCo's free-joint qvel[3:6] is the casing's angular
  velocity in the BODY frame (the linear part qvel[0:3] is in the world
  frame).  :func:`check_free_joint_frames` verifies this numerically against
  a finite difference of the quaternion; Ė = Q(E)^-1 ω_c by
  :func:`cubex_pin.kinematics.euler_rates`.
* wheels: qvel[6:9] are the relative wheel rates, as in the ball-joint model;
  the motor speed is ω_rel = -qvel (:mod:`cubex_pin.motor`).

The drivers' limits (4.59)-(4.62) are applied per MuJoCo step exactly as in
:class:`cubex_pin.sim.mujoco_backend.MuJoCoBackend`.

Contact quantities per control period (the pivot is vertex 0, the casing
frame's origin):

* slip: horizontal distance of the pivot vertex from its position at t = 0;
* lift: the gap between the pivot's contact sphere and the floor (negative:
  the soft contact's penetration while loaded), and whether the pivot has no
  active contact (zero normal force);
* f_n, |f_t| of the pivot's contact (``mujoco.mj_contactForce``, contact frame:
  normal first) and the friction-cone ratio |f_t| / f_n (<= μ while sticking
  in MuJoCo's pyramidal/elliptic cone; at μ it slides);
* tilt of the mass centre from the vertical, and a fall: another vertex
  touches the floor, or the tilt exceeds :data:`FALL_TILT_DEG`.

Friction coefficients.  A cube on a table: aluminium or ABS plastic on wood
or melamine laminate is μ ≈ 0.3-0.5 dry (engineering tables of static
friction for metal/plastic on wood: 0.2-0.6); :data:`TABLE_FRICTION` = 0.4 is
the middle of that, the export's default 0.5 its upper end, and
:data:`LOW_FRICTION` = 0.2 a smooth (waxed or glass) top to show the
dependence.

Time step.  MuJoCo's default contact is a spring-damper with time constant
0.02 s (solref); its documentation asks for timeconst >= 2 h, and the push of
20 ms and Ts = 16 ms should be whole numbers of steps: h = 1 ms (16 steps
per Ts, 20 per time constant).  :func:`push_study` takes ``substeps`` so that
a test can check the result at h = 0.5 ms.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ..controllers import make_controller
from ..kinematics import euler_rates, wrap_angle
from ..linearize import discrete_model, equilibrium
from ..motor import MotorModel
from ..params import CubeParams
from ..mjcf.export import mjcf_string

#: A cube on a table: aluminium/ABS on wood or laminate, μ ≈ 0.3-0.5 (module docstring).
TABLE_FRICTION = 0.4
#: A smooth (waxed, glass) table top, to show the dependence on μ.
LOW_FRICTION = 0.2
#: Push start (s), as the ``corner-push`` scenario, and its length (s).
PUSH_TIME_S = 1.0
PUSH_DURATION_S = 0.02
#: The cube "slides away" when the pivot vertex moves more than this (m): 5 mm is ten
#: vertex-sphere radii and ~3 % of the 0.18 m edge; a balancing cube creeps by microns.
SLIDE_AWAY_M = 5e-3
#: Fallen when the mass centre's tilt exceeds this (deg): the next vertex reaches the
#: floor at ~35 deg for the ideal cube, far beyond any recovery by the wheels.
FALL_TILT_DEG = 30.0
#: MuJoCo steps per Ts = 16 ms: h = 1 ms (module docstring).
SUBSTEPS = 16


def free_state(model, data) -> dict[str, np.ndarray]:
    """Orientation R_B^A, ZXZ angles E and body-frame ω_c of the casing from the free joint."""
    quat_wxyz = data.qpos[3:7]
    rotation = Rotation.from_quat(np.roll(quat_wxyz, -1))  # (w,x,y,z) -> scipy (x,y,z,w)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        E = rotation.as_euler("ZXZ")
    omega_c = np.array(data.qvel[3:6], dtype=float)  # body frame (check_free_joint_frames)
    return {"R": rotation.as_matrix(), "E": E, "omega_c": omega_c,
            "E_dot": euler_rates(E, omega_c)}


def check_free_joint_frames(params: CubeParams | None = None, seed: int = 0) -> dict[str, float]:
    """Verify numerically that free-joint qvel[3:6] is the BODY-frame angular velocity.

    A random angular velocity ω is set as qvel[3:6], the quaternion is
    integrated over a tiny dt with ``mj_integratePos``; the rotation
    R^T(t) R(t + dt) ≈ exp(dt [ω]) (body frame) is compared with R(t + dt)
    R^T(t) ≈ exp(dt [ω]) (world frame).

    Returns
    -------
    dict
        ``body_err`` and ``world_err``: |ω - ω_fd| (rad/s) under each hypothesis.
    """
    p = CubeParams() if params is None else params
    model = mujoco.MjModel.from_xml_string(mjcf_string(p, "free"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("corner").id)
    rng = np.random.default_rng(seed)
    omega = rng.normal(size=3)
    qvel = np.zeros(model.nv)
    qvel[3:6] = omega
    dt = 1e-6
    q0 = data.qpos.copy()
    q1 = q0.copy()
    mujoco.mj_integratePos(model, q1, qvel, dt)
    R0 = Rotation.from_quat(np.roll(q0[3:7], -1))
    R1 = Rotation.from_quat(np.roll(q1[3:7], -1))
    body = (R0.inv() * R1).as_rotvec() / dt
    world = (R1 * R0.inv()).as_rotvec() / dt
    # also: MuJoCo's own local-frame velocity of the casing body
    data.qvel[:] = qvel
    mujoco.mj_forward(model, data)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, model.body("casing").id,
                             vel, 1)
    return {"body_err": float(np.linalg.norm(body - omega)),
            "world_err": float(np.linalg.norm(world - omega)),
            "object_velocity_local_err": float(np.linalg.norm(vel[:3] - omega))}


@dataclass
class _Pivot:
    slip_m: float
    lift_m: float
    in_contact: bool
    f_n: float
    f_t: float


def _pivot_contact(model, data, pivot_geom: int, floor_geom: int, start_xy: np.ndarray,
                   casing: int) -> _Pivot:
    pos = data.xpos[casing]  # the casing frame's origin is the pivot vertex
    f_n = f_t = 0.0
    in_contact = False
    force = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        if {int(c.geom1), int(c.geom2)} == {pivot_geom, floor_geom}:
            mujoco.mj_contactForce(model, data, i, force)
            f_n += force[0]
            f_t = float(np.hypot(f_t, np.hypot(force[1], force[2])))
            in_contact = in_contact or force[0] > 0.0
    gap = float(data.geom_xpos[pivot_geom][2] - model.geom_size[pivot_geom][0])
    return _Pivot(float(np.hypot(*(pos[:2] - start_xy))), gap, in_contact,
                  float(f_n), float(f_t))


def run_free(impulse_Nms: float, friction: float = TABLE_FRICTION, duration_s: float = 3.0,
             params: CubeParams | None = None, *, substeps: int = SUBSTEPS,
             push_time_s: float = PUSH_TIME_S, push_duration_s: float = PUSH_DURATION_S,
             axis=(1.0, 0.0, 0.0), stop_on_slide: bool = False) -> dict:
    """One LQR run of the free cube on the corner with a push of ``impulse_Nms`` about ``axis``.

    The push is the torque impulse / push_duration_s (world frame) on the MuJoCo steps
    that start inside [push_time_s, push_time_s + push_duration_s).

    Returns
    -------
    dict
        ``friction``, ``impulse_Nms``, ``torque_Nm``, ``max_slip_mm``, ``max_lift_mm``
        (max gap between the pivot's sphere and the floor; <= 0 while pressed in), ``max_cone_ratio`` (max |f_t|/f_n while
        in contact), ``lost_contact_s`` (total time without pivot contact),
        ``first_slip_s`` (first time slip > 1 mm, or None), ``max_tilt_deg``,
        ``fell``, ``slid_away`` (slip > :data:`SLIDE_AWAY_M` or fell), ``outcome``,
        and ``trace`` (per-period arrays t, slip, lift, f_n, f_t, tilt).
    """
    p = CubeParams() if params is None else params
    Ts = p.Ts
    h = Ts / substeps
    model = mujoco.MjModel.from_xml_string(mjcf_string(p, "free", floor_friction=friction,
                                                       timestep_s=h))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("corner").id)
    mujoco.mj_forward(model, data)
    casing = model.body("casing").id
    pivot_geom, floor_geom = model.geom("vertex_0").id, model.geom("floor").id
    other_vertices = {model.geom(f"vertex_{n}").id for n in range(1, 8)}
    controller = make_controller("lqr", discrete_model(p, "corner"))
    controller.reset()
    motor = MotorModel.from_params(p)
    E0 = equilibrium(p, "corner")
    com = np.asarray(p.com, dtype=float)
    start_xy = data.xpos[casing][:2].copy()
    torque = np.asarray(axis, dtype=float) * impulse_Nms / push_duration_s
    n_steps = int(round(duration_s / Ts))
    rows = {k: [] for k in ("t", "slip", "lift", "f_n", "f_t", "tilt", "contact")}
    fell = False
    for k in range(n_steps + 1):
        t = k * Ts
        s = free_state(model, data)
        pv = _pivot_contact(model, data, pivot_geom, floor_geom, start_xy, casing)
        up = s["R"][2] @ com
        tilt = float(np.degrees(np.arccos(np.clip(up / np.linalg.norm(com), -1.0, 1.0))))
        others = any(int(data.contact[i].geom1) in other_vertices
                     or int(data.contact[i].geom2) in other_vertices for i in range(data.ncon))
        for key, val in (("t", t), ("slip", pv.slip_m), ("lift", pv.lift_m),
                         ("f_n", pv.f_n), ("f_t", pv.f_t), ("tilt", tilt),
                         ("contact", pv.in_contact)):
            rows[key].append(val)
        if others or tilt > FALL_TILT_DEG or not np.all(np.isfinite(data.qpos)):
            fell = True
            break
        if stop_on_slide and pv.slip_m > SLIDE_AWAY_M:
            break
        if k == n_steps:
            break
        x = np.concatenate([wrap_angle(s["E"] - E0), s["E_dot"]])
        request = np.asarray(controller(x), dtype=float).reshape(-1)
        current = motor.apply(request, -data.qvel[6:9]).current_A
        clipped = np.clip(request, -motor.i_max, motor.i_max)
        for j in range(substeps):
            if j > 0:
                current = motor.held_current(request, -data.qvel[6:9], clipped)
            data.ctrl[:] = current
            tj = t + j * h
            # same rule as Push.active, with a half-step guard against round-off
            pushed = push_time_s - 0.5 * h <= tj < push_time_s + push_duration_s - 0.5 * h
            data.xfrc_applied[casing, 3:] = torque if pushed else 0.0
            mujoco.mj_step(model, data)
        data.xfrc_applied[casing, 3:] = 0.0
    return _outcome({k: np.asarray(v) for k, v in rows.items()}, fell, friction, impulse_Nms,
                    float(np.linalg.norm(torque)), Ts)


def _outcome(tr: dict, fell: bool, friction: float, impulse_Nms: float, torque_Nm: float,
             Ts: float) -> dict:
    """The figures of one free-cube run from its per-period trace (see :func:`run_free`)."""
    loaded = tr["contact"] & (tr["f_n"] > 0.0)
    cone = float(np.max(tr["f_t"][loaded] / tr["f_n"][loaded])) if loaded.any() else float("nan")
    slip_over = np.nonzero(tr["slip"] > 1e-3)[0]
    max_slip = float(tr["slip"].max())
    slid = fell or max_slip > SLIDE_AWAY_M
    lost = float(np.sum(~tr["contact"][1:]) * Ts)  # t = 0: the keyframe, not yet loaded
    if fell:
        outcome = "fell"
    elif max_slip > SLIDE_AWAY_M:
        outcome = "slid away"
    elif max_slip > 1e-3:
        outcome = "balanced after slipping"
    else:
        outcome = "balanced" + (", contact lost briefly" if lost > 0 else "")
    return {"friction": float(friction), "impulse_Nms": float(impulse_Nms),
            "torque_Nm": torque_Nm, "max_slip_mm": 1e3 * max_slip,
            "max_lift_mm": 1e3 * float(tr["lift"].max()), "max_cone_ratio": cone,
            "lost_contact_s": lost,
            "first_slip_s": float(tr["t"][slip_over[0]]) if slip_over.size else None,
            "max_tilt_deg": float(tr["tilt"].max()), "fell": bool(fell),
            "slid_away": bool(slid), "outcome": outcome, "trace": tr}


def push_study(impulses_Nms, friction: float = TABLE_FRICTION, duration_s: float = 3.0,
               params: CubeParams | None = None, *, substeps: int = SUBSTEPS) -> list[dict]:
    """:func:`run_free` for each push impulse (N m s over 20 ms, about world X), no traces."""
    out = []
    for J in impulses_Nms:
        r = run_free(J, friction, duration_s, params, substeps=substeps)
        r.pop("trace")
        out.append(r)
    return out


def joint_model_falls(impulse_Nms: float, params: CubeParams | None = None,
                      duration_s: float = 3.0) -> bool:
    """Whether the joint-pivot (Pinocchio) corner model with LQR falls after the push."""
    from . import Push, SimulationConfig, Simulator
    cfg = SimulationConfig("corner", push=Push(PUSH_TIME_S, (impulse_Nms / PUSH_DURATION_S,
                                                             0.0, 0.0), PUSH_DURATION_S),
                           duration_s=duration_s)
    return bool(Simulator(cfg, params).run().fell)


def _bisect(pred, lo: float, hi: float, tol: float) -> float:
    """Smallest x in (lo, hi] with pred(x) True, given pred(lo) False and pred(hi) True."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return hi


def joint_fall_push(params: CubeParams | None = None, lo: float = 0.0, hi: float = 0.2,
                    tol: float = 5e-4) -> float:
    """Smallest push impulse (N m s) at which the joint-pivot LQR cube falls (bisection)."""
    return _bisect(lambda J: joint_model_falls(J, params), lo, hi, tol)


def find_slide_away(friction: float = TABLE_FRICTION, params: CubeParams | None = None, *,
                    lo: float = 0.0, hi: float = 0.2, tol: float = 2e-4,
                    substeps: int = SUBSTEPS, duration_s: float = 3.0) -> dict:
    """Smallest push impulse (N m s, 20 ms about world X) at which the free cube slides
    away (pivot moves > :data:`SLIDE_AWAY_M` or falls), by bisection on [lo, hi]
    (hi = 0.2 N m s, ten times the corner-push scenario), to ``tol``.

    Returns
    -------
    dict
        ``friction``; ``slide_away_Nms`` (None if even ``hi`` is kept);
        ``joint_fall_Nms`` (:func:`joint_fall_push`); ``joint_balances_at_slide``: the
        joint-pivot model still balances at the slide-away push (the case the joint model
        gets wrong); ``run``: the free run at that push.
    """
    joint_fall = joint_fall_push(params, tol=tol)

    def slides(J: float) -> bool:
        return run_free(J, friction, duration_s, params, substeps=substeps,
                        stop_on_slide=True)["slid_away"]

    if not slides(hi):
        return {"friction": friction, "slide_away_Nms": None, "joint_fall_Nms": joint_fall,
                "joint_balances_at_slide": None, "run": None}
    J = _bisect(slides, lo, hi, tol)
    run = run_free(J, friction, duration_s, params, substeps=substeps)
    run.pop("trace")
    return {"friction": friction, "slide_away_Nms": J, "joint_fall_Nms": joint_fall,
            "joint_balances_at_slide": not joint_model_falls(J, params), "run": run}
