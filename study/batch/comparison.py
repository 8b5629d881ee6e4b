"""Learners compared: the ``summary.md`` section of a run with ``--learners`` (learners ×
conditions).

Every learner ran the same trials (thrower, limits, raters and trial seeds: the same raters'
noise). Per learner and condition: the share of trials that hit within the run, the mean and
median first hit with bootstrap 95 % intervals (:func:`scipy.stats.bootstrap`, percentile
method, a fixed seed; a trial that never hit counts as iterations + 1, so misses count), the
worst trial, the never-hit trials per target, the executed and the mean-policy distance at 30,
60 and 120 throws, and the mean first hit as a ratio to exact-PoWER's and to the same learner's
exact condition.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from study.batch.analysis import RewardSummary, summarise
from study.batch.table import ThrowTable
from study.learners import DEFAULT_KIND

CHECKPOINTS = (30, 60, 120)
"""Iterations at which the distances are tabled."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261224


@dataclass(frozen=True)
class Interval:
    """A statistic and its bootstrap 95 % interval."""

    value: float
    low: float
    high: float

    def text(self, digits: int = 1) -> str:
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def interval(values: np.ndarray, statistic: str) -> Interval:
    """The mean or median of ``values`` with its bootstrap 95 % interval (a constant sample's
    interval is the value itself)."""
    from scipy import stats

    fn = np.mean if statistic == "mean" else np.median
    value = float(fn(values))
    if values.size < 2 or np.all(values == values[0]):
        return Interval(value, value, value)
    res = stats.bootstrap((values,), fn, confidence_level=0.95, n_resamples=BOOTSTRAP_RESAMPLES,
                          method="percentile", vectorized=True,
                          rng=np.random.default_rng(BOOTSTRAP_SEED))
    ci = res.confidence_interval
    return Interval(value, float(ci.low), float(ci.high))


@dataclass(frozen=True)
class Row:
    """One learner in one condition."""

    learner: str
    summary: RewardSummary
    mean: Interval
    median: Interval
    never_per_target: tuple[int, ...]

    @property
    def condition(self) -> str:
        return self.summary.reward


def rows(table: ThrowTable, conditions: Sequence[str]) -> list[Row]:
    """Every learner × condition of the table (learners in the table's order)."""
    out = []
    for learner in table.learners:
        for s in summarise(table.of_learner(learner), conditions):
            first = s.first_hit.astype(float)
            shares = list(s.per_target_hit_share.values())
            per_target = s.n_trials / max(1, len(shares))
            never = tuple(int(round((1.0 - share) * per_target)) for share in shares)
            out.append(Row(learner, s, interval(first, "mean"), interval(first, "median"),
                           never))
    return out


def _ratio(a: float, b: float | None) -> str:
    return "–" if b is None or not b or math.isnan(b) else f"{a / b:.2f}"


def render(table: ThrowTable, conditions: Sequence[str]) -> str:
    """The ``summary.md`` section comparing the learners."""
    rs = rows(table, conditions)
    exact = {r.learner: r.mean.value for r in rs if r.condition == "exact"}
    power_exact = exact.get(DEFAULT_KIND)
    n_iter = rs[0].summary.iterations if rs else 0
    head = ["learner", "condition", f"hit within {n_iter}", "mean first hit [95 % CI]",
            "median [95 % CI]", "worst", "never hit per target",
            *[f"distance @{c} (m)" for c in CHECKPOINTS if c <= n_iter],
            *[f"policy @{c} (m)" for c in CHECKPOINTS if c <= n_iter],
            "÷ exact-PoWER", "÷ own exact"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rs:
        s = r.summary
        cells = [r.learner, r.condition, f"{100 * s.hit_share:.1f} %", r.mean.text(),
                 r.median.text(), s.worst_text(), " ".join(map(str, r.never_per_target)),
                 *[f"{s.distance_at(c):.3f}" for c in CHECKPOINTS if c <= n_iter],
                 *[f"{s.policy_distance_at(c):.3f}" for c in CHECKPOINTS if c <= n_iter],
                 _ratio(r.mean.value, power_exact), _ratio(r.mean.value, exact.get(r.learner))]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join([
        "## Learners compared",
        "",
        "Every learner threw the same trials: the same thrower, limits, raters and trial seeds "
        "(so the same raters' noise). First hits count a trial that never hit as "
        f"{n_iter + 1}; intervals are bootstrap 95 % intervals ({BOOTSTRAP_RESAMPLES} "
        "resamples, percentile). Never hit per target: trials without a hit at each target, "
        "nearest first. Distances: the mean distance of the executed throws and of the mean "
        "policy (PoWER's θ_m without exploration; a learner that does not explore throws its "
        "policy) from the target. Ratios: mean first hit over exact-PoWER's and over the same "
        "learner's exact condition.",
        "",
        *lines,
        "",
    ])
