"""Simulated raters (study/raters.py): border functions, border noise, relative judgement, JSON."""

from __future__ import annotations

import math
import re
from collections import Counter
from typing import Any

import numpy as np
import pytest
from scipy.stats import norm

from study.raters import (
    ExactSensor,
    Rater,
    RelativeRater,
    SignedRater,
    StarRater,
    distance,
    rater_from_json,
)
from study.rewards import labels

RADIUS = 0.05
STAR_BORDERS = (0.25, 0.5, 1.0)
SIGNED_BORDERS = (0.4, 0.6)  # short, long


def star_border_function(signed_error: float, lateral_error: float) -> str:
    """The unsigned border function written out: 5★ hit, ≤ 0.25 m 4★, ≤ 0.5 m 3★, ≤ 1 m 2★."""
    d = math.hypot(signed_error, lateral_error)
    for stars, border in zip("5432", (RADIUS, *STAR_BORDERS), strict=True):
        if d <= border:
            return stars
    return "1"


def signed_border_function(signed_error: float, lateral_error: float) -> str:
    """The signed border function written out: hit by distance, then side and its border."""
    if math.hypot(signed_error, lateral_error) <= RADIUS:
        return "hit"
    if signed_error < 0:
        return "short" if -signed_error <= SIGNED_BORDERS[0] else "too_short"
    return "long" if signed_error <= SIGNED_BORDERS[1] else "too_long"


def throws(n: int, seed: int = 0) -> list[tuple[float, float]]:
    """Random landings within 1.5 m plus landings exactly on every border."""
    rng = np.random.default_rng(seed)
    points = [(float(e), float(lat)) for e, lat in
              zip(rng.uniform(-1.5, 1.5, n), rng.uniform(-0.3, 0.3, n), strict=True)]
    on_borders = [RADIUS, *STAR_BORDERS, *SIGNED_BORDERS]
    return points + [(s * b, 0.0) for b in on_borders for s in (-1.0, 1.0)]


def test_zero_noise_star_rater_is_its_border_function() -> None:
    rater = StarRater(RADIUS, STAR_BORDERS, noise=0.0, seed=1)
    for e, lat in throws(3000):
        assert rater.rate(e, lat) == star_border_function(e, lat)


def test_zero_noise_signed_rater_is_its_border_function() -> None:
    rater = SignedRater(RADIUS, *SIGNED_BORDERS, noise=0.0, seed=1)
    for e, lat in throws(3000):
        assert rater.rate(e, lat) == signed_border_function(e, lat)


def test_hit_is_the_euclidean_distance_within_the_radius() -> None:
    assert distance(0.03, 0.04) == pytest.approx(0.05)
    star = StarRater(RADIUS, noise=0.0)
    signed = SignedRater(RADIUS, noise=0.0)
    assert star.rate(0.03, 0.0399) == "5" and signed.rate(0.03, 0.0399) == "hit"
    assert star.rate(0.03, 0.0401) == "4"
    assert signed.rate(0.03, 0.0401) == "long" and signed.rate(-0.03, 0.0401) == "short"
    assert signed.rate(0.0, 0.2) == "long"  # a purely lateral miss counts as long


@pytest.mark.parametrize("offset", [-0.06, -0.02, 0.0, 0.03, 0.08])
def test_star_labels_flip_near_a_border_at_the_normal_rate(offset: float) -> None:
    """A throw ``offset`` beyond the 3★ border (0.5 m): 3★ with probability 1 − Φ(offset/σ)."""
    sigma, n = 0.05, 4000
    rater = StarRater(RADIUS, STAR_BORDERS, noise=sigma, seed=12)
    stars = [rater.rate(0.5 + offset, 0.0) for _ in range(n)]
    assert set(stars) <= {"3", "2"}  # the other borders are > 5σ away
    expected = norm.sf(offset / sigma)
    assert stars.count("3") / n == pytest.approx(expected, abs=0.03)  # ≈ 4 standard errors


