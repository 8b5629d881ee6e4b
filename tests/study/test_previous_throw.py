"""study.previous_throw: the ordinal logit, the likelihood-ratio test per run and the verdict
across runs: simulated absolute raters come out as no effect of the previous throw, the relative
rater as a clear effect."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, stats

from study import previous_throw as pt
from study.raters import RaterModel

MODEL = RaterModel(target_radius=0.05, star_borders=(0.25, 0.5, 1.0), star_noise=0.05,
                   signed_short_border=0.4, signed_long_border=0.4, signed_noise=0.05,
                   relative_jnd=0.1, relative_noise=0.05, exact_noise=0.0)


def test_grades_order_the_labels_by_quality() -> None:
    assert [pt.grade("unsigned", str(k)) for k in range(1, 6)] == [1, 2, 3, 4, 5]
    assert pt.grade("signed", "too_short") == pt.grade("signed", "too_long") == 1
    assert pt.grade("signed", "short") == pt.grade("signed", "long") == 2
    assert pt.grade("signed", "hit") == pt.HIT_GRADE["signed"] == 3
    assert pt.grade("signed", None) is None and pt.grade("exact", "1") is None


def test_two_grades_is_a_logistic_regression() -> None:
    """With two grades the ordinal logit is the logistic regression P(y = 1) = σ(βx − τ); the
    same ridge-penalised likelihood maximised independently gives the same fit."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=80)
    y = (rng.random(80) < 1 / (1 + np.exp(-(1.5 * x - 0.4)))).astype(int)
    ll, beta = pt.fit_ordinal(x[:, None], y)

    def nll(p: np.ndarray) -> float:
        z = p[0] * x - p[1]
        return float(np.sum(np.logaddexp(0, z) - y * z) + 0.5 * pt.RIDGE * p[0] ** 2)

    ref = optimize.minimize(nll, np.zeros(2), method="Nelder-Mead",
                            options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 10_000})
    assert beta[0] == pytest.approx(ref.x[0], abs=1e-4)
    assert ll == pytest.approx(-ref.fun, abs=1e-6)
    assert 1.0 < beta[0] < 2.2  # near the true slope 1.5


