"""The report's data types: what :func:`server.experimenter.report.build_report` reads and
computes, and what its writers (:mod:`server.experimenter.report_figures`,
:mod:`server.experimenter.report_text`) show. Apart from both, so neither side imports the other's
module."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.core.models import Participant
from server.experimenter import results
from study import previous_throw


@dataclass
class RatedThrow:
    """One rated throw of a run, as the report needs it."""

    iteration: int
    distance: float
    signed_error: float
    lateral_error: float
    label: str | None
    reward: float  # |r| (NaN if not rated)


@dataclass
class ReportRun:
    """A run with its rated throws in order."""

    run: results.RunData
    throws: list[RatedThrow]

    def series(self, name: str) -> np.ndarray:
        return np.asarray([getattr(t, name) for t in self.throws], dtype=float)


@dataclass
class FirstSuccess:
    """One condition's first-success iterations (censored at ``max_iterations + 1``)."""

    condition: str
    iterations: list[int]
    max_iterations: int

    @property
    def n(self) -> int:
        return len(self.iterations)

    @property
    def censored(self) -> int:
        return sum(i > self.max_iterations for i in self.iterations)

    @property
    def mean(self) -> float:
        return float(np.mean(self.iterations)) if self.iterations else math.nan

    @property
    def sd(self) -> float:
        return float(np.std(self.iterations, ddof=1)) if self.n > 1 else math.nan

    @property
    def median(self) -> float:
        return float(np.median(self.iterations)) if self.iterations else math.nan

    @property
    def worst(self) -> int:
        return max(self.iterations, default=0)

    @property
    def share_within_max(self) -> float:
        return (self.n - self.censored) / self.n if self.n else math.nan

    def worst_text(self) -> str:
        if not self.iterations:
            return "–"
        return f"none within {self.max_iterations}" if self.censored else str(self.worst)


@dataclass
class PairedComparison:
    """Within participants: first-success iteration of condition ``a`` minus ``b``."""

    a: str
    b: str
    differences: list[float]
    wilcoxon_statistic: float | None = None
    p: float | None = None
    rank_biserial: float | None = None
    ci_low: float | None = None
    ci_high: float | None = None

    @property
    def n(self) -> int:
        return len(self.differences)

    @property
    def mean(self) -> float:
        return float(np.mean(self.differences)) if self.differences else math.nan

    @property
    def median(self) -> float:
        return float(np.median(self.differences)) if self.differences else math.nan


@dataclass
class PreviousThrowResult:
    """The previous-throw analysis of one condition: the participants' ratings, and the same
    throws re-rated by the simulated absolute rater and by the relative rater."""

    condition: str
    participants: previous_throw.PreviousThrowSummary
    absolute: previous_throw.PreviousThrowSummary
    relative: previous_throw.PreviousThrowSummary


@dataclass
class Report:
    """Everything ``report.md`` and the figures show."""

    study: results.StudyResults
    params: Any
    runs: list[ReportRun]
    participants: list[Participant]
    first_success: list[FirstSuccess]
    paired: PairedComparison | None
    questionnaire: list[dict[str, Any]]
    previous: list[PreviousThrowResult]
    baseline: results.BaselineTrials | None
    baseline_status: str
    dropped: int = 0
    notes: list[str] = field(default_factory=list)


__all__ = [
    "FirstSuccess",
    "PairedComparison",
    "PreviousThrowResult",
    "RatedThrow",
    "Report",
    "ReportRun",
]