@pytest.mark.parametrize("offset", [-0.05, 0.0, 0.04])
def test_signed_labels_flip_near_a_border_at_the_normal_rate(offset: float) -> None:
    sigma, n = 0.05, 4000
    rater = SignedRater(RADIUS, *SIGNED_BORDERS, noise=sigma, seed=13)
    short = [rater.rate(-(SIGNED_BORDERS[0] + offset), 0.0) for _ in range(n)]
    long = [rater.rate(SIGNED_BORDERS[1] + offset, 0.0) for _ in range(n)]
    assert short.count("short") / n == pytest.approx(norm.sf(offset / sigma), abs=0.03)
    assert long.count("long") / n == pytest.approx(norm.sf(offset / sigma), abs=0.03)
    assert set(short) == {"short", "too_short"} and set(long) == {"long", "too_long"}


def test_relative_star_rater_moves_one_grade_against_the_previous_throw() -> None:
    rater = RelativeRater(StarRater(RADIUS, STAR_BORDERS, noise=0.0), jnd=0.1, noise=0.0)
    assert rater.reward_type == "unsigned"
    sequence = [
        (1.2, "1"),   # first throw: absolute
        (0.9, "2"),   # 0.3 m closer: one up
        (0.85, "2"),  # 5 cm closer, below the jnd: same
        (0.6, "3"),
        (0.4, "4"),
        (0.2, "4"),   # no fifth star without a hit
        (0.04, "5"),  # hit
        (0.45, "3"),  # after a hit: absolute again
        (0.75, "2"),  # 0.3 m farther: one down
        (1.1, "1"),
        (1.6, "1"),   # floor
    ]
    assert [rater.rate(e, 0.0) for e, _ in sequence] == [label for _, label in sequence]


def test_relative_signed_rater_grades_within_a_side_and_restarts_on_the_other() -> None:
    rater = RelativeRater(SignedRater(RADIUS, 0.4, 0.4, noise=0.0), jnd=0.1, noise=0.0)
    assert rater.reward_type == "signed"
    sequence = [
        (-1.0, "too_short"),  # absolute
        (-0.7, "short"),      # clearly closer: one up, although beyond the absolute border
        (-0.9, "too_short"),  # clearly farther
        (0.3, "long"),        # other side: absolute
        (0.5, "too_long"),    # clearly farther
        (0.45, "too_long"),   # about the same
        (-0.02, "hit"),
    ]
    assert [rater.rate(e, 0.0) for e, _ in sequence] == [label for _, label in sequence]


def test_relative_rater_comparison_noise_flips_at_the_normal_rate() -> None:
    """Δ = 0.12 m improvement against a 0.1 m jnd: one up with probability Φ(0.02/σ)."""
    sigma, n, ups = 0.04, 3000, 0
    rater = RelativeRater(StarRater(RADIUS, noise=0.0, seed=3), jnd=0.1, noise=sigma)
    for _ in range(n):
        rater.previous = (0.8, "2")
        ups += rater.rate(0.68, 0.0) == "3"
    assert ups / n == pytest.approx(norm.cdf(0.02 / sigma), abs=0.03)


def test_exact_sensor_measures_the_distance() -> None:
    assert ExactSensor().rate(0.3, -0.4) == 0.5
    noisy = ExactSensor(noise=0.02, seed=5)
    measured = np.array([noisy.rate(1.0, 0.0) for _ in range(4000)])
    assert measured.mean() == pytest.approx(1.0, abs=0.002)
    assert measured.std() == pytest.approx(0.02, rel=0.05)


def all_raters(seed: int) -> list[Rater]:
    rng = np.random.default_rng(seed)
    return [StarRater(RADIUS, seed=rng), SignedRater(RADIUS, seed=seed + 1),
            RelativeRater(StarRater(RADIUS, seed=seed + 2)),
            RelativeRater(SignedRater(RADIUS, seed=seed + 3)), ExactSensor(0.01, seed=seed + 4)]


