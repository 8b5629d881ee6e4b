"""How the learner's exploration was chosen: ``python -m study.batch.tune``.

The paper (§2.2): "Variance of the noise (σ²) is the only tuning parameter of this method", and
(§5) setting it is "very difficult and time-consuming". The simulated raters model a *person*
(their borders and noise are not the learner's to tune), so this sweep varies only the learner:
the exploration σ, and in a second stage the importance sampler's size L at the chosen σ. One
setting is chosen for all reward types, as the paper used one learner for all of them.

The sweep
---------
- Grid: every paper reward type (exact, unsigned, signed) × the configuration's 10 targets
  (2.4–4.0 m) × 120 iterations, kinematic physics. The reproduce run reports base seed 0; the
  sweep uses seeds 1 and 2, so the choice is not fitted to the trials it reports.
- Shape of σ (kept fixed, see below): only the joints the demonstration moves (S2, E1, W1)
  explore, each in proportion to its speed limit q̇_max: σ_w = k_w · q̇_max, σ_g = k_g · q̇_max
  (k_g in seconds), σ_y0 = 0.
- Stage 1 (screen): k_w × k_g (:data:`K_W` × :data:`K_G`) at L = 5, 10 trials per target (seed
  1). The former shipped default (the same σ for every joint) is a reference row.
- Stage 1b (confirm): the :data:`N_CONFIRM` best of stage 1 again on 20 more trials per target
  (seed 2), pooled: 30 trials per target, 300 per reward, as many as the reproduce grid. A
  10-trial share has a standard error of about 5 points, too much to rank on alone.
- Stage 2: the importance sampler size L (:data:`L_VALUES`) at the stage-1b choice, on the same
  30 trials per target.
- Criterion, over the rows of stages 1b and 2: the largest *lowest* share of trials that hit
  within 120 iterations over the three rewards (a setting must work for every reward, not only
  on average), where shares within one binomial standard error of the best count as tied
  (300 trials per reward cannot tell 95 % from 94 % apart: the standard error is 1.3 points);
  ties broken by the lower mean over the three rewards of the mean first-hit iteration (misses
  counted as 121). The tie rule was added after a first run for the centred demonstration,
  ranked by the raw shares, chose k_w 30 s, k_g 0.1 s, L 10 (95 %, against 94 % for settings
  whose first hits came about 30 % sooner), and on the reported seed 0 that setting's mean
  policy ended 15 cm from the target (exact reward) where the former setting's ended 1 cm.

Why this shape: the landing's lateral error depends on S1, S3 and E2 (about 2, 1.5 and 1.1 m
per rad of goal) and none of the labelled rewards says anything about the side (the signed
buttons are about along the throw only), so exploring those joints only scatters throws
sideways; y0 does not change the landing at all (the spring forgets the start before the
release) and only makes proposals infeasible. Scaling by the speed limit keeps each joint's
share of the infeasible proposals alike.

``python -m study.batch.tune --write`` regenerates ``study/batch/tuning.md`` (shipped;
``throwlab reproduce`` copies it into its output folder and links it from ``summary.md``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from study.batch import analysis, executors
from study.batch.runner import chunks, default_chunk_size, run_chunk
from study.batch.settings import (
    PAPER_CONDITIONS,
    load_study_config,
    params_of,
    settings_from_params,
)
from study.batch.store import TrialResult
from study.batch.table import ThrowTable
from study.raters import BorderModel

MOVED = np.array([0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
"""The joints the demonstration moves (S2, E1, W1); the others stay at 0 in it."""

K_W = (20.0, 30.0, 40.0, 50.0, 60.0, 80.0)
"""Stage 1: σ_w = k_w · q̇_max (per joint, rad/s → weight units)."""
K_G = (0.0, 0.03, 0.06, 0.1)
"""Stage 1: σ_g = k_g · q̇_max (s · rad/s = rad)."""
STAGE1_L = 5
"""Stage 1 importance sampler size."""
L_VALUES = (2, 3, 5, 10)
"""Stage 2: importance sampler sizes tried at the stage-1b choice."""
N_CONFIRM = 4
"""Stage 1b: how many of the best stage-1 settings are confirmed on more trials."""
SEED = 1
"""Base seed of the sweep (the reproduce run uses 0)."""
REWARDS = PAPER_CONDITIONS

TUNING_FILE = Path(__file__).with_name("tuning.md")
"""Where ``--write`` puts the sweep's report (shipped with the package)."""


