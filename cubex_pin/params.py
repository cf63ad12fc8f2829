"""Physical parameters of the cube: one source of truth.

The defaults are the values of the thesis' Appendix D (Tables D.2-D.4), plus
the choices the thesis leaves open, each documented in :data:`FIELDS` with its
source.  Any subset can be overridden from a TOML file whose keys are named
after the thesis' symbols (``m_w``, ``r``, ``I_c0``, ``I_wz``, ``I_w0``, ``mu``,
``b``, ``k_t`` ...)::

    # my_cube.toml
    m_total = 3.1      # kg, complete mass (Table D.2 "m_c")
    r = 0.095          # m, half the side
    mu = 0.8

Body frame B (Fig. 4.1): origin at the balancing corner, axes along the cube
edges; wheel k spins about body axis k.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import NoEffectWarning, ParameterError, ParamsFileError
from .tomlfile import read_toml
from .validate import bounded, shown


RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class PhysicalConsistencyWarning(UserWarning):
    """A parameter set is usable but not physically consistent.

    Warned by :func:`cubex_pin.plausibility.load_params_and_warn`, once per finding;
    defined here, with the parameters, so that a filter names it without importing
    the higher floor (pyproject's ``ignore::cubex_pin.params.PhysicalConsistencyWarning``).
    """


def _f(default: Any, unit: str, description: str, source: str, kind: str = "positive",
       bounds: tuple[float, float, str] | None = None):
    """A dataclass field carrying its unit, description, source, check kind and bounds.

    ``bounds = (lo, hi, reason)``: a value outside [lo, hi] is an error that states
    the bounds and the reason (see :data:`BOUNDS_NOTE`).
    """
    meta = {"unit": unit, "description": description, "source": source, "kind": kind,
            "bounds": bounds}
    return field(default=default, metadata=meta)


#: Why every magnitude has hard bounds (each field's metadata gives its own reason).
BOUNDS_NOTE = ("The bounds span the cubes one person can build, from palm-sized to person-"
               "sized, around the thesis' 18 cm, 2.9 kg cube; a value outside is almost surely "
               "a unit slip (g for kg, mm for m) and would also leave the range in which the "
               "ZOH discretization and the Riccati equation of the LQR stay well conditioned.")


@dataclass(frozen=True)
class CubeParams:
    """Parameters of the Cubex cube (SI units).

    Every field is a TOML key of the same name.  See :data:`FIELDS` (generated
    from the field metadata) for the unit, description, source and bounds of
    each; :func:`cubex_pin.plausibility.findings` for the plausibility checks that
    warn (a higher floor: they linearize the model).

    Raises
    ------
    ParameterError
        If a value is not finite, a mass, length or inertia is not positive,
        ``mu`` is outside (0, 1), a value is outside its field's bounds, the
        casing mass ``m_total - 3 m_w`` is not positive, or the mass centre
        (or the casing's, which realises ``cog_offset``) is outside the casing.
    """

    # --- D.1 cube casing (Table D.2) ---
    m_total: float = _f(2.9, "kg", "complete cube mass, wheels, batteries and all",
                        "Table D.2 (printed as m_c); casing mass m_c = m_total - 3 m_w, "
                        "see DESIGN.md",
                        bounds=(0.05, 100.0, "a palm-sized to a person-sized cube"))
    r: float = _f(0.09, "m", "half the length of one side", "Table D.2",
                  bounds=(0.005, 1.0, "a 1 cm to a 2 m cube"))
    I_c0: float = _f(0.0157, "kg m^2", "casing principal moment of inertia about its mass centre "
                     "(isotropic, (4.13))",
                     "Table D.2 (equals m_total (2r)^2/6, a solid cube of the complete mass)",
                     bounds=(1e-7, 100.0, "m (2r)^2/6 of the smallest and the largest cube "
                             "above, with margin"))
    # --- D.2 reaction wheels (Table D.3), each of the three ---
    m_w: float = _f(0.273, "kg", "mass of one wheel", "Table D.3",
                    bounds=(1e-3, 30.0, "a 1 g to a 30 kg wheel"))
    r_wheel: float = _f(0.06, "m", "wheel radius", "Table D.3",
                        bounds=(1e-3, 1.0, "a wheel that fits the cubes above"))
    h: float = _f(0.006, "m", "wheel thickness", "Table D.3",
                  bounds=(1e-4, 0.5, "a wheel that fits the cubes above"))
    I_wz: float = _f(0.79607e-3, "kg m^2", "wheel moment of inertia about its shaft", "Table D.3",
                     bounds=(1e-10, 30.0, "m_w r_wheel^2 of the smallest and the largest "
                             "wheel above"))
    I_w0: float = _f(0.24652e-3, "kg m^2", "wheel moment of inertia about its other axes",
                     "Table D.3",
                     bounds=(1e-10, 30.0, "as I_wz"))
    # --- D.3 motors (Table D.4), Maxon EC45 flat 70 W, 24 V winding ---
    L: float = _f(0.463e-3, "H", "motor inductance (phase to phase)",
                  "datasheet (App. C, line 11: 0.463 mH); Table D.4 prints 0.00463 H, "
                  "a factor 10 off (erratum). Read only by the plausibility check L/R <= Ts/10: "
                  "the simulator, LQR and MPC take the driver's current as the request (its "
                  "current loop, (4.59)), so L changes no result; a warning says when that "
                  "model stops being valid",
                  bounds=(1e-6, 1.0, "1 uH to 1 H: small to large servo motors"))
    R: float = _f(0.6, "ohm", "motor resistance (phase to phase)", "Table D.4",
                  bounds=(1e-3, 100.0, "1 mOhm to 100 Ohm: small to large servo motors"))
    k_w: float = _f(0.0369, "V s/rad", "motor voltage (back-EMF) constant", "Table D.4",
                    bounds=(1e-4, 10.0, "small to large servo motors"))
    k_t: float = _f(0.0369, "N m/A", "motor torque constant", "Table D.4, (4.59)",
                    bounds=(1e-4, 10.0, "small to large servo motors"))
    # --- choices the thesis leaves open (documented in DESIGN.md and README) ---
    mu: float = _f(0.75, "-", "wheel mass-centre position along its axis, (4.1), in (0, 1)",
                   "choice: the three wheels must not intersect, mu r - h/2 > r_wheel, i.e. "
                   "mu > 0.70 for Table D.3; 0.75 leaves 4.5 mm clearance", kind="unit_open")
    b: float = _f(1.35e-5, "N m s/rad", "wheel viscous friction",
                  "choice: datasheet k_t I_noload / omega_noload = 0.0369*0.234/640",
                  kind="nonnegative",
                  bounds=(0.0, 10.0, "1e6 times the datasheet estimate: locked wheels (at "
                          "1 rad/s 70 times the thesis motors' torque); more only makes the "
                          "integration stiffer"))
    g: float = _f(9.81, "m/s^2", "gravitational acceleration g_0 (4.25)", "standard value",
                  bounds=(0.1, 100.0, "below the Moon's 1.62 to above Jupiter's 24.8 m/s^2"))
    V_bat: float = _f(22.0, "V", "battery voltage for the back-EMF limit (4.62)",
                      "Section 5.1.1 (6-cell LiPo, nominal 22 V)",
                      bounds=(0.1, 1000.0, "a single cell to a high-voltage pack"))
    i_max: float = _f(4.0, "A", "motor driver current limit", "Section 6.3.2 (ESCON 36/3)",
                      bounds=(1e-3, 1000.0, "small to large servo drivers"))
    omega_noload: float = _f(6110 * RPM_TO_RAD_S, "rad/s", "motor no-load speed",
                             "datasheet (App. C, line 2: 6110 rpm)",
                             bounds=(1.0, 1e5, "10 rpm to 1e6 rpm"))
    Ts: float = _f(0.016, "s", "controller sampling period", "Section 6.3.3",
                   bounds=(1e-4, 1.0, "10 kHz, above the MPU-9250's 8 kHz gyro rate and any "
                           "loop of the thesis' STM32F407, to 1 s, 8 times the cube's "
                           "open-loop time constant of 0.13 s"))
    cog_offset: tuple[float, float, float] = _f(
        (0.0, 0.0, 0.0), "m", "offset Delta r of the combined mass centre, (7.4), body frame",
        "choice: zero (ideal cube); realised by shifting the casing mass centre; it must "
        "stay inside the casing", kind="vector3")
    # --- the jump-up's brakes and floor (cubex_pin.jump; the thesis gives no values) ---
    brake_torque: float = _f(
        8.0, "N m", "largest dry-friction torque of one wheel's brake, T_b, when fully "
        "engaged (new pad; brake_efficiency scales it)",
        "choice: Section 5.1.1 says only that servos on the 7 V rail actuate the brakes "
        "(10.5: they are used during jump-up). A pad with friction ~0.4 pressed on the "
        "0.06 m rim with ~330 N (a hobby servo's ~1.5 N m stall torque on a 4.5 mm cam) "
        "gives 8 N m; cubex_pin.jump.analysis shows what each value needs, and "
        "examples/sweeps/jump-*-speed-brake.toml map 2-60 N m",
        bounds=(0.01, 1000.0, "a light drag to a rigid latch (a bolt into the wheel)"))
    brake_delay: float = _f(
        0.02, "s", "dead time of a brake servo from command to pad contact (and from release "
        "command to the pad lifting)",
        "choice: a hobby servo takes its command with the next 50 Hz PWM frame (up to 20 "
        "ms) and moves a few degrees in a few ms (0.1 s per 60 deg)",
        kind="nonnegative", bounds=(0.0, 1.0, "instant to a very slow servo"))
    brake_ramp: float = _f(
        0.005, "s", "engagement ramp: the torque limit rises linearly from 0 to T_b (and "
        "falls on release) over this time",
        "choice: the pad's force builds while the servo compresses it, a few ms",
        kind="nonnegative", bounds=(0.0, 1.0, "a step to a very soft pad"))
    brake_efficiency: float = _f(
        1.0, "-", "wear of the brake: the torque limit is brake_efficiency * T_b",
        "choice: 1, a new pad; a worn or oily pad grips less",
        bounds=(0.01, 1.0, "a pad worn to 1 % of its grip to a new one"))
    floor_friction: float = _f(
        1.0, "-", "Coulomb friction coefficient between the cube's vertices and the floor "
        "(the jump's floor, cubex_pin.jump)",
        "choice: the jump needs its pivot to hold: with the default brake it slides below "
        "0.74 (face -> edge) and 0.92 (edge -> corner) (cubex_pin.jump.analysis); rubber "
        "(a mat, or rubber-tipped corners) on a dry surface gives about 1 (0.8-1.2 in "
        "engineering tables). A bare table (0.3-0.6, the MJCF export's default 0.5) lets "
        "the pivot slide: examples/sweeps/jump-friction-offset.toml maps it",
        kind="nonnegative", bounds=(0.0, 10.0, "ice to far beyond any dry surface pair"))

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = _checked_field(f, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        if self.m_c <= 0.0:
            raise ParameterError(
                f"m_total = {self.m_total} kg with m_w = {self.m_w} kg leaves a casing mass "
                f"m_total - 3 m_w = {self.m_c:.6g} kg: expected > 0")
        if np.linalg.norm(self.delta_r) >= self.r:
            raise ParameterError(
                f"cog_offset = {self.cog_offset} m: expected |cog_offset| < r = {self.r} m")
        # the casing carries the offset, (7.4): its own mass centre moves m_total/m_c as far
        limit = self.r * self.m_c / self.m_total
        if np.max(np.abs(self.delta_r)) >= limit:
            raise ParameterError(
                f"cog_offset = {self.cog_offset} m puts the casing's mass centre, which realises "
                f"the offset, at {np.round(self.r_casing, 6).tolist()} m, outside the casing "
                f"[0, 2r]^3: expected |cog_offset_i| < r m_c / m_total = {limit:.6g} m")

    # ------------------------------------------------------------------ derived
    @property
    def m_c(self) -> float:
        """Casing mass m_c of Chapter 4 (kg): complete mass less three wheels."""
        return self.m_total - 3.0 * self.m_w

    @property
    def delta_r(self) -> np.ndarray:
        """Offset of the combined mass centre Delta r (m, body frame), (7.4)."""
        return np.asarray(self.cog_offset, dtype=float)

    @property
    def r_cb(self) -> np.ndarray:
        """Nominal vector from the corner to the geometric centre (r, r, r) (m), Table 4.2."""
        return np.full(3, self.r)

    @property
    def r_casing(self) -> np.ndarray:
        """Casing mass centre r_1 (m, body frame).

        The geometric centre, shifted so that the combined mass centre moves by
        ``cog_offset`` (the casing carries the offset mass, (7.4)).
        """
        return self.r_cb + self.delta_r * (self.m_total / self.m_c)

    @property
    def r_wheels(self) -> np.ndarray:
        """Wheel mass centres r_2, r_3, r_4 as rows (m, body frame), (4.1)."""
        return self.r_cb[None, :] - self.mu * self.r * np.eye(3)

    @property
    def I_casing(self) -> np.ndarray:
        """Casing inertia I_1 about its mass centre (kg m^2, body axes), (4.13)."""
        return self.I_c0 * np.eye(3)

    def I_wheel(self, k: int) -> np.ndarray:
        """Inertia of wheel k = 0, 1, 2 about its centre (kg m^2, body axes), (4.17)."""
        diag = np.full(3, self.I_w0)
        diag[k] = self.I_wz
        return np.diag(diag)

    @property
    def com(self) -> np.ndarray:
        """Combined mass centre (m, body frame)."""
        first_moment = self.m_c * self.r_casing + self.m_w * self.r_wheels.sum(axis=0)
        return first_moment / self.m_total

    def to_dict(self) -> dict[str, Any]:
        """The parameters as plain Python values, keyed by TOML name."""
        return {f.name: (list(getattr(self, f.name)) if f.metadata["kind"] == "vector3"
                         else getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "CubeParams":
        """The inverse of :meth:`to_dict` (lists back to tuples; validated like a new
        instance): parameters sent as plain values to a worker process."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def replace(self, **changes: Any) -> "CubeParams":
        """A copy with some fields changed (validated like a new instance)."""
        unknown = sorted(set(changes) - set(FIELD_NAMES))
        if unknown:
            raise ParameterError(_unknown_key_message(unknown[0]))
        return dataclasses.replace(self, **changes)


def _checked_field(f: dataclasses.Field, value: Any) -> Any:
    """One field's value, type-, sign- and bounds-checked (ParameterError naming it)."""
    kind, unit = f.metadata["kind"], f.metadata["unit"]
    if kind == "vector3":
        try:
            vec = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"{f.name} = {shown(value)}: expected 3 numbers in {unit}"
                                 ) from None
        if vec.shape != (3,) or not np.all(np.isfinite(vec)):
            raise ParameterError(f"{f.name} = {shown(value)}: expected 3 finite numbers in "
                                 f"{unit}")
        return tuple(float(v) for v in vec)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{f.name} = {shown(value)}: expected a number in {unit}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ParameterError(f"{f.name} = {shown(value)}: expected a finite number") from None
    if not math.isfinite(value):
        raise ParameterError(f"{f.name} = {value}: expected a finite number")
    if kind == "positive" and value <= 0.0:
        raise ParameterError(f"{f.name} = {value}: expected > 0 ({f.metadata['description']}, "
                             f"{unit})")
    if kind == "nonnegative" and value < 0.0:
        raise ParameterError(f"{f.name} = {value}: expected >= 0 ({unit})")
    if kind == "unit_open" and not 0.0 < value < 1.0:
        raise ParameterError(f"{f.name} = {value}: expected 0 < {f.name} < 1")
    if f.metadata["bounds"] is not None:
        lo, hi, reason = f.metadata["bounds"]
        bounded(f.name, value, lo, hi, unit, reason)
    return value


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CubeParams))

