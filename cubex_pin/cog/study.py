"""The finders compared: linearized gain ranges, checked by nonlinear simulation; (7.14) vs (7.16).

:func:`run_study` is what ``cubex cog`` runs:

1. for every finder of the system, the stable gain range of the linearized
   closed loop (:func:`cubex_pin.cog.convergence.stable_range`) and its rate;
2. the range checked by simulation: the nonlinear loop (true state, the 2 mm
   offset of the fall scenarios, from rest at the nominal equilibrium) at half
   the largest stable gain must converge, and at twice it must not;
3. every finder at its default gain on the same run (the comparison);
4. (7.14) against (7.16) with the gravity vector the finder is given off by
   :data:`GRAVITY_ERROR_DEG` (a misaligned accelerometer): the rest current of
   the linearized loop and the nonlinear run.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..params import CubeParams
from ..sim import SimulationConfig, Simulator
from . import FINDERS, finder_class
from .convergence import loop_model, rest_current, spectrum, stable_range

#: The offsets of today's fall scenarios (m, body frame): corner-cog-fall and edge-cog-fall.
OFFSETS_M = {"corner": (0.002, -0.002, 0.0), "edge": (0.0, 0.002, 0.0)}
#: The misalignment of the finder's gravity vector in the (7.14)/(7.16) study (deg, about
#: the theta axis): 0.5 deg is a typical mounting tolerance of an IMU breakout board.
GRAVITY_ERROR_DEG = 0.5
#: Simulated time of each check (s): long enough for the slowest default (tau ~ 1 s) to
#: settle many times over and for a finder that does not converge to run the wheels into
#: the back-EMF limit (the fall scenarios fall within 7.2 s).
DURATION_S = 40.0


def gravity_error_rad(system: str) -> np.ndarray:
    """The study's gravity-vector error: :data:`GRAVITY_ERROR_DEG` on theta (corner) or beta."""
    error = np.zeros(3 if system == "corner" else 1)
    error[1 if system == "corner" else 0] = math.radians(GRAVITY_ERROR_DEG)
    return error


def finders_for(system: str) -> list[str]:
    """The finders defined for a system."""
    return [name for name in FINDERS[1:] if system in finder_class(name).systems]


@dataclass
class SimCheck:
    """One simulated run of a finder at a gain."""

    finder: str
    gain: float
    expect_converged: bool | None
    converged: bool
    fell: bool
    converged_time_s: float | None
    max_abs_wheel_speed_rad_s: float
    mean_abs_current_last_10s_A: float

    @property
    def agrees(self) -> bool | None:
        return None if self.expect_converged is None else self.converged == self.expect_converged


def finder_run(system: str, name: str, gain: float | None, params: CubeParams, *,
               duration_s: float = DURATION_S, gravity_error_rad=None):
    """The nonlinear loop with the offset, from rest at the nominal equilibrium (a result)."""
    config = SimulationConfig(system, duration_s=duration_s, cog_offset_m=OFFSETS_M[system],
                              cog_finder=name, cog_gain=gain,
                              cog_gravity_error_rad=gravity_error_rad)
    return Simulator(config, params).run()


def check_of(result, expect: bool | None = None) -> SimCheck:
    """What a finder run shows, against what the linearized loop expects."""
    cog = result.cog
    return SimCheck(cog["finder"], cog["gain"], expect, cog["converged"], result.fell,
                    cog["converged_time_s"], cog["max_abs_wheel_speed_rad_s"],
                    cog["mean_abs_current_last_10s_A"])


def simulate_finder(system: str, name: str, gain: float | None, params: CubeParams, *,
                    duration_s: float = DURATION_S, gravity_error_rad=None,
                    expect: bool | None = None) -> SimCheck:
    """:func:`finder_run`, summarized as a :class:`SimCheck`."""
    return check_of(finder_run(system, name, gain, params, duration_s=duration_s,
                               gravity_error_rad=gravity_error_rad), expect)


def _progress(message: str) -> None:
    print(f"cubex cog: {message}", file=sys.stderr, flush=True)


def run_study(system: str, params: CubeParams | None = None, *,
              duration_s: float = DURATION_S,
              progress: Callable[[str], None] = _progress,
              default_runs: dict | None = None) -> dict[str, Any]:
    """Ranges, simulated checks, the comparison at default gains and (7.14) vs (7.16).

    ``default_runs``, if given, receives each finder's run at its default gain
    (a :class:`~cubex_pin.sim.SimulationResult`, e.g. for Figure 9.12).
    """
    params = CubeParams() if params is None else params
    offset = OFFSETS_M[system]
    Ts = 0.016
    out: dict[str, Any] = {"system": system, "offset_m": list(offset), "duration_s": duration_s,
                           "finders": {}}
    r_true = np.asarray(params.replace(cog_offset=offset).com, dtype=float)
    for name in finders_for(system):
        progress(f"{system}: linearized loop of {name}")
        rng = stable_range(name, params, system, offset)
        cls = finder_class(name)
        default = spectrum(loop_model(name, params, system, offset), r_true, Ts)
        entry: dict[str, Any] = {
            "gain_unit": cls.gain_unit, "default_gain": cls.default_gain,
            "stable_low": rng.low, "stable_high": rng.high,
            "low_is_scan_start": rng.low is not None and rng.low <= rng.scanned[0][0],
            "high_is_max_gain": rng.high is not None and rng.high >= cls.max_gain,
            "best_gain": rng.best_gain, "best_rho": rng.best_rho,
            "best_time_constant_s": rng.best_time_constant_s,
            "default_rho": default.rho, "default_time_constant_s": default.time_constant_s,
            "scanned": [[g, r] for g, r in rng.scanned], "checks": []}
        gains: list[tuple[float | None, bool | None]] = [(None, default.stable)]
        if rng.high is not None:
            gains.append((0.5 * rng.high, True))
            if not entry["high_is_max_gain"]:
                gains.append((2.0 * rng.high, False))
        for gain, expect in gains:
            progress(f"{system}: simulating {name} at gain "
                     f"{cls.default_gain if gain is None else gain:.4g} for {duration_s:g} s")
            result = finder_run(system, name, gain, params, duration_s=duration_s)
            if gain is None and default_runs is not None:
                default_runs[name] = result
            check = check_of(result, expect)
            entry["checks"].append({**check.__dict__, "agrees": check.agrees,
                                    "default": gain is None})
        out["finders"][name] = entry
    out["gravity_error"] = _gravity_error_study(system, params, duration_s, progress)
    return out


def _gravity_error_study(system: str, params: CubeParams, duration_s: float,
                         progress: Callable[[str], None]) -> dict[str, Any]:
    """(7.14) vs (7.16) when the finder's gravity vector is off by GRAVITY_ERROR_DEG."""
    offset, error = OFFSETS_M[system], gravity_error_rad(system)
    out: dict[str, Any] = {"gravity_error_deg": GRAVITY_ERROR_DEG}
    for name in ("orthogonal", "orthogonal-7.16"):
        u = rest_current(name, params, system, offset, gravity_bias_rad=error)
        progress(f"{system}: {name} with the gravity vector {GRAVITY_ERROR_DEG:g} deg off")
        check = simulate_finder(system, name, None, params, duration_s=duration_s,
                                gravity_error_rad=tuple(error))
        out[name] = {"rest_current_linear_A": [float(v) for v in u],
                     "rest_current_linear_norm_A": float(np.linalg.norm(u)),
                     "simulated": check.__dict__}
    return out
