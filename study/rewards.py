r"""The three rewards of the paper (§3): exact distance, five stars (unsigned), signed buttons.

========  =================================================================================
reward    rating → r
========  =================================================================================
exact     measured distance d (m) → :math:`r = \exp(-d / s)` (this module's choice, below)
unsigned  ``"1"`` … ``"5"`` stars → 1/5, 2/5, 3/5, 4/5, 1
signed    ``too_short`` −1/3, ``short`` −2/3, ``hit`` 1, ``long`` 2/3, ``too_long`` 1/3
========  =================================================================================

The labels and their rewards are the conditions' (:mod:`study.conditions`, the one registry).
The signed reward carries the side of the target in its sign (negative = short) and the quality
of the throw in its magnitude; :class:`study.learners.power.PoWER` ranks and weights by
:math:`|r|`.

The exact reward :math:`r = \exp(-d/s)` is positive, 1 for a perfect throw and strictly
decreasing in the distance, as PoWER's update (paper eq. 7) needs. Its ratio for two throws,
:math:`r_1/r_2 = \exp(-(d_1 - d_2)/s)`, depends only on how much closer one landed, so a throw
10 cm better earns the same relative weight far from the target as near it. The length scale
:math:`s` (:data:`EXACT_SCALE` by default) is a study setting.

A run of a participant ends at the first five-star or ``hit`` rating (:func:`ends_run`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import cast

from study import conditions
from study.conditions import RewardType

__all__ = ["EXACT_SCALE", "HIT_LABELS", "REWARD_TYPES", "SIGNED_REWARDS", "UNSIGNED_REWARDS",
           "RewardType", "UnknownLabelError", "ends_run", "exact_reward", "labels", "reward_for"]

REWARD_TYPES = cast(tuple[RewardType, ...], conditions.names(paper=True))
"""The paper's reward types: ``("exact", "unsigned", "signed")`` (:mod:`study.conditions`)."""

EXACT_SCALE = 0.5
"""Default length scale :math:`s` (m) of the exact reward :math:`\\exp(-d/s)`."""

UNSIGNED_REWARDS: Mapping[str, float] = conditions.condition("unsigned").rewards
"""Five-star labels (display order) and their rewards."""

SIGNED_REWARDS: Mapping[str, float] = conditions.condition("signed").rewards
"""Signed labels (display order, short to long) and their rewards."""

HIT_LABELS: Mapping[str, str] = conditions.HIT_LABELS
"""The label that ends a participant's run, per labelled condition (read from the registry)."""


class UnknownLabelError(ValueError):
    """A rating that its reward type does not have; the message names the allowed ones."""


def _condition(reward_type: str) -> conditions.RatingCondition:
    """The registered condition of a reward type (one rewarded on its own: not ``relative``)."""
    kinds = conditions.reward_types()
    if reward_type not in kinds:
        raise ValueError(
            f"unknown reward type {reward_type!r}; expected one of {', '.join(kinds)}")
    return conditions.condition(reward_type)


def labels(reward_type: str) -> tuple[str, ...]:
    """The labels a person can give under ``reward_type``, in display order.

    ``("1", …, "5")`` for unsigned, ``("too_short", "short", "hit", "long", "too_long")`` for
    signed, and ``()`` for exact (rated by a measured distance, not a label).
    """
    return _condition(reward_type).labels


def exact_reward(distance: float, scale: float = EXACT_SCALE) -> float:
    """The exact reward :math:`r = \\exp(-d/s)` for a distance ``d`` ≥ 0 (m) and scale ``s`` > 0."""
    if not (math.isfinite(distance) and distance >= 0):
        raise ValueError(f"distance must be a finite number ≥ 0 (m), got {distance!r}")
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale!r}")
    return math.exp(-distance / scale)


def reward_for(reward_type: str, rating: str | float, *, scale: float = EXACT_SCALE) -> float:
    """The reward of one rating.

    Args:
        reward_type: ``"exact"``, ``"unsigned"`` or ``"signed"``.
        rating: the measured distance in metres for exact; a label (see :func:`labels`) otherwise.
        scale: length scale of the exact reward (m); unused by the labelled types.

    Raises:
        UnknownLabelError: a label its reward type does not have (the message names the allowed
            labels).
        ValueError: an unknown reward type, or a bad distance for exact.
    """
    table = _condition(reward_type).rewards
    if not table:  # exact: a measured distance
        if isinstance(rating, str):
            raise ValueError(f"the exact reward takes a distance in metres, not {rating!r}")
        return exact_reward(float(rating), scale)
    if not isinstance(rating, str) or rating not in table:
        raise UnknownLabelError(
            f"unknown {reward_type} label {rating!r}; allowed: {', '.join(table)}")
    return table[rating]


def ends_run(reward_type: str, label: str) -> bool:
    """Whether ``label`` ends a participant's run: five stars (unsigned) or ``hit`` (signed).

    Raises:
        UnknownLabelError: ``label`` is not one of the type's labels.
        ValueError: ``reward_type`` is exact (it has no labels: a throw hits when its distance
            is within the target radius) or unknown.
    """
    hit = _condition(reward_type).hit_label
    if hit is None:
        raise ValueError("the exact reward has no labels; a throw hits when its distance from "
                         "the target centre is within the target radius")
    reward_for(reward_type, label)
    return label == hit
