r"""PoWER: Policy learning by Weighting Exploration with the Returns (paper eqs. 7–8).

Kober & Peters, "Policy search for motor primitives in robotics", NIPS 2008 / Machine Learning
84, 2011. With terminal rewards only, as in the paper, one iteration is:

- explore (eq. 8): :math:`\theta_i = \theta_m + \varepsilon_i`,
  :math:`\varepsilon_i \sim \mathcal N(0, \operatorname{diag}\sigma^2)`, with one standard
  deviation for all weights :math:`w`, one for the goals :math:`g` and one for the starts
  :math:`y_0` (each may also be given per joint);
- update (eq. 7): the importance sampler is the :math:`L` best rollouts so far,

  .. math::

      \theta_{m+1} = \theta_m + \frac{\sum_{k=1}^{L} (\theta_k - \theta_m)\, |r_k|}
                                    {\sum_{k=1}^{L} |r_k|}.

Decisions
---------
- ``n_best`` :math:`L = 10` by default, as in Kober's reference implementation.
- Exploration does not decay: the paper uses fixed variances, and a participant's run ends at the
  first hit, so shrinking σ for precision would only slow the search.
- Signed rewards (:mod:`study.rewards`) carry the side of the target in the sign (negative =
  short, positive = long) and the quality in the magnitude: rollouts are ranked and weighted by
  :math:`|r|`. A reward of magnitude 1 is a hit, the best there is: it outranks everything and
  belongs to neither side. Whenever the history holds throws on both sides, the sampler holds the
  best throw of each side (paper §3: "always put in importance sampler matrix the shots that are
  on the different sides of the target"), each replacing the lowest-ranked member that is not a
  hit, so the update interpolates between a short and a long throw. Unsigned and exact rewards
  are positive: there is one side and the rule never applies.
- Discrete rewards tie. Ties are broken by recency, newest first by default
  (``tie_break="newest"``): a new throw rated like the sampler's worst takes its place, so the
  mean keeps moving on a plateau of equal ratings. Oldest first freezes the sampler on the early
  throws of a plateau, and since :math:`\theta_{m+1} = \sum_k \theta_k |r_k| / \sum_k |r_k|`
  depends only on the sampler's members, the mean then stops moving.

What is kept. The update depends on the sampler only, and the sampler of any later iteration is
drawn from today's :math:`L` best and each side's best plus the rollouts still to come (a rollout
that has fallen out of the :math:`L` best can never climb back: every later rollout only pushes
it further down). So the learner keeps just those, at most :math:`L + 2` rollouts with their
positions in the history, and its state stays the same small size over a run of any length: the
server reads and rewrites it on every rating. Every rollout is still logged by whoever runs the
learner (the server's throw table, the batch runner's CSV).

The whole state (mean, kept rollouts, generator state, settings) round-trips exactly through
:meth:`PoWER.to_json`, so a learner restored from the database continues bit for bit.
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from study.dmp import ParameterLayout
from study.learners.base import FloatArray, Rating
from study.learners.exploration import check_rest, keep_rest

KIND = "power"
"""PoWER's name in the learner registry (``[learner] kind = "power"``, the default)."""
TieBreak = Literal["newest", "oldest"]
"""How rollouts of equal :math:`|r|` are ranked: the newest or the oldest first."""

N_BEST = 10
"""Default size :math:`L` of the importance sampler (Kober's reference code)."""
HIT_REWARD = 1.0
"""Reward magnitude of a hit: the best a rollout can get, on neither side of the target."""

_FORMAT = "throwlab.power/2"
_FORMAT_FULL_HISTORY = "throwlab.power/1"  # every rollout stored; still read
FORMATS = (_FORMAT, _FORMAT_FULL_HISTORY)
"""The state formats :meth:`PoWER.from_json` reads (what tells a PoWER state from another
learner's)."""


