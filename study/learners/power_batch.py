r"""Many independent PoWER learners held as arrays: the learner of the lockstep batch runner.

:class:`BatchPoWER` holds B learners of :class:`study.learners.power.PoWER` with the same
settings (layout, exploration σ, sampler size :math:`L`, tie-break) and each its own mean, kept
rollouts and exploration generator, and runs their steps for all trials at once (paper eqs. 7–8,
as in :mod:`study.learners.power`):

- explore (eq. 8): :math:`\theta_{b} = \theta_{m,b} + \sigma \odot \varepsilon_{b}` for every
  trial :math:`b`, :math:`\varepsilon_b` the next row of trial :math:`b`'s own normal stream;
- update (eq. 7): :math:`\theta_{m+1,b} = \sum_k \theta_{k,b} |r_{k,b}| / \sum_k |r_{k,b}|` over
  trial :math:`b`'s importance sampler (its :math:`L` best by :math:`|r|`, ties by recency, a hit
  outranks everything, and with throws on both sides of the target each side's best is in).

Trial ``b`` is, bit for bit, the :class:`~study.learners.power.PoWER` it stands for: the same
proposals, the same mean after every update and the same JSON state (:meth:`BatchPoWER.to_json`),
so the two are interchangeable (:meth:`BatchPoWER.learner`, :meth:`BatchPoWER.from_learners`). How:

- **Exploration.** Each trial draws from its own PCG64 generator, seeded as ``PoWER(seed=…)``
  seeds it. Normals are drawn ahead in blocks of :data:`BLOCK` proposals per trial (one
  generator call per trial and block instead of one per proposal, peek and skip). A generator's
  ``standard_normal((a + b, P))`` draws exactly the normals of ``(a, P)`` followed by ``(b, P)``
  (what :meth:`PoWER.propose` with ``n`` relies on), so a trial's k-th proposal uses the k-th row
  of its stream whatever the blocks. The generator state a trial would have at its position
  (for :meth:`to_json`) is its stream's start state advanced by the rows used.
- **Ranking.** The kept rollouts of a trial (its :math:`L` best and each side's best, at most
  :math:`L + 2`: see :mod:`study.learners.power`) sit in :math:`L + 3` slots. Each update puts
  the new rollout in a free slot and sorts every trial's slots at once (:func:`numpy.lexsort` by
  :math:`-|r|`, then by recency), the same total order as PoWER's sort keys; a side's best is its
  first slot in that order. The sampler rule is applied with masks over the ranks.
- **Update.** Trials whose samplers have the same size :math:`s` (after the first :math:`L`
  updates, all of them) are averaged in one stacked product ``np.matmul((G, 1, s), (G, s, P))``:
  numpy runs it as one BLAS matrix-vector product per trial, with the shapes and strides of
  PoWER's ``weights @ np.stack(thetas)``, and ``weights.sum(axis=1)`` sums each contiguous row as
  PoWER's ``weights.sum()`` does. So each mean is the one PoWER computes, to the last bit (the
  tests compare with :func:`numpy.array_equal`, never a tolerance).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from study.dmp import ParameterLayout
from study.learners.base import FloatArray, Ratings
from study.learners.exploration import check_rest, keep_rest
from study.learners.power import (
    HIT_REWARD,
    KIND,
    N_BEST,
    PoWER,
    TieBreak,
    check_settings,
    sigma_parts,
)

BLOCK = 32
"""Proposals' normals drawn ahead per trial and generator call (a peek of more grows it)."""

IndexArray = NDArray[np.intp]