@dataclass(frozen=True)
class Candidate:
    """One learner setting of the sweep."""

    name: str
    k_w: float | None  # None: not of the per-speed-limit shape (the reference row)
    k_g: float | None
    n_best: int
    sigma_w: float | tuple[float, ...]
    sigma_g: float | tuple[float, ...]
    sigma_y0: float | tuple[float, ...] = 0.0
    stage: str = "1"


def shaped(k_w: float, k_g: float, n_best: int, stage: str = "1") -> Candidate:
    """σ on the moved joints in proportion to their speed limits."""
    from sim.robot import VELOCITY_LIMITS

    vl = np.asarray(VELOCITY_LIMITS)
    return Candidate(
        name=f"k_w {k_w:g}, k_g {k_g:g} s, L {n_best}", k_w=k_w, k_g=k_g, n_best=n_best,
        sigma_w=tuple(float(x) for x in np.round(k_w * vl * MOVED, 3)),
        sigma_g=tuple(float(x) for x in np.round(k_g * vl * MOVED, 4)), stage=stage)


REFERENCE = Candidate("former default: σ_w 30, σ_g 0.02, σ_y0 0.01 on every joint, L 10",
                      None, None, 10, 30.0, 0.02, 0.01, stage="ref")


@dataclass
class Row:
    """The sweep's outcome for one candidate (over all the trials it was run on)."""

    candidate: Candidate
    results: list[TrialResult]
    seconds: float
    trials: int  # per reward and target
    seeds: tuple[int, ...]

    def __post_init__(self) -> None:
        table = ThrowTable.from_trials(self.results)
        self.summaries = {s.reward: s for s in analysis.summarise(table, REWARDS)}
        self.proposals = float(np.mean([r.proposals.mean() for r in self.results]))

    @property
    def lowest_hit_share(self) -> float:
        return min(s.hit_share for s in self.summaries.values())

    @property
    def mean_first_hit(self) -> float:
        """Mean over the rewards of each reward's mean first-hit iteration (misses = N + 1)."""
        return float(np.mean([s.mean_first_hit for s in self.summaries.values()]))

    def key(self) -> tuple[float, float]:
        """Sort key of the criterion: best first."""
        return (-self.lowest_hit_share, self.mean_first_hit)

    def pooled(self, other: Row) -> Row:
        """This row's trials together with another run of the same candidate."""
        return Row(self.candidate, self.results + other.results, self.seconds + other.seconds,
                   self.trials + other.trials, self.seeds + other.seeds)


def evaluate(candidate: Candidate, executor: executors.Executor, *, trials: int = 10,
             seed: int = SEED, iterations: int = 120, border_model: BorderModel = "metres") -> Row:
    """Run the reduced grid with this learner setting (the shipped configuration otherwise)."""
    base = params_of(load_study_config(None))
    params = replace(base, learner=base.learner.model_copy(update={
        "sigma_w": candidate.sigma_w, "sigma_g": candidate.sigma_g,
        "sigma_y0": candidate.sigma_y0, "n_best": candidate.n_best}))
    settings = settings_from_params(params, conditions=REWARDS, trials=trials,
                                    iterations=iterations, seed=seed,
                                    border_model=border_model)
    t0 = time.perf_counter()
    size = default_chunk_size(settings.grid.n_trials, executor.workers, "kinematic")
    results = [r for _, rs in executor.map_unordered(
        run_chunk, chunks(settings, settings.grid.keys(), size)) for r in rs]
    return Row(candidate, results, time.perf_counter() - t0, trials, (seed,))


