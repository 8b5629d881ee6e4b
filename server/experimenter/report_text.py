"""``report.md``: a :class:`server.experimenter.report_data.Report` in words and tables."""

from __future__ import annotations

import math
from typing import Any

from server.experimenter.report_data import PairedComparison, Report
from study import previous_throw


def _f(x: float | None, digits: int = 1) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _p(p: float | None) -> str:
    if p is None:
        return "–"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def participants_md(report: Report) -> str:
    people = report.participants
    done = sum(p.phase == "done" for p in people)
    other = len(people) - done - report.dropped
    return (f"{len(people)} participants counted (test, excluded and withdrawn participants are "
            f"left out where the study marks them): {done} finished, {report.dropped} dropped "
            f"out, {other} not finished (in progress or left without being marked a dropout). "
            f"{report.study.runs_finished} finished runs enter the statistics "
            f"(configuration version {report.study.config_version}).")


def first_success_md(report: Report) -> str:
    rows = ["| condition | runs | first success mean ± sd | median | worst | "
            "success within the maximum |", "|---|---|---|---|---|---|"]
    for fs in report.first_success:
        censored = f" ({fs.censored} censored)" if fs.censored else ""
        rows.append(f"| {fs.condition} | {fs.n} | {_f(fs.mean)} ± {_f(fs.sd)}{censored} | "
                    f"{_f(fs.median)} | {fs.worst_text()} | "
                    f"{_f(100 * fs.share_within_max, 0)} % |")
    return "\n".join(rows)


def paired_md(c: PairedComparison | None) -> str:
    if c is None:
        return "Only with exactly two conditions."
    if c.n == 0:
        return "No participant finished both conditions."
    ci = (f"[{_f(c.ci_low)}, {_f(c.ci_high)}]" if c.ci_low is not None
          else "– (too few distinct differences)")
    return (f"First-success iteration {c.a} − {c.b} within the {c.n} participants who finished "
            f"both: mean difference {_f(c.mean)} (median {_f(c.median)}), 95 % bootstrap "
            f"interval of the mean {ci}; Wilcoxon signed-rank W = {_f(c.wilcoxon_statistic)}, "
            f"p = {_p(c.p)}; rank-biserial correlation r = {_f(c.rank_biserial, 2)} "
            f"(+1: {c.a} always later, −1: always earlier). Runs without a success count as "
            f"maximum + 1. With few participants these numbers are descriptive.")


def order_md(report: Report) -> str:
    rows = ["| condition | rated | runs | success rate | iterations to success median (mean) |",
            "|---|---|---|---|---|"]
    for o in report.study.order:
        its = o["iterations_to_success"]
        rate = o["success_rate"]
        rows.append(f"| {o['condition']} | {'first' if o['position'] == 0 else 'second'} | "
                    f"{o['runs']} | {_f(None if rate is None else 100 * rate, 0)} % | "
                    f"{_f(its['median'])} ({_f(its['mean'])}) |")
    tests = [f"- {t['condition']}: {t['test']}: n = {t['n_first']} / {t['n_second']}, "
             f"p = {_p(t['p'])}" for t in report.study.order_tests]
    return "\n".join(rows) + "\n\n" + ("\n".join(tests) if tests else "")


def questionnaire_md(items: list[dict[str, Any]]) -> str:
    if not items:
        return "The study has no questionnaire."
    out = []
    for q in items:
        head = f"- **{q['id']}** ({q['kind']}) {q['text']}: {q['n']} answers"
        if q["kind"] == "scale" and q["n"]:
            counts = ", ".join(f"{k}: {v}" for k, v in q["counts"].items())
            head += f"; mean {_f(q['mean'], 2)}, median {_f(q['median'])}; {counts}"
        elif q["counts"]:
            shown = list(q["counts"].items())[:10]
            head += "; " + "; ".join(f"“{k}” × {v}" for k, v in shown)
            if len(q["counts"]) > 10:
                head += f"; and {len(q['counts']) - 10} more"
        out.append(head)
    return "\n".join(out)


def _summary_row(who: str, s: previous_throw.PreviousThrowSummary) -> str:
    return (f"| {s.condition} | {who} | {s.fitted} of {s.runs} | {s.significant} | "
            f"{_f(s.median_beta_distance, 2)} | {_f(s.median_beta_change, 2)} | "
            f"{_p(s.fisher_p)} | {s.verdict()} |")


