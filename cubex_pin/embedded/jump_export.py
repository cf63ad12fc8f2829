"""The jump sequencer as C: ``cubex_jump.c/.h``, added to the export by ``cubex export-c --jump``.

The C file is the twin of :class:`cubex_pin.jump.sequence.JumpSequence`: the same phases
(lying, spin-up, brake, flight, catch, balance), the same rules and constants
(:mod:`cubex_pin.jump.sequence`), the catch regions of :mod:`cubex_pin.jump.catch` and
the balancing LQR gains of :mod:`cubex_pin.jump.balance` and the corner LQR with wheel
speeds, all designed here on the NOMINAL cube as the Python sequence designs them.  Its
targets are the analysis' required speeds in the move's ratio
(:func:`cubex_pin.jump.run.plan_moves`).  :func:`jump_values` is what the template is
filled with; :func:`render_jump` gives the two files' text.

What the C sequencer reads each period is what the Python one reads (the estimate's ZXZ
angles and rates, the absolute wheel speeds, the wheels' speeds relative to the casing
and the currents applied last period for the encoder observer); what it returns is the
phase, the phase's currents and the brakes' mask.  ``tests/test_export_jump.py`` drives
both with the same recorded inputs of a face -> corner jump and compares them period by
period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from string import Template

import numpy as np

from ..errors import ParameterError
from ..params import CubeParams

#: The jumps ``cubex export-c --jump`` knows, as ``cubex run --jump`` names them.
JUMPS: dict[str, tuple[str, str]] = {"face-to-edge": ("face", "edge"),
                                     "edge-to-corner": ("edge", "corner"),
                                     "face-to-corner": ("face", "corner")}
#: The balancing system each jump ends on: the export's --system must be that one.
END_SYSTEM = {name: end for name, (_, end) in JUMPS.items()}
#: The files the jump adds to the export.
JUMP_FILES: tuple[str, ...] = ("cubex_jump.c", "cubex_jump.h")


@dataclass(frozen=True)
class JumpPlanC:
    """What the C sequencer is generated from: the Python sequence and its plans."""

    name: str
    sequence: object   # cubex_pin.jump.sequence.JumpSequence (for its gains and constants)
    plans: list


def check_jump(jump: str, system: str) -> None:
    """A jump name ``cubex export-c`` can export with ``--system system``.

    Raises
    ------
    ParameterError
        For an unknown name, or a jump ending on another pose than ``system``.
    """
    if jump not in JUMPS:
        raise ParameterError(f"--jump {jump!r}: expected one of {', '.join(JUMPS)}")
    if END_SYSTEM[jump] != system:
        raise ParameterError(f"--jump {jump} ends on the {END_SYSTEM[jump]}: expected "
                             f"--system {END_SYSTEM[jump]}, got --system {system}")


class _NoBrakes:
    """The Python sequence's brake sink while its gains are read (nothing is commanded)."""

    def set_brakes(self, engaged) -> None:
        pass


def jump_plan(params: CubeParams, jump: str, *, speed_resolution_rad_s: float = 0.0
              ) -> JumpPlanC:
    """The Python sequence of ``jump`` on the nominal cube ``params`` and its plans."""
    from ..jump.moves import moves_between
    from ..jump.run import plan_moves
    from ..jump.sequence import JumpSequence

    if jump not in JUMPS:
        raise ParameterError(f"jump {jump!r}: expected one of {', '.join(JUMPS)}")
    plans = plan_moves(params, moves_between(*JUMPS[jump]))
    sequence = JumpSequence(params, plans, _NoBrakes(),
                            speed_resolution_rad_s=speed_resolution_rad_s)
    return JumpPlanC(jump, sequence, plans)


def _r(v: float) -> str:
    """A real as C reads it back exactly in double (17 significant digits)."""
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError(f"a jump constant is not finite: {v}")
    return repr(v)


def _list(values) -> str:
    return ", ".join(_r(v) for v in np.asarray(values, dtype=float).ravel())


