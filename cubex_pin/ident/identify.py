"""From experiment logs to the cube's parameters: every fit, the scale, what is not identifiable.

:func:`identify` is what ``cubex identify`` does:

1. read and check every log (:mod:`.data`), group them by experiment, and set aside the
   logs held out for validation (``validate``, and the last of two or more logs of an
   experiment when none is given);
2. ``spin-coast``: each wheel (:mod:`.wheel`), pooled over wheels and logs;
3. ``edge-multisine``: (I_2D, c_y, c_z) (:func:`.balance.fit_edge`), with b/k_t and I_wz
   from step 2 (or the nominal parameters, said so);
4. ``corner-multisine`` (+ ``corner-rest``): I_3D and c, physically consistent
   (:func:`.balance.fit_corner`); ``corner-rest`` alone gives the balance direction;
5. the parameters with their intervals (:func:`.fit.estimate_entry`), the quantities no
   experiment given determines with the reason, and an *equivalent* parameter set
   (:func:`equivalent_params`) that ``--params`` accepts: the nominal cube with every
   identified quantity put in (k_t, I_wz, b, k_w, R; I_c0 and the mass-centre offset
   chosen so that the model's I_2D / I_3D and first moment are the identified ones).

**The scale.**  Currents are measured, torques are not: every equation is k_t i = (inertia)
× (acceleration) + ..., so torque data fix the inertias, the friction and the first
moment only up to the common factor k_t.  One absolute quantity must be supplied: the
torque constant k_t (the data sheet's 36.9 mN m/A, or measured on a bench: a known weight
on a lever arm held by a known current), by default the nominal file's, or ``k_t``.  The
weighed mass does not fix it by itself: on a pivot only the first moment m c enters
(:mod:`.regressors`), so a mass gives k_t only together with the mass centre's distance
from the pivot, which is what is unknown.  The weighed mass (``mass``) is used for what it
does fix: the split of the identified first moment into mass and mass-centre offset, and
the pseudo-inertia's mass (:mod:`.consistency`).  The linear models the controllers are
designed on need only the ratios (A = I_3D^-1 ∂τ_g/∂E, B = k_t I_3D^-1): a wrong k_t
scales every identified inertia but not the redesigned controller.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import ParameterError
from ..kane import KaneCube
from ..kinematics import equilibrium_euler
from ..params import FIELD_NAMES, CubeParams
from .balance import BalanceFit, fit_corner, fit_edge, rest_statics
from .consistency import consistency_findings
from .data import ExperimentLog, load_experiment_log
from .fit import FitResult, estimate_entry, not_identifiable, pooled
from .regressors import identifiable_parameters, truth_base_parameters
from .wheel import WheelFit, fit_wheel, wheel_summary

Progress = Callable[[str], None]


@dataclass
class Identification:
    """What :func:`identify` found (JSON-ready pieces; :mod:`.report` writes them)."""

    parameters: dict[str, dict] = field(default_factory=dict)
    not_identifiable: dict[str, dict] = field(default_factory=dict)
    fits: list[dict] = field(default_factory=list)
    logs: list[dict] = field(default_factory=list)
    scale: dict = field(default_factory=dict)
    equivalent: CubeParams | None = None
    equivalent_notes: dict[str, str] = field(default_factory=dict)
    consistency: list[dict] = field(default_factory=list)
    assumptions: list[str] = field(default_factory=list)
    wheel_fits: list[WheelFit] = field(default_factory=list)
    balance_fits: dict[str, BalanceFit] = field(default_factory=dict)
    validation_logs: list[ExperimentLog] = field(default_factory=list)
    nominal: CubeParams | None = None


def _group(paths, validate, progress: Progress) -> tuple[dict, list, list[dict]]:
    fit_logs: dict[str, list[ExperimentLog]] = defaultdict(list)
    info = []
    for path in paths:
        progress(f"reading {path}")
        log = load_experiment_log(path)
        fit_logs[log.name].append(log)
    held = [load_experiment_log(p) for p in validate]
    if not held:  # the last of two or more logs of an experiment
        for name, logs in fit_logs.items():
            if len(logs) >= 2:
                held.append(logs.pop())
    for name, logs in fit_logs.items():
        info += [{"path": str(log.path), "experiment": name, "used_for": "fit",
                  "samples": int(len(log.seq))} for log in logs]
    info += [{"path": str(log.path), "experiment": log.name, "used_for": "validation",
              "samples": int(len(log.seq))} for log in held]
    return dict(fit_logs), held, info


def identify(paths: list[str | Path], nominal: CubeParams, *, validate: list = (),
             k_t: float | None = None, mass: float | None = None,
             progress: Progress | None = None) -> Identification:
    """The whole identification (module docstring).

    Parameters
    ----------
    paths : list of path
        Experiment logs to fit.
    nominal : CubeParams
        What is not identified, and the supplied absolute quantities by default.
    validate : list of path
        Logs held out: used for the validation plots only.
    k_t : float, optional
        The supplied torque constant (N m/A); default ``nominal.k_t``.
    mass : float, optional
        The weighed total mass (kg); default ``nominal.m_total``.

    Raises
    ------
    ParameterError
        A log that cannot be used (naming it and what is missing).
    FitFailed
        A fit that did not converge (nothing may be written).
    """
    say = progress or (lambda text: None)
    logs, held, info = _group(paths, validate, say)
    if not logs:
        raise ParameterError("no log left to fit: every log given is held out for validation")
    k_t = nominal.k_t if k_t is None else float(k_t)
    mass = nominal.m_total if mass is None else float(mass)
    out = Identification(logs=info, validation_logs=held, nominal=nominal)
    out.scale = {
        "absolute_quantity": "k_t",
        "k_t_N_m_per_A": k_t,
        "source": "supplied (--k-t)" if k_t != nominal.k_t else "the nominal --params (the "
                  "motor data sheet's value unless the file changes it)",
        "statement": "Currents are measured, torques are not: torque data fix every inertia, "
                     "friction and first moment only up to the common factor k_t; the "
                     "estimates below are the identified ratios times the supplied k_t. "
                     "The ratios (names ending in '/k_t' or of the form k_t/I) do not depend "
                     "on it, nor do the linear models the controllers are designed on.",
        "mass_kg": mass, "mass_source": "supplied (--mass)" if mass != nominal.m_total
        else "the nominal --params",
        "mass_use": "splits the identified first moment m c into the mass and the mass-centre "
                    "offset, and is the pseudo-inertia's mass; on a pivot it is not "
                    "identifiable and does not fix the scale"}
    g = nominal.g
    # ------------------------------------------------------------ spin-coast
    wheel = _wheels(logs.get("spin-coast", []), nominal, k_t, out, say)
    alpha, beta = wheel["alpha"], wheel["beta"]
    b_over_kt = beta / alpha
    I_wz = k_t / alpha
    # ------------------------------------------------------------ edge
    if "edge-multisine" in logs:
        say(f"edge: fitting {len(logs['edge-multisine'])} log(s)")
        truth = truth_base_parameters(nominal)
        fit = fit_edge(logs["edge-multisine"], k_t, b_over_kt, I_wz, g,
                       np.array([truth["I_2D"], truth["c_y"], truth["c_z"]]))
        out.balance_fits["edge"] = fit
        _edge_entries(fit, out, mass)
    # ------------------------------------------------------------ corner
    ms, rest = logs.get("corner-multisine", []), logs.get("corner-rest", [])
    if ms:
        say(f"corner: fitting {len(ms)} multisine and {len(rest)} rest log(s)")
        kane = KaneCube(nominal)
        fit = fit_corner(ms, rest, k_t, b_over_kt, I_wz, mass, g, kane.I_3D,
                         kane.first_moment)
        out.balance_fits["corner"] = fit
        _corner_entries(fit, out)
    elif rest:
        say(f"corner: the balance direction from {len(rest)} rest log(s)")
        _rest_direction(rest, b_over_kt, k_t, nominal, out)
    _not_identifiable(out, logs)
    out.equivalent, out.equivalent_notes = equivalent_params(out, nominal, k_t, mass)
    return out


# ---------------------------------------------------------------- wheels
def _wheels(logs: list[ExperimentLog], nominal: CubeParams, k_t: float, out: Identification,
            say: Progress) -> dict[str, float]:
    """The spin-coast entries; (alpha, beta) for the other fits (nominal without a log)."""
    if not logs:
        out.assumptions.append(
            "no spin-coast log: I_wz and b are the nominal values in the edge and corner "
            f"fits (I_wz = {nominal.I_wz:g} kg m^2, b = {nominal.b:g} N m s/rad)")
        return {"alpha": nominal.k_t / nominal.I_wz, "beta": nominal.b / nominal.I_wz}
    fits = []
    for log in logs:
        for k in range(3):
            say(f"spin-coast: wheel {k + 1} of {log.path}")
            fit = fit_wheel(log, k, nominal)
            fits.append(fit)
            out.fits.append({"experiment": "spin-coast", "log": str(log.path),
                             "converged": True, **wheel_summary(fit)})
    out.wheel_fits = fits
    values: dict[str, tuple[float, float, str]] = {}
    for name in ("alpha", "beta", "gamma"):
        v = [f.result.value(name) for f in fits]
        s = [f.result.se[f.result.names.index(name)] for f in fits]
        mean, se, p_value = pooled(v, s)
        values[name] = (mean, se, f"pooled over {len(fits)} wheel fits (scatter p = "
                                  f"{p_value:.3g})")
    t95 = min(f.result.t95 for f in fits)
    residuals = {f"wheel {f.wheel + 1}": f.result.residual_summary() for f in fits}
    method = ("energy balance (Pinocchio's kinetic-energy regressor) to start, then the "
              "exact solution of (4.55) against the encoder angles, multiple shooting")
    alpha, sa = values["alpha"][:2]
    beta, sb = values["beta"][:2]
    gamma, sg = values["gamma"][:2]
    entries = {
        "k_t/I_wz": (alpha, sa, "1/(A s^2)"), "b/I_wz": (beta, sb, "1/s"),
        "tau_c/I_wz": (gamma, sg, "rad/s^2"),
        "I_wz/k_t": (1.0 / alpha, sa / alpha ** 2, "A s^2"),
        "b/k_t": (beta / alpha, math.hypot(sb / alpha, beta * sa / alpha ** 2), "A s/rad"),
        "I_wz": (k_t / alpha, k_t * sa / alpha ** 2, "kg m^2"),
        "b": (k_t * beta / alpha, k_t * math.hypot(sb / alpha, beta * sa / alpha ** 2),
              "N m s/rad"),
        "tau_c": (k_t * gamma / alpha, k_t * math.hypot(sg / alpha, gamma * sa / alpha ** 2),
                  "N m"),
    }
    for name, (value, se, unit) in entries.items():
        out.parameters[name] = estimate_entry(
            value, se, t95, unit, "spin-coast", method, residuals,
            may_be_zero=name.startswith("tau_c"),
            source_logs=[str(log.path) for log in logs],
            note=values["gamma"][2] if name.startswith("tau_c") else values["alpha"][2])
    out.parameters["tau_c"]["cube_params_key"] = None  # CubeParams has no dry friction
    emf = [f for f in fits if "V_over_R" in f.result.names]
    if emf:
        v = [f.result.value("V_over_R") for f in emf]
        vs = [f.result.se[f.result.names.index("V_over_R")] for f in emf]
        w = [f.result.value("kw_over_R") for f in emf]
        ws = [f.result.se[f.result.names.index("kw_over_R")] for f in emf]
        c0, s0, _ = pooled(v, vs)
        c1, s1, _ = pooled(w, ws)
        V = nominal.V_bat
        # the speed V_bat/k_w is the ratio of the line's intercept and slope, whose errors
        # are strongly correlated (the limited periods lie far from omega = 0): its SE comes
        # from each wheel's covariance (delta method), and the wheels are pooled after
        speeds = [_ratio(f.result, "V_over_R", "kw_over_R") for f in emf]
        speed, speed_se, _ = pooled([s[0] for s in speeds], [s[1] for s in speeds])
        method_emf = ("the measured current in the periods the back-EMF limit (4.62) capped "
                      "the 4 A request, i = V_bat/R - (k_w/R) omega, with the wheel fit")
        limited = sum(f.limited_periods for f in emf)
        for name, (value, se, unit) in {
                "V_bat/R": (c0, s0, "A"), "k_w/R": (c1, s1, "A s/rad"),
                "back_emf_speed": (speed, speed_se, "rad/s"),
                "k_w": (V / speed, V * speed_se / speed ** 2, "V s/rad"),
                "R": (V / c0, V * s0 / c0 ** 2, "ohm")}.items():
            out.parameters[name] = estimate_entry(
                value, se, t95, unit, "spin-coast", method_emf, {"limited_periods": limited},
                source_logs=[str(log.path) for log in logs],
                note="k_w and R with the nominal V_bat = "
                     f"{V:g} V (measure the battery); V_bat/k_w and k_w/R need none")
    else:
        for name in ("V_bat/R", "k_w/R", "back_emf_speed", "k_w", "R"):
            out.parameters[name] = not_identifiable(
                "the spin-up never reached the back-EMF limit (fewer than 2 periods in which "
                "the measured current fell short of the 4 A request): the safety layer's "
                "550 rad/s latch stops the wheels first on this cube", "spin-coast")
    return {"alpha": alpha, "beta": beta}


def _ratio(result: FitResult, top: str, bottom: str) -> tuple[float, float]:
    """(value, SE) of x[top]/x[bottom] of one fit, their covariance included."""
    i, j = result.names.index(top), result.names.index(bottom)
    value, cov = result.derive(lambda x: np.array([x[i] / x[j]]))
    return float(value[0]), float(math.sqrt(max(cov[0, 0], 0.0)))


# ---------------------------------------------------------------- edge
def _edge_entries(fit: BalanceFit, out: Identification, mass: float) -> None:
    r = fit.result
    t95 = r.t95
    res = r.residual_summary()
    k_t = fit.k_t
    g = float(np.linalg.norm(fit.spectra[0].gravity_body.mean(axis=0)))  # the supplied g
    method = ("frequency response of the balancing edge in closed loop (ZOH-exact, noise from "
              "the periods' spread) and the periods' statics; initial values from Pinocchio's "
              "joint-torque regressor")
    samples = [int(s.rows.size) for s in fit.spectra]
    values, cov = r.derive(lambda x: np.array([
        x[0], x[1], x[2], math.atan2(x[1], x[2]), g * math.hypot(x[1], x[2]),
        x[0] / k_t, x[1] / k_t, x[2] / k_t, g * math.hypot(x[1], x[2]) / k_t]))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    names = [("I_2D", "kg m^2"), ("c_y_edge", "kg m"), ("c_z_edge", "kg m"),
             ("theta_balance_edge", "rad"), ("gravity_stiffness_edge", "N m/rad"),
             ("I_2D/k_t", "A s^2"), ("c_y_edge/k_t", "kg m A/(N m)"),
             ("c_z_edge/k_t", "kg m A/(N m)"), ("gravity_stiffness_edge/k_t", "A/rad")]
    for (name, unit), v, s in zip(names, values, se):
        out.parameters[name] = estimate_entry(float(v), float(s), t95, unit, "edge-multisine",
                                              method, res, periods=[sp.P for sp in fit.spectra])
    out.fits.append({"experiment": "edge-multisine", "converged": True, "nfev": r.nfev,
                     "message": r.message, "residuals": res, "initial": fit.initial,
                     "samples": samples})
    I_full_xx = r.x[0] + fit.I_wz
    d2 = (r.x[1] ** 2 + r.x[2] ** 2) / mass ** 2
    out.consistency.append({
        "what": "edge: the inertia about the edge with the wheels locked, I_2D + I_wz, is at "
                "least m d^2 (d the mass centre's distance from the edge)",
        "I_about_edge_kg_m2": I_full_xx, "m_d2_kg_m2": mass * d2,
        "consistent": bool(I_full_xx >= mass * d2), "mass_kg": mass})


# ---------------------------------------------------------------- corner
_I3_NAMES = ("I_3D_xx", "I_3D_yy", "I_3D_zz", "I_3D_xy", "I_3D_xz", "I_3D_yz")


def _corner_entries(fit: BalanceFit, out: Identification) -> None:
    r = fit.result
    k_t = fit.k_t
    res = r.residual_summary()

    def derived(x):
        base = fit.base(x)
        E0 = equilibrium_euler(base[6:])
        return np.concatenate([base, E0[1:], base / k_t])

    values, cov = r.derive(derived)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    names = ([(n, "kg m^2") for n in _I3_NAMES] + [(n, "kg m") for n in ("c_x", "c_y", "c_z")]
             + [("theta_balance_corner", "rad"), ("psi_balance_corner", "rad")]
             + [(f"{n}/k_t", "A s^2") for n in _I3_NAMES]
             + [(f"{n}/k_t", "kg m A/(N m)") for n in ("c_x", "c_y", "c_z")])
    method = ("frequency response of the balancing corner in closed loop, three orthogonal "
              "multisines (ZOH-exact), with every period's and rest window's statics; "
              "log-Cholesky pseudo-inertia (physically consistent by construction); initial "
              "values from Pinocchio's joint-torque regressor")
    for (name, unit), v, s in zip(names, values, se):
        out.parameters[name] = estimate_entry(float(v), float(s), r.t95, unit,
                                              "corner-multisine", method, res,
                                              periods=[sp.P for sp in fit.spectra],
                                              rest_windows=[st.P for st in fit.statics])
    out.fits.append({"experiment": "corner-multisine", "converged": True, "nfev": r.nfev,
                     "message": r.message, "residuals": res, "initial": fit.initial})
    base = fit.base()
    I3 = np.array([[base[0], base[3], base[4]], [base[3], base[1], base[5]],
                   [base[4], base[5], base[2]]])
    out.consistency.append(consistency_findings(I3 + fit.I_wz * np.eye(3), base[6:], fit.mass,
                                                "corner: the cube with its wheels locked "
                                                "about the corner (I_3D + I_wz 1)"))


def _rest_direction(logs: list[ExperimentLog], b_over_kt: float, k_t: float,
                    nominal: CubeParams, out: Identification) -> None:
    """corner-rest alone: the mass centre's direction from the statics (two angles)."""
    from .fit import weighted_fit

    statics = [rest_statics(log, b_over_kt, nominal.g) for log in logs]
    length = float(np.linalg.norm(KaneCube(nominal).first_moment))
    E0 = equilibrium_euler(KaneCube(nominal).first_moment)

    def direction(x):
        theta, psi = x
        return np.array([np.sin(theta) * np.sin(psi), np.sin(theta) * np.cos(psi),
                         np.cos(theta)])

    def residuals(x):
        c = length * direction(x)
        r = []
        for st in statics:  # each log's mean torque, whitened by its samples' noise
            r.append(st.residuals(c, k_t))
        return np.concatenate(r)

    result = weighted_fit(residuals, E0[1:], ("theta", "psi"), what="corner-rest statics")
    for j, name in enumerate(("theta_balance_corner", "psi_balance_corner")):
        out.parameters[name] = estimate_entry(
            float(result.x[j]), float(result.se[j]), result.t95, "rad", "corner-rest",
            "the rest phase's statics c x g + k_t u = 0 (the direction of c; |c| nominal; "
            "their noise from the samples' batch means)",
            result.residual_summary())
    out.fits.append({"experiment": "corner-rest", "converged": True, "nfev": result.nfev,
                     "residuals": result.residual_summary()})


