"""What every learner is: the rated throw it learns from, the protocol, and what it is built from.

A learner proposes the next θ (the thrower peeks at its upcoming proposals a round at a time,
:meth:`Learner.peek`, and skips past the ones it used, :meth:`Learner.skip`), learns from a rated
throw (:meth:`Learner.update` with a :class:`Rating`), has a mean policy θ_m (what it throws when
every proposal is rejected, and what the dashboards show it has learnt) and a JSON state that
resumes bit for bit (:meth:`Learner.to_json`, :func:`study.learners.learner_from_json`). The
thrower (:mod:`study.thrower`), the lockstep batch runner (:mod:`study.batch.runner`) and the web
engine (:mod:`server.participants.engine`) see learners only through this protocol, in its batch
form (:class:`BatchLearners`: B learners in lockstep) or one at a time; :class:`LearnerList` is
the batch form of learners that have no vectorised one.

Proposals within the limits are the learner's job where it can (a scaled demonstration is within
them by construction); the thrower still checks every proposal and re-proposes (its one
re-proposal policy), so a learner that cannot keep the limits, as PoWER's Gaussian exploration
cannot, stays safe.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from study.dmp import DMP, ParameterLayout

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Rating:
    """One rated throw, as a learner learns from it.

    Attributes:
        theta: the thrown θ (n_params,), a float copy.
        reward: the condition's reward of the rating (:mod:`study.rewards`); signed rewards carry
            the side of the target in the sign.
        label: the rating's label (``"short"``, ``"4"``, …; which side, how far), ``None`` for
            the exact condition (a measured distance, no label).
        distance: for the exact condition, the measured distance (m) the reward came from;
            ``None`` otherwise.
    """

    theta: FloatArray
    reward: float
    label: str | None = None
    distance: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", np.array(self.theta, dtype=float))
        object.__setattr__(self, "reward", float(self.reward))


@dataclass(frozen=True)
class Ratings:
    """The rated throws of B learners in lockstep, one row per learner (the batch form of
    :class:`Rating`).

    Attributes:
        theta: (B, n_params) the thrown θ.
        reward: (B,) the rewards.
        label: (B,) the labels (``None`` where there is none: exact, or not rated); all ``None``
            if omitted.
        distance: (B,) the exact condition's measured distances (NaN where there is none); all
            NaN if omitted.
        mask: (B,) which learners were rated (default all); the others' rows are ignored (an
            iteration that threw nothing: nothing was rated).
    """

    theta: FloatArray
    reward: FloatArray
    label: NDArray[np.object_] | None = None
    distance: FloatArray | None = None
    mask: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", np.asarray(self.theta, dtype=float))
        object.__setattr__(self, "reward", np.asarray(self.reward, dtype=float))
        if self.label is not None:
            object.__setattr__(self, "label", np.asarray(self.label, dtype=object))
        if self.distance is not None:
            object.__setattr__(self, "distance", np.asarray(self.distance, dtype=float))
        if self.mask is not None:
            object.__setattr__(self, "mask", np.asarray(self.mask, dtype=bool))

    @property
    def rated(self) -> NDArray[np.bool_]:
        """(B,) which learners were rated."""
        return np.ones(self.reward.shape[0], dtype=bool) if self.mask is None else self.mask

    def row(self, i: int) -> Rating:
        """Learner ``i``'s rating."""
        label = None if self.label is None else self.label[i]
        distance = None if self.distance is None or not np.isfinite(self.distance[i]) \
            else float(self.distance[i])
        return Rating(self.theta[i], float(self.reward[i]),
                      None if label is None else str(label), distance)


class ThrowModel(Protocol):
    """What a learner may use of the thrower it learns for (:class:`study.thrower.Thrower`): the
    demonstration's DMP, the limits and the noise-free landing of a θ, e.g. to find the range of
    a scale factor that keeps the limits."""

    @property
    def dmp(self) -> DMP:
        """The DMP fitted to the demonstration (its θ is every learner's start)."""
        ...

    def within_limits(self, thetas: FloatArray) -> NDArray[np.bool_]:
        """(B,) which of B θ (B, n_params) the thrower would execute (the limits it keeps)."""
        ...

    def mean_landings(self, means: FloatArray) -> FloatArray:
        """(B, 2) where the noise-free rollouts of B θ land (NaN: outside the limits or not
        coming down)."""
        ...


