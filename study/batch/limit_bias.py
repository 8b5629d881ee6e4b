"""PoWER's limit bias: where its mean goes when every reward ties, with and without the
thrower's re-proposals.

With a constant reward PoWER's update (eq. 7) averages the last L rollouts, so its mean should
wander evenly. The thrower never executes a proposal beyond the joint limits and proposes again
(:meth:`study.thrower.Thrower.select`); the rollouts the learner sees are then its Gaussian
exploration cut to the limits, which leans away from the speed limits, and the mean drifts
towards slower, shorter throws. This module measures it: ``runs`` learners at the shipped
settings start at the demonstration, get a constant reward for ``iterations`` iterations, and
the landing of the final mean policy (limits not checked) is compared with the demonstration's,

- ``every``: every proposal is rated (no limit check: the exploration as PoWER draws it);
- ``repropose``: the shipped thrower's re-proposal policy (what every study does).

``python -m study.batch.limit_bias`` prints the Markdown table of ``docs/reproduce/limits.md``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from study.batch.settings import params_of
from study.config import default_config
from study.learners import Ratings
from study.learners.power_batch import BatchPoWER
from study.thrower import Thrower

VARIANTS = ("every", "repropose")
REWARD = 0.5
"""The constant reward every throw gets."""


@dataclass(frozen=True)
class Drift:
    """Where the mean policies of ``runs`` tied-reward runs ended."""

    variant: str
    runs: int
    shorter: int
    """Runs whose final mean policy lands shorter than the demonstration."""
    median_change: float
    """Median change of the mean policy's landing (m, negative = shorter)."""
    rejected_share: float
    """Share of the proposals the limit check rejected."""

    @property
    def shorter_share(self) -> float:
        return self.shorter / self.runs

    def interval(self) -> tuple[float, float]:
        """Wilson 95 % interval of :attr:`shorter_share`."""
        z, n, p = 1.96, self.runs, self.shorter_share
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return centre - half, centre + half


def measure(variant: str, runs: int = 300, iterations: int = 120, seed: int = 0) -> Drift:
    """The drift of ``runs`` tied-reward PoWER runs (shipped settings, kinematic)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    config = default_config()
    power = config.power
    thrower = Thrower(params_of(config).thrower_settings("kinematic"))
    dmp, kinematic = thrower.dmp, thrower.kinematic
    seeds = np.random.SeedSequence(seed).generate_state(runs, np.uint64) >> np.uint64(1)
    learners = BatchPoWER(dmp.theta, dmp.slices, sigma_w=power.sigma_w,
                          sigma_g=power.sigma_g, sigma_y0=power.sigma_y0,
                          seeds=[int(s) for s in seeds], n_best=power.n_best,
                          tie_break=power.tie_break)
    start = float(kinematic.land(dmp.theta[None])[0, 0])
    targets = np.stack([np.full(runs, start), np.zeros(runs)], axis=1)
    proposed = rejected = 0
    for _ in range(iterations):
        if variant == "every":
            theta, thrown = learners.propose(), np.ones(runs, dtype=bool)
        else:
            selection = thrower.select(learners, targets)
            theta, thrown = selection.theta, selection.landed
            proposed += int(selection.proposals.sum())
            rejected += int(selection.proposals.sum() - thrown.sum())
        learners.update(Ratings(theta=theta, reward=np.full(runs, REWARD), mask=thrown))
    change = kinematic.land(learners.means)[:, 0] - start
    return Drift(variant, runs, int(np.sum(change < 0)), float(np.median(change)),
                 rejected / proposed if proposed else 0.0)


def markdown(drifts: list[Drift], iterations: int, seed: int) -> str:
    """The table of ``docs/reproduce/limits.md``."""
    rows = ["| proposals | runs | ended shorter (95 % interval) | median change of the mean "
            "policy's landing | proposals rejected |", "|---|---|---|---|---|"]
    names = {"every": "every one rated (no limit check)",
             "repropose": "re-proposed beyond the limits (the thrower)"}
    for d in drifts:
        lo, hi = d.interval()
        rows.append(f"| {names[d.variant]} | {d.runs} | {100 * d.shorter_share:.1f} % "
                    f"({100 * lo:.0f}–{100 * hi:.0f} %) | {100 * d.median_change:+.1f} cm | "
                    f"{100 * d.rejected_share:.1f} % |")
    return (f"Constant reward {REWARD:g}, {iterations} iterations, shipped PoWER settings, "
            f"kinematic, base seed {seed}.\n\n" + "\n".join(rows))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--iterations", type=int, default=120)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    drifts = [measure(v, args.runs, args.iterations, args.seed) for v in VARIANTS]
    print(markdown(drifts, args.iterations, args.seed))


if __name__ == "__main__":
    main()