@pytest.mark.parametrize("index", range(5))
def test_raters_round_trip_through_json_and_continue_exactly(index: int) -> None:
    rng = np.random.default_rng(9)
    original = all_raters(21)[index]
    for e in rng.uniform(-1.2, 1.2, 25):
        original.rate(float(e), 0.01)
    state = original.to_json()
    restored = rater_from_json(state)
    assert restored.to_json() == state
    assert type(restored) is type(original) and restored.reward_type == original.reward_type
    later = rng.uniform(-1.2, 1.2, 50)
    assert [original.rate(float(e), 0.02) for e in later] == \
        [restored.rate(float(e), 0.02) for e in later]


def test_same_seed_same_judgements() -> None:
    first, second = all_raters(4), all_raters(4)
    for a, b in zip(first, second, strict=True):
        assert [a.rate(0.45, 0.0) for _ in range(30)] == [b.rate(0.45, 0.0) for _ in range(30)]


def test_labels_are_those_of_the_rewards() -> None:
    rng = np.random.default_rng(0)
    star, signed = StarRater(RADIUS, seed=0), SignedRater(RADIUS, seed=0)
    for e in rng.uniform(-1.5, 1.5, 500):
        assert star.rate(float(e), 0.0) in labels("unsigned")
        assert signed.rate(float(e), 0.0) in labels("signed")


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="three increasing"):
        StarRater(RADIUS, (0.5, 0.25, 1.0))
    with pytest.raises(ValueError, match="three increasing"):
        StarRater(0.3, (0.25, 0.5, 1.0))
    with pytest.raises(ValueError, match="noise"):
        SignedRater(RADIUS, noise=-0.1)
    with pytest.raises(ValueError, match="target_radius"):
        SignedRater(0.0)
    with pytest.raises(ValueError, match="not a rater state"):
        rater_from_json('{"kind": "psychic"}')


# ------------------------------------------------------------------------- the noise model
# The documented model: at every judgement each configured border is moved by its own
# N(0, σ²) draw; the hit border (the target's rim) never moves. Each bound below is stated with
# its false-alarm probability for a correct rater and any seed; the seeds make the runs exact.

NOISE_SAMPLES = 20_000
FALSE_ALARM = 1e-6  # per check: a correct rater fails one of these with probability ≤ 1e-6
SIGMA = 0.05


@pytest.mark.parametrize("make", [
    lambda: StarRater(RADIUS, STAR_BORDERS, noise=0.3, seed=21),
    lambda: SignedRater(RADIUS, *SIGNED_BORDERS, noise=0.3, seed=22),
], ids=["stars", "signed"])
def test_the_hit_border_carries_no_noise(make: object) -> None:
    """1 mm inside the rim is always a hit, 1 mm outside never, under a border noise of 0.3 m:
    a rim moved by that noise would flip each of these with probability Φ(-0.001/0.3) ≈ 0.5."""
    rater = make()  # type: ignore[operator]
    hit = "5" if isinstance(rater, StarRater) else "hit"
    for along, across in ((1.0, 0.0), (-1.0, 0.0), (0.6, 0.8), (0.0, -1.0)):
        inside = [rater.rate((RADIUS - 0.001) * along, (RADIUS - 0.001) * across)
                  for _ in range(2000)]
        outside = [rater.rate((RADIUS + 0.001) * along, (RADIUS + 0.001) * across)
                   for _ in range(2000)]
        assert inside.count(hit) == 2000
        assert outside.count(hit) == 0