# ---------------------------------------------------------------- the rest
def _not_identifiable(out: Identification, logs: dict) -> None:
    """Every CubeParams key no fit determines, with the reason."""
    corner = identifiable_parameters("corner")
    edge = identifiable_parameters("edge")
    have = set(logs)
    reasons = {
        "m_total": corner.never["m"] + "; weigh the cube (--mass)",
        "k_t": "the scale: torque data fix the inertias only up to k_t; supplied, not "
               "identified (see 'scale')",
        "m_w": "enters only through the composites I_3D and the first moment (Pinocchio's "
               f"regressor of the pivot: rank {corner.rank}, the lumped body's 9 columns)",
        "mu": "as m_w: the wheels' positions enter only through I_3D and the first moment",
        "r": "geometry: measure it; only through I_3D and the first moment otherwise",
        "h": "geometry (wheel thickness): not in the dynamics",
        "r_wheel": "geometry (wheel radius): not in the dynamics",
        "I_w0": "the wheels' transverse inertia enters only through I_3D (2 I_w0 on its "
                "diagonal, (4.53))",
        "L": "never in the model: the drivers close a current loop (4.59)",
        "g": "supplied (the local gravity)",
        "V_bat": "supplied (measure the battery): the back-EMF fit gives V_bat/k_w and k_w/R",
        "i_max": "a driver setting, not a property to identify",
        "omega_noload": "a data-sheet value the model does not use",
        "Ts": "a setting (the control period)",
        "brake_torque": "not excited by these experiments (the jump-up's brakes)",
        "brake_delay": "not excited by these experiments",
        "brake_ramp": "not excited by these experiments",
        "brake_efficiency": "not excited by these experiments",
        "floor_friction": "not excited by these experiments (the casing rests or pivots)",
        "I_c0": "not alone: only I_2D / I_3D (the composites) are identified; identified.toml "
                "gives the equivalent I_c0 with the nominal m_w, mu, r, I_w0",
    }
    if "spin-coast" not in have:
        for key in ("I_wz", "b"):
            reasons[key] = "needs a spin-coast log"
        for key in ("k_w", "R"):
            reasons[key] = "needs a spin-coast log that reaches the back-EMF limit"
    elif not out.parameters.get("k_w", {}).get("identifiable"):
        for key in ("k_w", "R"):
            reasons[key] = out.parameters["k_w"]["reason"]
    if not ({"edge-multisine", "corner-multisine"} & have):
        reasons["I_c0"] = "needs an edge-multisine or corner-multisine log"
    if "corner-multisine" not in have:
        reasons["cog_offset"] = (
            "the offset along the edge (x) needs corner-multisine; across it, "
            "edge-multisine gives it" if "edge-multisine" in have else
            "needs corner-multisine (all three components) or edge-multisine (y, z)")
    for key, why in reasons.items():
        if key in FIELD_NAMES:
            out.not_identifiable[key] = {"reason": why}
    out.not_identifiable["lumped_pivot_parameters"] = {
        "corner": {"identifiable": list(corner.identifiable), "never": corner.never,
                   "regressor_rank": corner.rank, "energy_regressor_rank": corner.energy_rank},
        "edge": {"identifiable": list(edge.identifiable), "never": edge.never,
                 "regressor_rank": edge.rank, "energy_regressor_rank": edge.energy_rank}}