def choose(rows: Sequence[Row]) -> Row:
    """The criterion: the largest lowest hit share, where a share within one binomial standard
    error √(p(1 − p)/n) of the best one counts as equal (n trials per reward do not tell such
    shares apart); among those, the lowest mean first-hit iteration."""
    best = min(rows, key=Row.key)
    p = best.lowest_hit_share
    n = min(s.n_trials for s in best.summaries.values())
    tied = [r for r in rows if r.lowest_hit_share >= p - math.sqrt(p * (1.0 - p) / n)]
    return min(tied, key=lambda r: (r.mean_first_hit, -r.lowest_hit_share))


def _cell(s: analysis.RewardSummary) -> str:
    return f"{100 * s.hit_share:.0f} % / {s.mean_first_hit:.1f}"


def table(rows: Sequence[Row], chosen: Row | None = None) -> str:
    """The sweep as a Markdown table: by stage, best first by the criterion within a stage."""
    head = ("| stage | setting | trials / target | "
            + " | ".join(f"{r}: hit ≤ 120 / mean first hit" for r in REWARDS)
            + " | lowest hit share | mean of means | proposals / iteration |")
    lines = [head, "|---|---|---:|" + "---:|" * (len(REWARDS) + 3)]
    order = {"1": 2, "ref": 3, "1b": 0, "2": 1}
    for row in sorted(rows, key=lambda r: (order.get(r.candidate.stage, 9), r.key())):
        mark = " **(chosen)**" if chosen is not None and row is chosen else ""
        lines.append(
            f"| {row.candidate.stage} | {row.candidate.name}{mark} | {row.trials} | "
            + " | ".join(_cell(row.summaries[r]) for r in REWARDS)
            + f" | {100 * row.lowest_hit_share:.0f} % | {row.mean_first_hit:.1f} | "
            f"{row.proposals:.2f} |")
    return "\n".join(lines)


def sweep(executor: executors.Executor, *, trials: int = 10, confirm_trials: int = 20,
          n_confirm: int = N_CONFIRM, seed: int = SEED, k_w: Sequence[float] = K_W,
          k_g: Sequence[float] = K_G, l_values: Sequence[int] = L_VALUES,
          iterations: int = 120, progress: bool = True) -> tuple[list[Row], Row]:
    """The stages of the module docstring; every row run and the chosen one.

    Rows of stage 1 and the reference hold ``trials`` trials per target (seed ``seed``); rows
    of stages 1b and 2 hold those plus ``confirm_trials`` more (seed ``seed + 1``).
    """
    rows: list[Row] = []

    def run(candidate: Candidate, n: int, s: int) -> Row:
        row = evaluate(candidate, executor, trials=n, seed=s, iterations=iterations)
        if progress:
            print(f"{candidate.name} (stage {candidate.stage}, {n} trials, seed {s}): lowest "
                  f"hit share {100 * row.lowest_hit_share:.0f} %, mean first hit "
                  f"{row.mean_first_hit:.1f}, {row.seconds:.0f} s", flush=True)
        return row

    stage1 = [run(shaped(w, g, STAGE1_L), trials, seed) for w in k_w for g in k_g]
    rows += stage1
    rows.append(run(REFERENCE, trials, seed))
    confirmed = []
    for row in sorted(stage1, key=Row.key)[:n_confirm]:
        c = replace(row.candidate, stage="1b")
        confirmed.append(row.pooled(run(c, confirm_trials, seed + 1)))
        confirmed[-1].candidate = c
    rows += confirmed
    best = choose(confirmed)
    assert best.candidate.k_w is not None and best.candidate.k_g is not None
    stage2 = []
    for n_best in l_values:
        if n_best != best.candidate.n_best:
            c = shaped(best.candidate.k_w, best.candidate.k_g, n_best, stage="2")
            stage2.append(run(c, trials, seed).pooled(run(c, confirm_trials, seed + 1)))
    rows += stage2
    return rows, choose(confirmed + stage2)


