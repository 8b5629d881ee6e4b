"""The report's figures from a :class:`server.experimenter.report_data.Report`, drawn by
:mod:`study.batch.figures` (the code of ``throwlab reproduce``); see the report module for what
each shows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.experimenter import results
from server.experimenter.report_data import Report
from study.batch import figures
from study.batch.analysis import fit_nakagami

BAND = "± 1 standard error"


def _series(condition: str, curve: results.Curve, what: str) -> figures.Series:
    mean = np.asarray([np.nan if v is None else v for v in curve.mean], dtype=float)
    se = np.asarray([np.nan if v is None else v for v in curve.se], dtype=float)
    n = max(curve.n, default=0)
    label = f"{figures.STYLE.get(condition, ('', '', condition))[2]}, {what} n = {n}"
    return figures.Series(condition, label, mean, mean - se, mean + se)


def _rows(report: Report, name: str) -> dict[str, np.ndarray]:
    length = max([int(report.params.max_iterations)]
                 + [len(r.throws) for r in report.runs if r.run.status == "finished"])
    out = {}
    for cond in report.study.conditions:
        rows = [results.carry_forward(list(r.series(name)), length) for r in report.runs
                if r.run.condition == cond and r.run.status == "finished"]
        out[cond] = np.vstack(rows) if rows else np.empty((0, length))
    return out


def participant_series(report: Report, name: str) -> list[figures.Series]:
    """The participants' mean of ``distance`` or ``reward`` per condition (carried forward)."""
    return [_series(c, results.Curve.of(c, rows), "participants,")
            for c, rows in _rows(report, name).items() if rows.shape[0]]


def baseline_series(report: Report, name: str) -> list[figures.Series]:
    """The simulated raters' mean per condition, weighted by the participants' targets as on
    the dashboard (:func:`server.experimenter.results.baseline_summary`)."""
    base = report.baseline
    if base is None:
        return []
    weights = results.target_weights([r.run for r in report.runs], len(base.targets))
    if name == "distance":
        summary = results.baseline_summary(base, weights)
        return [_series(c["condition"], results.Curve(**c), "simulated,")
                for c in summary["curves"] if c["condition"] in report.study.conditions]
    out = []
    for cond in base.conditions:
        per_target = base.rewards.get(cond)
        if cond not in report.study.conditions or not per_target:
            continue
        rows, w = [], []
        for ti, trials in enumerate(per_target):
            for row in trials:
                rows.append(row)
                w.append(weights[ti] / max(1, len(trials)) if ti < len(weights) else 0.0)
        warr = np.asarray(w)
        curve = results.Curve.of(cond, np.asarray(rows)[warr > 0], warr[warr > 0])
        out.append(_series(cond, curve, "simulated,"))
    return out


def first_success_bars(report: Report) -> list[figures.FirstHitBar]:
    """Per condition the simulated (shaded) and the participants' (white) bar."""
    bars = []
    base = report.baseline
    weights = (results.target_weights([r.run for r in report.runs], len(base.targets))
               if base is not None else [])
    for fs in report.first_success:
        if base is not None and fs.condition in base.first_success:
            cap = base.iterations + 1
            sim = [s or cap for ti, ts in enumerate(base.first_success[fs.condition])
                   if ti < len(weights) and weights[ti] > 0 for s in ts]
            if sim:
                bars.append(_bar(fs.condition, "simulated", sim, base.iterations, True))
        if fs.iterations:
            bars.append(_bar(fs.condition, "participants", fs.iterations, fs.max_iterations,
                             False))
    return bars


def _bar(condition: str, who: str, iterations: list[int], max_iterations: int, shaded: bool
         ) -> figures.FirstHitBar:
    arr = np.asarray(iterations, dtype=float)
    fit = fit_nakagami(arr)
    name = figures.STYLE.get(condition, ("", "", condition))[2].split(" (")[0]
    return figures.FirstHitBar(
        condition, f"{name}\n{who}\n(n = {arr.size})", float(arr.mean()),
        fit.sd if fit else 0.0, int(arr.max()), int((arr > max_iterations).sum()),
        max_iterations, shaded)


def participant_panels(report: Report) -> list[tuple[str, list[figures.ParticipantRun]]]:
    """One panel per counted participant with runs: their runs in the order rated."""
    by_p: dict[int, list[figures.ParticipantRun]] = {}
    for r in report.runs:
        if r.throws:
            by_p.setdefault(r.run.participant_id, []).append(figures.ParticipantRun(
                r.run.condition, r.series("distance"), r.series("reward")))
    names = {p.id: p.external_id or f"#{p.id}" for p in report.participants}
    return [(f"{names.get(pid, pid)} ({pid})", runs) for pid, runs in by_p.items()]


def write_report_figures(report: Report, out_dir: Path) -> list[Path]:
    """The four figures as PNG and SVG; returns the paths."""
    simulated_title = ("Simulated raters" if report.baseline is not None
                       else f"Simulated raters (baseline {report.baseline_status})")
    radius = report.study.target_radius
    paths = figures.save_figure(figures.comparison_figure(
        [(simulated_title, baseline_series(report, "distance")),
         ("Participants", participant_series(report, "distance"))],
        title=f"Mean distance from the target ({BAND})", ylabel="mean distance (cm)",
        scale=100, target_radius=radius), out_dir, "fig2_distance")
    reward_sim = baseline_series(report, "reward")
    if report.baseline is not None and not reward_sim:
        simulated_title += " (no rewards in this baseline)"
    paths += figures.save_figure(figures.comparison_figure(
        [(simulated_title, reward_sim),
         ("Participants", participant_series(report, "reward"))],
        title=f"Mean reward of the rated throws, |r| for signed labels ({BAND})",
        ylabel="mean reward r (dimensionless)", ylim=(0, 1.05)), out_dir, "fig3_reward")
    paths += figures.save_figure(figures.first_hit_comparison(first_success_bars(report)),
                                 out_dir, "fig5_first_success")
    paths += figures.save_figure(figures.participants_figure(participant_panels(report),
                                                             radius), out_dir, "participants")
    return paths
