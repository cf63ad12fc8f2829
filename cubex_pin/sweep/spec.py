"""A sweep spec: the TOML file of ``cubex sweep --spec``, read and checked into :class:`SweepSpec`.

The format (every key is checked; an unknown key is an error)::

    [sweep]
    name = "corner-roa"          # required: a name for the outputs
    description = "..."          # optional
    system = "corner"            # required: "corner" or "edge", or "free": the jump-up
                                 # (cubex_pin.jump.study; settings move, wheel_speed_rad_s)
    controller = "lqr"           # "lqr" (default), "lqr-spinning-top" (corner), "none", "mpc"
    solver = "dual-gradient"     # optional, the MPC's QP solver
    duration_s = 3.0             # required: simulated time of every run (s), <= 600
    mode = "grid"                # "grid" (default) or "monte-carlo"
    samples = 100                # monte-carlo only (required there): draws per grid point
    seed = 2017                  # monte-carlo only: seed of the draws (default 0)
    metric = "max_tilt_deg"      # the outcome the Monte-Carlo histogram shows
    controller_params = "nominal"  # the controller is designed on the nominal
                                 # parameters ("nominal", default) or on each run's
                                 # plant parameters ("plant")
    tilt_from = "controller"     # initial tilts from the controller model's equilibrium
                                 # ("controller", default) or from the plant's true one
                                 # ("plant": every design starts from the same states)

    [base]                       # settings shared by every run (one value each)
    cog_finder = "orthogonal"

    [grid]                       # axes: a non-empty list of values each; the runs are
    initial_tilt_deg = [1, 2]    # their cartesian product, in the order written
    initial_azimuth_deg = [0, 90, 180, 270]

    [uncertainty]                # monte-carlo only: what each draw varies
    m_total = 0.05               # a CubeParams field: relative std of a normal draw
    k_t = { relative_std = 0.05 }          # the same, spelled out
    I_wz = { relative_range = 0.10 }       # uniform within +-10 % of the nominal value
    initial_tilt_deg = { range = [0, 3] }  # a setting: uniform within [lo, hi]

A key is a setting (:data:`~cubex_pin.sweep.settings.SETTINGS`: the initial
tilt and its direction, rates, the plant's mass-centre offset in mm, the COG
finder and its gain, push, noise, estimator, ...) or a scalar
:class:`~cubex_pin.params.CubeParams` field (the TRUE plant's value).  A key
appears in at most one of ``[base]``, ``[grid]`` and ``[uncertainty]``.

Grid mode runs every grid point once; Monte-Carlo mode runs ``samples`` draws
at every grid point (one point without ``[grid]``).  Draw j is the same at
every grid point (common random numbers: gains are compared on the same cubes)
and comes from ``numpy.random.SeedSequence(seed, spawn_key=(j,))`` alone, so
it does not depend on the worker count or the order the runs finish in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..controllers.factory import CONTROLLERS, check_for_system
from ..errors import ParameterError
from ..tomlfile import read_toml
from ..validate import SEED_MAX, SYSTEMS, shown
from .settings import (DRAWABLE, MAX_RUNS, PARAM_FIELDS, SETTINGS, SpecError, check_setting,
                       is_number)

MODES: tuple[str, ...] = ("grid", "monte-carlo")
#: the systems of a sweep: the closed loop on the corner or the edge, or the jump on the
#: free cube (:mod:`cubex_pin.jump.study`)
SWEEP_SYSTEMS: tuple[str, ...] = (*SYSTEMS, "free")
CONTROLLER_PARAMS: tuple[str, ...] = ("nominal", "plant")
#: what an initial tilt is measured from: the controller model's equilibrium or the plant's
TILT_FROM: tuple[str, ...] = ("controller", "plant")
#: the longest run of a sweep (s): 600 s is 37 500 control periods
MAX_DURATION_S = 600.0
#: the outcomes a histogram may show (numeric row columns)
METRICS: tuple[str, ...] = ("catch_z_deg", "max_pivot_slip_mm", "peak_specific_force_g",
                            "max_tilt_deg", "final_tilt_deg", "fall_time_s", "settling_time_s",
                            "max_abs_current_A", "max_abs_wheel_speed_rad_s",
                            "max_abs_wheel_speed_absolute_rad_s", "cog_converged_time_s",
                            "cog_estimate_error_mm", "cog_mean_abs_current_last_10s_A")
#: the largest relative spread of a drawn parameter: 3 sigma of 0.3 stays positive
MAX_RELATIVE = 0.3

_SWEEP_KEYS = ("name", "description", "system", "controller", "solver", "duration_s", "mode",
               "samples", "seed", "metric", "controller_params", "tilt_from")
_TABLES = ("sweep", "base", "grid", "uncertainty")


@dataclass(frozen=True)
class Draw:
    """How one key is drawn in Monte-Carlo mode.

    Attributes
    ----------
    key : str
    kind : {"relative_std", "relative_range", "range"}
        Normal with std ``value`` x nominal, uniform within +-``value`` x
        nominal (CubeParams fields), or uniform within ``value = (lo, hi)``
        (settings; per component for ``cog_offset_mm``).
    value : float or tuple of 2 float
    """

    key: str
    kind: str
    value: float | tuple[float, float]


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep spec (see the module docstring for the meaning of each field)."""

    name: str
    system: str
    duration_s: float
    controller: str = "lqr"
    solver: str | None = None
    description: str = ""
    mode: str = "grid"
    samples: int = 1
    seed: int = 0
    metric: str = "max_tilt_deg"
    controller_params: str = "nominal"
    tilt_from: str = "controller"
    base: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    uncertainty: dict[str, Draw] = field(default_factory=dict)
    #: the file it was read from, if any
    source: str | None = None

    @property
    def grid_points(self) -> int:
        """Points of the grid (1 without axes)."""
        return math.prod(len(v) for v in self.grid.values())

    @property
    def n_runs(self) -> int:
        """Runs of the sweep: grid points x samples."""
        return self.grid_points * (self.samples if self.mode == "monte-carlo" else 1)

    def echo(self) -> dict[str, Any]:
        """The spec as JSON-ready values (what sweep.json repeats)."""
        sweep = {k: getattr(self, k) for k in _SWEEP_KEYS if k not in ("samples", "seed")}
        if self.mode == "monte-carlo":
            sweep.update(samples=self.samples, seed=self.seed)
        return {"sweep": sweep, "base": _plain(self.base),
                "grid": {k: [_plain(v) for v in vs] for k, vs in self.grid.items()},
                "uncertainty": {k: {d.kind: _plain(d.value)} for k, d in self.uncertainty.items()},
                "runs": self.n_runs, "source": self.source}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec file.

    Raises
    ------
    SpecError
        For a file that cannot be read, is not TOML, or breaks the format.
    """
    data = read_toml(path, SpecError, "sweep spec file")
    try:
        return parse_spec(data, source=str(path))
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None


def parse_spec(data: dict[str, Any], source: str | None = None) -> SweepSpec:
    """Check a parsed spec (a dict of the TOML tables) into a :class:`SweepSpec`.

    Raises
    ------
    SpecError
        Naming the key, its value and what was expected.
    """
    unknown = [k for k in data if k not in _TABLES]
    if unknown:
        raise SpecError(f"unknown table or key {unknown[0]!r}: expected the tables "
                        f"{', '.join(f'[{t}]' for t in _TABLES)}")
    for table in _TABLES:
        if table in data and not isinstance(data[table], dict):
            raise SpecError(f"{table} = {shown(data[table])}: expected a table [{table}]")
    sweep = _sweep_table(data.get("sweep"))
    system = sweep["system"]
    base = {k: check_setting(f"[base] {k}", k, v, system)
            for k, v in data.get("base", {}).items()}
    grid = _grid_table(data.get("grid", {}), system)
    uncertainty = _uncertainty_table(data.get("uncertainty", {}), system)
    spec = SweepSpec(**sweep, base=base, grid=grid, uncertainty=uncertainty, source=source)
    _check_consistency(spec)
    return spec


def _sweep_table(table: dict[str, Any] | None) -> dict[str, Any]:
    """The [sweep] table's values, checked."""
    if table is None:
        raise SpecError("missing table [sweep] (with name, system and duration_s)")
    for key in table:
        if key not in _SWEEP_KEYS:
            raise SpecError(f"[sweep]: unknown key {key!r}; expected one of {_SWEEP_KEYS}")
    for key in ("name", "system", "duration_s"):
        if key not in table:
            raise SpecError(f"[sweep]: missing key {key!r}")
    out = dict(table)

    def need(key: str, ok: bool, expected: str) -> None:
        if key in table and not ok:
            raise SpecError(f"[sweep] {key} = {shown(table[key])}: expected {expected}")

    need("name", isinstance(table["name"], str) and table["name"].strip() != "",
         "a non-empty string")
    need("description", isinstance(table.get("description"), str), "a string")
    need("system", table["system"] in SWEEP_SYSTEMS, f"one of {SWEEP_SYSTEMS}")
    need("controller", table.get("controller") in CONTROLLERS, f"one of {CONTROLLERS}")
    if table["system"] == "free":
        if out.get("controller", "lqr") != "lqr":
            raise SpecError(f"[sweep] controller = {shown(table['controller'])}: a jump "
                            "(system 'free') catches and balances with its LQRs: expected "
                            "'lqr'")
    else:
        try:
            check_for_system(out.get("controller", "lqr"), out.get("system", "corner"))
        except ParameterError as exc:
            raise SpecError(f"[sweep] {exc}") from None
    need("solver", isinstance(table.get("solver"), str), "a QP solver name")
    duration = table["duration_s"]
    need("duration_s", is_number(duration) and 0 < duration <= MAX_DURATION_S,
         f"a simulated time 0 < s <= {MAX_DURATION_S:g}")
    out["duration_s"] = float(duration)
    need("mode", table.get("mode") in MODES, f"one of {MODES}")
    samples = table.get("samples")
    need("samples", isinstance(samples, int) and not isinstance(samples, bool)
         and 1 <= samples <= MAX_RUNS, f"an integer 1 <= samples <= {MAX_RUNS}")
    seed = table.get("seed")
    need("seed", isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= SEED_MAX,
         "an integer 0 <= seed <= 2^64 - 1")
    need("metric", table.get("metric") in METRICS, f"one of {METRICS}")
    need("controller_params", table.get("controller_params") in CONTROLLER_PARAMS,
         f"one of {CONTROLLER_PARAMS}")
    need("tilt_from", table.get("tilt_from") in TILT_FROM, f"one of {TILT_FROM}")
    if table.get("tilt_from") == "plant" and table["system"] == "free":
        raise SpecError("[sweep] tilt_from = 'plant' applies to the balancing systems "
                        "('corner', 'edge'): a jump starts lying on the floor")
    if out.get("mode", "grid") == "grid":
        for key in ("samples", "seed"):
            if key in table:
                raise SpecError(f"[sweep] {key} = {shown(table[key])} applies to mode = "
                                "'monte-carlo' only")
    elif "samples" not in table:
        raise SpecError("[sweep] mode = 'monte-carlo' needs samples = N (draws per grid point)")
    if "solver" in table and out.get("controller", "lqr") != "mpc":
        raise SpecError(f"[sweep] solver = {shown(table['solver'])} applies to controller = "
                        "'mpc' only")
    return out