def equivalent_params(out: Identification, nominal: CubeParams, k_t: float,
                      mass: float) -> tuple[CubeParams, dict[str, str]]:
    """The nominal cube with the identified quantities put in (module docstring, step 5).

    Raises
    ------
    ParameterError
        If the identified values make no valid cube (a value outside CubeParams' bounds).
    """
    p = out.parameters
    changes: dict[str, Any] = {"k_t": k_t}
    notes = {"k_t": out.scale["source"]}
    if mass != nominal.m_total:
        changes["m_total"], notes["m_total"] = mass, "supplied (--mass)"

    def ok(name):
        return p.get(name, {}).get("identifiable")

    for key, name in (("I_wz", "I_wz"), ("b", "b"), ("k_w", "k_w"), ("R", "R")):
        if ok(name):
            changes[key], notes[key] = p[name]["estimate"], f"identified ({name}, spin-coast)"
    base = nominal.replace(**changes)
    # the first moment c = m_total (r_cb + offset) - m_w mu r 1 -> the offset
    shift = base.m_w * base.mu * base.r
    offset = np.array(base.cog_offset, dtype=float)
    if all(ok(n) for n in ("c_x", "c_y", "c_z")):
        c = np.array([p[n]["estimate"] for n in ("c_x", "c_y", "c_z")])
        offset = (c + shift) / base.m_total - base.r
        notes["cog_offset"] = "from the identified first moment c (corner) and the mass"
    elif ok("c_y_edge") and ok("c_z_edge"):
        for j, n in ((1, "c_y_edge"), (2, "c_z_edge")):
            offset[j] = (p[n]["estimate"] + shift) / base.m_total - base.r
        notes["cog_offset"] = ("y and z from the edge's first moment and the mass; x nominal "
                               "(the edge does not see it)")
    try:
        base = base.replace(cog_offset=tuple(float(v) for v in offset))
    except ParameterError as exc:
        raise ParameterError(f"the identified first moment puts the mass centre outside the "
                             f"casing with the mass {base.m_total:g} kg: {exc}") from None
    # I_c0 so that the model's I_3D (diagonal mean) or I_2D is the identified one
    estimates = []
    zero = base.replace(I_c0=1e-7)
    I3_zero = KaneCube(zero).I_3D - 1e-7 * np.eye(3)
    if all(ok(n) for n in _I3_NAMES[:3]):
        diag = np.array([p[n]["estimate"] for n in _I3_NAMES[:3]])
        se = np.array([p[n]["std_error"] for n in _I3_NAMES[:3]])
        estimates.append((float(np.mean(diag - np.diag(I3_zero))),
                          float(np.sqrt(np.sum(se ** 2)) / 3.0), "corner I_3D diagonal"))
    if ok("I_2D"):
        estimates.append((p["I_2D"]["estimate"] - float(I3_zero[0, 0]),
                          p["I_2D"]["std_error"], "edge I_2D"))
    if estimates:
        v, s, _ = pooled([e[0] for e in estimates], [e[1] for e in estimates])
        try:
            base = base.replace(I_c0=v)
        except ParameterError as exc:
            raise ParameterError(f"the identified inertia leaves the casing an equivalent "
                                 f"I_c0 = {v:.4g} kg m^2: {exc}") from None
        notes["I_c0"] = ("equivalent: makes the model's " + " and ".join(e[2] for e in estimates)
                         + " the identified value(s) with the nominal m_w, mu, r, I_w0")
        out.parameters["I_c0_equivalent"] = estimate_entry(
            v, s, 1.96, "kg m^2", "+".join(sorted({e[2].split()[0] for e in estimates})),
            "derived: the identified composite less the nominal bodies' share",
            {}, cube_params_key="I_c0")
    return base, notes


__all__ = ["Identification", "equivalent_params", "identify"]