class BatchPoWER:
    """B independent PoWER learners (one per trial) with the same settings, as arrays (a
    :class:`study.learners.BatchLearners`).

    Args:
        theta: initial mean :math:`\\theta_0`, (n_params,) for every trial or (B, n_params).
        layout: where ``w``, ``g`` and ``y0`` sit in θ (``dmp.slices``).
        sigma_w, sigma_g, sigma_y0: exploration standard deviations, as for
            :class:`~study.learners.power.PoWER`.
        seeds: one exploration seed per trial (B of them), each what ``PoWER(seed=…)`` takes.
        n_best: size :math:`L` of the importance sampler.
        tie_break: rank rollouts of equal :math:`|r|` ``"newest"`` or ``"oldest"`` first.

    Methods that act on some trials take ``trials``, distinct trial indices (default: all, in
    order); arrays they return or take have one row per listed trial.
    """

    kind = KIND

    def __init__(self, theta: ArrayLike, layout: ParameterLayout, *, sigma_w: ArrayLike,
                 sigma_g: ArrayLike, sigma_y0: ArrayLike, seeds: Sequence[int | None],
                 n_best: int = N_BEST, tie_break: TieBreak = "newest",
                 rest: ArrayLike | None = None) -> None:
        generators = [np.random.Generator(np.random.PCG64(seed)) for seed in seeds]
        self._setup(theta, layout, {"w": sigma_w, "g": sigma_g, "y0": sigma_y0}, n_best,
                    tie_break, [g.bit_generator.state for g in generators], rest)

    def _setup(self, theta: ArrayLike, layout: ParameterLayout, sigma: dict[str, Any],
               n_best: int, tie_break: str, generator_states: Sequence[Mapping[str, Any]],
               rest: ArrayLike | None = None) -> None:
        n_trials, size = len(generator_states), layout.size
        if n_trials < 1:
            raise ValueError("a batch needs at least one trial (one seed each)")
        try:
            means = np.array(np.broadcast_to(np.asarray(theta, dtype=float), (n_trials, size)))
        except ValueError:
            raise ValueError(f"θ must have {size} values for {layout} (or one row per trial), "
                             f"got {np.shape(theta)}") from None
        self.layout = layout
        self.n_best, self.tie_break = check_settings(n_best, tie_break)
        self._sigma_parts = sigma_parts(sigma, layout.n_joints)
        self.sigma: FloatArray = layout.broadcast(**self._sigma_parts)
        """Exploration standard deviation of every entry of θ (n_params,)."""
        self.rest = check_rest(rest, layout)
        """The directions removed from every draw (``PoWER``'s ``rest``), or ``None``."""
        self._means = means
        # Kept rollouts: L + 3 slots per trial (at most L + 2 kept, and the one being added),
        # θ, reward and position in the history; position −1 marks a free slot.
        slots = self.n_best + 3
        self._slot_theta = np.zeros((n_trials, slots, size))
        self._slot_reward = np.zeros((n_trials, slots))
        self._slot_index = np.full((n_trials, slots), -1, dtype=np.int64)
        self._n = np.zeros(n_trials, dtype=np.int64)
        # Exploration streams: row j of trial b's stream is the normals of its j-th proposal.
        # _noise[b, i] is row _buffer_row[b] + i; the generator stands at the buffer's end;
        # _stream_state[b] is the generator state at row _stream_row[b] (for to_json).
        self._generators = []
        for state in generator_states:
            generator = np.random.Generator(np.random.PCG64())
            generator.bit_generator.state = state
            self._generators.append(generator)
        self._stream_state = [dict(state) for state in generator_states]
        self._stream_row = np.zeros(n_trials, dtype=np.int64)
        self._position = np.zeros(n_trials, dtype=np.int64)
        self._buffer_row = np.zeros(n_trials, dtype=np.int64)
        self._noise = np.empty((n_trials, BLOCK, size))
        for generator, rows in zip(self._generators, self._noise, strict=True):
            generator.standard_normal(out=rows)

    @classmethod
    def from_learners(cls, learners: Sequence[PoWER]) -> BatchPoWER:
        """A batch continuing exactly where these per-trial learners are (same settings)."""
        states = [json.loads(learner.to_json()) for learner in learners]
        if not states:
            raise ValueError("a batch needs at least one trial (one learner each)")
        settings = [(s["layout"], s["sigma"], s["n_best"], s["tie_break"], s.get("rest"))
                    for s in states]
        if any(setting != settings[0] for setting in settings):
            raise ValueError("the learners of a batch must share layout, σ, n_best and "
                             "tie_break")
        layout, sigma, n_best, tie_break, rest = settings[0]
        batch = cls.__new__(cls)
        batch._setup([s["mean"] for s in states], ParameterLayout(**layout), sigma, n_best,
                     tie_break, [s["generator"] for s in states], rest)
        batch._n[:] = [s["n_rollouts"] for s in states]
        for b, state in enumerate(states):
            kept = state["kept"]
            count = len(kept["index"])
            batch._slot_index[b, :count] = kept["index"]
            batch._slot_theta[b, :count] = kept["theta"]
            batch._slot_reward[b, :count] = kept["reward"]
        return batch

    @property
    def n_trials(self) -> int:
        """How many learners (trials) the batch holds: B."""
        return len(self._generators)

    @property
    def means(self) -> FloatArray:
        """Every trial's current mean :math:`\\theta_m`, (B, n_params) (a copy)."""
        return self._means.copy()

    @property
    def n_rollouts(self) -> NDArray[np.int64]:
        """How many rollouts each trial's learner has been updated with, (B,) (a copy)."""
        return self._n.copy()

    def propose(self, trials: ArrayLike | None = None) -> FloatArray:
        """Draw each listed trial's next proposal :math:`\\theta_m + \\sigma\\varepsilon` (eq. 8),
        (R, n_params): row ``i`` is what ``PoWER.propose()`` of trial ``trials[i]`` returns."""
        rows = self._trials(trials)
        noise = self._ahead(rows, 1)[:, 0]
        self._position[rows] += 1
        return self._means[rows] + self.sigma * self._shaped(noise)

    def peek(self, n: int, trials: ArrayLike | None = None) -> FloatArray:
        """The next ``n`` proposals of each listed trial, (R, n, n_params), without drawing
        them (``PoWER.peek``); :meth:`skip` then moves past the ones used."""
        rows = self._trials(trials)
        return self._means[rows, None] + self.sigma * self._shaped(self._ahead(rows, n))

    def _shaped(self, noise: FloatArray) -> FloatArray:
        """The draws as PoWER shapes them (without the ``rest`` directions, if any)."""
        return noise if self.rest is None else keep_rest(noise, self.rest, self.layout)

    def skip(self, counts: ArrayLike, trials: ArrayLike | None = None) -> None:
        """Advance each listed trial past ``counts`` proposals (one count for all, or one per
        trial; as ``PoWER.skip``, a count ≤ 0 skips nothing)."""
        rows = self._trials(trials)
        self._position[rows] += np.maximum(np.broadcast_to(counts, rows.shape), 0)

    def update(self, ratings: Ratings) -> None:
        """Record each trial's rollout and reward and move its mean (eq. 7), as
        ``PoWER.update(ratings.row(b))`` for every trial ``b`` rated.

        Args:
            ratings: the rolled-out parameters, (B, n_params), their rewards, (B,) (signed
                rewards carry the side in the sign), and which trials update (``mask``, default
                all; the others' rows are ignored: an infeasible iteration, nothing was thrown,
                nothing rated). PoWER uses the rewards only.
        """
        n_trials, size = self._means.shape
        thetas_, rewards_ = ratings.theta, ratings.reward
        mask_ = np.ones(n_trials, dtype=bool) if ratings.mask is None else ratings.mask
        if thetas_.shape != (n_trials, size) or rewards_.shape != (n_trials,) \
                or mask_.shape != (n_trials,):
            raise ValueError(f"update takes θ ({n_trials}, {size}), rewards and mask "
                             f"({n_trials},); got {thetas_.shape}, {rewards_.shape}, "
                             f"{mask_.shape}")
        rows = np.flatnonzero(mask_)
        thetas_, rewards_ = thetas_[rows], rewards_[rows]
        if not np.all(np.isfinite(thetas_)):
            raise ValueError("θ must be finite")
        if not np.all(np.isfinite(rewards_)):
            raise ValueError("rewards must be finite")
        if rows.size == 0:
            return
        free = np.argmax(self._slot_index[rows] < 0, axis=1)  # there always is one
        self._slot_theta[rows, free] = thetas_
        self._slot_reward[rows, free] = rewards_
        self._slot_index[rows, free] = self._n[rows]
        self._n[rows] += 1
        order, rewards_ranked, top, short_best, long_best = self._ranking(rows)
        sampler = self._sampler(rewards_ranked, top, short_best, long_best)
        # Forget what can never enter a sampler again: beyond the L best, all but the sides' best.
        forget = ~(top | short_best | long_best) & np.isfinite(rewards_ranked)
        self._slot_index[np.repeat(rows, forget.sum(axis=1)), order[forget]] = -1
        self._move_means(rows, order, rewards_ranked, sampler)

    def _ranking(self, rows: IndexArray) -> tuple[IndexArray, FloatArray, NDArray[np.bool_],
                                                  NDArray[np.bool_], NDArray[np.bool_]]:
        """The kept slots of these trials best first, and masks over those ranks.

        Returns ``order`` (R, slots): slot of each rank; the rewards by rank (NaN: free slot);
        ``top``: the L best; ``short_best`` / ``long_best``: the best rollout of each side.
        """
        index = self._slot_index[rows]
        free = index < 0
        # PoWER's sort key (−|r|, ∓position), ascending = best first; free slots last.
        quality = np.where(free, np.inf, -np.abs(self._slot_reward[rows]))
        recency = -index if self.tie_break == "newest" else index
        order = np.lexsort((recency, quality), axis=1)
        rewards = np.where(np.take_along_axis(free, order, axis=1), np.nan,
                           np.take_along_axis(self._slot_reward[rows], order, axis=1))
        top = np.isfinite(rewards)
        top[:, self.n_best:] = False
        short = (rewards < 0) & (np.abs(rewards) < HIT_REWARD)  # as PoWER's is_short/is_long
        long = (rewards > 0) & (rewards < HIT_REWARD)
        return order, rewards, top, _first(short), _first(long)

    def _sampler(self, rewards: FloatArray, top: NDArray[np.bool_], short_best: NDArray[np.bool_],
                 long_best: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Which ranks form each trial's importance sampler (``PoWER.importance_sampler``).

        The L best; when a trial has both sides, each side's best outside them (short first)
        replaces the lowest-ranked member that is neither a hit nor a side's best, while there
        is one.
        """
        both = short_best.any(axis=1) & long_best.any(axis=1)
        short_missing = both & (short_best & ~top).any(axis=1)
        long_missing = both & (long_best & ~top).any(axis=1)
        evictable = top & ~short_best & ~long_best & (np.abs(rewards) < HIT_REWARD)
        added = np.minimum(short_missing.astype(int) + long_missing,
                           evictable.sum(axis=1))
        add_short = short_missing & (added >= 1)
        add_long = long_missing & (added >= 1 + add_short)
        from_last = np.cumsum(evictable[:, ::-1], axis=1)[:, ::-1]  # evictable ranks ≥ this
        evicted = evictable & (from_last <= added[:, None])
        return (top & ~evicted) | (short_best & add_short[:, None]) \
            | (long_best & add_long[:, None])

    def _move_means(self, rows: IndexArray, order: IndexArray, rewards: FloatArray,
                    sampler: NDArray[np.bool_]) -> None:
        """Eq. 7 for these trials: the |r|-weighted average of each sampler's members (in rank
        order, as PoWER), one stacked product per sampler size; all-zero rewards keep the mean."""
        sizes = sampler.sum(axis=1)
        members = np.argsort(~sampler, axis=1, kind="stable")  # the sampler's ranks come first
        for size in np.unique(sizes):
            group = np.flatnonzero(sizes == size)
            ranks = members[group, :size]
            weights = np.abs(np.take_along_axis(rewards[group], ranks, axis=1))
            total = weights.sum(axis=1)
            moving = total > 0
            trials, weights, total = rows[group][moving], weights[moving], total[moving]
            slots = np.take_along_axis(order[group][moving], ranks[moving], axis=1)
            members_theta = self._slot_theta[trials[:, None], slots]  # (G, size, n_params)
            self._means[trials] = np.matmul(weights[:, None, :], members_theta)[:, 0] \
                / total[:, None]

    def _trials(self, trials: ArrayLike | None) -> IndexArray:
        if trials is None:
            return np.arange(self.n_trials)
        return np.asarray(trials, dtype=np.intp).reshape(-1)

    def _ahead(self, rows: IndexArray, n: int) -> FloatArray:
        """The next ``n`` rows of these trials' normal streams, (R, n, n_params), not used up."""
        if n > self._noise.shape[1]:
            self._grow(n)
        width = self._noise.shape[1]
        short = rows[self._position[rows] + n > self._buffer_row[rows] + width]
        for b in short.tolist():  # refill: keep the unused rows, draw the rest
            start, end = self._position[b], self._buffer_row[b] + width
            if start < end:
                keep = int(end - start)
                self._noise[b, :keep] = self._noise[b, width - keep:]
            else:
                keep = 0
                self._generators[b].standard_normal((int(start - end), self._noise.shape[2]))
            self._generators[b].standard_normal(out=self._noise[b, keep:])
            self._buffer_row[b] = start
        offsets = (self._position[rows] - self._buffer_row[rows])[:, None] + np.arange(n)
        return self._noise[rows[:, None], offsets]

    def _grow(self, width: int) -> None:
        """Widen every trial's buffer to ``width`` rows, drawing the extra rows."""
        n_trials, old, size = self._noise.shape
        noise = np.empty((n_trials, width, size))
        noise[:, :old] = self._noise
        for generator, rows in zip(self._generators, noise[:, old:], strict=True):
            generator.standard_normal(out=rows)
        self._noise = noise

    def _generator_state(self, trial: int) -> dict[str, Any]:
        """Trial ``trial``'s generator state at its position (as its PoWER's generator)."""
        generator = np.random.Generator(np.random.PCG64())
        generator.bit_generator.state = self._stream_state[trial]
        used = int(self._position[trial] - self._stream_row[trial])
        if used:
            generator.standard_normal((used, self.layout.size))
        self._stream_state[trial] = generator.bit_generator.state
        self._stream_row[trial] = self._position[trial]
        return self._stream_state[trial]

    def learner(self, trial: int) -> PoWER:
        """Trial ``trial``'s learner as a :class:`~study.learners.power.PoWER` in exactly its
        state."""
        index = self._slot_index[trial]
        kept = np.flatnonzero(index >= 0)
        rollouts = {int(index[s]): (self._slot_theta[trial, s], float(self._slot_reward[trial, s]))
                    for s in kept}
        return PoWER._restore(self._means[trial], self.layout, self._sigma_parts, self.n_best,
                              self.tie_break, rollouts, int(self._n[trial]),
                              self._generator_state(trial), self.rest)

    def to_json(self, trial: int) -> str:
        """Trial ``trial``'s learner state, exactly the JSON its :class:`PoWER` would write."""
        return self.learner(trial).to_json()


def _first(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Only the first True of each row."""
    first = np.zeros_like(mask)
    rows = np.flatnonzero(mask.any(axis=1))
    first[rows, np.argmax(mask[rows], axis=1)] = True
    return first