def check_independent_normal_noise(noise: np.ndarray, sigma: float) -> None:
    """``noise`` (samples × borders) is N(0, σ²) per border, the borders uncorrelated.

    - mean: |x̄| ≤ z·σ/√n with z = Φ⁻¹(1 − α/2) (α = FALSE_ALARM): ≈ 4.9 σ/√n, 0.0017 m here;
    - standard deviation: (n−1)s²/σ² within the χ²(n−1) interval of probability 1 − α (s within
      ±3.5 % of σ at n = 20 000); a noise of σ·√3 or σ² would be far outside;
    - distribution: Kolmogorov–Smirnov against N(0, σ²), p > α;
    - independence: every pair's Pearson r has p > α (|r| ≲ 0.035 at n = 20 000); one shared
      draw gives r = 1.
    """
    from scipy import stats

    n, k = noise.shape
    z = norm.isf(FALSE_ALARM / 2)
    chi_low, chi_high = stats.chi2.ppf([FALSE_ALARM / 2, 1 - FALSE_ALARM / 2], n - 1)
    for j in range(k):
        x = noise[:, j]
        assert abs(x.mean()) <= z * sigma / math.sqrt(n), (j, x.mean())
        assert chi_low <= (n - 1) * x.var(ddof=1) / sigma**2 <= chi_high, (j, x.std(ddof=1))
        assert stats.kstest(x, stats.norm(0.0, sigma).cdf).pvalue > FALSE_ALARM, j
    for i in range(k):
        for j in range(i + 1, k):
            r = stats.pearsonr(noise[:, i], noise[:, j])
            assert r.pvalue > FALSE_ALARM, (i, j, r.statistic)


def test_star_borders_move_by_independent_normal_noise() -> None:
    rater = StarRater(RADIUS, STAR_BORDERS, noise=SIGMA, seed=31)
    drawn = np.array([rater.judgement_borders() for _ in range(NOISE_SAMPLES)])
    check_independent_normal_noise(drawn - np.asarray(STAR_BORDERS), SIGMA)


def test_signed_borders_move_by_independent_normal_noise() -> None:
    """A judgement uses only one side's border, so the labels cannot show whether the two
    share a draw: the borders a judgement is made with can."""
    rater = SignedRater(RADIUS, *SIGNED_BORDERS, noise=SIGMA, seed=32)
    drawn = np.array([rater.judgement_borders() for _ in range(NOISE_SAMPLES)])
    check_independent_normal_noise(drawn - np.asarray(SIGNED_BORDERS), SIGMA)


def test_each_rating_is_made_with_that_judgements_borders() -> None:
    """rate() judges with judgement_borders(): the same seed gives the label the drawn borders
    give, throw by throw (a rater drawing its noise elsewhere, or not at all, differs)."""
    star, star_twin = (StarRater(RADIUS, STAR_BORDERS, noise=SIGMA, seed=41) for _ in range(2))
    signed, signed_twin = (SignedRater(RADIUS, *SIGNED_BORDERS, noise=SIGMA, seed=42)
                           for _ in range(2))
    for e, lat in throws(3000, seed=4):
        borders = star_twin.judgement_borders()
        d = math.hypot(e, lat)
        expected = "5" if d <= RADIUS else str(1 + int(np.count_nonzero(d <= borders)))
        assert star.rate(e, lat) == expected
        short, long = signed_twin.judgement_borders()
        if d <= RADIUS:
            expected = "hit"
        elif e < 0:
            expected = "too_short" if -e > short else "short"
        else:
            expected = "too_long" if e > long else "long"
        assert signed.rate(e, lat) == expected


def test_close_star_borders_give_the_labels_of_independent_draws() -> None:
    """From the labels alone: borders 0.30, 0.31, 0.32 m with σ = 5 cm and a throw at 0.31 m.
    The star count is 2 + the number of borders the throw is within; with independent draws it
    is Poisson-binomial (p = Φ(-0.2), ½, Φ(0.2)), with one shared draw it is 1★ or 4★ only
    (P(2★ or 3★) ≈ 0.16 instead of 0.72). χ² goodness of fit over n = 20 000 ratings, p > 1e-6."""
    from scipy import stats

    borders = (0.30, 0.31, 0.32)
    rater = StarRater(RADIUS, borders, noise=SIGMA, seed=51)
    counts = Counter(rater.rate(0.31, 0.0) for _ in range(NOISE_SAMPLES))
    p = [norm.cdf((b - 0.31) / SIGMA) for b in borders]
    within = np.array([1.0])  # distribution of how many borders the throw is within
    for pi in p:
        within = np.convolve(within, [1 - pi, pi])
    observed = [counts[str(1 + k)] for k in range(4)]
    assert sum(observed) == NOISE_SAMPLES
    assert stats.chisquare(observed, within * NOISE_SAMPLES).pvalue > FALSE_ALARM, observed


