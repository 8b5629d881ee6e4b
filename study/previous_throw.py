"""Does a rating depend on the previous throw? The paper's explanation of its human result, tested.

The paper (§4.3) explains why people did better with the signed buttons than the simulated raters
predicted: "people tend to rate the shots in comparison to the previous one and that way
unintentionally form a gradient". If so, a rating carries information about the change against
the previous throw beyond what the throw's own distance from the target explains.

The model, per run (one participant in one condition)
    The rating as an ordered grade ``y`` (stars 1–5; signed buttons by quality: too short / too
    long 1, short / long 2, hit 3; :func:`grade`), for every rated throw that has a previous one,
    explained by an **ordinal logit** (proportional odds)::

        P(y ≥ k) = σ(β_d·d_t + β_y·y_{t−1} + β_Δ·Δ⊥_t − τ_k),   Δ_t = d_t − d_{t−1}

    with ``d_t`` the throw's distance from the target centre (m), and in both models the previous
    throw's grade ``y_{t−1}`` (a rater who anchors on the last rating without looking at the
    change is no gradient), all predictors standardised within the run, thresholds ``τ`` for
    the grades the run used, fitted by maximum likelihood
    (``scipy.optimize``, BFGS on the analytic gradient). An ordinal model because a grade is
    ordered but not interval-scaled and the simulated absolute raters are exactly that: a grade
    is the distance against a few noisy borders, an ordered model of the distance alone. A tiny
    ridge term (:data:`RIDGE`, the same in both models) keeps the slopes finite when a run's
    grades are perfectly ordered by distance. Whether the change adds is the likelihood-ratio
    test of ``β_Δ = 0`` (the model without the change against the one with it; χ² with 1
    degree of freedom).

    The change enters as ``Δ⊥_t``, its part that the other columns do not explain: the
    least-squares residual of ``Δ_t`` on an intercept, ``d_t`` and ``y_{t−1}``, standardised.
    The two models are the same as with ``Δ_t`` itself (it spans the same columns), so is the
    hypothesis, and without the ridge so would be the likelihood ratio. With the ridge they are
    not: ``Δ_t`` grows with ``d_t``, and where the grades are perfectly ordered by distance (half
    the runs of a simulated absolute rater) the model with ``Δ_t`` could spread the distance's
    steep slope over both columns and so pay a smaller penalty for it. That alone won it a
    likelihood ratio, mostly with ``β_Δ < 0``, the direction the explanation predicts: on null
    runs (below) 65–80 % of the slopes came out negative, where half should.

    Written on numpy/scipy rather than statsmodels' ``OrderedModel`` to keep the default install
    lean: the likelihood is ten lines and the test is one χ² tail.

Across participants
    Per condition: the runs that could be fitted (at least :data:`MIN_THROWS` modelled throws and
    two grades), Fisher's combination (``scipy.stats.combine_pvalues``) of their one-sided
    likelihood-ratio p-values in the direction the paper's explanation predicts, ``β_Δ < 0``:
    a throw that got worse than the one before is rated lower than its distance alone predicts
    (:attr:`RunFit.p_directed`; a change that pushed ratings the other way would be no gradient
    and no support for the explanation). The verdict is "effect of the previous throw" when
    Fisher's p is below :data:`ALPHA`. (A Wilcoxon signed-rank test of the runs' ``β_Δ`` against
    0 is not offered: the slopes of null runs are not symmetric about 0, and at the 1 % level it
    rejected 3 % of null studies of 24 runs and 15 % of 96 runs, 26 % and 92 % with ``Δ_t``.)

Type-I error and power, measured
    On learning runs of the batch learner (kinematic thrower), each cut at its first success as
    the web study ends a run there, rated by the configuration's absolute raters, whose ratings
    drove the learning (no effect by construction); configuration of the bots' report test
    (targets 2.6 and 3.0 m, the short demonstration, at most 30 throws; 800 runs per condition,
    83 % (stars) and 51 % (signed) of them modelled, median 22 and 18 throws). One-sided
    p < 0.05 in 1.7 % [95 % CI 0.8, 2.9] (stars) and 0.7 % [0.2, 2.1] (signed) of the modelled
    runs, p < 0.01 in none; β_Δ < 0 in 45 % and 43 %. The test is conservative, not exact: where
    the distance orders the grades perfectly the change has nothing to explain, the likelihood
    ratio stays near 0 and p near ½ (none of those runs below 0.05; 3.5 % and 2.9 % of the
    others). The verdict "effect" came out in under 0.05 % of 20,000 simulated null studies
    each of 6, 12, 24 and 96 participants (one run each, resampled from these runs). With
    ``Δ_t`` itself as the added column (stars): p < 0.05 in 3.0 % [1.8, 4.6] of the runs but
    β_Δ < 0 in 69 %, and the verdict in 0.1, 0.2, 0.3 and 1.2 % of those studies, above
    :data:`ALPHA` from about a hundred participants on. The shipped configuration (ten targets
    2.4–4.0 m, at most 120 throws; 1,000 runs per condition): 1.9 % and 1.3 % of the modelled
    null runs below 0.05, the verdict in at most 0.1 %. Power: the relative rater
    (:class:`study.raters.RelativeRater`), rating its own learning runs on the same
    configurations, gives p < 0.05 in 77–78 % of its runs (bots' configuration) and 66–69 %
    (shipped), and the verdict "effect" in 99.6 % and 93–95 % of studies of six participants,
    in all of 24. Measured by ``python -m study.batch.previous_throw_calibration`` (``--seed 7``;
    ``--trials 400`` with the bots' configuration, the default 100 with the shipped one);
    ``tests/study/test_previous_throw_calibration.py`` checks these bounds.

    Not done: a parametric bootstrap of the likelihood ratio under each run's fitted null model
    would make the test exact rather than conservative, at some 200 pairs of refits per run
    (about two CPU minutes for the 144 runs of a 24-participant report, against 0.7 s now).

Calibration in a report
    :func:`rerate` rates a run's own throws again with a simulated rater (an absolute one of
    :mod:`study.raters`, or :class:`study.raters.RelativeRater`), so the same analysis shows what
    "no effect" and "a clear effect" look like on exactly these throws.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from study import conditions
from study.raters import Rater

GRADES: Mapping[str, Mapping[str, int]] = conditions.GRADES
"""The ordered grade of each label of a rating condition (signed: by quality, not by side), as
:mod:`study.conditions` registers them."""
HIT_GRADE: Mapping[str, int] = conditions.HIT_GRADES
"""The grade of a hit (5★, hit) per condition."""

MIN_THROWS = 6
"""A run needs at least this many throws with a previous one to be modelled."""

RIDGE = 0.01
"""Ridge penalty on the standardised slopes (½·RIDGE·|β|²), the same in both models."""

ALPHA = 0.01
"""Fisher's combined p below this: the previous throw adds to what the distance explains."""