def report(rows: Sequence[Row], chosen: Row, *, trials: int, confirm_trials: int, seed: int,
           seconds: float, workers: int) -> str:
    """``tuning.md``: what was swept, the criterion, the table and the choice."""
    c = chosen.candidate
    lines = [
        "# How the learner's exploration σ was chosen",
        "",
        "Generated by `python -m study.batch.tune --write` (see `study/batch/tune.py` for the "
        "reasoning). "
        "Only the learner was varied; the simulated raters (borders, noise) are the shipped "
        "person model throughout.",
        "",
        f"- Grid per setting: {', '.join(REWARDS)} × 10 targets (2.4–4.0 m) × 120 iterations, "
        f"kinematic physics; stage 1 and `ref`: {trials} trials per target (seed {seed}); "
        f"stages 1b and 2: those and {confirm_trials} more (seed {seed + 1}). The reproduce run "
        "reports seed 0.",
        "- σ shape: only S2, E1, W1 explore; σ_w = k_w · q̇_max, σ_g = k_g · q̇_max (q̇_max: each "
        "joint's speed limit), σ_y0 = 0. Stage 1: k_w × k_g at L = 5 (screen); 1b: the "
        f"{N_CONFIRM} best of stage 1 confirmed on more trials; 2: L at the 1b choice; `ref`: "
        "the former shipped default.",
        "- Criterion (over stages 1b and 2): the largest lowest share of trials hitting within "
        "120 iterations over the three rewards, shares within one binomial standard error of the "
        "best counting as tied; ties: the lower mean (over the rewards) of the mean first-hit "
        "iteration (misses counted as 121). See `study/batch/tune.py` for why the tie rule.",
        "- Cells: share of trials that hit within 120 iterations / mean first-hit iteration "
        "(misses counted as 121). Proposals per iteration above 1 are infeasible proposals "
        "(re-proposed). With 100 trials per reward a share has a standard error of about 5 "
        "points, with 300 about 3.",
        f"- {len(rows)} runs in {seconds / 60:.1f} min on {workers} worker(s).",
        "",
        table(rows, chosen),
        "",
        _lowest_line(rows),
        "",
        f"**Chosen: {c.name}**: σ_w = {_listed(c.sigma_w)}, σ_g = {_listed(c.sigma_g)} rad "
        f"(joints S1…W2), σ_y0 = 0, L = {c.n_best} (lowest hit share "
        f"{100 * chosen.lowest_hit_share:.0f} %).",
        "",
    ]
    return "\n".join(lines)


def _lowest_line(rows: Sequence[Row]) -> str:
    """Which reward holds the lowest hit share, counted over the runs."""
    counts: dict[str, int] = {}
    for row in rows:
        worst = min(row.summaries.values(), key=lambda s: s.hit_share).reward
        counts[worst] = counts.get(worst, 0) + 1
    parts = ", ".join(f"{r} in {n}" for r, n in sorted(counts.items(), key=lambda kv: -kv[1]))
    return f"The reward with the lowest hit share: {parts} of the {len(rows)} runs."


def _listed(v: float | tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]" if isinstance(v, tuple) else f"{v:g}"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m study.batch.tune", description=__doc__.split(
        "\n")[0])
    parser.add_argument("--trials", type=int, default=10,
                        help="stage 1: trials per reward and target")
    parser.add_argument("--confirm-trials", type=int, default=20,
                        help="stages 1b and 2: more trials per reward and target")
    parser.add_argument("--seed", type=int, default=SEED, help="base seed of the sweep")
    parser.add_argument("--workers", type=int, default=None, help="worker processes")
    parser.add_argument("--write", action="store_true", help=f"write {TUNING_FILE.name}")
    args = parser.parse_args(argv)
    workers = args.workers or executors.default_workers()
    pool = executors.make_executor("local", workers)
    t0 = time.perf_counter()
    try:
        rows, chosen = sweep(pool, trials=args.trials, confirm_trials=args.confirm_trials,
                             seed=args.seed)
    finally:
        pool.close()
    text = report(rows, chosen, trials=args.trials, confirm_trials=args.confirm_trials,
                  seed=args.seed, seconds=time.perf_counter() - t0, workers=workers)
    print(text)
    if args.write:
        TUNING_FILE.write_text(text, encoding="utf-8")
        print(f"wrote {TUNING_FILE}")


if __name__ == "__main__":
    main()
