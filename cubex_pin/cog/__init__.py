"""Centre-of-gravity offset (Chapter 7): the thesis' finders, an offset-free alternative,
their convergence, and the setpoint stage that puts them in the loop.

Finders (``--cog-finder``):

========================  =============================================  ===============
name                      update                                         systems
========================  =============================================  ===============
``none``                  the nominal equilibrium (FixedSetpoint)        both
``gradient``              (7.1)-(7.3), rate normalized by Ts             edge
``projection``            (7.6)-(7.7)                                    both
``orthogonal``            Algorithm 2 with (7.14)                        both
``orthogonal-7.16``       Algorithm 2 with (7.16)                        both
``offset-free``           disturbance estimate + target (u_s = 0)        both
========================  =============================================  ===============
"""

from __future__ import annotations

from ..errors import ParameterError
from ..linearize import LinearModel
from ..params import CubeParams
from .finders import (E_TRES_RAD2_S2, CogFinder, FinderModel, GradientFinder,
                      Orthogonal716Finder, OrthogonalFinder, ProjectionFinder)
from .offset_free import OffsetFreeFinder
from .setpoint import FinderSetpoint

_CLASSES = {cls.name: cls for cls in (GradientFinder, ProjectionFinder, OrthogonalFinder,
                                      Orthogonal716Finder, OffsetFreeFinder)}
#: every --cog-finder name; "none" keeps the nominal equilibrium
FINDERS: tuple[str, ...] = ("none", *_CLASSES)


def finder_class(name: str) -> type[CogFinder]:
    """The class of a finder name (not "none")."""
    if name not in _CLASSES:
        raise ParameterError(f"cog finder {name!r}: expected one of {FINDERS}")
    return _CLASSES[name]


def make_finder(name: str, params: CubeParams, linear: LinearModel,
                gain: float | None = None) -> CogFinder:
    """A finder for the controller's discrete model, on the NOMINAL parameters.

    Parameters
    ----------
    name : str
        One of :data:`FINDERS` except "none".
    params : CubeParams
        What the controller believes (the nominal cube).
    linear : LinearModel
        The controller's discrete model (its Ts and equilibrium heading).
    gain : float, optional
        The finder's tuning factor (its class's ``default_gain``).
    """
    cls = finder_class(name)
    phi = float(linear.x_equilibrium[0]) if linear.system == "corner" else 0.0
    model = FinderModel.from_params(params, linear.system, linear.Ts, phi)
    if cls is OffsetFreeFinder:
        return OffsetFreeFinder(model, linear, gain)
    return cls(model, gain)


__all__ = ["FINDERS", "E_TRES_RAD2_S2", "CogFinder", "FinderModel", "FinderSetpoint",
           "make_finder", "finder_class"]