def _grid_table(table: dict[str, Any], system: str) -> dict[str, tuple[Any, ...]]:
    """The [grid] axes: a non-empty list of checked values each."""
    grid: dict[str, tuple[Any, ...]] = {}
    for key, values in table.items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"[grid] {key} = {shown(values)}: expected a non-empty list of "
                            "values (one per grid point of this axis)")
        cleaned = tuple(check_setting(f"[grid] {key}[{i}]", key, v, system)
                        for i, v in enumerate(values))
        if len(set(cleaned)) != len(cleaned):
            raise SpecError(f"[grid] {key} = {shown(values)}: a value repeats (every grid "
                            "point would run twice)")
        grid[key] = cleaned
    return grid


def _uncertainty_table(table: dict[str, Any], system: str) -> dict[str, Draw]:
    """The [uncertainty] draws, checked."""
    draws: dict[str, Draw] = {}
    for key, value in table.items():
        where = f"[uncertainty] {key}"
        if key in PARAM_FIELDS:
            if is_number(value):
                value = {"relative_std": value}
            if not (isinstance(value, dict) and len(value) == 1
                    and next(iter(value)) in ("relative_std", "relative_range")):
                raise SpecError(f"{where} = {shown(value)}: expected a relative std (a "
                                "number), {relative_std = x} or {relative_range = x}")
            kind, x = next(iter(value.items()))
            if not (is_number(x) and 0 < x <= MAX_RELATIVE):
                raise SpecError(f"{where}.{kind} = {shown(x)}: expected a number 0 < x <= "
                                f"{MAX_RELATIVE:g} (a fraction of the nominal value)")
            draws[key] = Draw(key, kind, float(x))
        elif key in DRAWABLE:
            rng = value.get("range") if isinstance(value, dict) and len(value) == 1 else None
            if not (isinstance(rng, list) and len(rng) == 2 and all(map(is_number, rng))
                    and rng[0] < rng[1]):
                raise SpecError(f"{where} = {shown(value)}: expected {{range = [lo, hi]}} "
                                "with lo < hi (a uniform draw)")
            for end in rng:  # both ends must be valid values of the setting
                check_setting(where, key, [end] * 3 if key == "cog_offset_mm" else end, system)
            draws[key] = Draw(key, "range", (float(rng[0]), float(rng[1])))
        elif key in SETTINGS:
            raise SpecError(f"{where}: the setting {key!r} cannot be drawn; expected a "
                            f"CubeParams field or one of {DRAWABLE}")
        else:
            raise SpecError(f"{where}: unknown key {key!r}; expected a CubeParams field "
                            f"({', '.join(PARAM_FIELDS)}) or one of {DRAWABLE}")
    return draws


