"""BatchPoWER (study/learners/power_batch.py) against one study.learners.power.PoWER per trial,
bit for bit.

Every comparison is :func:`numpy.array_equal` (or equal JSON text), never a tolerance: the batch
runner's results must not depend on whether the learners ran as a batch.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from study.dmp import ParameterLayout
from study.learners import Rating, Ratings
from study.learners.power import PoWER
from study.learners.power_batch import BLOCK, BatchPoWER

REWARDS = {
    "exact": None,  # exp(−d/s) of a random distance: no ties
    "unsigned": [0.2, 0.4, 0.6, 0.8, 1.0],
    "signed": [-1 / 3, -2 / 3, 1.0, 2 / 3, 1 / 3],
    # Beyond the study's rewards: zero (no side, no weight) and −1 (|r| of a hit, no side).
    "edge": [-1 / 3, -2 / 3, 1.0, 2 / 3, 0.0, -1.0],
}


def _reward(kind: str, rng: np.random.Generator, size: int) -> np.ndarray:
    values = REWARDS[kind]
    if values is None:
        return np.exp(-np.abs(rng.normal(size=size)) / 0.5)
    # Hits are rare, as in a run: a plateau of ties with an occasional hit.
    p = {"signed": [0.3, 0.3, 0.05, 0.2, 0.15], "unsigned": [0.4, 0.3, 0.15, 0.1, 0.05],
         "edge": [0.2, 0.2, 0.05, 0.1, 0.4, 0.05]}[kind]
    return rng.choice(values, size=size, p=p)


def _pair(layout: ParameterLayout, seeds: list[int], **settings: object
          ) -> tuple[BatchPoWER, list[PoWER]]:
    theta = np.linspace(-1.0, 1.0, layout.size)
    sigma = {"sigma_w": np.linspace(1.0, 20.0, layout.n_joints), "sigma_g": 0.05,
             "sigma_y0": 0.01}
    batch = BatchPoWER(theta, layout, seeds=seeds, **sigma, **settings)  # type: ignore[arg-type]
    singles = [PoWER(theta, layout, seed=s, **sigma, **settings)  # type: ignore[arg-type]
               for s in seeds]
    return batch, singles


def _lockstep(batch: BatchPoWER, singles: list[PoWER], kind: str, iterations: int,
              rng: np.random.Generator) -> None:
    """Drive both like the runner does and assert every proposal and mean is the same."""
    n = len(singles)
    for _ in range(iterations):
        thetas = batch.propose()
        assert np.array_equal(thetas, np.stack([s.propose() for s in singles]))
        # Re-proposals of some trials: peek ahead (sometimes beyond the drawn block), use some.
        redo = np.flatnonzero(rng.random(n) < 0.4)
        for size in (1, 2, 4, 12, 40)[: int(rng.integers(0, 5)) if redo.size else 0]:
            ahead = batch.peek(size, redo)
            assert np.array_equal(ahead, np.stack([singles[j].peek(size) for j in redo]))
            used = rng.integers(0, size + 1, size=redo.size)
            batch.skip(used, redo)
            for j, u in zip(redo, used, strict=True):
                singles[j].skip(int(u))
            thetas[redo] = ahead[np.arange(redo.size), np.maximum(used - 1, 0)]
        fallback = np.flatnonzero(rng.random(n) < 0.05)  # every proposal infeasible: the mean
        thetas[fallback] = batch.means[fallback]
        rewards = _reward(kind, rng, n)
        mask = rng.random(n) < 0.85  # the rest: nothing thrown, no update
        rewards[~mask] = np.nan
        batch.update(Ratings(thetas, rewards, mask=mask))
        for j in np.flatnonzero(mask):
            singles[j].update(Rating(thetas[j], float(rewards[j])))
        assert np.array_equal(batch.means, np.stack([s.mean for s in singles]))
        assert np.array_equal(batch.n_rollouts, [s.n_rollouts for s in singles])


@pytest.mark.parametrize("tie_break", ["newest", "oldest"])
@pytest.mark.parametrize("kind", ["exact", "unsigned", "signed"])
def test_batch_equals_per_trial_learners_over_a_long_run(kind: str, tie_break: str) -> None:
    layout = ParameterLayout(n_joints=7, n_kernels=25)  # the study's θ: 189 values
    seeds = list(range(100, 130))
    rng = np.random.default_rng([len(kind), len(tie_break)])
    batch, singles = _pair(layout, seeds, tie_break=tie_break)
    _lockstep(batch, singles, kind, 130, rng)
    assert [batch.to_json(j) for j in range(len(seeds))] == [s.to_json() for s in singles]


@pytest.mark.parametrize("kind", ["signed", "edge"])
@pytest.mark.parametrize("n_best", [1, 2, 3])
def test_small_samplers_with_both_sides_and_hits(n_best: int, kind: str) -> None:
    """Few places: the sides' best and hits compete for them (the eviction rule's edge cases)."""
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    batch, singles = _pair(layout, list(range(20)), n_best=n_best)
    _lockstep(batch, singles, kind, 150, np.random.default_rng(n_best))
    assert [batch.to_json(j) for j in range(20)] == [s.to_json() for s in singles]


def test_zero_rewards_keep_the_mean_as_per_trial() -> None:
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    batch, singles = _pair(layout, [1, 2, 3])
    for rewards in ([0.0, 0.5, 0.0], [0.0, 0.0, -0.5], [0.0, 1.0, 0.25]):
        thetas = batch.propose()
        for single, theta, reward in zip(singles, thetas, rewards, strict=True):
            single.propose()
            single.update(Rating(theta, reward))
        batch.update(Ratings(thetas, rewards))
        assert np.array_equal(batch.means, np.stack([s.mean for s in singles]))


def test_learners_convert_both_ways_and_continue_bit_for_bit() -> None:
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    batch, singles = _pair(layout, [5, 6, 7, 8], n_best=4, tie_break="oldest")
    rng = np.random.default_rng(3)
    _lockstep(batch, singles, "signed", 40, rng)
    exported = [batch.learner(j) for j in range(4)]
    assert [e.to_json() for e in exported] == [s.to_json() for s in singles]
    # A batch restored from per-trial learners (and from the batch's own export) goes on alike.
    _lockstep(BatchPoWER.from_learners(exported), singles, "signed", 40, rng)
    resumed = BatchPoWER.from_learners([PoWER.from_json(s.to_json()) for s in singles])
    for _ in range(3):
        thetas = resumed.propose()
        assert np.array_equal(thetas, np.stack([s.propose() for s in singles]))


def test_peek_beyond_the_block_and_skip_beyond_the_buffer() -> None:
    layout = ParameterLayout(n_joints=1, n_kernels=2)
    batch, singles = _pair(layout, [0, 1])
    ahead = batch.peek(BLOCK + 5)
    assert np.array_equal(ahead, np.stack([s.peek(BLOCK + 5) for s in singles]))
    batch.skip([3 * BLOCK, 0])
    singles[0].skip(3 * BLOCK)
    assert np.array_equal(batch.propose(), np.stack([s.propose() for s in singles]))
    assert batch.to_json(0) == singles[0].to_json()
    assert json.loads(batch.to_json(1))["generator"] == json.loads(singles[1].to_json())[
        "generator"]


def test_bad_arguments_are_rejected() -> None:
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    sigma = {"sigma_w": 1.0, "sigma_g": 0.1, "sigma_y0": 0.1}
    with pytest.raises(ValueError, match="at least one trial"):
        BatchPoWER(np.zeros(layout.size), layout, seeds=[], **sigma)
    with pytest.raises(ValueError, match="10 values"):
        BatchPoWER(np.zeros(3), layout, seeds=[1], **sigma)
    with pytest.raises(ValueError, match="tie_break"):
        BatchPoWER(np.zeros(layout.size), layout, seeds=[1], tie_break="random",  # type: ignore[arg-type]
                   **sigma)
    batch = BatchPoWER(np.zeros(layout.size), layout, seeds=[1, 2], **sigma)
    with pytest.raises(ValueError, match="rewards must be finite"):
        batch.update(Ratings(batch.propose(), [0.5, np.nan]))
    batch.update(Ratings(batch.propose(), [0.5, np.nan], mask=[True, False]))  # masked out: ignored
    assert batch.n_rollouts.tolist() == [1, 0]
    with pytest.raises(ValueError, match="share"):
        BatchPoWER.from_learners([PoWER(np.zeros(layout.size), layout, n_best=n, **sigma)
                                  for n in (2, 3)])
