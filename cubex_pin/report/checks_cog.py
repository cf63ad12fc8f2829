"""The report's centre-of-gravity section: the finders' algebra and their linearized convergence.

Only what is fast belongs here (about 2 s): the algebra of (7.14)/(7.16) and of
the offset-free target, and the spectral radius of the linearized closed loop
at each finder's default gain.  The gain ranges checked by nonlinear
simulation are ``cubex cog`` (a minute per system); the region of attraction,
hundreds of runs, is the published sweep ``examples/sweeps/``.
"""

from __future__ import annotations

import math

import numpy as np

from ..cog.convergence import loop_model, rest_current, spectrum
from ..cog.finders import FinderModel, Orthogonal716Finder, OrthogonalFinder, body_down
from ..cog.offset_free import OffsetFreeFinder, offset_free_gain_check
from ..cog.study import GRAVITY_ERROR_DEG, OFFSETS_M, finders_for, gravity_error_rad
from .context import ReportContext
from .model import Check, Section, Table

TITLE = "Centre-of-gravity finders (Chapter 7)"
#: A default gain must converge with a margin: rho at most 1 - 1e-3 per period, a time
#: constant below 16 s, well inside the ~8 s the wheels' back-EMF budget allows a 2 mm offset
RHO_MARGIN = 1e-3


def _check(name: str, description: str, error: float, tolerance: float, reason: str,
           states: int) -> Check:
    return Check(name, description, error, error, tolerance, reason, states, TITLE)


def _algebra_checks(ctx: ReportContext) -> list[Check]:
    params = ctx.params
    model = FinderModel.from_params(params, "corner", 0.016)
    rng = np.random.default_rng(ctx.seed)
    worst_714 = worst_716 = 0.0
    for _ in range(ctx.n_states):
        angles = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.6, 1.3),
                           rng.uniform(0.3, 1.2)])
        e_g = body_down("corner", angles)
        r_hat = model.r_cb_nominal + rng.normal(scale=3e-3, size=3)
        r_true = model.r_cb_nominal + rng.normal(scale=3e-3, size=3)
        current = -model.m_t * np.cross(r_true, model.g0 * e_g) / model.k_t  # T of (7.5)
        diff = r_true - r_hat
        got = OrthogonalFinder(model).delta_perp(r_hat, angles, current)
        worst_714 = max(worst_714, float(np.abs(got - (diff - (diff @ e_g) * e_g)).max()))
        got = Orthogonal716Finder(model).delta_perp(r_hat, angles, current)
        worst_716 = max(worst_716, float(np.abs(got - (r_true - (r_true @ e_g) * e_g)).max()))
    scale = float(np.linalg.norm(model.r_cb_nominal))
    reason = "a few cross products of ~0.15 m vectors in double precision: 1e-14 relative"
    checks = [
        _check("cog_7_14_is_the_perpendicular_error", "(7.14) at a steady state (T of (7.5)) "
               "equals the part of r_cb - r̂ perpendicular to gravity, relative to |r_cb|",
               worst_714 / scale, 1e-14, reason, ctx.n_states),
        _check("cog_7_16_is_the_perpendicular_truth", "(7.16) at a steady state equals the "
               "part of the TRUE r_cb perpendicular to gravity, relative to |r_cb|",
               worst_716 / scale, 1e-14, reason, ctx.n_states)]
    for system in ("corner", "edge"):
        linear = ctx.discrete(system)
        finder = OffsetFreeFinder(FinderModel.from_params(params, system, linear.Ts), linear)
        n = len(linear.x_equilibrium)
        worst = 0.0
        for k in range(n):
            x = np.zeros(2 * n)
            x[k] = 1.0
            r = (np.eye(2 * n) - linear.A) @ x
            if not np.any(r):
                continue  # the corner's heading: gravity does not act on it, r = 0 is in range
            worst = max(worst, float(np.abs(r - linear.B @ (np.linalg.pinv(linear.B) @ r)).max()
                                     / np.abs(r).max()))
        checks.append(_check(
            f"cog_offset_free_steady_state_in_range_B_{system}", "(I - A)[Δ; 0] lies in the "
            "range of B (ZOH: both are Γ times the continuous ones), so every rest point of "
            "the offset-free loop needs zero current: the out-of-range part, relative",
            worst, 1e-12, "a least-squares projection in double precision: 1e-12 relative",
            n))
        sigma = offset_free_gain_check(ctx.lqr(system).K, finder)
        checks.append(_check(
            f"cog_offset_free_nonsingular_{system}", "1 / smallest singular value of "
            "I + K (I - A)^+ B (finite: u = 0 is the only rest current)", 1.0 / sigma, 1e3,
            "well conditioned: the rest-current argument holds with a margin", 1))
    return checks


def cog_sections(ctx: ReportContext) -> list[Section]:
    """Algebra, the default gains' spectral radius, and (7.14) vs (7.16) under a gravity error."""
    params = ctx.params
    checks = _algebra_checks(ctx)
    rows = []
    for system in ("corner", "edge"):
        offset = OFFSETS_M[system]
        r_true = np.asarray(params.replace(cog_offset=offset).com, dtype=float)
        error = gravity_error_rad(system)
        for name in finders_for(system):
            loop = loop_model(name, params, system, offset)
            sp = spectrum(loop, r_true, 0.016)
            rest = "-"
            if sp.stable and name in ("orthogonal", "orthogonal-7.16"):
                u = rest_current(name, params, system, offset, gravity_bias_rad=error)
                rest = f"{np.linalg.norm(u):.3g}"
            rows.append([system, name, f"{loop.finder.gain:g}", f"{sp.rho:.4f}",
                         "diverges" if not sp.stable else f"{sp.time_constant_s:.3f}", rest])
            if name == "projection":
                continue  # diverges with the PD LQR: a finding (table), not a check
            checks.append(_check(
                f"cog_{name}_{system}_default_gain_converges",
                f"{name} on the {system}: spectral radius of the linearized loop (plant, LQR, "
                f"finder) at its default gain, 2 mm offset", sp.rho, 1.0 - RHO_MARGIN,
                "below 1 with a 1e-3 margin per period: converges", 1))
    intro = ("The finders of Chapter 7 and an offset-free alternative (disturbance estimate and "
             "zero-current target, Pannocchia & Rawlings 2003) as setpoint stages "
             "(`cubex simulate --cog-finder`). The closed loop of plant, LQR and finder is "
             "linearized about the offset equilibrium (cubex_pin/cog/convergence.py); its "
             "spectral radius says whether and how fast a finder converges. The gain ranges, "
             "checked by nonlinear simulation, are `cubex cog --system corner|edge`; the "
             "region of attraction is the sweep `examples/sweeps/`. The vector projection "
             "approach (7.6)-(7.7) diverges with the thesis' LQR on (E, dE/dt): that "
             "controller holds the cube tipped TOWARD the offset, so the vertical turns away "
             "from it. (7.14)'s rest point depends on the gravity vector it is given agreeing "
             f"with the controller's frame: {GRAVITY_ERROR_DEG:g} deg of misalignment leaves "
             "it at rest with amps of current (last column), which spins the wheels into the "
             "back-EMF limit; (7.16) integrates the torque and rests only where T = 0, which "
             "is why it works on the real cube (Section 7.2.2.1).")
    table = Table("Linearized loop at the default gains (rho per period; tau = -Ts/ln rho; rest "
                  f"current with the finder's gravity vector {GRAVITY_ERROR_DEG:g} deg off)",
                  ["system", "finder", "gain", "rho", "tau (s)", "rest current (A)"], rows)
    return [Section(TITLE, intro, checks, tables=[table])]