def grade(condition: str, label: str | None) -> int | None:
    """The ordered grade of ``label`` in ``condition`` (None if it has none)."""
    if label is None:
        return None
    return GRADES.get(condition, {}).get(str(label))


@dataclass(frozen=True)
class RunFit:
    """The two ordinal models of one run and the likelihood-ratio test between them."""

    n: int  # modelled throws (each with a previous one)
    grades: int  # distinct grades used
    beta_distance: float  # per standard deviation of the distance (model with both)
    beta_change: float  # per standard deviation of Δ⊥, the change beyond d_t and y_{t−1}
    lr: float  # 2·(log L with both − log L with the distance alone)
    p: float  # two-sided: does the change add at all?

    @property
    def p_directed(self) -> float:
        """One-sided p of the paper's direction, ``β_Δ < 0`` (a throw worse than the one
        before is rated lower than its distance alone predicts): half the two-sided p if the
        slope points that way, else one minus that."""
        return self.p / 2 if self.beta_change < 0 else 1 - self.p / 2


def _ordinal_nll(params: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """The penalised negative log-likelihood and its gradient (BFGS on finite differences took
    four times as long)."""
    p = x.shape[1]
    beta = params[:p]
    # thresholds increasing: the first free, then positive steps
    steps = np.concatenate([[1.0], np.exp(params[p + 1:])])
    tau = np.cumsum(np.concatenate([params[p:p + 1], steps[1:]]))
    k = len(tau) + 1
    eta = x @ beta
    upper = np.concatenate([[-np.inf], tau])[y]  # P(y ≥ its grade) uses τ_grade (−∞: the lowest)
    lower = np.concatenate([tau, [np.inf]])[y]
    p_at_least = _sigmoid(eta - upper)
    p_above = _sigmoid(eta - lower)
    prob = np.clip(p_at_least - p_above, 1e-300, None)
    nll = float(-np.sum(np.log(prob)) + 0.5 * RIDGE * float(beta @ beta))
    # d(−log prob) / dτ at each observation's two thresholds (σ' = σ(1 − σ), 0 at ±∞)
    at_upper = p_at_least * (1 - p_at_least) / prob
    at_lower = p_above * (1 - p_above) / prob
    grad_beta = -x.T @ (at_upper - at_lower) + RIDGE * beta
    grad_tau = (np.bincount(y[y > 0] - 1, at_upper[y > 0], minlength=k - 1)
                - np.bincount(y[y < k - 1], at_lower[y < k - 1], minlength=k - 1))
    grad_steps = np.cumsum(grad_tau[::-1])[::-1] * steps  # τ_j = Σ_{m ≤ j} step_m
    return nll, np.concatenate([grad_beta, grad_steps])


def _sigmoid(z: np.ndarray) -> np.ndarray:
    out: np.ndarray = 0.5 * (1.0 + np.tanh(0.5 * z))  # stable at ±inf
    return out


def fit_ordinal(x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Ordinal logit of grades ``y`` (0 … K−1, every one used) on columns ``x``: (log L, β).

    ``log L`` includes the ridge term (see :data:`RIDGE`)."""
    y = np.asarray(y, dtype=int)
    k = int(y.max()) + 1
    x = np.asarray(x, dtype=float).reshape(len(y), -1)
    cum = np.array([(y < j).mean() for j in range(1, k)])
    tau0 = np.log(np.clip(cum, 1e-3, 1 - 1e-3) / np.clip(1 - cum, 1e-3, 1))
    steps = np.log(np.clip(np.diff(tau0), 1e-2, None))
    start = np.concatenate([np.zeros(x.shape[1]), tau0[:1], steps])
    res = optimize.minimize(_ordinal_nll, start, args=(x, y), method="BFGS", jac=True)
    return -float(res.fun), np.asarray(res.x[: x.shape[1]])


def fit_run(distances: Sequence[float] | np.ndarray, grades: Sequence[int | None],
            hit_grade: int | None = None) -> RunFit | None:
    """Both models for one run's throws in order (grade None where a throw was not rated);
    ``None`` if the run is too short or used a single grade (nothing to explain).

    Throws graded ``hit_grade`` (5★, hit) are previous throws but not modelled: every rater calls
    a hit by the target's rim, without noise, so a hit is no judgement to explain (and, perfectly
    separated by the distance, it would drive the slope to infinity)."""
    d = np.asarray(distances, dtype=float)
    g = np.asarray([np.nan if v is None else v for v in grades], dtype=float)
    ok = np.isfinite(d) & np.isfinite(g)
    d, g = d[ok], g[ok]
    current, change, before, y_raw = d[1:], d[1:] - d[:-1], g[:-1], g[1:]
    if hit_grade is not None:
        judged = y_raw != hit_grade
        current, change, before, y_raw = (current[judged], change[judged], before[judged],
                                          y_raw[judged])
    if len(y_raw) < MIN_THROWS:
        return None
    used = np.unique(y_raw)
    if used.size < 2 or current.std() == 0 or change.std() == 0:
        return None
    y = np.asarray(np.searchsorted(used, y_raw))
    base = np.column_stack(
        [_standardised(current)] + ([_standardised(before)] if before.std() > 0 else []))
    new = _beyond(change, base)
    if new is None:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ll0, _ = fit_ordinal(base, y)
        ll1, beta = fit_ordinal(np.column_stack([base, new]), y)
    lr = max(0.0, 2.0 * (ll1 - ll0))
    return RunFit(n=len(y), grades=int(used.size), beta_distance=float(beta[0]),
                  beta_change=float(beta[-1]), lr=lr, p=float(stats.chi2.sf(lr, 1)))


def _standardised(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = (x - x.mean()) / x.std()
    return out


def _beyond(change: np.ndarray, base: np.ndarray) -> np.ndarray | None:
    """The change's part that the null model's columns do not explain linearly (least-squares
    residual on them and an intercept), standardised; None if nothing is left.

    The same column space as the change itself, so the hypothesis is the same; but the ridge can
    no longer lower its penalty by spreading the distance's slope over the distance and the
    change (both grow with d_t): that made β_Δ < 0 under the null (see the module docstring)."""
    design = np.column_stack([np.ones(len(change)), base])
    residual = change - design @ np.linalg.lstsq(design, change, rcond=None)[0]
    if residual.std() <= 1e-9 * change.std():
        return None
    return _standardised(residual)


@dataclass(frozen=True)
class PreviousThrowSummary:
    """One condition's runs together (see the module docstring)."""

    condition: str
    runs: int  # runs offered
    fitted: int  # runs that could be modelled
    significant: int  # fitted runs with their own one-sided p < 0.05 (:attr:`RunFit.p_directed`)
    median_beta_distance: float | None
    median_beta_change: float | None
    fisher_p: float | None

    @property
    def effect(self) -> bool | None:
        """Whether the previous throw adds (Fisher's p < :data:`ALPHA`); None without data."""
        return None if self.fisher_p is None else self.fisher_p < ALPHA

    def verdict(self) -> str:
        """The finding in words."""
        if self.effect is None:
            return "too little data"
        return "effect of the previous throw" if self.effect else "no effect of the previous throw"


def summarise_fits(condition: str, fits: Sequence[RunFit | None]) -> PreviousThrowSummary:
    """The runs of one condition together."""
    good = [f for f in fits if f is not None]
    fisher = None
    if good:
        pvals = np.clip([f.p_directed for f in good], 1e-300, 1.0)
        fisher = float(stats.combine_pvalues(pvals, method="fisher").pvalue)
    changes = [f.beta_change for f in good]
    return PreviousThrowSummary(
        condition=condition, runs=len(fits), fitted=len(good),
        significant=sum(f.p_directed < 0.05 for f in good),
        median_beta_distance=float(np.median([f.beta_distance for f in good])) if good else None,
        median_beta_change=float(np.median(changes)) if good else None,
        fisher_p=fisher)


def rerate(rater: Rater, signed_errors: Sequence[float] | np.ndarray,
           lateral_errors: Sequence[float] | np.ndarray) -> list[str | None]:
    """The labels ``rater`` gives these throws in order (None where a throw has no landing)."""
    out: list[str | None] = []
    for s, lat in zip(signed_errors, lateral_errors, strict=True):
        out.append(None if not (math.isfinite(s) and math.isfinite(lat))
                   else str(rater.rate(s, lat)))
    return out


__all__ = [
    "ALPHA",
    "GRADES",
    "HIT_GRADE",
    "MIN_THROWS",
    "PreviousThrowSummary",
    "RunFit",
    "fit_ordinal",
    "fit_run",
    "grade",
    "rerate",
    "summarise_fits",
]
