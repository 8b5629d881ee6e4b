"""A study's report: the paper's Figs. 2, 3 and 5 from the participants' data beside the
simulated-rater baseline, one panel per participant, and ``report.md`` (``throwlab report``, the
dashboard's report download).

Who counts
    :func:`counted_participants` is the one place that selects the participants of a report:
    those on the configuration version reported, without test, excluded or withdrawn ones (where
    the participant table has those flags). Their finished runs enter the curves and statistics,
    as on the results page (:mod:`server.experimenter.results`, whose run reading, curves,
    condition-order tests and baseline this module reuses).

Figures (drawn by :mod:`study.batch.figures`, the code of ``throwlab reproduce``)
    - ``fig2_distance``: mean distance to the target against iteration per condition, simulated
      raters (left) and participants (right), each with a band of ± one standard error; after a
      run's success rating its last distance is carried forward (as on the dashboard).
    - ``fig3_reward``: mean reward of the rated throws (|r| for signed labels), carried forward
      the same way.
    - ``fig5_first_success``: per condition the mean first-success iteration (the rating 5★ /
      hit) with the standard deviation of a Nakagami fit, and the worst case; simulated bars
      shaded, participants' white; runs without a success count as maximum + 1 (censored).
    - ``participants``: one small panel per participant.

Statistics in ``report.md``
    First success per condition (mean ± sd, median, worst, share of runs with a success within
    the maximum; censored at maximum + 1); within participants who finished both conditions the
    Wilcoxon signed-rank test (``scipy.stats.wilcoxon``) of the difference in first-success
    iteration, the matched-pairs rank-biserial correlation as its effect size
    (``(W⁺ − W⁻) / (W⁺ + W⁻)``, zero differences dropped as the test drops them) and a 95 %
    bootstrap percentile interval of the mean difference (``scipy.stats.bootstrap``, seeded);
    condition order; the questionnaire item by item; and the previous-throw analysis
    (:mod:`study.previous_throw`) on the participants' ratings and, for calibration, on the same
    throws re-rated by the configuration's simulated absolute raters and relative rater.
"""

from __future__ import annotations

import io
import math
import threading
import zipfile
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel
from pydantic import Field as PydanticField
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.core.models import Participant, Study, StudyConfigVersion, Throw
from server.experimenter import results
from server.experimenter.report_data import (
    FirstSuccess,
    PairedComparison,
    PreviousThrowResult,
    RatedThrow,
    Report,
    ReportRun,
)
from study import previous_throw
from study.atomicfile import atomic_write_text

if TYPE_CHECKING:
    from server.core.studyconfig import StudyParams

BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
CALIBRATION_SEED = 0
"""Seeds of the bootstrap interval and of the simulated raters that re-rate the throws."""

FIGURE_NAMES = ("fig2_distance", "fig3_reward", "fig5_first_success", "participants")

_DRAWING = threading.Lock()


# ------------------------------------------------------------------------------- reading


def counted_participants(session: Session, config: StudyConfigVersion) -> list[Participant]:
    """The participants a report counts: on ``config``, neither test, excluded nor withdrawn
    (the dashboard's results count the same ones: :func:`results.in_results`)."""
    query = select(Participant).where(Participant.config_id == config.id, results.in_results())
    return list(session.scalars(query.order_by(Participant.id)))


def load_report_runs(session: Session, config: StudyConfigVersion, counted: set[int]
                     ) -> list[ReportRun]:
    """The runs of the ``counted`` participants (ids) with their rated throws."""
    runs = [r for r in results.load_runs(session, config) if r.participant_id in counted]
    if not runs:
        return []
    by_run: dict[int, dict[int, RatedThrow]] = {r.run_id: {} for r in runs}
    for row in session.execute(
        select(Throw.run_id, Throw.iteration, Throw.distance, Throw.signed_error,
               Throw.lateral_error, Throw.label, Throw.reward)
        .where(Throw.run_id.in_(list(by_run)), Throw.kind.in_(results.SHOWN_KINDS),
               Throw.rated_at.is_not(None))
        .order_by(Throw.run_id, Throw.iteration, Throw.attempt)
    ):
        by_run[row.run_id][row.iteration] = RatedThrow(
            iteration=row.iteration, distance=_num(row.distance),
            signed_error=_num(row.signed_error), lateral_error=_num(row.lateral_error),
            label=row.label, reward=abs(_num(row.reward)))
    return [ReportRun(r, [by_run[r.run_id][i] for i in sorted(by_run[r.run_id])]) for r in runs]


def _num(value: float | None) -> float:
    return math.nan if value is None else float(value)


# --------------------------------------------------------------------------- statistics


def first_success(condition: str, runs: Sequence[results.RunData], max_iterations: int
                  ) -> FirstSuccess:
    """First-success iterations of a condition's finished runs (no success: maximum + 1)."""
    return FirstSuccess(condition, [r.first_success_iteration or max_iterations + 1
                                    for r in runs if r.status == "finished"
                                    and r.condition == condition], max_iterations)