# ------------------------------------------------------------- settings, defaults, the model


def test_defaults_are_the_documented_borders_and_noise() -> None:
    from study.raters import BORDER_NOISE, RELATIVE_JND, RELATIVE_NOISE, SIGNED_BORDER

    assert (STAR_BORDERS, SIGNED_BORDER, BORDER_NOISE) == ((0.25, 0.5, 1.0), 0.4, 0.05)
    assert (RELATIVE_JND, RELATIVE_NOISE) == (0.1, 0.05)
    star = StarRater(RADIUS)
    assert (star.borders, star.noise, star.target_radius) == ((0.25, 0.5, 1.0), 0.05, RADIUS)
    signed = SignedRater(RADIUS)
    assert (signed.short_border, signed.long_border, signed.noise) == (0.4, 0.4, 0.05)
    relative = RelativeRater(star)
    assert (relative.jnd, relative.noise, relative.previous) == (0.1, 0.05, None)
    assert ExactSensor().noise == 0.0


def test_settings_at_their_limits() -> None:
    """Noise 0 and jnd 0 are allowed, a radius or border of 0, a negative, infinite or NaN value
    is not; the star borders must be strictly increasing beyond the radius."""
    StarRater(RADIUS, noise=0.0)
    RelativeRater(StarRater(RADIUS), jnd=0.0, noise=0.0)
    ExactSensor(noise=0.0)
    message = (r"^borders must be three increasing distances \(4★, 3★, 2★\) beyond the target "
               r"radius 0\.05, got \(0\.25, 0\.25, 1\.0\)$")
    with pytest.raises(ValueError, match=message):
        StarRater(RADIUS, (0.25, 0.25, 1.0))
    for borders in ((0.25, 0.5, 0.5), (0.05, 0.5, 1.0), (0.25, 0.5), (0.25, 0.5, 1.0, 2.0)):
        with pytest.raises(ValueError, match="^borders must be three increasing"):
            StarRater(RADIUS, borders)
    for bad in (0.0, -0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match=rf"^short_border must be a positive number of "
                                             rf"metres, got {re.escape(repr(bad))}$"):
            SignedRater(RADIUS, short_border=bad)
        with pytest.raises(ValueError, match="^long_border must be a positive"):
            SignedRater(RADIUS, long_border=bad)
        with pytest.raises(ValueError, match="^target_radius must be a positive"):
            StarRater(bad)
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match=rf"^noise must be a number of metres ≥ 0, got "
                                             rf"{re.escape(repr(bad))}$"):
            ExactSensor(noise=bad)
        with pytest.raises(ValueError, match="^noise must be"):
            StarRater(RADIUS, noise=bad)
        with pytest.raises(ValueError, match="^jnd must be"):
            RelativeRater(StarRater(RADIUS), jnd=bad)
        with pytest.raises(ValueError, match="^noise must be"):
            RelativeRater(StarRater(RADIUS), noise=bad)
    for text in ('{"kind": "psychic"}', "[1]", "{}"):
        with pytest.raises(ValueError, match=r"^not a rater state \(kind must be one of star, "
                                             r"signed, relative, exact\)$"):
            rater_from_json(text)


def test_a_relative_rater_round_trips_its_memory_and_its_wrapped_rater() -> None:
    rater = RelativeRater(SignedRater(RADIUS, 0.3, 0.5, noise=0.02, seed=6), jnd=0.07,
                          noise=0.03)
    rater.rate(-0.8, 0.0)
    restored = rater_from_json(rater.to_json())
    assert isinstance(restored, RelativeRater) and isinstance(restored.absolute, SignedRater)
    assert (restored.jnd, restored.noise) == (0.07, 0.03)
    assert restored.previous == rater.previous and rater.previous is not None
    assert (restored.absolute.short_border, restored.absolute.long_border,
            restored.absolute.noise) == (0.3, 0.5, 0.02)
    star = RelativeRater(StarRater(RADIUS, (0.2, 0.4, 0.9), noise=0.01, seed=2))
    again = rater_from_json(star.to_json())
    assert isinstance(again, RelativeRater) and again.previous is None
    assert isinstance(again.absolute, StarRater) and again.absolute.borders == (0.2, 0.4, 0.9)


