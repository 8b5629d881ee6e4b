"""study.batch.analysis: first-hit statistics, censoring, Nakagami fit, summary.md, the claims."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from study.batch import analysis
from study.batch.settings import TrialKey
from study.batch.store import TrialResult
from study.batch.table import ThrowTable


def _trial(reward: str, target: int, trial: int, distances: np.ndarray, radius: float = 0.05,
           signed: bool = False) -> TrialResult:
    distances = np.array(distances, dtype=float)
    n = len(distances)
    sign = -1.0 if trial % 2 else 1.0
    reward_value = 1.0 / (1.0 + distances)
    return TrialResult(
        key=TrialKey(reward, target, trial),
        target_distance=2.4 + 0.4 * target,
        seed=1000 + trial,
        label=np.array(["x"] * n),
        reward=sign * reward_value if signed else reward_value,
        landing_x=2.4 + 0.4 * target + distances,
        landing_y=np.zeros(n),
        signed_error=distances,
        lateral_error=np.zeros(n),
        distance=distances,
        hit=distances <= radius,
        feasible=np.ones(n, dtype=bool),
        proposals=np.ones(n, dtype=np.int64),
        mean_landing_x=2.4 + 0.4 * target + distances / 2,
        mean_landing_y=np.zeros(n),
        mean_distance=distances / 2,
    )


def _decay(first_hit: int | None, n: int) -> np.ndarray:
    """Distances falling from 1 m; within the radius from ``first_hit`` on (never if None)."""
    d = np.linspace(1.0, 0.2, n)
    if first_hit is not None:
        d[first_hit - 1:] = 0.01
    return d


def test_first_hit_statistics_with_censoring() -> None:
    n = 20
    firsts = {"exact": [3, 5, 7, 9], "unsigned": [4, 6, None, 10]}
    results = [
        _trial(reward, 0, k, _decay(fh, n))
        for reward, fhs in firsts.items()
        for k, fh in enumerate(fhs)
    ]
    table = ThrowTable.from_trials(results)
    ex, un = analysis.summarise(table)
    assert ex.reward == "exact" and un.reward == "unsigned"
    assert ex.first_hit.tolist() == [3, 5, 7, 9]
    assert ex.mean_first_hit == pytest.approx(6.0)
    assert ex.sd_first_hit == pytest.approx(np.std([3, 5, 7, 9], ddof=1))
    assert ex.median_first_hit == 6.0 and ex.worst_first_hit == 9 and ex.n_censored == 0
    # a trial that never hits is censored at max + 1 and reported as such
    assert un.first_hit.tolist() == [4, 6, n + 1, 10]
    assert un.n_censored == 1 and un.hit_share == 0.75
    assert un.worst_text() == f"not hit within {n}"
    assert ex.distance_at(1) == pytest.approx(1.0)
    assert np.isnan(ex.distance_at(n + 1))


def test_nakagami_fit_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    data = np.round(stats.nakagami(1.7, scale=25).rvs(300, random_state=rng)) + 1
    fit = analysis.fit_nakagami(data)
    assert fit is not None
    nu, _, scale = stats.nakagami.fit(data, floc=0)
    assert fit.nu == pytest.approx(nu) and fit.scale == pytest.approx(scale)
    assert fit.mean == pytest.approx(stats.nakagami(nu, scale=scale).mean())
    assert fit.mean == pytest.approx(data.mean(), rel=0.05)
    assert analysis.fit_nakagami(np.array([4.0, 4.0, 4.0])) is None


def test_infeasible_throws_are_left_out_of_the_means() -> None:
    d = np.array([1.0, 0.5, 0.01])
    r = _trial("exact", 0, 0, d)
    r.feasible[1] = False
    r.distance[1] = np.nan
    r.reward[1] = np.nan
    s = analysis.summarise(ThrowTable.from_trials([r, _trial("exact", 0, 1, d)]))[0]
    assert s.mean_distance[1] == pytest.approx(0.5)
    assert s.infeasible_share == pytest.approx(1 / 6)


def test_signed_rewards_are_averaged_by_magnitude() -> None:
    d = np.array([1.0, 0.5])
    rs = [_trial("signed", 0, k, d, signed=True) for k in range(2)]
    s = analysis.summarise(ThrowTable.from_trials(rs))[0]
    assert s.mean_reward == pytest.approx(1 / (1 + d))


def _grid_table(n: int = 40) -> ThrowTable:
    plan = {"exact": [5, 8, 12, 9], "unsigned": [7, 10, 14, 30], "signed": [8, 11, 13, 20],
            "relative": [15, None, 30, 25]}
    return ThrowTable.from_trials([
        _trial(reward, t, k, _decay(fh, n))
        for reward, fhs in plan.items()
        for t in range(2)
        for k, fh in enumerate(fhs)
    ])


def test_claims_and_summary_sections() -> None:
    summaries = analysis.summarise(_grid_table())
    claims = "\n".join(analysis.claims(summaries))
    assert "All rewards converge" in claims
    assert "unsigned works almost as good as exact" in claims
    assert "factor of 1.79" in claims  # 15.25 / 8.5 (two targets, same plan)
    assert "signed works almost as good as exact" in claims and "factor of 1.53" in claims
    assert "Signed has a better worst case than unsigned" in claims and "**holds**" in claims
    text = analysis.render_summary(summaries, settings_md="- seed: 0", raters_md="borders",
                                   relative_labels="unsigned")
    for section in ("## Results per reward", "## The paper's claims against these numbers",
                    "## Beyond the paper: the relative rater", "## Simulated raters and why",
                    "## Settings", "## Definitions"):
        assert section in text
    assert "| relative | 8 |" in text and "(2 censored)" in text
    assert "distance @10 (cm)" in text and "distance @30 (cm)" in text
    assert "distance @60" not in text  # beyond the 40 iterations of this run
    assert "slower than" in analysis.relative_finding(summaries, "unsigned")


def test_flat_trials_and_hit_share_per_target() -> None:
    n = 10
    flat = _trial("unsigned", 0, 0, np.full(n, 2.0))
    flat.label = np.array(["1"] * n)
    graded = _trial("unsigned", 1, 1, np.full(n, 0.4))
    graded.label = np.array(["1", "2"] * (n // 2))
    hit = _trial("unsigned", 1, 2, _decay(4, n))
    hit.label = np.array(["3"] * 3 + ["5"] * (n - 3))
    short = _trial("signed", 0, 0, np.full(n, 2.0))
    short.label = np.array(["too_short"] * (n - 1) + [""])  # an infeasible throw: no label
    sides = _trial("signed", 0, 1, np.full(n, 2.0))
    sides.label = np.array(["too_short", "too_long"] * (n // 2))
    un, si = analysis.summarise(ThrowTable.from_trials([flat, graded, hit, short, sides]))
    assert (un.flat_trials, si.flat_trials) == (1, 1)
    assert un.per_target_hit_share == {2.4: 0.0, 2.8: 0.5}
    text = analysis.misses([un, si])
    assert "unsigned: 2 of 3 trials never hit, 1 of them rated with the lowest grade" in text
    assert "signed: 2 of 2 trials never hit, 1 of them" in text


def test_worst_case_when_both_have_trials_that_never_hit() -> None:
    n = 20
    plan = {"unsigned": [4, None, 6, 8], "signed": [3, None, None, 5]}
    table = ThrowTable.from_trials([_trial(r, 0, k, _decay(fh, n))
                                    for r, fhs in plan.items() for k, fh in enumerate(fhs)])
    worst = next(c for c in analysis.claims(analysis.summarise(table)) if "worst case" in c)
    assert "**does not hold**" in worst and "never hit: signed 2, unsigned 1" in worst
    plan = {"unsigned": [4, None, None, 8], "signed": [3, None, 9, 5]}
    table = ThrowTable.from_trials([_trial(r, 0, k, _decay(fh, n))
                                    for r, fhs in plan.items() for k, fh in enumerate(fhs)])
    worst = next(c for c in analysis.claims(analysis.summarise(table)) if "worst case" in c)
    assert "**holds**" in worst


def test_rejected_proposals_and_the_drift_of_tied_trials_are_reported() -> None:
    n = 6
    tied = _trial("signed", 0, 0, np.full(n, 2.0))
    tied.label = np.array(["too_short"] * n)
    tied.mean_landing_x = np.linspace(1.5, 1.2, n)  # the mean policy drifts shorter
    tied.proposals = np.array([1, 3, 1, 1, 21, 1])  # 2 + 20 proposals rejected
    tied.feasible[4] = False  # the fallback to the mean was rejected too: nothing thrown
    tied.distance[4] = np.nan
    level = _trial("signed", 0, 1, np.full(n, 2.0))
    level.label = np.array(["too_long"] * n)  # tied too; its mean policy does not move
    (s,) = analysis.summarise(ThrowTable.from_trials([tied, level]))
    assert s.infeasible_share == pytest.approx(1 / 12)
    assert s.rejected_share == pytest.approx(1 - 11 / 34)  # 11 thrown of 28 + 6 proposals
    assert (s.flat_trials, s.flat_shorter) == (2, 1)
    text = analysis.limits_markdown([s])
    assert "signed 67.6 %" in text and "signed 1 of 2" in text


def test_a_convergence_verdict_close_to_the_rule_says_one_seed_does_not_settle_it() -> None:
    summaries = analysis.summarise(_grid_table())
    ex = summaries[0]
    ratio = ex.convergence_ratio()
    late = float(np.nanmean(ex.mean_distance[-4:]))
    assert ratio == pytest.approx(late / ex.mean_distance[0])
    claims = "\n".join(analysis.claims(summaries))
    assert f"late / first {ratio:.3f}" in claims
    near = [s for s in summaries[:3] if abs(s.convergence_ratio() - analysis.CONVERGED) < 0.05]
    assert ("one seed does not settle it" in claims) == bool(near)
    ex.mean_distance = ex.mean_distance.copy()
    ex.mean_distance[-4:] = analysis.CONVERGED * ex.mean_distance[0] - 0.001
    assert "The verdict for exact is within 0.05" in "\n".join(analysis.claims(summaries))