def previous_md(report: Report) -> str:
    rows = ["| condition | ratings by | runs modelled | runs with one-sided p < 0.05 | "
            "median β distance | median β change | Fisher p | verdict |",
            "|---|---|---|---|---|---|---|---|"]
    for r in report.previous:
        rows.append(_summary_row("**participants**", r.participants))
        rows.append(_summary_row("simulated absolute rater, same throws", r.absolute))
        rows.append(_summary_row("simulated relative rater, same throws", r.relative))
    findings = []
    for r in report.previous:
        findings.append(
            f"- {r.condition}: participants: **{r.participants.verdict()}**; calibration on "
            f"their throws: absolute rater {r.absolute.verdict()}, relative rater "
            f"{r.relative.verdict()}.")
    return "\n".join([
        "The paper explains its human result by people rating each throw against the previous "
        "one. Model, per run: an ordinal logit (proportional odds) of the rating's grade (stars "
        "1–5; signed buttons by quality: too short / too long 1, short / long 2) on the throw's "
        "distance d_t and the previous throw's grade (a rater who merely anchors on the last "
        "rating is no gradient), against the same model with the change Δ_t = d_t − d_{t−1} "
        "added (as its part the other two predictors do not explain linearly, so that the ridge "
        "cannot favour it); predictors standardised within the run, a ridge of "
        f"{previous_throw.RIDGE:g} on the slopes; hits are not modelled (every rater calls a hit "
        "by the target's rim, without noise). Does the change add? A likelihood-ratio test per "
        f"run (χ², 1 df; runs with at least {previous_throw.MIN_THROWS} modelled throws and two "
        "grades), one-sided in the direction the explanation predicts (β change < 0: a throw "
        "that got worse than the previous one is rated lower than its distance alone "
        "predicts), combined over runs by Fisher's method; the verdict is \"effect\" when "
        f"Fisher's p < {previous_throw.ALPHA:g}. β are per standard deviation. Measured on "
        "simulated learning runs rated by absolute raters (no effect by construction), the "
        "per-run test is conservative (p < 0.05 in 1–2 % of the runs) and the verdict \"effect\" "
        "came out in at most 0.1 % of simulated null studies of 6 to 96 participants; on relative "
        "raters' runs p < 0.05 in 66–78 % (study/previous_throw.py). The calibration "
        "rows rate the very same throws again with the "
        "configuration's simulated raters: what no effect (absolute rater) and an effect "
        "(relative rater) look like here.",
        "",
        "\n".join(rows),
        "",
        "\n".join(findings),
    ])


def render_report(report: Report) -> str:
    """The whole ``report.md``."""
    s = report.study
    baseline = ("the simulated raters of this configuration (batch runner, "
                f"{report.baseline.physics} physics, {report.baseline.trials_per_target} trials "
                "per target, weighted by the participants' targets)"
                if report.baseline is not None else f"not available ({report.baseline_status})")
    return "\n".join([
        f"# Study report: {s.title} (`{s.slug}`)",
        "",
        "Generated by `throwlab report`. The paper: Lončarević et al., *Replacing reward "
        "function with user feedback*, Figs. 2, 3 and 5.",
        "",
        "## Participants",
        "",
        participants_md(report),
        "",
        "## Figures",
        "",
        f"Baseline: {baseline}. Curves carry a run's last value forward after its success "
        "rating; bands are ± one standard error.",
        "",
        "- Fig. 2, mean distance to the target: ![](fig2_distance.png)",
        "- Fig. 3, mean reward of the rated throws: ![](fig3_reward.png)",
        "- Fig. 5, first success (shaded simulated, white participants): "
        "![](fig5_first_success.png)",
        "- Each participant: ![](participants.png)",
        "",
        "Every figure is also an SVG of the same name.",
        "",
        "## First success per condition",
        "",
        "First success: the iteration of the rating 5★ / hit; runs without one are censored at "
        "the maximum + 1 (mean, sd and median are then lower bounds).",
        "",
        first_success_md(report),
        "",
        "## Within participants",
        "",
        paired_md(report.paired),
        "",
        "## Condition order",
        "",
        order_md(report),
        "",
        "## Questionnaire",
        "",
        questionnaire_md(report.questionnaire),
        "",
        "## Do people rate against the previous throw?",
        "",
        previous_md(report),
        "",
    ])
