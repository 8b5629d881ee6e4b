"""The ``speed`` learner (study/learners/speed.py): the axis, the posterior, the protocol."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from study.config import default_config
from study.learners import LearnerSetup, Rating, Ratings, build_batch, build_learner
from study.learners import speed_model as sm
from study.learners.speed import SpeedLearner, SpeedSettings, axis_of
from study.raters import SignedRater, StarRater
from study.thrower import Thrower, ThrowerSettings


@functools.cache
def _thrower() -> Thrower:
    return Thrower(ThrowerSettings.from_config(default_config(), mode="kinematic"))


def _settings() -> SpeedSettings:
    return default_config().speed.for_study(default_config())


def _setup(condition: str, target: tuple[float, float]) -> LearnerSetup:
    t = _thrower()
    return LearnerSetup(theta=t.dmp.theta, layout=t.dmp.slices, seed=None, condition=condition,
                        target=target, thrower=t)


def test_scaled_throws_release_at_one_place_with_the_speed_scaled() -> None:
    t = _thrower()
    axis = axis_of(t)
    scales = np.array([0.5, 1.0, 1.3])
    traj = t.operator(axis.thetas(scales, np.zeros(3)))
    ref = t.operator(t.dmp.theta)
    pose = sm.release_pose(ref.t, ref.q, t.release_time)
    for k, s in enumerate(scales):
        assert np.allclose(traj.q[k], pose + s * (ref.q - pose), atol=1e-9)
        assert np.allclose(traj.qd[k], s * ref.qd, atol=1e-9)
    # s = 1 is the demonstration, and the landing grows with s along the throw
    landing = t.mean_landings(axis.thetas(np.linspace(0.6, axis.s_max, 12), np.zeros(12)))
    assert np.all(np.diff(landing[:, 0]) > 0)
    assert np.allclose(landing[:, 1], 0.0, atol=1e-9)
    assert np.allclose(t.mean_landings(axis.thetas(np.ones(1), np.zeros(1))),
                       t.mean_landings(t.dmp.theta[None]), atol=1e-9)


def test_the_feasible_scales_end_where_the_thrower_starts_refusing() -> None:
    t = _thrower()
    axis = axis_of(t)
    inside = axis.thetas(np.array([axis.s_max]), np.zeros(1))
    outside = axis.thetas(np.array([axis.s_max * 1.001]), np.zeros(1))
    assert t.within_limits(inside)[0] and not t.within_limits(outside)[0]
    assert 1.3 < axis.s_max < 1.6  # the demonstration is at 75 % of a speed limit at most


def _run(condition: str, distance: float, n: int = 20, seed: int = 3) -> tuple[SpeedLearner, int]:
    """A speed learner against the simulated rater of the condition; first hit (0: none)."""
    t = _thrower()
    learner = build_learner("speed", _settings(), _setup(condition, (distance, 0.0)))
    assert isinstance(learner, SpeedLearner)
    rater = StarRater(0.05, seed=seed) if condition == "unsigned" else SignedRater(0.05, seed=seed)
    for it in range(n):
        theta = learner.peek(1)[0]
        assert t.within_limits(theta[None])[0]
        x, y = t.mean_landings(theta[None])[0]
        signed, lateral = x - distance, y
        if condition == "exact":
            d = float(np.hypot(signed, lateral))
            learner.update(Rating(theta, np.exp(-d / 0.2), distance=d))
            if d <= 0.05:
                return learner, it + 1
            continue
        label = rater.rate(signed, lateral)
        learner.update(Rating(theta, 0.0, label=label))
        if label in ("hit", "5"):
            return learner, it + 1
    return learner, 0


@pytest.mark.parametrize("condition", ["exact", "unsigned", "signed"])
def test_it_hits_targets_across_the_range_within_a_few_throws(condition: str) -> None:
    firsts = [_run(condition, d)[1] for d in (2.4, 3.2, 4.0)]
    assert all(0 < f <= 10 for f in firsts), firsts


def test_a_target_beyond_reach_is_said_so_and_the_nearest_throw_kept() -> None:
    learner, first = _run("signed", 7.0, n=15)
    assert first == 0
    assert learner.stage == "beyond_reach"
    assert learner.scale == pytest.approx(learner.batch.axis.s_max)
    restored = SpeedLearner.from_json(learner.to_json())
    assert restored.stage == "beyond_reach" and restored.scale == learner.scale


def test_a_sideways_miss_turns_to_the_base_joint_within_the_limits() -> None:
    # the target the rater sees is 12 cm to the side of the one the learner knows: no scale
    # hits it, and after its budget of searching throws the learner turns the base joint
    t = _thrower()
    learner = build_learner("speed", _settings(), _setup("unsigned", (3.2, 0.0)))
    assert isinstance(learner, SpeedLearner)
    rater = StarRater(0.05, seed=1)
    yaws = []
    for _ in range(25):
        theta = learner.peek(1)[0]
        assert t.within_limits(theta[None])[0]
        yaws.append(learner.batch.yaw[0])
        x, y = t.mean_landings(theta[None])[0]
        learner.update(Rating(theta, 0.0, label=rater.rate(x - 3.2, y - 0.12)))
    assert learner.stage == "refine"
    assert yaws[:_settings().refine_budget] == [0.0] * _settings().refine_budget
    assert len(set(yaws[_settings().refine_budget:])) > 2  # it searches sideways
    restored = SpeedLearner.from_json(learner.to_json())
    assert np.array_equal(restored.mean, learner.mean)


def test_the_state_resumes_bit_for_bit_and_a_batch_row_is_the_single_learner() -> None:
    t = _thrower()
    conditions = ["exact", "unsigned", "signed"]
    distances = [2.5, 3.3, 3.9]
    setups = [_setup(c, (d, 0.0)) for c, d in zip(conditions, distances, strict=True)]
    batch = build_batch("speed", _settings(), setups)
    singles = [build_learner("speed", _settings(), s) for s in setups]
    raters = [None, StarRater(0.05, seed=4), SignedRater(0.05, seed=5)]
    for _ in range(6):
        thetas = batch.means
        assert all(np.array_equal(thetas[i], singles[i].mean) for i in range(3))
        landing = t.mean_landings(thetas)
        labels: list[str | None] = []
        dists = []
        for i in range(3):
            se, le = landing[i, 0] - distances[i], landing[i, 1]
            d = float(np.hypot(se, le))
            dists.append(d if i == 0 else np.nan)
            r = raters[i]
            labels.append(None if r is None else r.rate(se, le))
        ratings = Ratings(theta=thetas, reward=np.zeros(3), label=np.array(labels, dtype=object),
                          distance=np.array(dists))
        batch.update(ratings)
        for i in range(3):
            singles[i] = SpeedLearner.from_json(singles[i].to_json())  # what the server does
            singles[i].update(ratings.row(i))
            assert batch.to_json(i) == singles[i].to_json()
    for i in range(3):
        assert np.array_equal(batch.means[i], singles[i].mean)


def test_bad_ratings_are_refused_clearly() -> None:
    learner = build_learner("speed", _settings(), _setup("signed", (3.0, 0.0)))
    theta = learner.peek(1)[0]
    with pytest.raises(ValueError, match="unknown signed label"):
        learner.update(Rating(theta, 0.0, label="4"))
    with pytest.raises(ValueError, match="not a scaled demonstration"):
        learner.update(Rating(theta + 0.01, 0.0, label="short"))
    exact = build_learner("speed", _settings(), _setup("exact", (3.0, 0.0)))
    with pytest.raises(ValueError, match="measured distance"):
        exact.update(Rating(theta, 0.5))
    with pytest.raises(ValueError, match="needs its thrower"):
        build_learner("speed", _settings(), LearnerSetup(theta=theta, layout=_thrower().dmp.slices))
    with pytest.raises(ValueError, match="hit_threshold"):
        SpeedSettings(hit_threshold=1.5)


def test_hit_probability_is_the_posterior_mass_within_the_hit_window() -> None:
    grid = sm.Grid.build(1.0, root_step=0.01, beyond=0.0, slope_min=2.0, slope_max=4.0,
                         n_slopes=2)
    post = np.zeros((grid.slopes.size, grid.roots.size), dtype=np.float32)
    post[0, 50] = 1.0  # all mass at root 0.5 with slope 2: hits within ±0.025 of it
    ph = sm.hit_probability(post[None], grid, 0.05, np.arange(1, grid.roots.size))[0]
    # candidate index c is ph[c - 1]; the window is ±2.5 steps, root 50's mass [49.5, 50.5)
    assert ph[47] == pytest.approx(1.0) and ph[51] == pytest.approx(1.0)  # candidates 48, 52
    assert ph[46] == pytest.approx(0.0, abs=1e-6) and ph[52] == pytest.approx(0.0, abs=1e-6)
    assert ph.sum() == pytest.approx(0.05 / 2 * 2 / 0.01, rel=1e-5)  # window width in steps


def test_the_learner_bench_reports_each_step_against_powers() -> None:
    from study.learners.speed_bench import CHECKPOINTS, report

    results = {(kind, n): ms for kind, ms in (("power", 2.0), ("speed", 5.0))
               for n in CHECKPOINTS}
    text = report(results)
    assert "| speed | 5.00 (2.5× PoWER) |" in text
    assert text.count("\n") == 3
