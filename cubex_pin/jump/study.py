"""Many jumps: the sweep's task (``[sweep] system = "free"``) and the learning study.

A jump sweep is a ``cubex sweep`` spec with ``system = "free"`` (the jump runs on the free
MuJoCo cube): its runs set the move (``move``), the largest braked wheel speed
(``wheel_speed_rad_s``, default the analysis' on the nominal cube; or
``wheel_speed_factor``, that factor of the analysis' required speed for the run's own cube
and brake, one move only), the TRUE cube's
CubeParams fields (``brake_torque``, ``brake_efficiency``, ``floor_friction``, ...) and
mass-centre offset (``cog_offset_mm``), and ``seed``.  ``controller_params = "nominal"``
(default): the sequence believes the nominal cube, as a real cube's would; ``"plant"``:
it knows the run's cube.  ``duration_s`` caps each jump's simulated time.  :func:`jump_row` is the task :func:`cubex_pin.sweep.runner.run_tasks`
runs on local processes or Dask; a failure is a row, never an exception.

:func:`learning_study` runs ``--learn`` on cubes the jump was not tuned on
(:data:`UNTUNED`), for the README.
"""

from __future__ import annotations

import time
from typing import Any

from ..params import CubeParams

#: the moves a sweep may run (one move, or the whole face -> corner jump)
SWEEP_MOVES: dict[str, tuple[str, str]] = {"face-to-edge": ("face", "edge"),
                                           "edge-to-corner": ("edge", "corner"),
                                           "face-to-corner": ("face", "corner")}
#: the outcome columns of a jump row, in table order
JUMP_OUTCOMES: tuple[str, ...] = (
    "success", "failed_phase", "failed_move", "reason", "required_wheel_speed_rad_s",
    "required_true_rad_s", "wheel_speed_rad_s", "catch_z_deg", "max_pivot_slip_mm", "max_lift_off_mm",
    "peak_specific_force_g", "peak_gyro_dps", "brake_energy_J", "simulated_s",
    "fell", "balanced")


def plant_and_nominal(context, settings: dict[str, Any]) -> tuple[CubeParams, CubeParams]:
    """The run's true cube and what its sequence believes (module docstring)."""
    from ..sweep.settings import PARAM_FIELDS

    nominal = CubeParams.from_dict(context.params)
    changes = {k: v for k, v in settings.items() if k in PARAM_FIELDS}
    if "cog_offset_mm" in settings:
        changes["cog_offset"] = tuple(x * 1e-3 for x in settings["cog_offset_mm"])
    plant = nominal.replace(**changes) if changes else nominal
    believes = plant if (context.controller_params == "plant"
                         or settings.get("design_on_plant")) else nominal
    return plant, believes


def jump_row(context, run) -> dict[str, Any]:
    """One jump of a sweep; its row (inputs, status, :data:`JUMP_OUTCOMES`, wall time)."""
    from ..errors import IntegrationError
    from .analysis import required_speed
    from .brake import BrakeModel
    from .moves import moves_between
    from .run import check_speeds, run_jump

    row: dict[str, Any] = {"index": run.index, "point": run.point, "sample": run.sample,
                           **run.inputs, "status": "ok", "error": None}
    start = time.perf_counter()
    try:
        settings = run.settings
        begin, end = SWEEP_MOVES[settings.get("move", "face-to-corner")]
        plant, believes = plant_and_nominal(context, settings)
        moves = moves_between(begin, end)
        true_required = [required_speed(plant, m, BrakeModel.from_params(plant))
                         for m in moves]
        speeds = settings.get("wheel_speed_rad_s")
        if "wheel_speed_factor" in settings:
            speeds = settings["wheel_speed_factor"] * true_required[-1].required_speed_rad_s
        if speeds is not None:
            speeds = check_speeds([speeds], moves, plant)
        result = run_jump(plant, begin, end, nominal=believes, speeds=speeds,
                          seed=int(settings.get("seed", 0)),
                          max_duration_s=context.duration_s)
        row.update(jump_outcomes(result))
        row["required_true_rad_s"] = _one([r.required_speed_rad_s if r.feasible else None
                                           for r in true_required])
    except IntegrationError as exc:
        row.update(status="failed: integration", error=_message(exc))
    except Exception as exc:  # noqa: BLE001 - every failure becomes a row, never a lost run
        row.update(status="failed", error=_message(exc))
    row["wall_time_s"] = time.perf_counter() - start
    return row


#: longest error message kept in a row (characters), as a closed-loop sweep's
MAX_ERROR_CHARS = 400


def _message(exc: BaseException) -> str:
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS - 3] + "..."


