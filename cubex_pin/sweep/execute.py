"""One run of a sweep, from its settings to its table row (what a worker executes).

:func:`execute` runs a jump (:func:`cubex_pin.jump.study.jump_row`) for
``system = "free"``.  It never raises for a run that fails: a failure is a row with
``status = "failed"`` (``"failed: integration"`` for an
:class:`~cubex_pin.errors.IntegrationError`, an unstable step) and the error
message, so no run is ever dropped from the table.

The plant of a run is the nominal :class:`~cubex_pin.params.CubeParams` (or the
true cube of ``cubex sweep --plant-params``) with the run's parameter changes and
mass-centre offset.  The controller is
designed on the nominal parameters (``controller_params = "nominal"``: a
robustness study, the controller does not know the drawn cube; with
``--plant-params``, the ``--params`` file is the design and the other the truth:
a design on identified parameters is run on the cube they were identified from),
or on the run's plant parameters (``"plant"``, or the setting ``design_on_plant``,
which also gives it the true offset).  Initial tilts are measured from the
equilibrium of the controller's model, as ``cubex simulate --initial-tilt-deg``
does, or with ``tilt_from = "plant"`` from the plant's true equilibrium, so that
two designs compared on one plant start from the same states.

A controller on the nominal cube driving a changed plant is handed to the
:class:`~cubex_pin.sim.Simulator` ready-made, and the Simulator is told the
nominal cube (``nominal=``), so a COG finder in such a run knows only the
nominal cube too; with the mass-centre offset alone (``cog_offset_mm``)
controller and finder both keep the nominal cube.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import IntegrationError
from ..params import CubeParams
from .runs import Run
from .settings import PARAM_FIELDS, config_changes

#: longest error message kept in a row (characters)
MAX_ERROR_CHARS = 400

#: the outcome columns of every row (:func:`execute`), in table order
OUTCOMES: tuple[str, ...] = (
    "fell", "fall_time_s", "simulated_s", "max_tilt_deg", "final_tilt_deg", "settling_time_s",
    "balanced", "max_abs_current_A", "max_abs_wheel_speed_rad_s",
    "max_abs_wheel_speed_absolute_rad_s", "back_emf_limit_fraction", "substeps_used")


@dataclass(frozen=True)
class Context:
    """What every run of a sweep shares (sent to each worker with its run).

    Attributes
    ----------
    system, controller : str
    solver : str or None
    duration_s : float
    controller_params : {"nominal", "plant"}
    params : dict
        The nominal CubeParams as plain values (:meth:`CubeParams.to_dict`).
    plant : dict or None
        The true cube's CubeParams as plain values when it is not the nominal one
        (``cubex sweep --plant-params``).
    tilt_from : {"controller", "plant"}
        The equilibrium initial tilts are measured from.
    """

    system: str
    controller: str
    solver: str | None
    duration_s: float
    controller_params: str
    params: dict[str, Any]
    plant: dict[str, Any] | None = None
    tilt_from: str = "controller"


def cubes(context: Context) -> tuple[CubeParams, CubeParams]:
    """(nominal, true cube before the run's changes) of a sweep's context."""
    nominal = CubeParams.from_dict(context.params)
    return nominal, nominal if context.plant is None else CubeParams.from_dict(context.plant)


def build(context: Context, run: Run):
    """The :class:`~cubex_pin.sim.SimulationConfig`, the plant's and the controller's parameters.

    Raises
    ------
    ParameterError, DimensionError, SolverNotFound
        When the settings make no valid configuration (a drawn mass that leaves
        no casing mass, say).
    """
    from ..controllers.factory import make_controller
    from ..linearize import discrete_model, equilibrium
    from ..sim import SimulationConfig

    nominal, truth = cubes(context)
    settings = run.settings
    param_changes = {k: v for k, v in settings.items() if k in PARAM_FIELDS}
    plant = truth.replace(**param_changes) if param_changes else truth
    # design_on_plant: the Simulator designs on the plant (with its offset) itself
    on_plant = context.controller_params == "plant" or bool(settings.get("design_on_plant"))
    design = plant if on_plant else nominal
    E0 = equilibrium(design, "corner") if context.system == "corner" else None
    changes, _ = config_changes(settings, context.system, E0)
    if context.tilt_from == "plant" and "initial_tilt_deg" in settings:
        # the plant as the Simulator builds it (with the setting's offset), and the model the
        # controller is designed on (the plant with that offset under design_on_plant)
        true = plant if "cog_offset_mm" not in settings else plant.replace(
            cog_offset=tuple(x * 1e-3 for x in settings["cog_offset_mm"]))
        model_of = true if settings.get("design_on_plant") else design
        changes["initial_angles_rad"] = _tilt_from_plant(true, model_of, context.system,
                                                         settings)
    controller: Any = context.controller
    if (param_changes or context.plant is not None) and not on_plant:
        # the controller keeps the nominal cube while the plant is the changed one; the
        # Simulator designs on the parameters it is given, so it gets a ready controller
        model = discrete_model(nominal, context.system,
                               wheel_states=bool(settings.get("wheel_states", False)))
        controller = make_controller(context.controller, model, context.solver, params=nominal)
    config = SimulationConfig(system=context.system, controller=controller,
                              solver=context.solver if isinstance(controller, str) else None,
                              duration_s=context.duration_s, **changes)
    return config, plant, design


def _tilt_from_plant(plant: CubeParams, design: CubeParams, system: str,
                     settings: dict[str, Any]) -> tuple[float, ...]:
    """The initial deviation from the design's equilibrium that tilts the PLANT's
    equilibrium by ``initial_tilt_deg`` (towards ``initial_azimuth_deg``), rad."""
    import math

    from ..kinematics import wrap_angle
    from ..linearize import equilibrium
    from ..sim import corner_tilt_deviation

    tilt = math.radians(settings["initial_tilt_deg"])
    E_plant, E_design = equilibrium(plant, system), equilibrium(design, system)
    if system == "edge":
        return (float(E_plant[0] - E_design[0] + tilt),)
    target = E_plant + corner_tilt_deviation(
        E_plant, tilt, math.radians(settings.get("initial_azimuth_deg", 0.0)))
    return tuple(float(x) for x in wrap_angle(target - E_design))


def check_settings(context: Context, spec) -> None:
    """Build the configuration of ``[base]`` and of every grid value alone, before any run.

    A setting no configuration accepts (an unknown estimator, a push after the
    end of the run) is then one error naming the key, not a table of failed
    rows.  CubeParams values are left out: whether a drawn or gridded cube is
    valid is each run's outcome (a failed row).

    Raises
    ------
    SpecError
        ``[grid] key = value: <the configuration's message>``.
    """
    from ..errors import CubexError
    from ..mpc.solvers import check_names
    from .settings import SpecError

    if context.system == "free":
        from ..jump.study import check_jump_settings

        check_jump_settings(context, spec)
        return

    if spec.solver is not None:
        check_names([spec.solver])
    base = {k: v for k, v in spec.base.items() if k not in PARAM_FIELDS}
    cases = [("[base]", None, None)] + [(f"[grid] {k}", k, v) for k, vs in spec.grid.items()
                                        if k not in PARAM_FIELDS for v in vs]
    for where, key, value in cases:
        settings = dict(base) if key is None else {**base, key: value}
        try:
            build(context, Run(index=0, point=0, sample=None, settings=settings))
        except CubexError as exc:
            shown_value = "" if key is None else f" = {value!r}"
            raise SpecError(f"{where}{shown_value}: {exc}") from None


def execute(context: Context, run: Run) -> dict[str, Any]:
    """Simulate one run; its row (inputs, status, outcomes, wall time).

    Returns
    -------
    dict
        ``index``, ``point``, ``sample``, the run's inputs, ``status`` ("ok",
        "failed", "failed: integration"), ``error`` (None or the message), the
        :data:`OUTCOMES`, the ``cog_*`` outcomes of a COG finder when the
        simulator reports them, and ``wall_time_s``.
    """
    if context.system == "free":
        from ..jump.study import jump_row

        return jump_row(context, run)
    from ..sim import Simulator

    row: dict[str, Any] = {"index": run.index, "point": run.point, "sample": run.sample,
                           **run.inputs, "status": "ok", "error": None}
    start = time.perf_counter()
    try:
        config, plant, design = build(context, run)
        result = Simulator(config, plant, nominal=design).run()
        row.update(outcomes(result))
    except IntegrationError as exc:
        row.update(status="failed: integration", error=_message(exc))
    except Exception as exc:  # noqa: BLE001 - every failure becomes a row, never a lost run
        row.update(status="failed", error=_message(exc))
    row["wall_time_s"] = time.perf_counter() - start
    return row


def _message(exc: BaseException) -> str:
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS - 3] + "..."


def outcomes(result) -> dict[str, Any]:
    """The outcome columns of a :class:`~cubex_pin.sim.SimulationResult`."""
    s = result.summary()
    row = {key: s[key] for key in OUTCOMES if key in s}
    row["simulated_s"] = s["duration_s"]
    row["substeps_used"] = result.metadata.get("substeps_used")
    row.update(cog_outcomes(getattr(result, "cog", None)))
    return row


def cog_outcomes(cog: dict[str, Any] | None) -> dict[str, Any]:
    """A COG finder's report as ``cog_*`` columns (none without a finder).

    Every entry but the finder's name (an input already) and the constants of
    the convergence test becomes ``cog_<key>`` (the gain: ``cog_gain_used``);
    ``cog_estimate_error_mm`` is |r_cb estimated - r_cb true| when both are given.
    """
    if not cog:
        return {}
    # the finder's name and a gain given are inputs; the gain used (its default when none
    # was given) is an outcome of its own; constants of the convergence test are left out
    names = {"gain": "cog_gain_used"}
    row = {names.get(k, f"cog_{k}"): (list(v) if isinstance(v, (tuple, np.ndarray)) else v)
           for k, v in cog.items() if k not in ("finder", "converged_current_A", "gain_unit")}
    true, est = cog.get("r_cb_true_m"), cog.get("r_cb_estimated_m")
    if true is not None and est is not None:
        err = np.asarray(est, dtype=float) - np.asarray(true, dtype=float)
        row["cog_estimate_error_mm"] = float(np.linalg.norm(err) * 1e3)
    return row