def test_the_exact_sensor_adds_its_noise_to_each_coordinate() -> None:
    """The measured distance from landing errors moved by N(0, σ²) along and across: with the
    landing at the centre, d² / σ² is χ² with 2 degrees of freedom (KS test, p > 1e-6 at
    n = 20 000); noise on one coordinate only, or on the distance, is far from it."""
    from scipy import stats

    sensor = ExactSensor(noise=0.02, seed=8)
    d = np.array([sensor.rate(0.0, 0.0) for _ in range(NOISE_SAMPLES)])
    assert stats.kstest((d / 0.02) ** 2, stats.chi2(2).cdf).pvalue > FALSE_ALARM
    twin = np.random.Generator(np.random.PCG64(8))
    sensor = ExactSensor(noise=0.02, seed=8)
    for e, lat in ((0.3, -0.4), (1.0, 0.2), (-0.5, 0.0)):
        n_along, n_across = 0.02 * twin.standard_normal(2)
        assert sensor.rate(e, lat) == math.hypot(e + n_along, lat + n_across)


def _model() -> Any:
    from study.raters import RaterModel

    return RaterModel(target_radius=RADIUS, star_borders=(0.2, 0.4, 0.8), star_noise=0.03,
                      signed_short_border=0.35, signed_long_border=0.45, signed_noise=0.04,
                      relative_jnd=0.09, relative_noise=0.06, exact_noise=0.01)


def test_the_rater_model_builds_each_conditions_rater_with_its_settings() -> None:
    model = _model()
    star = model.rater("unsigned", 1)
    assert isinstance(star, StarRater)
    assert (star.target_radius, star.borders, star.noise) == (RADIUS, (0.2, 0.4, 0.8), 0.03)
    signed = model.rater("signed", 1)
    assert isinstance(signed, SignedRater)
    assert (signed.target_radius, signed.short_border, signed.long_border, signed.noise) == (
        RADIUS, 0.35, 0.45, 0.04)
    exact = model.rater("exact", 1)
    assert isinstance(exact, ExactSensor) and exact.noise == 0.01
    relative = model.rater("relative", 1)
    assert isinstance(relative, RelativeRater) and isinstance(relative.absolute, StarRater)
    assert (relative.jnd, relative.noise) == (0.09, 0.06)
    relative = model.rater("relative", 1, relative_labels="signed")
    assert isinstance(relative, RelativeRater) and isinstance(relative.absolute, SignedRater)
    # one generator serves the whole rater, seeded as given
    assert model.rater("unsigned", 5).to_json() == StarRater(
        RADIUS, (0.2, 0.4, 0.8), 0.03, seed=5).to_json()
    with pytest.raises(ValueError, match=r"^no rater for 'stars'; expected one of exact, "
                                         r"unsigned, signed, relative$"):
        model.rater("stars")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^relative labels must be unsigned or signed, not "
                                         r"'exact'$"):
        model.rater("relative", relative_labels="exact")  # type: ignore[arg-type]


def test_the_rater_models_scale_moves_the_person_not_the_rim_nor_the_sensor() -> None:
    model = _model()
    star = model.rater("unsigned", 1, scale=2.0)
    assert isinstance(star, StarRater)
    assert (star.target_radius, star.borders, star.noise) == (RADIUS, (0.4, 0.8, 1.6), 0.06)
    signed = model.rater("signed", 1, scale=2.0)
    assert isinstance(signed, SignedRater)
    assert (signed.target_radius, signed.short_border, signed.long_border, signed.noise) == (
        RADIUS, 0.7, 0.9, 0.08)
    relative = model.rater("relative", 1, relative_labels="signed", scale=2.0)
    assert isinstance(relative, RelativeRater) and isinstance(relative.absolute, SignedRater)
    assert (relative.jnd, relative.noise, relative.absolute.short_border) == (0.18, 0.12, 0.7)
    exact = model.rater("exact", 1, scale=2.0)
    assert isinstance(exact, ExactSensor) and exact.noise == 0.01


