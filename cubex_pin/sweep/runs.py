"""The runs of a sweep: grid points times draws, each a plain, picklable :class:`Run`.

Run ``index`` = grid point x samples + sample (grid points in the cartesian
order of the ``[grid]`` axes as written, the last axis fastest).  A draw
depends on its sample number and the spec's seed only
(``numpy.random.SeedSequence(seed, spawn_key=(sample,))``, keys drawn in sorted
order), so a table is the same whatever the worker count or scheduler.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..params import CubeParams
from .spec import Draw, SweepSpec


@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Position in the table (0-based).
    point : int
        Grid point (0-based; 0 without a grid).
    sample : int or None
        Monte-Carlo draw number (None in grid mode).
    inputs : dict
        The grid values and draws of this run (the table's input columns):
        settings in their spec units, CubeParams fields as absolute values.
    settings : dict
        Every setting of the run: ``[base]`` merged with ``inputs``.
    """

    index: int
    point: int
    sample: int | None
    inputs: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)


def draw(spec: SweepSpec, sample: int, nominal: CubeParams) -> dict[str, Any]:
    """The values of Monte-Carlo draw ``sample`` (see the module docstring).

    CubeParams fields: nominal x (1 + s z), z standard normal (``relative_std``
    s) or uniform in [-1, 1] (``relative_range`` s); settings: uniform within
    their range (per component for ``cog_offset_mm``).
    """
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample,)))
    values: dict[str, Any] = {}
    for key in sorted(spec.uncertainty):
        d: Draw = spec.uncertainty[key]
        if d.kind == "range":
            lo, hi = d.value  # type: ignore[misc]
            size = 3 if key == "cog_offset_mm" else None
            x = rng.uniform(lo, hi, size=size)
            values[key] = tuple(float(v) for v in x) if size else float(x)
            continue
        z = rng.standard_normal() if d.kind == "relative_std" else rng.uniform(-1.0, 1.0)
        values[key] = float(getattr(nominal, key) * (1.0 + d.value * z))
    return values


def expand(spec: SweepSpec, nominal: CubeParams | None = None) -> list[Run]:
    """Every run of ``spec``, in table order.

    Parameters
    ----------
    nominal : CubeParams, optional
        The nominal parameters the relative draws are taken around
        (default: the thesis values).
    """
    nominal = CubeParams() if nominal is None else nominal
    axes = list(spec.grid)
    points = list(itertools.product(*(spec.grid[k] for k in axes)))
    samples: list[int | None] = (list(range(spec.samples)) if spec.mode == "monte-carlo"
                                 else [None])
    draws = {j: draw(spec, j, nominal) for j in samples if j is not None}
    runs = []
    for p, values in enumerate(points):
        for j in samples:
            inputs = dict(zip(axes, values))
            if j is not None:
                inputs.update(draws[j])
            runs.append(Run(index=len(runs), point=p, sample=j, inputs=inputs,
                            settings={**spec.base, **inputs}))
    return runs
