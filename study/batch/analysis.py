"""Summary statistics of a batch run, the Nakagami fit of Fig. 5, and ``summary.md``.

Definitions used throughout (and printed in ``summary.md``):

- *Distance*: Euclidean distance (m) in the target plane between the ball's landing point and
  the target centre; a *hit* is a distance within the target radius (the true outcome, not the
  rater's opinion). Infeasible throws (trajectory outside the joint or speed limits) are not
  executed: they have no landing and no distance and are left out of the means (their share is
  reported).
- *First-hit iteration*: the 1-based iteration of a trial's first hit. A trial that never hits
  within the maximum number of iterations ``N`` is *censored*: it counts as ``N + 1`` in the
  mean, standard deviation, median and Nakagami fit (so those are lower bounds when anything is
  censored), and the number of censored trials is reported beside them. The worst case is then
  "not hit within N".
- *Nakagami fit* (paper Fig. 5): ``scipy.stats.nakagami.fit(first_hits, floc=0)``; the bar is the
  sample mean, its whisker the standard deviation of the fitted distribution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from study.batch.settings import PAPER_CONDITIONS
from study.batch.table import ThrowTable
from study.raters import CONDITIONS

CHECKPOINTS = (10, 30, 60, 120)
"""Iterations at which ``summary.md`` reports the mean distance."""

ALMOST_AS_GOOD = 1.5
"""A reduced reward is "almost as good" as exact if its mean first-hit iteration is at most this
factor times exact's (our reading of the paper's phrase; the factor itself is always printed)."""

CONVERGED = 0.25
"""A reward "converges" if the mean distance over its last 10 % of iterations is at most this
fraction of the mean distance of the first throw (and below the mean of the first 10 %)."""


CLOSE_CALL = 0.05
"""A convergence ratio this close to :data:`CONVERGED` is reported as not settled by one seed."""


@dataclass
class NakagamiFit:
    nu: float
    scale: float
    mean: float
    sd: float


@dataclass
class RewardSummary:
    """Statistics of one reward type over all its trials."""

    reward: str
    n_trials: int
    iterations: int
    first_hit: np.ndarray  # per trial, censored at iterations + 1
    hit_within_max: np.ndarray  # per trial, bool
    mean_distance: np.ndarray  # per iteration (m)
    q25_distance: np.ndarray
    q75_distance: np.ndarray
    mean_reward: np.ndarray  # per iteration; |r| for signed labels
    infeasible_share: float
    policy_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per iteration, the mean distance of the mean policy: where the noise-free rollout of the
    mean θ_m each throw was drawn around lands (m). The executed throws add PoWER's exploration
    to it."""
    nakagami: NakagamiFit | None = None
    per_target_mean_first_hit: dict[float, float] = field(default_factory=dict)
    per_target_hit_share: dict[float, float] = field(default_factory=dict)
    rejected_share: float = 0.0
    """Share of all proposals the thrower rejected (beyond the joint position or speed limits,
    or not coming down) and re-proposed: what the re-proposal policy hides from
    :attr:`infeasible_share` (iterations in which nothing at all could be thrown)."""
    flat_shorter: int = 0
    """Of the :attr:`flat_trials`, how many ended with a mean policy that throws shorter than it
    did at the first iteration (with tied rewards PoWER's mean should wander either way; see
    :func:`limits_markdown`)."""
    flat_trials: int = 0
    """Trials rated with the lowest grade only, from the first throw to the last (1★ every time,
    or too short every time, or too long every time): the rater never told the learner anything
    but "far off", so every throw tied and the mean could only wander."""

    @property
    def n_hit(self) -> int:
        return int(self.hit_within_max.sum())

    @property
    def n_censored(self) -> int:
        return self.n_trials - self.n_hit

    @property
    def hit_share(self) -> float:
        return self.n_hit / self.n_trials if self.n_trials else math.nan

    @property
    def mean_first_hit(self) -> float:
        return float(np.mean(self.first_hit))

    @property
    def sd_first_hit(self) -> float:
        return float(np.std(self.first_hit, ddof=1)) if self.n_trials > 1 else 0.0

    @property
    def median_first_hit(self) -> float:
        return float(np.median(self.first_hit))

    @property
    def p95_first_hit(self) -> float:
        return float(np.percentile(self.first_hit, 95))

    @property
    def worst_first_hit(self) -> int:
        """Largest first-hit iteration (``iterations + 1`` if some trial never hit)."""
        return int(np.max(self.first_hit))

    def worst_text(self) -> str:
        if self.n_censored:
            return f"not hit within {self.iterations}"
        return str(self.worst_first_hit)

    def distance_at(self, iteration: int) -> float:
        """Mean distance (m) at a 1-based iteration (NaN beyond the run)."""
        if iteration > self.iterations:
            return math.nan
        return float(self.mean_distance[iteration - 1])

    def policy_distance_at(self, iteration: int) -> float:
        """Mean distance (m) of the mean policy at a 1-based iteration (NaN beyond the run)."""
        if iteration > self.iterations or iteration > len(self.policy_distance):
            return math.nan
        return float(self.policy_distance[iteration - 1])

    def convergence_ratio(self, policy: bool = False) -> float:
        """The late mean distance over the first throw's (:meth:`converged` holds at most
        :data:`CONVERGED`)."""
        curve = self.policy_distance if policy else self.mean_distance
        if curve.size == 0 or not curve[0] > 0:
            return math.nan
        return float(np.nanmean(curve[-max(1, self.iterations // 10):])) / float(curve[0])

    def converged(self, policy: bool = False) -> bool:
        """Whether the mean distance over the last 10 % of iterations is at most
        :data:`CONVERGED` × the first throw's and below the first 10 %'s: of the executed throws,
        or (``policy``) of the mean policy."""
        curve = self.policy_distance if policy else self.mean_distance
        if curve.size == 0:
            return False
        n = self.iterations
        tail = max(1, n // 10)
        first = curve[0]
        late = float(np.nanmean(curve[-tail:]))
        early = float(np.nanmean(curve[:tail]))
        return bool(late <= CONVERGED * first and late < early)


def fit_nakagami(first_hits: np.ndarray) -> NakagamiFit | None:
    """Nakagami fit with the location fixed at 0; ``None`` if the data cannot be fitted."""
    data = np.asarray(first_hits, dtype=float)
    if data.size < 2 or np.all(data == data[0]):
        return None
    try:
        nu, _, scale = stats.nakagami.fit(data, floc=0)
    except (ValueError, RuntimeError, FloatingPointError):
        return None
    if not (np.isfinite(nu) and np.isfinite(scale)) or nu <= 0 or scale <= 0:
        return None
    dist = stats.nakagami(nu, loc=0, scale=scale)
    return NakagamiFit(float(nu), float(scale), float(dist.mean()), float(dist.std()))


def summarise(table: ThrowTable, rewards: Sequence[str] | None = None) -> list[RewardSummary]:
    """One :class:`RewardSummary` per reward type present in ``table`` (paper order)."""
    present = set(table["condition"].tolist())
    order = [r for r in (rewards or CONDITIONS) if r in present]
    return [summarise_reward(table, r) for r in order]


def summarise_reward(table: ThrowTable, reward: str) -> RewardSummary:
    mask = table["condition"] == reward
    trials = np.stack([table["target_index"][mask], table["trial"][mask]], axis=1)
    iteration = table["iteration"][mask]
    n_iter = int(iteration.max())
    # rows are sorted by (target, trial, iteration) within a reward type
    uniq, inverse = np.unique(trials, axis=0, return_inverse=True)
    n_trials = len(uniq)
    shape = (n_trials, n_iter)

    def grid(name: str, fill: float | bool = np.nan) -> np.ndarray:
        g = np.full(shape, fill, dtype=np.asarray(fill).dtype if isinstance(fill, bool) else float)
        g[inverse.ravel(), iteration - 1] = table[name][mask]
        return g

    distance = grid("distance")
    policy = grid("mean_distance")
    reward_value = grid("reward")
    hit = grid("hit", False)
    feasible = grid("feasible", False)

    any_hit = np.asarray(hit.any(axis=1), dtype=bool)
    first = np.where(any_hit, hit.argmax(axis=1) + 1, n_iter + 1)

    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean_d = np.nanmean(distance, axis=0)
            policy_d = np.nanmean(policy, axis=0)
            q25 = np.nanpercentile(distance, 25, axis=0)
            q75 = np.nanpercentile(distance, 75, axis=0)
            mean_r = np.nanmean(np.abs(reward_value) if _signed_labels(table, reward) else
                                reward_value, axis=0)

    target_of_trial = {
        int(ti): float(d)
        for ti, d in zip(table["target_index"][mask], table["target_distance"][mask], strict=True)
    }
    per_target: dict[float, float] = {}
    per_target_hit: dict[float, float] = {}
    for ti in sorted(target_of_trial):
        sel = uniq[:, 0] == ti
        per_target[target_of_trial[ti]] = float(first[sel].mean())
        per_target_hit[target_of_trial[ti]] = float(any_hit[sel].mean())

    labels = np.full(shape, "", dtype=object)
    labels[inverse.ravel(), iteration - 1] = table["label"][mask]
    proposals = grid("proposals", 0.0)
    mean_x = grid("mean_landing_x")
    flat = flat_shorter = 0
    for k, row in enumerate(labels):
        given = {lab for lab in row if lab != ""}
        if given and (given <= {"1"} or given <= {"too_short"} or given <= {"too_long"}):
            flat += 1
            ends = mean_x[k][np.isfinite(mean_x[k])]
            flat_shorter += int(ends.size >= 2 and ends[-1] < ends[0])

    return RewardSummary(
        reward=reward,
        n_trials=n_trials,
        iterations=n_iter,
        first_hit=first,
        hit_within_max=any_hit,
        mean_distance=mean_d,
        q25_distance=q25,
        q75_distance=q75,
        mean_reward=mean_r,
        infeasible_share=float(1.0 - feasible.mean()),
        policy_distance=policy_d,
        nakagami=fit_nakagami(first),
        per_target_mean_first_hit=per_target,
        per_target_hit_share=per_target_hit,
        rejected_share=float(1.0 - feasible.sum() / proposals.sum()) if proposals.sum() else 0.0,
        flat_shorter=flat_shorter if reward != "exact" else 0,
        flat_trials=flat if reward != "exact" else 0,
    )


def _signed_labels(table: ThrowTable, reward: str) -> bool:
    """Whether this reward type's rewards carry a side in their sign."""
    if reward == "signed":
        return True
    if reward == "relative":
        values = table["reward"][table["condition"] == reward]
        return bool(np.nanmin(values) < 0) if np.isfinite(values).any() else False
    return False


# --------------------------------------------------------------------------------------------
# summary.md


def _f(x: float, digits: int = 1) -> str:
    return "–" if not np.isfinite(x) else f"{x:.{digits}f}"


def results_table(summaries: Sequence[RewardSummary]) -> str:
    """The per-reward table of ``summary.md`` (Markdown)."""
    n_iter = summaries[0].iterations if summaries else 0
    checkpoints = [c for c in CHECKPOINTS if c <= n_iter] or [n_iter]
    head = (
        "| reward | trials | first hit mean ± sd | median | worst | hit within max | "
        "Nakagami mean ± sd | "
        + " | ".join(f"distance @{c} (cm)" for c in checkpoints)
        + " | "
        + " | ".join(f"mean policy @{c} (cm)" for c in checkpoints)
        + " | infeasible |"
    )
    sep = "|" + "---|" * (7 + 2 * len(checkpoints) + 1)
    rows = [head, sep]
    for s in summaries:
        nk = f"{_f(s.nakagami.mean)} ± {_f(s.nakagami.sd)}" if s.nakagami else "–"
        censored = f" ({s.n_censored} censored)" if s.n_censored else ""
        rows.append(
            f"| {s.reward} | {s.n_trials} | {_f(s.mean_first_hit)} ± {_f(s.sd_first_hit)}"
            f"{censored} | {_f(s.median_first_hit)} | {s.worst_text()} | "
            f"{100 * s.hit_share:.1f} % | {nk} | "
            + " | ".join(_f(100 * s.distance_at(c)) for c in checkpoints)
            + " | "
            + " | ".join(_f(100 * s.policy_distance_at(c)) for c in checkpoints)
            + f" | {100 * s.infeasible_share:.2f} % |"
        )
    return "\n".join(rows)


def claims(summaries: Sequence[RewardSummary]) -> list[str]:
    """The paper's claims checked against these numbers, one Markdown bullet each."""
    by = {s.reward: s for s in summaries}
    out: list[str] = []

    paper = [by[r] for r in PAPER_CONDITIONS if r in by]
    if paper:
        for policy in (False, True):
            ok = [s.reward for s in paper if s.converged(policy)]
            bad = [s.reward for s in paper if not s.converged(policy)]
            curve = "distance_at" if not policy else "policy_distance_at"
            detail = "; ".join(
                f"{s.reward}: {_f(100 * getattr(s, curve)(1))} cm at iteration 1 → "
                f"{_f(100 * getattr(s, curve)(s.iterations))} cm at {s.iterations} (late / first "
                f"{s.convergence_ratio(policy):.3f})"
                + ("" if policy else f", {100 * s.hit_share:.1f} % of trials hit")
                for s in paper
            )
            close = [s.reward for s in paper
                     if abs(s.convergence_ratio(policy) - CONVERGED) < CLOSE_CALL]
            verdict = "**holds**" if not bad else f"**does not hold** for {', '.join(bad)}"
            what = ("the mean policy (where the noise-free rollout of the learner's mean θ_m "
                    "lands)" if policy else "the executed throws (mean θ_m plus exploration)")
            out.append(
                f"- *All rewards converge (mean distance tends towards zero)*, judged on {what}: "
                f"{verdict} (rule: mean distance over the last 10 % of iterations ≤ "
                f"{CONVERGED:g} × the first iteration's; converged: {', '.join(ok) or 'none'}). "
                f"{detail}."
                + (f" The verdict for {', '.join(close)} is within {CLOSE_CALL:g} of the rule: "
                   "one seed does not settle it (another base seed can turn it)." if close else "")
            )

    if "exact" in by:
        ex = by["exact"]
        for r in ("unsigned", "signed"):
            if r not in by:
                continue
            s = by[r]
            factor = s.mean_first_hit / ex.mean_first_hit
            verdict = "**holds**" if factor <= ALMOST_AS_GOOD else "**does not hold**"
            out.append(
                f"- *{r} works almost as good as exact*: {verdict}: mean first-hit iteration "
                f"{_f(s.mean_first_hit)} vs {_f(ex.mean_first_hit)}, a factor of "
                f"{factor:.2f} (we read \"almost as good\" as ≤ {ALMOST_AS_GOOD:g}×); median "
                f"{_f(s.median_first_hit)} vs {_f(ex.median_first_hit)}."
            )

    if "unsigned" in by and "signed" in by:
        u, s = by["unsigned"], by["signed"]
        if s.n_censored and u.n_censored:
            # both have trials that never hit: the worst case is "never"; fewer such is better
            better, tie = s.n_censored < u.n_censored, s.n_censored == u.n_censored
        else:
            better = s.worst_first_hit < u.worst_first_hit
            tie = s.worst_first_hit == u.worst_first_hit
        verdict = "**holds**" if better else ("**tie**" if tie else "**does not hold**")
        p95 = "lower" if s.p95_first_hit < u.p95_first_hit else (
            "equal" if s.p95_first_hit == u.p95_first_hit else "higher")
        rule = ("both have trials that never hit, so the one with fewer of them has the "
                "better worst case" if s.n_censored and u.n_censored else
                "the later worst first hit is the worse")
        out.append(
            f"- *Signed has a better worst case than unsigned*: {verdict}: worst first hit "
            f"signed {s.worst_text()} vs unsigned {u.worst_text()}; never hit: signed "
            f"{s.n_censored}, unsigned {u.n_censored} ({rule}); a single maximum over "
            f"{s.n_trials} trials is noisy, so also the 95th percentile: signed "
            f"{_f(s.p95_first_hit)} vs unsigned {_f(u.p95_first_hit)} ({p95} for signed)."
        )
        slightly = u.mean_first_hit <= s.mean_first_hit
        factor = s.mean_first_hit / u.mean_first_hit
        size = ("slightly" if factor <= 1.15 else "by much more than slightly") if slightly else ""
        out.append(
            f"- *In simulation unsigned works slightly better than signed on average* (paper §4.3, "
            f"Fig. 5): {'**holds**' if slightly else '**does not hold**'}"
            f"{f' (better {size})' if size else ''}: mean first hit unsigned "
            f"{_f(u.mean_first_hit)} vs signed {_f(s.mean_first_hit)}, signed a factor of "
            f"{factor:.2f} later; hit within {u.iterations}: unsigned "
            f"{100 * u.hit_share:.1f} %, signed {100 * s.hit_share:.1f} %."
        )
    return out


def relative_finding(summaries: Sequence[RewardSummary], relative_labels: str) -> str:
    """What the ``relative`` condition shows, against the absolute rater on the same labels."""
    by = {s.reward: s for s in summaries}
    if "relative" not in by:
        return (
            "The relative rater was not part of this run; add it with "
            "`--conditions exact,unsigned,signed,relative`."
        )
    rel = by["relative"]
    base = by.get(relative_labels)
    lines = [
        f"The relative rater gives {relative_labels} labels judged against the previous throw. "
        f"Mean first hit {_f(rel.mean_first_hit)} ± {_f(rel.sd_first_hit)} (median "
        f"{_f(rel.median_first_hit)}, worst {rel.worst_text()}, {100 * rel.hit_share:.1f} % hit "
        f"within {rel.iterations})."
    ]
    if base is not None:
        factor = rel.mean_first_hit / base.mean_first_hit
        if factor > 1.1:
            what = "slower than"
        elif factor < 0.9:
            what = "faster than"
        else:
            what = "about as fast as"
        more = ("more" if rel.hit_share > base.hit_share else
                "fewer" if rel.hit_share < base.hit_share else "as many")
        lines.append(
            f"Compared with the absolute {relative_labels} rater ({_f(base.mean_first_hit)}, "
            f"{100 * base.hit_share:.1f} % hit) the relative rater is {what} it (factor "
            f"{factor:.2f} in mean first-hit iteration) and {more} of its trials hit within "
            f"{rel.iterations} ({rel.n_hit} vs {base.n_hit} of {rel.n_trials}; never hit: "
            f"{rel.n_censored} vs {base.n_censored}, of which rated with the lowest grade only "
            f"throughout: {rel.flat_trials} vs {base.flat_trials})."
        )
    if "signed" in by:
        s = by["signed"]
        lines.append(
            f"The absolute signed rater needs {_f(s.mean_first_hit)} iterations on average."
        )
    return " ".join(lines)


def render_summary(
    summaries: Sequence[RewardSummary],
    *,
    settings_md: str,
    raters_md: str,
    relative_labels: str,
    interpretation_md: str = "",
    files_md: str = "",
) -> str:
    """The whole ``summary.md``."""
    parts = [
        "# ThrowLab: the paper's computer-simulated study, reproduced",
        "",
        "Lončarević et al., *Replacing reward function with user feedback*, §4 and Figs. 2, 3, 5. "
        "Generated by `throwlab reproduce`.",
        "",
        "## Results per reward",
        "",
        results_table(summaries),
        "",
        "First-hit iterations are 1-based. Trials that never hit within the maximum are censored "
        "at maximum + 1 in the mean, sd, median and Nakagami fit (those are then lower bounds) "
        "and counted in brackets. Distances are the mean over trials of the distance between "
        "landing point and target centre, feasible throws only.",
        "",
        "Mean first-hit iteration per target distance:",
        "",
        _per_target_table(summaries),
        "",
        "Share of trials that hit within the maximum, per target distance:",
        "",
        _per_target_table(summaries, share=True),
        "",
        *([misses(summaries), ""] if misses(summaries) else []),
        limits_markdown(summaries),
        "",
        "## The paper's claims against these numbers",
        "",
        *claims(summaries),
        "",
        "## Beyond the paper: the relative rater",
        "",
        relative_finding(summaries, relative_labels),
        "",
    ]
    if interpretation_md:
        parts += [interpretation_md, ""]
    parts += ["## Simulated raters and why", "", raters_md, "", "## Settings", "", settings_md, ""]
    if files_md:
        parts += ["## Files", "", files_md, ""]
    parts += [
        "## Definitions",
        "",
        "- distance: |landing − target| in the target plane (m; tables in cm).",
        "- hit: distance ≤ target radius (the true outcome, whatever the rater said).",
        "- first hit: 1-based iteration of the first hit; censored at maximum + 1 if none.",
        "- Nakagami: `scipy.stats.nakagami.fit(first_hits, floc=0)`; Fig. 5 shows the sample mean "
        "with the fitted distribution's standard deviation.",
        "- infeasible: iterations in which nothing could be thrown (every proposal and the mean "
        "left a joint position or speed limit); a rejected proposal is not executed, gets no "
        "rating and does not enter the learner's importance sampler, and the learner proposes "
        "again (the rejected share is given below the tables).",
        "",
    ]
    return "\n".join(parts)


def _per_target_table(summaries: Sequence[RewardSummary], share: bool = False) -> str:
    if not summaries:
        return ""
    targets = sorted({d for s in summaries for d in s.per_target_mean_first_hit})
    head = "| reward | " + " | ".join(f"{d:.2f} m" for d in targets) + " |"
    sep = "|---|" + "---|" * len(targets)
    rows = [head, sep]
    for s in summaries:
        if share:
            cells = [f"{100 * s.per_target_hit_share[d]:.0f} %"
                     if d in s.per_target_hit_share else "–" for d in targets]
        else:
            cells = [_f(s.per_target_mean_first_hit.get(d, math.nan)) for d in targets]
        rows.append(f"| {s.reward} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def limits_markdown(summaries: Sequence[RewardSummary]) -> str:
    """What the joint limits do to the learner: the proposals rejected and re-proposed, and the
    drift of the mean when the ratings tie (PoWER's limit bias)."""
    if not summaries:
        return ""
    rejected = "; ".join(f"{s.reward} {100 * s.rejected_share:.1f} %" for s in summaries)
    flat = [s for s in summaries if s.flat_trials]
    drift = ""
    if flat:
        drift = (
            " Of the trials rated with the lowest grade only (every reward tied), the mean policy "
            "ended shorter than it started in " + "; ".join(
                f"{s.reward} {s.flat_shorter} of {s.flat_trials}" for s in flat) + ".")
    return (
        "Share of all proposals rejected by the limit check and re-proposed (the *infeasible* "
        "column counts only iterations in which nothing at all could be thrown): " + rejected
        + "." + drift + " Re-proposing is not neutral: the throws the learner sees are drawn "
        "from its Gaussian exploration cut to the limits, which leans away from the speed "
        "limits, so when the rewards tie PoWER's mean drifts towards slower, shorter throws "
        "instead of wandering evenly. Measured with a constant reward (`python -m "
        "study.batch.limit_bias`, docs/reproduce/limits.md; 300 runs of 120 iterations): 85 % "
        "(95 % interval 80–88 %) of runs end shorter with the re-proposals against 52 % "
        "(46–57 %) when every proposal is thrown."
    )


def misses(summaries: Sequence[RewardSummary]) -> str:
    """Why labelled-reward trials miss: how many never heard anything but the lowest grade."""
    parts = []
    for s in summaries:
        if s.reward == "exact" or not s.n_censored:
            continue
        parts.append(
            f"{s.reward}: {s.n_censored} of {s.n_trials} trials never hit, {s.flat_trials} of "
            f"them rated with the lowest grade only (1★, or too short every time, or too long "
            f"every time) from the first throw to the last")
    if not parts:
        return ""
    return (
        "Where the labelled rewards miss (see the hit share per target above: the farther the "
        "target, the more misses): " + "; ".join(parts) + ". Such a trial's throws all tie, "
        "so nothing pulls PoWER's mean towards the target until a throw happens to land within "
        "the rater's next border, and the re-proposals beyond the limits push it towards "
        "slower throws meanwhile (next paragraph)."
    )