def _throws(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A learning-like run: the error shrinks towards the target, with exploration noise."""
    mean = 0.8 * np.exp(-np.arange(n) / 15) * rng.choice([-1, 1])
    return mean + rng.normal(0, 0.15, n), rng.normal(0, 0.03, n)


@pytest.mark.parametrize("condition", ["unsigned", "signed"])
def test_absolute_raters_no_effect_relative_rater_an_effect(condition: str) -> None:
    rng = np.random.default_rng(11)
    fits: dict[str, list[pt.RunFit | None]] = {"absolute": [], "relative": []}
    for k in range(6):
        signed, lateral = _throws(rng, 40)
        distance = np.hypot(signed, lateral)
        for kind, rater in (("absolute", MODEL.rater(condition, k)),  # type: ignore[arg-type]
                            ("relative", MODEL.rater("relative", k,
                                                     relative_labels=condition))):  # type: ignore[arg-type]
            labels = pt.rerate(rater, signed, lateral)
            fits[kind].append(pt.fit_run(distance, [pt.grade(condition, lab) for lab in labels],
                                         pt.HIT_GRADE[condition]))
    absolute = pt.summarise_fits(condition, fits["absolute"])
    relative = pt.summarise_fits(condition, fits["relative"])
    assert absolute.fitted == relative.fitted == 6
    assert absolute.effect is False and absolute.fisher_p is not None and absolute.fisher_p > 0.05
    assert relative.effect is True and relative.fisher_p is not None and relative.fisher_p < 1e-6
    # a throw worse than the one before is rated lower than its distance alone predicts
    assert relative.median_beta_change is not None and relative.median_beta_change < -1
    assert relative.significant >= 4 and absolute.significant <= 1
    assert relative.verdict() == "effect of the previous throw"
    assert absolute.verdict() == "no effect of the previous throw"


def test_short_or_single_grade_runs_are_not_modelled() -> None:
    d = np.linspace(1.0, 0.1, 20)
    assert pt.fit_run(d[:pt.MIN_THROWS], [1] * pt.MIN_THROWS) is None  # too short
    assert pt.fit_run(d, [2] * 20) is None  # one grade: nothing to explain
    # hits are previous throws but not modelled: 20 throws, 10 of them hits, leave 9 (< 10?)
    grades = [1, 3] * 10
    fit = pt.fit_run(d, grades, hit_grade=3)
    assert fit is None  # every modelled throw has grade 1
    empty = pt.summarise_fits("unsigned", [None, None])
    assert empty.runs == 2 and empty.fitted == 0 and empty.verdict() == "too little data"


def test_the_ridge_gives_the_change_no_direction_where_the_distance_orders_the_grades() -> None:
    """Grades by fixed borders (no noise), so the distance orders them perfectly and the change
    has nothing to explain: its slope is negative in about half the runs. With the change itself
    as the added column the ridge spread the distance's slope over both and made it negative in
    three runs of four (149 of these 200)."""
    rng = np.random.default_rng(4)
    negative = fitted = 0
    for _ in range(200):
        d = np.abs(0.9 * np.exp(-np.arange(20) / 8) + rng.normal(0, 0.12, 20)) + 0.06
        stars = 4 - np.searchsorted(np.array([0.25, 0.5, 1.0]), d)  # 4★ within 0.25 m … 1★
        fit = pt.fit_run(d, [int(s) for s in stars])
        if fit is not None:
            fitted += 1
            negative += fit.beta_change < 0
    assert fitted == 200
    # within the 99 % two-sided binomial bounds of one half
    assert stats.binom.ppf(0.005, 200, 0.5) <= negative <= stats.binom.ppf(0.995, 200, 0.5), \
        negative


def _noisy_run(n: int, seed: int = 5) -> tuple[np.ndarray, list[int]]:
    """``n`` throws graded 1–3 by noisy borders on the distance (no hits)."""
    rng = np.random.default_rng(seed)
    d = np.abs(rng.normal(0.6, 0.3, n)) + 0.06
    grades = 3 - np.searchsorted(np.array([0.4, 0.8]), d + rng.normal(0, 0.15, n))
    return d, [int(g) for g in np.clip(grades, 1, 3)]


def test_a_run_needs_six_modelled_throws_and_six_are_enough() -> None:
    """Six throws with a previous one (seven throws) are modelled, five are not; written out,
    not read from ``MIN_THROWS``."""
    assert pt.MIN_THROWS == 6
    d, grades = _noisy_run(7)
    assert len(set(grades[1:])) >= 2  # (so only the length can stop the fit)
    six = pt.fit_run(d, grades)
    assert six is not None and six.n == 6
    assert pt.fit_run(d[:6], grades[:6]) is None
    # hits are previous throws, not modelled: 7 modelled of 8 throws with one hit
    fit = pt.fit_run(np.append(d, 0.01), [*grades, 4], hit_grade=4)
    assert fit is not None and fit.n == 6


def test_the_likelihood_ratio_is_chi_squared_with_one_degree_of_freedom() -> None:
    """One added slope, one degree of freedom: p = P(χ²₁ > LR) = erfc(√(LR/2)), written out
    (with two degrees of freedom p would be exp(−LR/2))."""
    import math

    checked = 0
    for seed in range(12):
        d, grades = _noisy_run(30, seed)
        fit = pt.fit_run(d, grades)
        if fit is None or fit.lr < 0.5:
            continue
        checked += 1
        assert fit.p == pytest.approx(math.erfc(math.sqrt(fit.lr / 2)), rel=1e-9)
        assert fit.p < math.exp(-fit.lr / 2)
        half = fit.p / 2
        assert fit.p_directed == pytest.approx(half if fit.beta_change < 0 else 1 - half)
    assert checked >= 3, checked


def test_the_likelihood_ratio_is_twice_the_models_log_likelihood_difference() -> None:
    """LR = 2·(log L₁ − log L₀) of the two models refitted here from the same columns (found by
    mutation testing: 3·(…) and max(1, …) passed)."""
    d, grades = _noisy_run(30, 3)
    fit = pt.fit_run(d, grades)
    assert fit is not None
    g = np.asarray(grades, dtype=float)
    current, change, before, y_raw = d[1:], d[1:] - d[:-1], g[:-1], g[1:]
    y = np.searchsorted(np.unique(y_raw), y_raw)
    base = np.column_stack([pt._standardised(current), pt._standardised(before)])
    new = pt._beyond(change, base)
    assert new is not None
    ll0, _ = pt.fit_ordinal(base, y)
    ll1, beta = pt.fit_ordinal(np.column_stack([base, new]), y)
    assert fit.lr == pytest.approx(max(0.0, 2 * (ll1 - ll0)), rel=1e-6, abs=1e-9)
    assert fit.beta_change == pytest.approx(beta[-1], rel=1e-6)
    small = [pt.fit_run(*_noisy_run(30, seed)) for seed in range(20)]
    assert any(f is not None and 0 < f.lr < 1 for f in small)  # (so max(1, …) would show)


def test_unrated_throws_and_throws_without_a_landing_are_left_out() -> None:
    """A throw without a grade or without a distance is dropped before the model (found by
    mutation testing): the fit equals that of the run without it."""
    d, grades = _noisy_run(30, 4)
    whole = pt.fit_run(d, grades)
    holes = pt.fit_run(np.insert(d, 10, np.nan), [*grades[:10], 2, *grades[10:]])
    unrated = pt.fit_run(np.insert(d, 10, 0.3), [*grades[:10], None, *grades[10:]])
    assert whole is not None and holes is not None and unrated is not None
    for other in (holes, unrated):
        assert (other.n, other.lr, other.beta_change) == pytest.approx(
            (whole.n, whole.lr, whole.beta_change))


def test_rerate_labels_only_landed_throws_and_needs_both_errors() -> None:
    rater = MODEL.rater("unsigned", 0)  # type: ignore[arg-type]
    labels = pt.rerate(rater, [0.0, float("nan"), 0.2, 0.1], [0.0, 0.0, float("inf"), 0.0])
    assert labels[1] is None and labels[2] is None
    assert labels[0] is not None and labels[3] is not None
    with pytest.raises(ValueError):
        pt.rerate(rater, [0.0, 0.1], [0.0])