class PoWER:
    """A PoWER learner over a packed DMP parameter vector θ (a :class:`study.learners.Learner`).

    Args:
        theta: initial mean :math:`\\theta_0` (n_params,), e.g. ``dmp.theta``.
        layout: where ``w``, ``g`` and ``y0`` sit in θ (``dmp.slices``).
        sigma_w: exploration standard deviation of the kernel weights: a scalar, or one value
            per joint applied to all of that joint's weights.
        sigma_g: exploration standard deviation of the goals (rad): scalar or per joint.
        sigma_y0: exploration standard deviation of the starts (rad): scalar or per joint.
        n_best: size :math:`L` of the importance sampler.
        seed: seed of the exploration generator (PCG64); None draws fresh OS entropy.
        tie_break: rank rollouts of equal :math:`|r|` ``"newest"`` first or ``"oldest"`` first.
        rest: ``None`` (the paper's exploration), or per joint the direction of the exploration
            that moves the acceleration at t = 0 (:func:`study.learners.exploration.
            rest_directions`), removed from every draw so that the throw starts as the
            demonstration does (``[power] start_at_rest``: for the robot's acceleration limits).
    """

    kind: ClassVar[str] = KIND

    def __init__(self, theta: ArrayLike, layout: ParameterLayout, *, sigma_w: ArrayLike,
                 sigma_g: ArrayLike, sigma_y0: ArrayLike, n_best: int = N_BEST,
                 seed: int | None = None, tie_break: TieBreak = "newest",
                 rest: ArrayLike | None = None) -> None:
        mean = np.array(theta, dtype=float)
        if mean.shape != (layout.size,):
            raise ValueError(f"θ must have {layout.size} values for {layout}, got {mean.shape}")
        self.layout = layout
        self.n_best, self.tie_break = check_settings(n_best, tie_break)
        self._sigma_parts = sigma_parts({"w": sigma_w, "g": sigma_g, "y0": sigma_y0},
                                        layout.n_joints)
        self.sigma: FloatArray = layout.broadcast(**self._sigma_parts)
        """Exploration standard deviation of every entry of θ (n_params,)."""
        self.rest = check_rest(rest, layout)
        self._mean = mean
        # The kept rollouts (see the module docstring) by their position in the history, their
        # ranking as sort keys best first, and each side's best rollout.
        self._n = 0
        self._kept: dict[int, tuple[FloatArray, float]] = {}
        self._rank_keys: list[tuple[float, int]] = []
        self._side_best: list[tuple[float, int] | None] = [None, None]  # short, long
        self._rng = np.random.Generator(np.random.PCG64(seed))

    @property
    def mean(self) -> FloatArray:
        """The current mean :math:`\\theta_m` (a copy)."""
        return self._mean.copy()

    @property
    def n_rollouts(self) -> int:
        """How many rollouts the learner has been updated with."""
        return self._n

    @property
    def kept(self) -> NDArray[np.intp]:
        """Positions in the history (0 = first rollout) of the kept rollouts, best first."""
        return np.array([self._index(key) for key in self._rank_keys], dtype=np.intp)

    def rollout(self, index: int) -> tuple[FloatArray, float]:
        """θ (a copy) and reward of a kept rollout, by its position in the history."""
        theta, reward = self._kept[index]
        return theta.copy(), reward

    def propose(self, n: int | None = None) -> FloatArray:
        """Draw the next rollout's parameters :math:`\\theta_m + \\varepsilon` (eq. 8).

        With ``n``, draw the next ``n`` proposals at once, (n, n_params): row ``i`` is exactly
        what the ``i``-th of ``n`` calls one by one would have returned, and the generator ends
        in the same state.
        """
        shape = self.layout.size if n is None else (n, self.layout.size)
        noise = self._rng.standard_normal(shape)
        if self.rest is not None:
            noise = keep_rest(noise, self.rest, self.layout)
        return self._mean + self.sigma * noise

    def peek(self, n: int) -> FloatArray:
        """The next ``n`` proposals :meth:`propose` would return (n, n_params), without drawing
        them: the generator is left as it was.

        A batch runner that has to re-propose after an infeasible throw evaluates several of
        the upcoming proposals in one batch and then skips (:meth:`skip`) the ones it used, so
        the learner sees exactly the proposals it would have seen one by one.
        """
        bit_generator = self._rng.bit_generator
        state = bit_generator.state
        try:
            return self.propose(n)
        finally:
            bit_generator.state = state

    def skip(self, n: int) -> None:
        """Advance the generator past ``n`` proposals (as if :meth:`propose` had drawn them)."""
        if n > 0:
            self._rng.standard_normal((n, self.layout.size))

    def update(self, rating: Rating) -> None:
        """Record a rollout and its reward, and move the mean (eq. 7).

        Args:
            rating: the parameters that were rolled out (n_params,), normally from
                :meth:`propose`, and their reward; signed rewards carry the side of the target
                in the sign. PoWER uses the reward only (neither the label nor the distance).
        """
        theta_, reward = rating.theta, rating.reward
        if theta_.shape != (self.layout.size,) or not np.all(np.isfinite(theta_)):
            raise ValueError(f"θ must be {self.layout.size} finite values, got {theta_.shape}")
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {reward!r}")
        self._append(theta_, float(reward))
        sampler = self.importance_sampler()
        weights = np.abs([self._kept[k][1] for k in sampler])
        total = weights.sum()
        if total > 0:  # all-zero rewards carry no information: keep the mean
            # Eq. 7 is the |r|-weighted average of the sampler's members; computed as such, the
            # mean is exactly the same whenever the sampler is.
            self._mean = weights @ np.stack([self._kept[k][0] for k in sampler]) / total

    def _append(self, theta: FloatArray, reward: float) -> None:
        """Add a rollout: ranking and the sides' best, then forget what can no longer count."""
        k = self._n
        self._n = k + 1
        self._kept[k] = (theta, reward)
        key = self._rank_key(reward, k)
        bisect.insort(self._rank_keys, key)
        side = 0 if is_short(reward) else 1 if is_long(reward) else None
        if side is not None:
            best = self._side_best[side]
            if best is None or key < best:
                self._side_best[side] = key
        tail = self._rank_keys[self.n_best:]
        if tail:
            for key in tail:
                if key not in self._side_best:
                    del self._kept[self._index(key)]
            self._rank_keys[self.n_best:] = [key for key in tail if key in self._side_best]

    def _rank_key(self, reward: float, k: int) -> tuple[float, int]:
        """Sort key of rollout ``k``: ascending keys are best first (:math:`|r|`, then recency)."""
        return (-abs(reward), -k if self.tie_break == "newest" else k)

    @staticmethod
    def _index(key: tuple[float, int]) -> int:
        return abs(key[1])

    def importance_sampler(self) -> NDArray[np.intp]:
        """Indices of the rollouts in the importance sampler, in rank order.

        The :attr:`n_best` best by :math:`|r|` (ties by :attr:`tie_break`); whenever the history
        has throws on both sides of the target (negative and positive rewards other than hits),
        the best of each side that is not already in replaces the lowest-ranked member that is
        neither a hit nor the other side's best.
        """
        top = self._rank_keys[: self.n_best]
        short, long = self._side_best
        if short is None or long is None:
            return np.array([self._index(key) for key in top], dtype=np.intp)
        chosen = list(top)
        for best in (short, long):
            if best in chosen:
                continue
            evictable = [key for key in chosen if key != short and key != long
                         and abs(self._kept[self._index(key)][1]) < HIT_REWARD]
            if evictable:
                chosen.remove(evictable[-1])
                chosen.append(best)
        chosen.sort()
        return np.array([self._index(key) for key in chosen], dtype=np.intp)

    def to_json(self) -> str:
        """The learner state as JSON: settings, mean, kept rollouts and generator state."""
        kept = self.kept.tolist()
        state: dict[str, Any] = {
            "format": _FORMAT,
            "layout": {"n_joints": self.layout.n_joints, "n_kernels": self.layout.n_kernels},
            "sigma": {name: part.tolist() for name, part in self._sigma_parts.items()},
            "n_best": self.n_best,
            "tie_break": self.tie_break,
            "mean": self._mean.tolist(),
            "n_rollouts": self._n,
            "kept": {"index": kept, "theta": [self._kept[k][0].tolist() for k in kept],
                     "reward": [self._kept[k][1] for k in kept]},
            "generator": self._rng.bit_generator.state,
        }
        if self.rest is not None:  # only then: the paper's states stay as they were
            state["rest"] = self.rest.tolist()
        return json.dumps(state, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> PoWER:
        """Restore a learner from :meth:`to_json` (or the older format that stored every
        rollout); it continues exactly where that one was."""
        state = json.loads(text)
        if not isinstance(state, dict) or state.get("format") not in (_FORMAT,
                                                                      _FORMAT_FULL_HISTORY):
            raise ValueError(f"not a PoWER state (expected format {_FORMAT!r})")
        if state["format"] == _FORMAT:
            kept = state["kept"]
            rollouts = dict(zip(kept["index"], zip(kept["theta"], kept["reward"], strict=True),
                                strict=True))
            n_rollouts = int(state["n_rollouts"])
        else:
            rollouts = dict(enumerate(zip(state["thetas"], state["rewards"], strict=True)))
            n_rollouts = len(rollouts)
        sigma = state["sigma"]
        return cls._restore(state["mean"], ParameterLayout(**state["layout"]), sigma,
                            state["n_best"], state["tie_break"], rollouts, n_rollouts,
                            state["generator"], state.get("rest"))

    @classmethod
    def _restore(cls, mean: ArrayLike, layout: ParameterLayout, sigma: dict[str, Any],
                 n_best: int, tie_break: TieBreak,
                 rollouts: dict[int, tuple[ArrayLike, float]], n_rollouts: int,
                 generator: dict[str, Any], rest: ArrayLike | None = None) -> PoWER:
        """A learner in a given state: its settings (``sigma`` per part ``w``, ``g``, ``y0``),
        mean, the kept rollouts by history position, how many rollouts it has seen and its
        generator state (what :meth:`from_json` reads, and what
        :meth:`study.learners.power_batch.BatchPoWER.learner` hands over)."""
        learner = cls(mean, layout, sigma_w=sigma["w"], sigma_g=sigma["g"],
                      sigma_y0=sigma["y0"], n_best=n_best, tie_break=tie_break, rest=rest)
        size = learner.layout.size
        # Replaying the kept rollouts in history order rebuilds exactly the same ranking: the
        # forgotten ones could never have displaced them.
        for index in sorted(rollouts):
            theta, reward = rollouts[index]
            theta_ = np.array(theta, dtype=float)
            if theta_.shape != (size,) or not 0 <= index < n_rollouts:
                raise ValueError(f"not a PoWER state (rollout {index}: θ of shape "
                                 f"{theta_.shape})")
            learner._n = index
            learner._append(theta_, float(reward))
        learner._n = n_rollouts
        learner._rng.bit_generator.state = generator
        return learner


def check_settings(n_best: int, tie_break: str) -> tuple[int, TieBreak]:
    """The sampler size and tie-break of a learner (one or a batch), checked.

    Raises:
        ValueError: ``n_best`` below 1, or an unknown tie-break.
    """
    if n_best < 1:
        raise ValueError(f"n_best must be at least 1, got {n_best}")
    if tie_break not in get_args(TieBreak):
        raise ValueError(f"tie_break must be 'newest' or 'oldest', got {tie_break!r}")
    return int(n_best), cast(TieBreak, tie_break)


def sigma_parts(sigma: Mapping[str, ArrayLike], n_joints: int) -> dict[str, FloatArray]:
    """The exploration standard deviations of ``w``, ``g`` and ``y0`` (each a scalar or one per
    joint) as (n_joints,) each, checked (:func:`_per_joint`)."""
    return {name: _per_joint(f"sigma_{name}", sigma[name], n_joints) for name in ("w", "g", "y0")}


def is_short(reward: float) -> bool:
    """Whether a reward is a miss short of the target (negative, not a hit)."""
    return reward < 0 and abs(reward) < HIT_REWARD


def is_long(reward: float) -> bool:
    """Whether a reward is a miss beyond the target (positive, not a hit)."""
    return 0 < reward < HIT_REWARD


def _per_joint(name: str, value: ArrayLike, n_joints: int) -> FloatArray:
    """An exploration standard deviation given as a scalar or per joint, as (n_joints,)."""
    try:
        per_joint = np.broadcast_to(np.asarray(value, dtype=float), (n_joints,)).copy()
    except ValueError:
        raise ValueError(f"{name} takes a number or {n_joints} (one per joint)") from None
    if np.any(per_joint < 0) or not np.all(np.isfinite(per_joint)):
        raise ValueError(f"{name}: exploration standard deviations must be finite and ≥ 0")
    return per_joint