#: name -> {"unit", "description", "source", "default", "bounds"} for every parameter;
#: ``bounds`` is (lo, hi, reason) or None (see :data:`BOUNDS_NOTE`).
FIELDS: dict[str, dict[str, Any]] = {
    f.name: {"unit": f.metadata["unit"], "description": f.metadata["description"],
             "source": f.metadata["source"], "default": f.default,
             "bounds": f.metadata["bounds"]}
    for f in dataclasses.fields(CubeParams)
}


def _unknown_key_message(key: str) -> str:
    hint = ""
    if key == "m_c":
        hint = (" (m_c is derived: Table D.2 calls the complete mass m_c, Chapter 4 the "
                "casing mass; set m_total, the complete mass, instead)")
    return f"unknown parameter {shown(key)}{hint}; expected one of: {', '.join(FIELD_NAMES)}"


#: Tables of a parameter file that other readers own: ``[sensors]`` is read by
#: :mod:`cubex_pin.sensor_params` (``SensorParams.from_mapping``, through its
#: ``load_sensor_params``) and skipped here.
OTHER_TABLES: tuple[str, ...] = ("sensors",)


def params_from_mapping(values: Mapping[str, Any], base: CubeParams | None = None,
                        source: str = "overrides") -> CubeParams:
    """Apply a mapping of overrides to ``base`` (default: the thesis defaults).

    Tables named in :data:`OTHER_TABLES` (``[sensors]``) are skipped: another
    reader owns them.

    Raises
    ------
    ParameterError
        On an unknown key or an invalid value; the message names ``source``.
    """
    base = CubeParams() if base is None else base
    values = cube_keys(values, source)
    try:
        return dataclasses.replace(base, **values)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def cube_keys(values: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The cube's keys of a parameter mapping, checked by name (values are checked later).

    Raises
    ------
    ParameterError
        For an unknown key, or a table other than :data:`OTHER_TABLES`.
    """
    out = {}
    for key, value in values.items():
        if key in OTHER_TABLES:
            if not isinstance(value, dict):
                raise ParameterError(f"{source}: {key} = {shown(value)}: expected a table "
                                     f"[{key}]")
            continue
        if isinstance(value, dict):
            raise ParameterError(f"{source}: [{key}] is a table; expected top-level keys "
                                 f"'name = value' (e.g. {', '.join(FIELD_NAMES[:4])})"
                                 f" or one of the tables {list(OTHER_TABLES)}")
        if key not in FIELD_NAMES:
            raise ParameterError(f"{source}: {_unknown_key_message(key)}")
        out[key] = value
    return out


def load_params(path: str | Path | None = None, *, warn: bool = True) -> CubeParams:
    """Load parameters: the thesis defaults overridden by a TOML file.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with any subset of the keys of :class:`CubeParams`, and
        optionally a ``[sensors]`` table, which is skipped here (it belongs to
        :mod:`cubex_pin.sensor_params`).  ``None`` gives the defaults.
    warn : bool
        Emit a :class:`~cubex_pin.errors.NoEffectWarning` for a file that sets no
        cube parameter.  The plausibility findings are not this module's to warn
        about (they linearize the model, a floor above it): commands load through
        :func:`cubex_pin.plausibility.load_params_and_warn`, which warns about both.

    Raises
    ------
    ParamsFileError
        If the file is missing, not a regular file, empty, not UTF-8 or not valid
        TOML (:func:`~cubex_pin.tomlfile.read_toml`).
    ParameterError
        On an unknown key or an invalid value.
    """
    if path is None:
        params = CubeParams()
    else:
        values = read_toml(path, ParamsFileError, "parameter file")
        params = params_from_mapping(values, source=str(path))
        if warn and not cube_keys(values, str(path)):
            warnings.warn(f"{path} sets no cube parameter: the thesis defaults are used",
                          NoEffectWarning, stacklevel=2)
    return params