def jump_values(plan: JumpPlanC) -> dict[str, str]:
    """The template's values: every constant and gain of the Python sequence."""
    from ..jump import sequence as S
    from ..jump.moves import start_rotation

    seq, plans = plan.sequence, plan.plans
    p = seq.params
    if len(plans) > 2:
        raise ParameterError(f"{len(plans)} moves: the C sequencer holds at most 2")
    K_edge = np.asarray(seq.edge_lqr.design.K, dtype=float)
    K_corner = np.asarray(seq.corner_lqr.design.K, dtype=float)
    if K_edge.shape != (1, 3) or K_corner.shape != (3, 9):
        raise ParameterError(f"LQR gains of shape {K_edge.shape}, {K_corner.shape}: "
                             "expected (1, 3) and (3, 9)")
    braked, targets, a_body = [], [], []
    for pl in plans:
        b = list(pl.move.braked) + [0] * (2 - len(pl.move.braked))
        t = list(pl.targets_rad_s) + [0.0] * (2 - len(pl.move.braked))
        braked.append("{" + ", ".join(str(i) for i in b) + "}")
        targets.append("{" + _list(t) + "}")
        a_body.append("{" + _list(start_rotation(pl.move, p).T @ pl.region.axis_world) + "}")
    return {
        "moves": " -> ".join(pl.move.name for pl in plans), "n_moves": str(len(plans)),
        "edge_hold_s": f"{S.EDGE_HOLD_S:g}",
        "Ts": _r(p.Ts), "k_t": _r(p.k_t), "b": _r(p.b), "I_wz": _r(p.I_wz),
        "i_max": _r(p.i_max), "speed_gain": _r(seq.speed_gain), "lying_s": _r(S.LYING_S),
        "speed_tol": _r(S.SPEED_TOLERANCE_RAD_S), "stuck": _r(S.STUCK_RAD_S),
        "resolution": _r(seq.speed_resolution), "observer_gain": _r(S.OBSERVER_GAIN),
        "brake_timeout": _r(S.BRAKE_TIMEOUT_S), "flight_timeout": _r(S.FLIGHT_TIMEOUT_S),
        "lifted": _r(S.LIFTED_RAD), "settled": _r(S.SETTLED_RAD),
        "settled_rate": _r(S.SETTLED_RATE_RAD_S), "catch_timeout": _r(S.CATCH_TIMEOUT_S),
        "fallen": _r(S.FALLEN_RAD), "edge_hold": _r(S.EDGE_HOLD_S),
        "balance_s": _r(S.BALANCE_S), "theta_edge": _r(seq.theta_edge),
        "E0": _list(seq.E0), "com": _list(p.com), "K_edge": _list(K_edge),
        "K_corner": ", ".join("{" + _list(row) + "}" for row in K_corner),
        "start_face": "1" if plans[0].move.start == "face" else "0",
        "n_braked": ", ".join(str(len(pl.move.braked)) for pl in plans),
        "braked": ", ".join(braked),
        "corner_end": ", ".join("1" if pl.move.balance_system == "corner" else "0"
                                for pl in plans),
        "targets": ", ".join(targets),
        "spin_up_limit": _list([pl.spin_up_limit_s for pl in plans]),
        "a_body": ", ".join(a_body),
        "lam": _list([pl.region.lam_1_s for pl in plans]),
        "z_limit": _list([pl.region.z_limit_rad for pl in plans]),
        "alpha_max": _list([pl.region.alpha_max_rad for pl in plans]),
    }


def render_jump(plan: JumpPlanC) -> dict[str, str]:
    """``cubex_jump.h`` and ``cubex_jump.c`` for ``plan`` (they include cubex_config.h)."""
    values = jump_values(plan)
    folder = resources.files("cubex_pin.embedded").joinpath("templates")
    # substitute, not safe_substitute: a placeholder without a value is a bug, not C
    return {name: Template(folder.joinpath(name + ".in").read_text("utf-8")).substitute(values)
            for name in JUMP_FILES}


def jump_markdown(plan: JumpPlanC, sizeof_jump: int) -> str:
    """The section ``cubex export-c --jump`` appends to API.md: the sequencer's contract,
    its failure codes and the plan's figures."""
    from ..jump import sequence as S

    rows = []
    for pl in plan.plans:
        r = pl.region
        rows.append(f"| {pl.move.name} | {', '.join(str(k + 1) for k in pl.move.braked)} | "
                    f"{', '.join(f'{v:.1f}' for v in pl.targets_rad_s)} | "
                    f"{pl.spin_up_limit_s:.2f} | {math.degrees(r.alpha_max_rad):.1f} | "
                    f"{math.degrees(r.z_limit_rad):.2f} | {r.lam_1_s:.2f} | "
                    f"{pl.move.balance_system} |")
    resolution = plan.sequence.speed_resolution
    return f"""
## The jump sequencer (`--jump {plan.name}`: cubex_jump.c/.h)

`#include "cubex_jump.h"`; `cubex_jump_init(&j)` once, then every period
`phase = cubex_jump_step(&j, &in, current_A, &brake_mask)` with `in` the period's estimate
(ZXZ angles and rates, absolute wheel speeds), the wheels' speeds relative to the casing and
last period's applied currents.  It returns the phase (`CUBEX_JUMP_LYING` 0, `_SPIN_UP` 1,
`_BRAKE` 2, `_FLIGHT` 3, `_CATCH` 4, `_BALANCE` 5), writes the phase's request (A, not
clamped: the safety layer clamps it) and the commanded brakes (bit k: wheel k+1), and sets
`j.brake_changed` in the period a rule changes them.  `j.failure` (`CUBEX_JUMP_FAIL_*`,
cubex_jump.h) ends the jump with zero currents; `j.succeeded` after {S.BALANCE_S:g} s of
balance on the last pose (the LQR keeps running).  The C twin of
`cubex_pin.jump.sequence.JumpSequence` (same rules and constants; tests/test_export_jump.py
compares them period by period on a recorded face -> corner jump).  Wheel speeds:
{"exact (no observer)" if resolution == 0 else f"encoder differences, one count = {resolution:.2f} rad/s per period, read through the observer (4.59)"}.
sizeof(cubex_jump) = {sizeof_jump} bytes on the exporting host.

| move | braked wheels | targets (rad/s) | spin-up limit (s) | alpha_max (deg) | z limit (deg) | lambda (1/s) | caught by |
|---|---|---|---|---|---|---|---|
""" + "\n".join(rows) + "\n"


_JUMP_PROBE = r"""#include <stdio.h>
#include "cubex_jump.h"
int main(void) { printf("%lu\n", (unsigned long)sizeof(cubex_jump)); return 0; }
"""


def sizeof_jump(files: dict[str, str]) -> int:
    """sizeof(cubex_jump) from a host build of a probe against the headers of ``files``."""
    from ..mpc.compiled import run_probe

    out = run_probe(files, _JUMP_PROBE, "cubex_jump.h does not compile")
    return int(out)
