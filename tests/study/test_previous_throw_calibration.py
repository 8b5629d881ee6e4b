"""study.previous_throw's type-I error and power on learning runs as a study has them.

Runs of the batch learner (kinematic thrower; the bots' configuration of
tests/server/experimenter/test_report_bots.py: targets 2.6 and 3.0 m, the short demonstration, at
most 30 throws), each cut at its first success as the web study ends a run there. Rated by the
configuration's absolute raters, whose ratings drove the learning, a run has no effect of the
previous throw by construction: its one-sided p must be no more often below 0.05 than chance
allows, and β_Δ must point either way equally often. Rated by the relative rater, most runs
must show the effect.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

import pytest
from scipy import stats

from study import previous_throw as pt
from study.batch.previous_throw_calibration import describe, learning_runs
from study.config import DEFAULT_STUDY_FILE, parse_config
from study.raters import RelativeLabels

pytestmark = pytest.mark.slow

NULL_TRIALS = {"unsigned": 80, "signed": 130}
"""Null runs per target (two targets) and condition: about 130 of each can be modelled (a
signed run more often uses one grade only)."""
POWER_TRIALS = 15
"""Relative-rater runs per target and condition."""

# The module docstring's figures (study.previous_throw), written out: the runs here (other seeds,
# fewer runs) must agree with each within its 99 % binomial range, and the docstring must still
# state it, so neither can change without the other.
DOC_NULL = {"unsigned": 0.017, "signed": 0.007}  # one-sided p < 0.05 among null runs
DOC_NEGATIVE = {"unsigned": 0.45, "signed": 0.43}  # β_Δ < 0 among null runs
DOC_POWER = (0.77, 0.78)  # relative rater, p < 0.05 (bots' configuration)
DOC_TEXT = ("One-sided p < 0.05 in 1.7 % [95 % CI 0.8, 2.9] (stars) and 0.7 % [0.2, 2.1] "
            "(signed) of the modelled runs, p < 0.01 in none; β_Δ < 0 in 45 % and 43 %.",
            "gives p < 0.05 in 77–78 % of its runs (bots' configuration)")


def _within(count: int, n: int, share: float) -> bool:
    """Whether ``count`` of ``n`` is inside the 99 % range of Binomial(n, share)."""
    return bool(stats.binom.ppf(0.005, n, share) <= count <= stats.binom.ppf(0.995, n, share))


def _bots_config_text() -> str:
    text = resources.files("study").joinpath(DEFAULT_STUDY_FILE).read_text(encoding="utf-8")
    for pattern, value in ((r"(?m)^max_iterations = \d+", "max_iterations = 30"),
                           (r"(?m)^distances = \[[^\]]*\]", "distances = [2.6, 3.0]"),
                           (r'(?m)^demonstration = "centre"', 'demonstration = "short"')):
        text, n = re.subn(pattern, value, text)
        assert n == 1, pattern
    return text


@cache
def _fits(condition: RelativeLabels, rater: str) -> tuple[pt.RunFit | None, ...]:
    """The model of every simulated run of ``condition`` rated by ``rater`` (``absolute`` or
    ``relative``), each run cut at its first success."""
    relative = rater == "relative"
    return tuple(learning_runs(parse_config(_bots_config_text()), condition, relative,
                               POWER_TRIALS if relative else NULL_TRIALS[condition], 20261218))


@pytest.mark.parametrize("condition", ["unsigned", "signed"])
def test_absolute_raters_are_significant_no_more_often_than_chance(
        condition: RelativeLabels) -> None:
    fits = [f for f in _fits(condition, "absolute") if f is not None]
    n = len(fits)
    assert n >= 120, n
    below = sum(f.p_directed < 0.05 for f in fits)
    # at most the 99th percentile of Binomial(n, 0.05) (measured: 1–2 % of the runs)
    assert below <= stats.binom.ppf(0.99, n, 0.05), (below, n)
    # the slope of the change points either way as often (99 % two-sided binomial bounds); with
    # the change itself as the added column the ridge made 65–80 % of them negative
    negative = sum(f.beta_change < 0 for f in fits)
    assert stats.binom.ppf(0.005, n, 0.5) <= negative <= stats.binom.ppf(0.995, n, 0.5), \
        (negative, n)
    # and from below: the test is conservative, not dead. At p < 0.25 it rejects in 15–19 % of
    # these runs (an exact test would in 25 %): at least the 0.5th percentile of 10 %, at most
    # the 99.5th of 25 %
    quarter = sum(f.p_directed < 0.25 for f in fits)
    assert stats.binom.ppf(0.005, n, 0.10) <= quarter <= stats.binom.ppf(0.995, n, 0.25), \
        (quarter, n)
    # the docstring's figures for these runs
    assert _within(below, n, DOC_NULL[condition]), (below, n)
    assert _within(negative, n, DOC_NEGATIVE[condition]), (negative, n)
    # all of them as one study (a hundred and more participants): still no effect
    pooled = pt.summarise_fits(condition, fits)
    assert pooled.effect is False and pooled.fisher_p is not None and pooled.fisher_p > 0.5


@pytest.mark.parametrize("condition", ["unsigned", "signed"])
def test_relative_rater_is_found_in_most_runs(condition: RelativeLabels) -> None:
    fits = [f for f in _fits(condition, "relative") if f is not None]
    n = len(fits)
    assert n >= 20, n
    found = sum(f.p_directed < 0.05 for f in fits)
    # the 77–78 % measured on 700 such runs (the docstring), both ways: 70 and 72 % here
    assert _within(found, n, DOC_POWER[0]) and _within(found, n, DOC_POWER[1]), (found, n)
    assert found <= n - 2, (found, n)  # not every run: the relative rater is noisy too
    # the first six of them, as a study of six participants, give the verdict
    six = pt.summarise_fits(condition, fits[:6])
    assert six.effect is True and six.fisher_p is not None and six.fisher_p < 1e-4


def test_the_docstring_states_the_figures_checked_here() -> None:
    doc = " ".join((pt.__doc__ or "").split())
    for text in DOC_TEXT:
        assert text in doc, text


def test_the_measurement_reads_its_numbers_from_the_runs() -> None:
    """``python -m study.batch.previous_throw_calibration``'s lines for the signed null runs:
    the counts of the test above, and simulated studies that (nearly) never find an effect."""
    fits = _fits("signed", "absolute")
    lines = describe(fits)
    modelled = [f for f in fits if f is not None]
    below = sum(f.p_directed < 0.05 for f in modelled)
    assert lines[0].startswith(f"runs {len(fits)}, modelled {len(modelled)}; "
                               f"p < 0.05 {below / len(modelled):.3f} [")
    assert len(lines) == 1 + 4 and all("verdict \"effect\" 0.00" in line for line in lines[1:])