def jump_outcomes(result) -> dict[str, Any]:
    """The outcome columns of a :class:`~cubex_pin.jump.run.JumpResult`.

    ``fell`` and ``balanced`` are the sweep summary's words for a jump that failed and
    one that jumped and balanced.
    """
    j = result.to_json()
    fail = j["failure"] or {}
    catches = [c for c in j["state_at_catch"] if c]
    return {"success": j["success"], "failed_phase": fail.get("phase"),
            "failed_move": fail.get("move"), "reason": fail.get("reason"),
            "required_wheel_speed_rad_s": _one(j["required_wheel_speed_rad_s"]),
            "wheel_speed_rad_s": _one(j["wheel_speed_rad_s"]),
            "catch_z_deg": catches[-1]["z_deg"] if catches else None,
            "max_pivot_slip_mm": 1e3 * j["max_pivot_slip_m"],
            "max_lift_off_mm": 1e3 * j["max_lift_off_m"],
            "peak_specific_force_g": j["imu"]["peak_specific_force_g"],
            "peak_gyro_dps": j["imu"]["peak_gyro_rate_dps"],
            "brake_energy_J": float(sum(j["peaks"]["brake_energy_J"])),
            "simulated_s": j["simulated_s"], "fell": not j["success"],
            "balanced": j["success"]}


def _one(values: list):
    """A move's value alone, or the list of a two-move jump's."""
    return values[0] if len(values) == 1 else values


def check_jump_settings(context, spec) -> None:
    """Build the true cube of ``[base]`` and of every grid value alone, before any run
    (a setting no cube accepts is one error naming it, not a table of failed rows)."""
    from ..errors import CubexError
    from ..sweep.settings import PARAM_FIELDS, SpecError

    base = dict(spec.base)
    cases = [("[base]", None, None)] + [(f"[grid] {k}", k, v) for k, vs in spec.grid.items()
                                        for v in vs if k not in PARAM_FIELDS]
    keys = set(spec.base) | set(spec.grid)
    if {"wheel_speed_rad_s", "wheel_speed_factor"} <= keys:
        raise SpecError("wheel_speed_rad_s and wheel_speed_factor both set: give one")
    moves = spec.grid.get("move", (spec.base.get("move", "face-to-corner"),))
    if keys & {"wheel_speed_rad_s", "wheel_speed_factor"} and "face-to-corner" in moves:
        raise SpecError("a wheel speed for move 'face-to-corner' (two moves, two speeds): "
                        "give it for one move (face-to-edge or edge-to-corner), or none "
                        "(the analysis')")
    for where, key, value in cases:
        settings = dict(base) if key is None else {**base, key: value}
        try:
            plant, _ = plant_and_nominal(context, settings)
            if "wheel_speed_rad_s" in settings:
                from .moves import moves_between
                from .run import check_speeds

                begin, end = SWEEP_MOVES[settings.get("move", "face-to-corner")]
                check_speeds([settings["wheel_speed_rad_s"]], moves_between(begin, end), plant)
        except CubexError as exc:
            shown_value = "" if key is None else f" = {value!r}"
            raise SpecError(f"{where}{shown_value}: {exc}") from None


# ------------------------------------------------------------- the learning study
#: Cubes the jump was not tuned on (the sequence and the analysis believe the thesis' cube,
#: with its 8 N m brake on a rubber floor): another brake, a worn one, a bare table, a
#: mass-centre offset, and a cube whose mass and wheels differ from the nominal ones.
UNTUNED: dict[str, dict[str, Any]] = {
    "brake 6 N m": {"brake_torque": 6.0},
    "brake 14 N m": {"brake_torque": 14.0},
    "worn brake (70 %)": {"brake_efficiency": 0.7},
    "table, mu 0.5": {"floor_friction": 0.5},
    "offset (2, -1, 0) mm": {"cog_offset": (0.002, -0.001, 0.0)},
    "offset (0, 0, 1.5) mm": {"cog_offset": (0.0, 0.0, 0.0015)},
    "heavier cube, smaller wheels": {"m_total": 3.05, "I_wz": 0.76e-3, "I_w0": 0.235e-3},
}
#: tries the learning study allows
STUDY_TRIES = 8


def learning_study(cases: dict[str, dict[str, Any]] | None = None, tries: int = STUDY_TRIES,
                   start: str = "face", end: str = "corner", progress=None) -> list[dict]:
    """``--learn`` on each untuned cube: the tries to success and the speeds learned."""
    from .learn import learn

    nominal = CubeParams()
    out = []
    for name, changes in (UNTUNED if cases is None else cases).items():
        true = nominal.replace(**changes)
        t0 = time.perf_counter()
        learning = learn(true, start, end, tries, nominal=nominal)
        entry = {"cube": name, "changes": {k: list(v) if isinstance(v, tuple) else v
                                           for k, v in changes.items()},
                 "success": learning.success, "tries_to_success": learning.tries_to_success,
                 "tries": [t.to_json() for t in learning.tries],
                 "wall_time_s": time.perf_counter() - t0}
        out.append(entry)
        if progress is not None:
            progress(entry)
    return out
