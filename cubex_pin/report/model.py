"""The verification report's data: checks, errata, figures, sections."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass
class Check:
    """One cross-check: worst error over the sampled states against a tolerance.

    ``passed`` is computed, never set: max_rel_error <= tolerance.
    """

    name: str
    description: str
    max_abs_error: float
    max_rel_error: float
    tolerance: float
    tolerance_reason: str
    states: int
    section: str = ""
    detail: str = ""

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.max_rel_error) and self.max_rel_error <= self.tolerance)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["passed"] = self.passed
        return out


@dataclass
class Erratum:
    """A printed equation the cross-checks show to be wrong, with its evidence."""

    equation: str
    printed: str
    correct: str
    evidence: str
    effect: str = ""


@dataclass
class Figure:
    """A PNG figure embedded in the HTML report."""

    title: str
    caption: str
    png: bytes


@dataclass
class Table:
    """A small table (header + rows of strings) shown in a section."""

    title: str
    header: list[str]
    rows: list[list[str]]


@dataclass
class Section:
    """A group of checks with its figures and tables."""

    title: str
    intro: str = ""
    checks: list[Check] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class Report:
    """Everything `cubex verify` writes."""

    params: dict[str, Any]
    param_table: list[dict[str, Any]]
    warnings: list[str]
    sections: list[Section]
    errata: list[Erratum]
    versions: dict[str, str]

    @property
    def checks(self) -> list[Check]:
        return [check for section in self.sections for check in section.checks]

    @property
    def passed(self) -> bool:
        return all(check.passed for check in self.checks)

    def to_json(self) -> dict[str, Any]:
        return {
            "passed": self.passed,
            "checks": [c.to_json() for c in self.checks],
            "errata": [asdict(e) for e in self.errata],
            "warnings": list(self.warnings),
            "params": self.params,
            "param_table": self.param_table,
            "sections": {s.title: s.data for s in self.sections if s.data},
            "versions": self.versions,
        }


def error_metrics(values: np.ndarray, reference: np.ndarray,
                  floor: float = 1e-300) -> tuple[float, float]:
    """(max |values - reference|, that divided by max(|reference|_inf, floor))."""
    values = np.asarray(values, dtype=float)
    reference = np.asarray(reference, dtype=float)
    abs_err = float(np.max(np.abs(values - reference))) if values.size else 0.0
    scale = max(float(np.max(np.abs(reference))) if reference.size else 0.0, floor)
    return abs_err, abs_err / scale