def paired_comparison(a: str, b: str, pairs: Sequence[tuple[float, float]]) -> PairedComparison:
    """Wilcoxon signed-rank test, rank-biserial effect size and a bootstrap interval of the
    mean difference of ``(a, b)`` pairs (see the module docstring); ``None`` where a statistic
    cannot be computed (fewer than two pairs, or every difference zero)."""
    from scipy import stats

    diffs = [float(x - y) for x, y in pairs]
    out = PairedComparison(a, b, diffs)
    nonzero = np.asarray([d for d in diffs if d != 0])
    if len(diffs) < 2 or nonzero.size == 0:
        return out
    ranks = stats.rankdata(np.abs(nonzero))
    plus, minus = float(ranks[nonzero > 0].sum()), float(ranks[nonzero < 0].sum())
    out.rank_biserial = (plus - minus) / (plus + minus)
    test = stats.wilcoxon(diffs)
    out.wilcoxon_statistic = float(test.statistic)
    out.p = float(test.pvalue) if math.isfinite(float(test.pvalue)) else None
    if len(set(diffs)) > 1:
        boot = stats.bootstrap((np.asarray(diffs),), np.mean, n_resamples=BOOTSTRAP_RESAMPLES,
                               confidence_level=0.95, method="percentile",
                               random_state=np.random.default_rng(BOOTSTRAP_SEED))
        out.ci_low = float(boot.confidence_interval.low)
        out.ci_high = float(boot.confidence_interval.high)
    return out


def questionnaire_summary(questions: Sequence[Any], answers: Sequence[dict[str, Any] | None]
                          ) -> list[dict[str, Any]]:
    """Per question: how many answered and, by kind, the mean / median and counts (scale), the
    counts (choice) or the distinct answers (text)."""
    out = []
    for q in questions:
        given = [a[q.id] for a in answers if a and a.get(q.id) not in (None, "")]
        item: dict[str, Any] = {"id": q.id, "text": q.text, "kind": q.kind, "n": len(given)}
        if q.kind == "scale":
            values = [float(v) for v in given if _is_number(v)]
            item["mean"] = float(np.mean(values)) if values else None
            item["median"] = float(np.median(values)) if values else None
            item["counts"] = dict(sorted(Counter(int(v) for v in values).items()))
        elif q.kind == "choice":
            item["counts"] = dict(Counter(str(v) for v in given).most_common())
        else:
            item["counts"] = dict(Counter(str(v).strip() for v in given).most_common())
        out.append(item)
    return out


