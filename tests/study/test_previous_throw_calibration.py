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
import warnings
from functools import cache
from importlib import resources

import numpy as np
import pytest
from scipy import stats

from study import previous_throw as pt
from study.batch.runner import run_trials
from study.batch.settings import check_conditions, settings_from_config
from study.config import DEFAULT_STUDY_FILE, parse_config

pytestmark = pytest.mark.slow

NULL_TRIALS = {"unsigned": 80, "signed": 130}
"""Null runs per target (two targets) and condition: about 130 of each can be modelled (a
signed run more often uses one grade only)."""
POWER_TRIALS = 15
"""Relative-rater runs per target and condition."""


def _bots_config_text() -> str:
    text = resources.files("study").joinpath(DEFAULT_STUDY_FILE).read_text(encoding="utf-8")
    for pattern, value in ((r"(?m)^max_iterations = \d+", "max_iterations = 30"),
                           (r"(?m)^distances = \[[^\]]*\]", "distances = [2.6, 3.0]"),
                           (r'(?m)^demonstration = "centre"', 'demonstration = "short"')):
        text, n = re.subn(pattern, value, text)
        assert n == 1, pattern
    return text


@cache
def _fits(condition: str, rater: str) -> tuple[pt.RunFit | None, ...]:
    """The model of every simulated run of ``condition`` rated by ``rater`` (``absolute`` or
    ``relative``), each run cut at its first success."""
    relative = rater == "relative"
    settings = settings_from_config(
        parse_config(_bots_config_text()),
        rewards=check_conditions(["relative" if relative else condition]),
        trials=POWER_TRIALS if relative else NULL_TRIALS[condition], seed=20261218,
        relative_labels="signed" if condition == "signed" else "unsigned")
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for run in run_trials(settings, settings.grid.keys()):
            hits = np.flatnonzero(run.hit)
            end = int(hits[0]) + 1 if hits.size else len(run.label)
            out.append(pt.fit_run(run.distance[:end],
                                  [pt.grade(condition, lab) for lab in run.label[:end]],
                                  pt.HIT_GRADE[condition]))
    return tuple(out)


@pytest.mark.parametrize("condition", ["unsigned", "signed"])
def test_absolute_raters_are_significant_no_more_often_than_chance(condition: str) -> None:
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
    # all of them as one study (a hundred and more participants): still no effect
    pooled = pt.summarise_fits(condition, fits)
    assert pooled.effect is False and pooled.fisher_p is not None and pooled.fisher_p > 0.5


@pytest.mark.parametrize("condition", ["unsigned", "signed"])
def test_relative_rater_is_found_in_most_runs(condition: str) -> None:
    fits = [f for f in _fits(condition, "relative") if f is not None]
    n = len(fits)
    assert n >= 20, n
    share = sum(f.p_directed < 0.05 for f in fits) / n
    assert share >= 0.6, share  # measured on 700 such runs: 77–78 %
    # the first six of them, as a study of six participants, give the verdict
    six = pt.summarise_fits(condition, fits[:6])
    assert six.effect is True and six.fisher_p is not None and six.fisher_p < 1e-4
