"""study.learners.ordinal: the interval-censored model of the rating, its steps, its state."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from study.batch.runner import run_trials
from study.batch.settings import TrialKey, settings_from_config
from study.config import ConfigError, parse_config
from study.dmp import ParameterLayout
from study.learners import LearnerSetup, Rating, build_learner, learner_from_json
from study.learners.ordinal import OrdinalLearner, OrdinalSettings, RatingModel

LAYOUT = ParameterLayout(n_joints=3, n_kernels=10)
SCALE = (1.0, 0.0, 1.0)  # 20 explored entries
MODEL = RatingModel(hit_radius=0.05)


def _linear(seed: int = 0, offset: float = -0.8) -> tuple[np.ndarray, float]:
    """A linear world: e(x) = offset + b·x over the explored entries, |b| = 0.3 m."""
    b = np.random.default_rng(seed).standard_normal(20)
    return 0.3 * b / np.linalg.norm(b), offset


def _signed(e: float) -> str:
    if abs(e) <= 0.05:
        return "hit"
    if e < 0:
        return "too_short" if e < -0.4 else "short"
    return "too_long" if e > 0.4 else "long"


def _stars(e: float) -> str:
    d = abs(e)
    return "5" if d <= 0.05 else "4" if d <= 0.25 else "3" if d <= 0.5 else "2" if d <= 1.0 \
        else "1"


def _learner(seed: int = 1, **settings: Any) -> OrdinalLearner:
    return OrdinalLearner(np.zeros(LAYOUT.size), LAYOUT,
                          OrdinalSettings(scale_w=SCALE, **settings), MODEL, seed=seed)


def _error(learner: OrdinalLearner, theta: np.ndarray, world: tuple[np.ndarray, float]) -> float:
    b, offset = world
    return float(offset + b @ learner._x_of(theta))


def _run(learner: OrdinalLearner, world: tuple[np.ndarray, float], n: int, rate=_signed
         ) -> list[float]:
    errors = []
    for _ in range(n):
        theta = learner.peek(1)[0]
        learner.skip(1)
        e = _error(learner, theta, world)
        errors.append(e)
        label = rate(e)
        learner.update(Rating(theta, 0.0, label=label))
    return errors


def test_each_label_stands_for_the_signed_errors_of_its_borders() -> None:
    model = RatingModel(hit_radius=0.05, short_border=0.3, long_border=0.5)
    assert model.intervals("signed", "short", 0.01, 1.0) == ((-0.3, -0.05),)
    assert model.intervals("signed", "too_long", 0.01, 1.0) == ((0.5, 1.5),)
    assert model.intervals("signed", "hit", 0.01, 1.0) == ((-0.05, 0.05),)
    assert model.intervals("unsigned", "3", 0.01, 1.0) == ((0.25, 0.5), (-0.5, -0.25))
    assert model.intervals("unsigned", "1", 0.01, 2.0) == ((1.0, 3.0), (-3.0, -1.0))
    np.testing.assert_allclose(model.intervals("exact", 0.2, 0.01, 1.0),
                               ((0.19, 0.21), (-0.21, -0.19)))
    with pytest.raises(ValueError, match="unknown signed label 'far'"):
        model.intervals("signed", "far", 0.01, 1.0)
    with pytest.raises(ValueError, match="star borders must be three increasing"):
        RatingModel(hit_radius=0.05, star_borders=(0.5, 0.25, 1.0))


@pytest.mark.parametrize(("field", "value", "message"), [
    ("noise", 0.0, "noise must be a positive number"),
    ("lapse", 1.0, r"lapse must lie in \[0, 1\)"),
    ("explore_min", 2.0, "need explore_min ≤ explore ≤ explore_max"),
    ("window", 1, "window must be at least 2"),
    ("grow", 0.5, "grow must be at least 1"),
])
def test_settings_are_validated(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        OrdinalSettings(**{field: value})  # type: ignore[arg-type]


def test_the_study_configuration_validates_the_ordinal_section() -> None:
    config = parse_config('[learner]\nkind = "ordinal"\n[ordinal]\nprior_slope = 0.05\n')
    assert config.learner_settings().settings().prior_slope == 0.05
    with pytest.raises(ConfigError, match="ordinal"):
        parse_config('[ordinal]\nexplore = 5.0\n')


def test_peek_shows_exactly_the_proposals_that_skip_then_passes() -> None:
    learner = _learner()
    world = _linear()
    _run(learner, world, 3)
    ahead = learner.peek(25)  # past the back-off after 20 rejected proposals
    one_by_one = []
    for _ in range(25):
        one_by_one.append(learner.peek(1)[0])
        learner.skip(1)
    np.testing.assert_array_equal(ahead, np.stack(one_by_one))


def test_its_json_state_resumes_bit_for_bit() -> None:
    world = _linear(seed=3)
    learner = _learner(seed=5)
    _run(learner, world, 12)
    learner.skip(3)  # mid-iteration: three proposals rejected
    restored = learner_from_json(learner.to_json())
    assert isinstance(restored, OrdinalLearner) and restored.to_json() == learner.to_json()
    a = _run(learner, world, 10)
    b = _run(restored, world, 10)
    assert a == b
    np.testing.assert_array_equal(learner.mean, restored.mean)


def test_signed_labels_find_the_target_of_a_linear_world_within_a_few_ratings() -> None:
    firsts = []
    for seed in range(8):
        world = _linear(seed, offset=(-0.8, 0.6)[seed % 2])
        errors = _run(_learner(seed), world, 40)
        firsts.append(next((k + 1 for k, e in enumerate(errors) if abs(e) <= 0.05), 41))
    assert max(firsts) <= 20 and np.mean(firsts) <= 10


def test_stars_and_the_exact_distance_find_it_too_though_they_do_not_tell_the_side() -> None:
    # five explored entries: the ratings soon outnumber them and settle which side each is on
    layout = ParameterLayout(n_joints=1, n_kernels=5)
    for rate in (_stars, None):
        for seed in range(4):
            b = np.random.default_rng(seed).standard_normal(5)
            world = (0.3 * b / np.linalg.norm(b), 0.7)
            learner = OrdinalLearner(np.zeros(layout.size), layout, OrdinalSettings(scale_w=1.0),
                                     MODEL, seed=seed)
            errors = []
            for _ in range(40):
                theta = learner.peek(1)[0]
                learner.skip(1)
                e = _error(learner, theta, world)
                errors.append(e)
                learner.update(Rating(theta, 0.0, label=rate(e)) if rate else
                               Rating(theta, 0.0, distance=abs(e)))
            assert min(abs(e) for e in errors) <= 0.05, (rate, seed)


def test_it_keeps_moving_when_every_label_falls_beyond_the_last_border() -> None:
    learner = _learner(explore=1.0, grow=1.5, explore_max=3.0)
    theta = learner.peek(1)[0]
    mean = learner.mean
    sizes = []
    for _ in range(4):
        learner.update(Rating(theta, 0.0, label="too_short"))
        sizes.append(learner._rho)
    assert sizes == [1.5, 2.25, 3.0, 3.0]  # the exploration grows to its cap
    np.testing.assert_array_equal(learner.mean, mean)  # no direction: the mean waits
    learner.update(Rating(theta + 1e-3, 0.0, label="short"))
    assert learner._rho < 1.0 and not np.array_equal(learner.mean, mean)


def test_a_mean_beyond_the_limits_backs_off_towards_the_last_throw() -> None:
    learner = _learner(backoff_after=4, backoff=0.5)
    world = _linear()
    _run(learner, world, 5)
    anchor, center = learner._anchor.copy(), learner._center.copy()
    learner.skip(4)  # four proposals rejected
    learner.peek(1)  # the fifth is drawn around a mean halfway back
    np.testing.assert_array_equal(learner._center, center)  # peek leaves the state
    learner.skip(1)
    np.testing.assert_allclose(learner._center, center + 0.5 * (anchor - center))


def test_the_registry_builds_it_from_the_study_and_the_batch_study_runs_it() -> None:
    config = parse_config('[learner]\nkind = "ordinal"\n[throw]\nmode = "kinematic"\n')
    setup = LearnerSetup(theta=np.zeros(LAYOUT.size), layout=LAYOUT, seed=1)
    with pytest.raises(ValueError, match="needs the target radius"):
        config.make_learner(setup)
    settings = settings_from_config(config, conditions=("signed",), n_targets=1, trials=2,
                                    iterations=15, seed=4)
    results = run_trials(settings, [TrialKey("signed", 0, 0), TrialKey("signed", 0, 1)])
    assert all(r.feasible.sum() >= 10 for r in results)
    # learning: the throws end much closer than they started
    assert all(np.nanmean(r.distance[-5:]) < 0.5 * r.distance[0] for r in results)
    layout = ParameterLayout(n_joints=7, n_kernels=25)
    built = build_learner("ordinal", config.ordinal, LearnerSetup(
        theta=np.zeros(layout.size), layout=layout, seed=1, thrower=_Radius()))  # type: ignore
    assert isinstance(built, OrdinalLearner) and built.rating_model.hit_radius == 0.05
    assert math.isclose(built.settings.prior_slope, OrdinalSettings().prior_slope)


class _Radius:
    class settings:  # noqa: N801 - what a Thrower carries
        target_radius = 0.05