@dataclass(frozen=True)
class LearnerSetup:
    """What a learner may need to be built (:func:`study.learners.build_learner`).

    Attributes:
        theta: the initial θ (n_params,): the demonstration's DMP (``dmp.theta``).
        layout: where ``w``, ``g`` and ``y0`` sit in θ (``dmp.slices``).
        seed: the learner's seed; None draws fresh OS entropy.
        condition: the rating condition's name (:data:`study.conditions.CONDITIONS`), ``None``
            if not known.
        target: the target centre (x, y) in metres, ``None`` if not known.
        thrower: the thrower the learner learns for (its DMP and limits), ``None`` if none.
    """

    theta: FloatArray
    layout: ParameterLayout
    seed: int | None = None
    condition: str | None = None
    target: tuple[float, float] | None = None
    thrower: ThrowModel | None = field(default=None, compare=False)


class Learner(Protocol):
    """One learner (one run of one participant, or one batch trial)."""

    @property
    def kind(self) -> str:
        """The learner's name in the registry (``[learner] kind``), e.g. ``"power"``."""
        ...

    @property
    def mean(self) -> FloatArray:
        """The mean policy θ_m (n_params,) (a copy)."""
        ...

    def peek(self, n: int) -> FloatArray:
        """The next ``n`` proposals (n, n_params), without drawing them (the state is left as
        it was)."""
        ...

    def skip(self, n: int) -> None:
        """Move past ``n`` proposals (as if they had been drawn); ``n`` ≤ 0 skips nothing."""
        ...

    def update(self, rating: Rating) -> None:
        """Learn from a rated throw."""
        ...

    def to_json(self) -> str:
        """The whole state as JSON; :func:`study.learners.learner_from_json` restores it so that
        it continues bit for bit."""
        ...


class BatchLearners(Protocol):
    """B learners in lockstep (:class:`study.learners.power_batch.BatchPoWER`, or
    :class:`LearnerList` of per-trial learners): what the thrower and the batch runner use."""

    @property
    def means(self) -> FloatArray:
        """(B, n_params) the current means θ_m."""
        ...

    def peek(self, n: int, trials: NDArray[np.intp]) -> FloatArray:
        """(R, n, n_params) the next ``n`` proposals of each listed learner, not drawn."""
        ...

    def skip(self, counts: NDArray[np.int64], trials: NDArray[np.intp]) -> None:
        """Advance each listed learner past its count of proposals."""
        ...

    def update(self, ratings: Ratings) -> None:
        """Learn, for every learner ``b`` rated in ``ratings``, from its row (as
        ``Learner.update(ratings.row(b))``)."""
        ...

    def to_json(self, trial: int) -> str:
        """Learner ``trial``'s state, exactly the JSON it would write on its own."""
        ...


class LearnerList:
    """Per-trial learners seen as :class:`BatchLearners` (the web engine has one; a learner
    without a vectorised form runs a batch this way)."""

    def __init__(self, learners: Sequence[Learner]) -> None:
        self.learners = list(learners)

    @property
    def means(self) -> FloatArray:
        """(B, n_params) the current means θ_m."""
        return np.stack([learner.mean for learner in self.learners])

    def peek(self, n: int, trials: NDArray[np.intp]) -> FloatArray:
        """(R, n, n_params) the next ``n`` proposals of each listed learner, not drawn."""
        return np.stack([self.learners[j].peek(n) for j in trials.tolist()])

    def skip(self, counts: NDArray[np.int64], trials: NDArray[np.intp]) -> None:
        """Advance each listed learner past its count of proposals."""
        for j, n in zip(trials.tolist(), counts.tolist(), strict=True):
            self.learners[j].skip(n)

    def update(self, ratings: Ratings) -> None:
        """Each rated learner learns from its row."""
        for b in np.flatnonzero(ratings.rated).tolist():
            self.learners[b].update(ratings.row(b))

    def to_json(self, trial: int) -> str:
        """Learner ``trial``'s state."""
        return self.learners[trial].to_json()