def test_the_noise_draws_are_the_generators_own_in_order() -> None:
    """Bit for bit (what a resumed batch run or bot relies on): a judgement's borders are the
    configured ones plus σ times the generator's next standard normals; the relative rater's
    perceived improvement is the true one plus σ times the next."""
    twin = np.random.Generator(np.random.PCG64(61))
    star = StarRater(RADIUS, STAR_BORDERS, noise=SIGMA, seed=61)
    for _ in range(3):
        expected = np.asarray(STAR_BORDERS) + SIGMA * twin.standard_normal(3)
        assert star.judgement_borders().tolist() == expected.tolist()
    twin = np.random.Generator(np.random.PCG64(62))
    signed = SignedRater(RADIUS, *SIGNED_BORDERS, noise=SIGMA, seed=62)
    for _ in range(3):
        expected = np.asarray(SIGNED_BORDERS) + SIGMA * twin.standard_normal(2)
        assert signed.judgement_borders() == tuple(expected.tolist())
    # improvement 0.2 m + 0.25·z against a jnd of 0.2: one up when z > 0, down when z < -1.6
    twin = np.random.Generator(np.random.PCG64(63))
    relative = RelativeRater(StarRater(RADIUS, noise=0.0, seed=63), jnd=0.2, noise=0.25)
    for _ in range(40):
        relative.previous = (0.8, "2")
        improvement = 0.2 + 0.25 * twin.standard_normal()
        step = int(improvement > 0.2) - int(improvement < -0.2)
        assert relative.rate(0.6, 0.0) == str(2 + step)


def test_the_relative_rater_at_its_exact_borders() -> None:
    """On the rim is a hit; an improvement of exactly the jnd (either way) is no step; a purely
    lateral miss belongs to the long side; the long grades are ("too_long", "long")."""
    rater = RelativeRater(SignedRater(RADIUS, 0.4, 0.4, noise=0.0), jnd=0.25, noise=0.0)
    rater.previous = (0.3, "long")
    assert rater.rate(RADIUS, 0.0) == "hit"  # on the rim, though 0.25 closer than a "long"
    rater.previous = (0.75, "too_short")
    assert rater.rate(-0.5, 0.0) == "too_short"  # 0.25 closer: exactly the jnd, no step
    rater.previous = (0.5, "short")
    assert rater.rate(-0.75, 0.0) == "short"  # 0.25 farther: no step down either
    rater.previous = (0.5, "short")
    assert rater.rate(0.0, 0.3) == "long"  # lateral: the long side, judged absolutely
    rater = RelativeRater(SignedRater(RADIUS, 0.4, 0.4, noise=0.0), jnd=0.1, noise=0.0)
    assert [rater.rate(e, 0.0) for e in (0.6, 0.45)] == ["too_long", "long"]  # up, relatively


def test_signed_settings_errors_name_the_setting() -> None:
    with pytest.raises(ValueError, match=r"^target_radius must be a positive number of metres, "
                                         r"got 0\.0$"):
        SignedRater(0.0)
    with pytest.raises(ValueError, match=r"^noise must be a number of metres ≥ 0, got -1\.0$"):
        SignedRater(RADIUS, noise=-1.0)


def test_the_rater_model_seeds_every_rater_with_the_given_seed() -> None:
    model = _model()
    assert model.rater("exact", 5).to_json() == ExactSensor(0.01, seed=5).to_json()
    assert model.rater("signed", 5).to_json() == SignedRater(
        RADIUS, 0.35, 0.45, 0.04, seed=5).to_json()
    assert model.rater("relative", 5).to_json() == RelativeRater(
        StarRater(RADIUS, (0.2, 0.4, 0.8), 0.03, seed=5), 0.09, 0.06).to_json()