def _check_consistency(spec: SweepSpec) -> None:
    """Rules between tables: one place per key, draws only in Monte-Carlo, bounded size."""
    places = {"[base]": spec.base, "[grid]": spec.grid, "[uncertainty]": spec.uncertainty}
    seen: dict[str, str] = {}
    for place, table in places.items():
        for key in table:
            if key in seen:
                raise SpecError(f"{key!r} is in both {seen[key]} and {place}: give it in one")
            seen[key] = place
    if spec.mode == "grid" and spec.uncertainty:
        raise SpecError(f"[uncertainty] ({', '.join(spec.uncertainty)}) applies to mode = "
                        "'monte-carlo' only")
    if spec.mode == "monte-carlo" and not spec.uncertainty:
        raise SpecError("mode = 'monte-carlo' with an empty [uncertainty]: every draw would be "
                        "the same run")
    if "initial_azimuth_deg" in seen and "initial_tilt_deg" not in seen:
        raise SpecError("initial_azimuth_deg has no effect without initial_tilt_deg (it is "
                        "the direction of the initial tilt)")
    if "cog_gain" in seen and "cog_finder" not in seen:
        raise SpecError("cog_gain has no effect without cog_finder")
    if spec.n_runs > MAX_RUNS:
        raise SpecError(f"the sweep has {spec.n_runs} runs ({spec.grid_points} grid points"
                        + (f" x {spec.samples} samples" if spec.mode == "monte-carlo" else "")
                        + f"): expected at most {MAX_RUNS}")
