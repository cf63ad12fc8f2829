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

from .errors import ParameterError, ParamsFileError
from .tomlfile import read_toml


RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class PhysicalConsistencyWarning(UserWarning):
    """A parameter set is usable but not physically consistent."""


def _f(default: Any, unit: str, description: str, source: str, kind: str = "positive"):
    """A dataclass field carrying its unit, description, source and check kind."""
    meta = {"unit": unit, "description": description, "source": source, "kind": kind}
    if isinstance(default, tuple):
        return field(default=default, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class CubeParams:
    """Parameters of the Cubex cube (SI units).

    Every field is a TOML key of the same name.  See :data:`FIELDS` (generated
    from the field metadata) for the unit, description and source of each.

    Raises
    ------
    ParameterError
        If a value is not finite, a mass, length or inertia is not positive,
        ``mu`` is outside (0, 1), or the casing mass ``m_total - 3 m_w`` is not
        positive.
    """

    # --- D.1 cube casing (Table D.2) ---
    m_total: float = _f(2.9, "kg", "complete cube mass, wheels, batteries and all",
                        "Table D.2 (printed as m_c); casing mass m_c = m_total - 3 m_w, "
                        "see DESIGN.md")
    r: float = _f(0.09, "m", "half the length of one side", "Table D.2")
    I_c0: float = _f(0.0157, "kg m^2", "casing principal moment of inertia about its mass centre "
                     "(isotropic, (4.13))",
                     "Table D.2 (equals m_total (2r)^2/6, a solid cube of the complete mass)")
    # --- D.2 reaction wheels (Table D.3), each of the three ---
    m_w: float = _f(0.273, "kg", "mass of one wheel", "Table D.3")
    r_wheel: float = _f(0.06, "m", "wheel radius", "Table D.3")
    h: float = _f(0.006, "m", "wheel thickness", "Table D.3")
    I_wz: float = _f(0.79607e-3, "kg m^2", "wheel moment of inertia about its shaft", "Table D.3")
    I_w0: float = _f(0.24652e-3, "kg m^2", "wheel moment of inertia about its other axes",
                     "Table D.3")
    # --- D.3 motors (Table D.4), Maxon EC45 flat 70 W, 24 V winding ---
    L: float = _f(0.463e-3, "H", "motor inductance (phase to phase)",
                  "datasheet (App. C, line 11: 0.463 mH); Table D.4 prints 0.00463 H, "
                  "a factor 10 off (erratum)")
    R: float = _f(0.6, "ohm", "motor resistance (phase to phase)", "Table D.4")
    k_w: float = _f(0.0369, "V s/rad", "motor voltage (back-EMF) constant", "Table D.4")
    k_t: float = _f(0.0369, "N m/A", "motor torque constant", "Table D.4, (4.59)")
    # --- choices the thesis leaves open (documented in DESIGN.md and README) ---
    mu: float = _f(0.75, "-", "wheel mass-centre position along its axis, (4.1), in (0, 1)",
                   "choice: the three wheels must not intersect, mu r - h/2 > r_wheel, i.e. "
                   "mu > 0.70 for Table D.3; 0.75 leaves 4.5 mm clearance", kind="unit_open")
    b: float = _f(1.35e-5, "N m s/rad", "wheel viscous friction",
                  "choice: datasheet k_t I_noload / omega_noload = 0.0369*0.234/640",
                  kind="nonnegative")
    g: float = _f(9.81, "m/s^2", "gravitational acceleration g_0 (4.25)", "standard value")
    V_bat: float = _f(22.0, "V", "battery voltage for the back-EMF limit (4.62)",
                      "Section 5.1.1 (6-cell LiPo, nominal 22 V)")
    i_max: float = _f(4.0, "A", "motor driver current limit", "Section 6.3.2 (ESCON 36/3)")
    omega_noload: float = _f(6110 * RPM_TO_RAD_S, "rad/s", "motor no-load speed",
                             "datasheet (App. C, line 2: 6110 rpm)")
    Ts: float = _f(0.016, "s", "controller sampling period", "Section 6.3.3")
    cog_offset: tuple[float, float, float] = _f(
        (0.0, 0.0, 0.0), "m", "offset Delta r of the combined mass centre, (7.4), body frame",
        "choice: zero (ideal cube); realised by shifting the casing mass centre",
        kind="vector3")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            kind = f.metadata["kind"]
            if kind == "vector3":
                try:
                    vec = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    raise ParameterError(
                        f"{f.name} = {value!r}: expected 3 numbers in {f.metadata['unit']}"
                    ) from None
                if vec.shape != (3,) or not np.all(np.isfinite(vec)):
                    raise ParameterError(
                        f"{f.name} = {value!r}: expected 3 finite numbers in "
                        f"{f.metadata['unit']}")
                object.__setattr__(self, f.name, tuple(float(v) for v in vec))
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ParameterError(
                    f"{f.name} = {value!r}: expected a number in {f.metadata['unit']}")
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(f"{f.name} = {value}: expected a finite number")
            if kind == "positive" and value <= 0.0:
                raise ParameterError(
                    f"{f.name} = {value}: expected > 0 ({f.metadata['description']}, "
                    f"{f.metadata['unit']})")
            if kind == "nonnegative" and value < 0.0:
                raise ParameterError(f"{f.name} = {value}: expected >= 0 ({f.metadata['unit']})")
            if kind == "unit_open" and not 0.0 < value < 1.0:
                raise ParameterError(f"{f.name} = {value}: expected 0 < {f.name} < 1")
            object.__setattr__(self, f.name, value)
        if self.m_c <= 0.0:
            raise ParameterError(
                f"m_total = {self.m_total} kg with m_w = {self.m_w} kg leaves a casing mass "
                f"m_total - 3 m_w = {self.m_c:.6g} kg: expected > 0")
        if np.linalg.norm(self.delta_r) >= self.r:
            raise ParameterError(
                f"cog_offset = {self.cog_offset} m: expected |cog_offset| < r = {self.r} m")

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

    # ------------------------------------------------------------ consistency
    def consistency_warnings(self) -> list[str]:
        """Physical-consistency findings that do not prevent loading.

        Checks each body's inertia (positive definite, triangle inequality of
        the principal moments) and that the wheels fit and do not intersect.

        Returns
        -------
        list of str
            One sentence per finding, empty when everything is consistent.
        """
        found: list[str] = []
        # the three wheels share one inertia (up to axis order): check it once
        bodies = [("casing", self.I_casing), ("each wheel", self.I_wheel(2))]
        for name, inertia in bodies:
            found.extend(inertia_findings(name, inertia))
        gap = self.mu * self.r - self.h / 2.0 - self.r_wheel
        if gap <= 0.0:
            found.append(
                f"wheels intersect: mu r - h/2 - r_wheel = {gap * 1e3:.2f} mm <= 0 "
                f"(mu = {self.mu}, r = {self.r} m, h = {self.h} m, r_wheel = {self.r_wheel} m)")
        if self.mu * self.r + self.h / 2.0 > self.r:
            found.append(f"wheels stick out of the casing: mu r + h/2 = "
                         f"{self.mu * self.r + self.h / 2:.4f} m > r = {self.r} m")
        return found

    def to_dict(self) -> dict[str, Any]:
        """The parameters as plain Python values, keyed by TOML name."""
        return {f.name: (list(getattr(self, f.name)) if f.metadata["kind"] == "vector3"
                         else getattr(self, f.name)) for f in dataclasses.fields(self)}

    def replace(self, **changes: Any) -> "CubeParams":
        """A copy with some fields changed (validated like a new instance)."""
        unknown = sorted(set(changes) - set(FIELD_NAMES))
        if unknown:
            raise ParameterError(_unknown_key_message(unknown[0]))
        return dataclasses.replace(self, **changes)


def inertia_findings(name: str, inertia: np.ndarray) -> list[str]:
    """Physical-consistency findings for one body's 3x3 inertia about its centre.

    A rigid body's inertia is symmetric positive definite and its principal
    moments satisfy the triangle inequality I_a <= I_b + I_c.
    """
    found = []
    inertia = np.asarray(inertia, dtype=float)
    if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-15):
        found.append(f"{name}: inertia is not symmetric")
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if moments[0] <= 0.0:
        found.append(f"{name}: inertia is not positive definite (principal moments "
                     f"{moments} kg m^2)")
    largest = moments[-1]
    others = moments[0] + moments[1]
    if largest > others * (1.0 + 1e-12):
        found.append(
            f"{name}: principal moments {np.round(moments, 9).tolist()} kg m^2 violate the "
            f"triangle inequality ({largest:.6g} > {moments[0]:.6g} + {moments[1]:.6g}); "
            f"no rigid body has them")
    return found


FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CubeParams))

#: name -> {"unit", "description", "source", "default"} for every parameter.
FIELDS: dict[str, dict[str, Any]] = {
    f.name: {"unit": f.metadata["unit"], "description": f.metadata["description"],
             "source": f.metadata["source"], "default": f.default}
    for f in dataclasses.fields(CubeParams)
}


def _unknown_key_message(key: str) -> str:
    hint = ""
    if key == "m_c":
        hint = (" (m_c is derived: Table D.2 calls the complete mass m_c, Chapter 4 the "
                "casing mass; set m_total, the complete mass, instead)")
    return f"unknown parameter {key!r}{hint}; expected one of: {', '.join(FIELD_NAMES)}"


def params_from_mapping(values: Mapping[str, Any], base: CubeParams | None = None,
                        source: str = "overrides") -> CubeParams:
    """Apply a mapping of overrides to ``base`` (default: the thesis defaults).

    Raises
    ------
    ParameterError
        On an unknown key or an invalid value; the message names ``source``.
    """
    base = CubeParams() if base is None else base
    for key, value in values.items():
        if isinstance(value, dict):
            raise ParameterError(f"{source}: [{key}] is a table; expected top-level keys "
                                 f"'name = value' (e.g. {', '.join(FIELD_NAMES[:4])})")
        if key not in FIELD_NAMES:
            raise ParameterError(f"{source}: {_unknown_key_message(key)}")
    try:
        return dataclasses.replace(base, **dict(values))
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def load_params(path: str | Path | None = None, *, warn: bool = True) -> CubeParams:
    """Load parameters: the thesis defaults overridden by a TOML file.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with any subset of the keys of :class:`CubeParams`.  ``None``
        gives the defaults.
    warn : bool
        Emit a :class:`PhysicalConsistencyWarning` per consistency finding.

    Raises
    ------
    ParamsFileError
        If the file is missing or is not valid TOML.
    ParameterError
        On an unknown key or an invalid value.
    """
    if path is None:
        params = CubeParams()
    else:
        values = read_toml(path, ParamsFileError, "parameter file")
        params = params_from_mapping(values, source=str(path))
    if warn:
        for message in params.consistency_warnings():
            warnings.warn(message, PhysicalConsistencyWarning, stacklevel=2)
    return params
