"""Rewards exactly as the design's table (study/rewards.py, paper §3)."""

from __future__ import annotations

import math

import pytest

from study.rewards import (
    REWARD_TYPES,
    UnknownLabelError,
    ends_run,
    exact_reward,
    labels,
    reward_for,
)


def test_unsigned_stars_give_fifths() -> None:
    assert [reward_for("unsigned", s) for s in ("1", "2", "3", "4", "5")] == [
        1 / 5, 2 / 5, 3 / 5, 4 / 5, 1.0]


def test_signed_buttons_carry_the_side_in_the_sign() -> None:
    assert reward_for("signed", "too_short") == -1 / 3
    assert reward_for("signed", "short") == -2 / 3
    assert reward_for("signed", "hit") == 1.0
    assert reward_for("signed", "long") == 2 / 3
    assert reward_for("signed", "too_long") == 1 / 3


def test_exact_reward_is_positive_and_decreasing_exp_of_distance() -> None:
    assert reward_for("exact", 0.0) == 1.0
    assert reward_for("exact", 0.5, scale=0.5) == pytest.approx(math.exp(-1))
    assert reward_for("exact", 0.3) == exact_reward(0.3)
    distances = [0.0, 0.05, 0.1, 0.5, 1.0, 3.0]
    rewards = [reward_for("exact", d) for d in distances]
    assert all(r > 0 for r in rewards)
    assert all(a > b for a, b in zip(rewards, rewards[1:], strict=False))
    # The ratio of two throws depends only on how much closer one landed.
    assert exact_reward(0.2) / exact_reward(0.3) == pytest.approx(
        exact_reward(1.2) / exact_reward(1.3))


def test_labels_in_display_order() -> None:
    assert REWARD_TYPES == ("exact", "unsigned", "signed")
    assert labels("unsigned") == ("1", "2", "3", "4", "5")
    assert labels("signed") == ("too_short", "short", "hit", "long", "too_long")
    assert labels("exact") == ()


def test_only_five_stars_and_hit_end_a_run() -> None:
    assert [ends_run("unsigned", s) for s in labels("unsigned")] == [False] * 4 + [True]
    assert [ends_run("signed", s) for s in labels("signed")] == [False, False, True, False, False]
    with pytest.raises(ValueError, match="target radius"):
        ends_run("exact", "5")


@pytest.mark.parametrize(("reward_type", "label", "allowed"), [
    ("unsigned", "6", "1, 2, 3, 4, 5"),
    ("unsigned", 5, "1, 2, 3, 4, 5"),
    ("signed", "too short", "too_short, short, hit, long, too_long"),
    ("signed", "5", "too_short, short, hit, long, too_long"),
])
def test_unknown_labels_name_the_allowed_ones(reward_type: str, label: object,
                                              allowed: str) -> None:
    with pytest.raises(UnknownLabelError, match=f"allowed: {allowed}$"):
        reward_for(reward_type, label)  # type: ignore[arg-type]
    with pytest.raises(UnknownLabelError):
        ends_run(reward_type, label)  # type: ignore[arg-type]


def test_bad_reward_types_and_distances_are_rejected() -> None:
    with pytest.raises(ValueError, match="expected one of exact, unsigned, signed"):
        reward_for("stars", "5")
    with pytest.raises(ValueError, match="distance"):
        reward_for("exact", -0.1)
    with pytest.raises(ValueError, match="distance"):
        reward_for("exact", math.nan)
    with pytest.raises(ValueError, match="not 'hit'"):
        reward_for("exact", "hit")


def test_exact_reward_scale_is_used_and_checked() -> None:
    """The scale reaches exact_reward through reward_for, and a scale of 0 or less is refused
    with its reason (not a ZeroDivisionError)."""
    assert reward_for("exact", 0.5, scale=0.25) == math.exp(-2.0)
    assert exact_reward(0.5, 0.25) == math.exp(-2.0)
    for scale in (0.0, -1.0):
        with pytest.raises(ValueError, match=rf"^scale must be positive, got {scale!r}$"):
            exact_reward(0.5, scale)


def test_the_exact_reward_has_no_run_ending_label() -> None:
    with pytest.raises(ValueError, match=r"^the exact reward has no labels; a throw hits when its "
                                         r"distance from the target centre is within the target "
                                         r"radius$"):
        ends_run("exact", "5")
