"""The type-I error and power of :mod:`study.previous_throw`, measured on simulated learning runs.

``python -m study.batch.previous_throw_calibration [--config FILE] [--trials N] [--seed S]``

Runs of the batch learner (:func:`study.batch.runner.run_trials`, kinematic thrower) on every
target of the configuration, each cut at its first success as the web study ends a run there.
Rated by the configuration's absolute raters, whose ratings drove the learning, a run has no
effect of the previous throw by construction (the null); rated by the relative rater, it has one
(power). Printed per condition and kind: the runs modelled, the share of one-sided p below 0.05
and 0.01 with 95 % Clopper–Pearson intervals, the share of β_Δ < 0, a Kolmogorov–Smirnov test of
the p-values against uniform, and the share of simulated studies of 6, 12, 24 and 96
participants (one run each, resampled with replacement from these runs) that get the verdict
"effect". The numbers in :mod:`study.previous_throw`'s docstring came from this.
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from study import previous_throw as pt
from study.batch.runner import run_trials
from study.batch.settings import load_study_config, settings_from_config
from study.config import StudyConfig
from study.raters import RelativeLabels

STUDY_SIZES = (6, 12, 24, 96)
"""Participants of the simulated studies."""
RESAMPLES = 20_000
"""Simulated studies per size."""


def learning_runs(cfg: StudyConfig, condition: RelativeLabels, relative: bool, trials: int,
                  seed: int) -> list[pt.RunFit | None]:
    """The previous-throw model of ``trials`` simulated runs per target of ``condition``, rated
    by the configuration's absolute rater or (``relative``) its relative rater."""
    settings = settings_from_config(cfg, conditions=("relative",) if relative else (condition,),
                                    trials=trials, seed=seed, relative_labels=condition)
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for run in run_trials(settings, settings.grid.keys()):
            hits = np.flatnonzero(run.hit)
            end = int(hits[0]) + 1 if hits.size else len(run.label)
            fits.append(pt.fit_run(run.distance[:end],
                                   [pt.grade(condition, label) for label in run.label[:end]],
                                   pt.HIT_GRADE[condition]))
    return fits


def _share(k: int, n: int) -> str:
    ci = stats.binomtest(k, n).proportion_ci(0.95)
    return f"{k / n:.3f} [{ci.low:.3f}, {ci.high:.3f}]"


def describe(fits: Sequence[pt.RunFit | None], seed: int = 0) -> list[str]:
    """The lines the module prints for one condition and kind of rater (see the docstring)."""
    good = [f for f in fits if f is not None]
    if not good:
        return [f"runs {len(fits)}, none modelled"]
    p = np.array([f.p_directed for f in good])
    n = len(good)
    lines = [f"runs {len(fits)}, modelled {n}; p < 0.05 {_share(int((p < 0.05).sum()), n)}; "
             f"p < 0.01 {_share(int((p < 0.01).sum()), n)}; β_Δ < 0 "
             f"{_share(sum(f.beta_change < 0 for f in good), n)}; KS against uniform p "
             f"{stats.kstest(p, stats.uniform.cdf).pvalue:.2g}"]
    every = np.array([np.nan if f is None else f.p_directed for f in fits])
    rng = np.random.default_rng(seed)
    for size in STUDY_SIZES:
        drawn = every[rng.integers(0, len(fits), (RESAMPLES, size))]
        modelled = np.isfinite(drawn).sum(axis=1)
        # Fisher's statistic over each study's modelled runs, as summarise_fits combines them
        chi2 = -2 * np.nansum(np.log(np.clip(drawn, 1e-300, 1.0)), axis=1)
        fisher = np.where(modelled > 0, stats.chi2.sf(chi2, 2 * np.maximum(modelled, 1)), 1.0)
        lines.append(f"  studies of {size} participants: verdict \"effect\" "
                     f"{_share(int((fisher < pt.ALPHA).sum()), RESAMPLES)}")
    return lines


def main(argv: Sequence[str] | None = None) -> None:
    """Print the measurement for a configuration (the shipped one by default)."""
    parser = argparse.ArgumentParser(prog="python -m study.batch.previous_throw_calibration",
                                     description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--config", type=Path, help="study configuration TOML (default: shipped)")
    parser.add_argument("--trials", type=int, default=100, help="runs per target and condition")
    parser.add_argument("--seed", type=int, default=7, help="base seed of the runs")
    args = parser.parse_args(argv)
    cfg = load_study_config(args.config)
    for condition in ("unsigned", "signed"):
        for relative in (False, True):
            kind = "relative rater (power)" if relative else "absolute rater (null)"
            print(f"{condition}, {kind}:")
            for line in describe(learning_runs(cfg, condition, relative, args.trials,
                                               args.seed)):
                print("  " + line)


if __name__ == "__main__":
    main()