def _is_number(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


# ---------------------------------------------------------------- the previous throw


def run_fit(run: ReportRun, labels: Sequence[str | None] | None = None
            ) -> previous_throw.RunFit | None:
    """The previous-throw model of one run, on its own labels or on ``labels``."""
    cond = run.run.condition
    given = labels if labels is not None else [t.label for t in run.throws]
    return previous_throw.fit_run(run.series("distance"),
                                  [previous_throw.grade(cond, lab) for lab in given],
                                  previous_throw.HIT_GRADE.get(cond))


def previous_throw_analysis(runs: Sequence[ReportRun], conditions: Sequence[str],
                            params: StudyParams) -> list[PreviousThrowResult]:
    """Per condition with grades (unsigned, signed): see :class:`PreviousThrowResult`."""
    out = []
    for cond in conditions:
        if cond not in previous_throw.GRADES:
            continue
        mine = [r for r in runs if r.run.condition == cond and r.run.status == "finished"]
        own: list[previous_throw.RunFit | None] = []
        absolute: list[previous_throw.RunFit | None] = []
        relative: list[previous_throw.RunFit | None] = []
        for k, r in enumerate(mine):
            own.append(run_fit(r))
            signed, lateral = r.series("signed_error"), r.series("lateral_error")
            seed = CALIBRATION_SEED * 1_000_003 + k
            for fits, rater in (
                    (absolute, params.config.rater(cond, seed)),
                    (relative, params.config.rater(cond, seed, relative=True))):
                fits.append(run_fit(r, previous_throw.rerate(rater, signed, lateral)))
        out.append(PreviousThrowResult(
            cond, previous_throw.summarise_fits(cond, own),
            previous_throw.summarise_fits(cond, absolute),
            previous_throw.summarise_fits(cond, relative)))
    return out


# ----------------------------------------------------------------------------- the report


def build_report(session: Session, study: Study, cache: results.BaselineCache | None, *,
                 config_version: int | None = None, wait_for_baseline: float | None = None
                 ) -> Report:
    """Read and analyse a study (``wait_for_baseline``: seconds to wait for the baseline to be
    computed; ``None`` takes it only if it is ready)."""
    from server.core.studyconfig import study_params
    from study.rewards import HIT_LABELS

    res = results.study_results(session, study, None, config_version)
    config = next(v for v in results.config_versions(session, study)
                  if v.version == res.config_version)
    params = study_params(config.id, config.toml)
    people = counted_participants(session, config)
    ids = {p.id for p in people}
    runs = load_report_runs(session, config, ids)
    plain = [r.run for r in runs]
    res = results.summarise_study(
        study.slug, study.title, config.version, res.config_versions, params, plain,
        len(people), sum(p.phase == "done" for p in people))
    conditions = list(params.conditions)
    firsts = [first_success(c, plain, int(params.max_iterations)) for c in conditions]
    paired = None
    if len(conditions) == 2:
        a, b = conditions
        by_p: dict[int, dict[str, results.RunData]] = {}
        for r in plain:
            if r.status == "finished":
                by_p.setdefault(r.participant_id, {})[r.condition] = r
        cap = int(params.max_iterations) + 1
        pairs = [(float(d[a].first_success_iteration or cap),
                  float(d[b].first_success_iteration or cap))
                 for d in by_p.values() if a in d and b in d]
        paired = paired_comparison(a, b, pairs)
    baseline, status = None, "off"
    if cache is not None:
        labels = {c: HIT_LABELS[c] for c in conditions if c in HIT_LABELS}
        if wait_for_baseline is not None:
            baseline, status = cache.wait(params.config, labels, wait_for_baseline), "ready"
        else:
            status, baseline = cache.get(params.config, labels)
    return Report(
        study=res, params=params, runs=runs, participants=people, first_success=firsts,
        paired=paired,
        questionnaire=questionnaire_summary(params.questions, [p.questionnaire for p in people]),
        previous=previous_throw_analysis(runs, conditions, params),
        baseline=baseline, baseline_status=status,
        dropped=sum(getattr(p, "dropped_at", None) is not None for p in people),
    )


def write_report(report: Report, out_dir: Path) -> list[Path]:
    """Write the figures (PNG and SVG) and ``report.md`` into ``out_dir``; returns the paths."""
    # the writers import matplotlib: only when a report is written
    from server.experimenter.report_figures import write_report_figures
    from server.experimenter.report_text import render_report

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = write_report_figures(report, out_dir)
    md = out_dir / "report.md"
    atomic_write_text(md, render_report(report))
    return [*paths, md]


class ReportFiles(BaseModel):
    """What the dashboard's report holds: the files written and the baseline used."""

    slug: str
    files: list[str]
    figures: list[str] = PydanticField(description="The PNG figures, in the report's order.")
    baseline_status: str


def report_folder(data_dir: Path, slug: str) -> Path:
    """Where the dashboard keeps a study's latest report."""
    return data_dir / "reports" / slug


def make_study_report(session: Session, study: Study, cache: results.BaselineCache | None,
                      data_dir: Path) -> ReportFiles:
    """The dashboard's report: built with the baseline if it is ready (never waiting for it),
    written to :func:`report_folder`."""
    report = build_report(session, study, cache)
    folder = report_folder(data_dir, study.slug)
    stamp_path = folder / ".data-stamp"
    stamp = _data_stamp(session, study, report)
    names = [f"{n}.{x}" for n in FIGURE_NAMES for x in ("png", "svg")] + ["report.md"]
    unchanged = (stamp_path.is_file() and stamp_path.read_text() == stamp
                 and all((folder / n).is_file() for n in names))
    if not unchanged:  # the same data draw the same figures: keep the ones drawn
        with _DRAWING:  # matplotlib's pyplot is not thread-safe; routes run in a thread pool
            write_report(report, folder)
            atomic_write_text(stamp_path, stamp)
    return ReportFiles(slug=study.slug, files=sorted(names),
                       figures=[f"{n}.png" for n in FIGURE_NAMES],
                       baseline_status=report.baseline_status)


def _data_stamp(session: Session, study: Study, report: Report) -> str:
    """What the report depends on: the participants counted, their rated throws, the
    configuration version and the baseline."""
    ids = sorted(p.id for p in report.participants)
    rated = session.execute(
        select(func.count(Throw.id), func.max(Throw.id))
        .where(Throw.run_id.in_([r.run.run_id for r in report.runs] or [-1]),
               Throw.rated_at.is_not(None))).one()
    phases = sorted((p.id, p.phase, str(p.questionnaire)) for p in report.participants)
    base = report.baseline.fingerprint if report.baseline is not None else report.baseline_status
    return repr((study.id, report.study.config_version, ids, tuple(rated), phases, base))


def zip_folder(folder: Path) -> bytes:
    """The files of ``folder`` (not recursive) as a zip, names sorted."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(folder.iterdir()):
            if path.is_file() and not path.name.startswith("."):
                z.write(path, path.name)
    return buf.getvalue()


__all__ = [
    "FIGURE_NAMES",
    "FirstSuccess",
    "PairedComparison",
    "PreviousThrowResult",
    "Report",
    "ReportFiles",
    "ReportRun",
    "build_report",
    "counted_participants",
    "first_success",
    "paired_comparison",
    "previous_throw_analysis",
    "make_study_report",
    "questionnaire_summary",
    "report_folder",
    "write_report",
    "zip_folder",
]
