"""PoWER (study/learners/power.py, paper eqs. 7–8), including learning on a closed-form stand-in
task.

The stand-in task: θ has the DMP layout of 2 "joints" × 3 kernels (10 values, θ_0 = 0). Joint 0
sets the release speed, joint 1 the release angle, smoothly and with a little nonlinearity
(:func:`release`); the ball flies drag-free from 1.6 m height and lands (:func:`landing`) at
3.24 m for θ_0. Targets are the paper's ten positions from 2.4 m to 4.0 m with a 0.10 m diameter;
a throw hits when it lands within 0.05 m of the target centre. Exploration σ_w = 6, σ_g = σ_y0 =
0.15 spread the landing by about 0.25 m; raters and rewards use the study defaults.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from study.dmp import ParameterLayout
from study.learners import Rating
from study.learners.power import PoWER
from study.raters import ExactSensor, Rater, SignedRater, StarRater
from study.rewards import reward_for

LAYOUT = ParameterLayout(n_joints=2, n_kernels=3)
TARGETS = np.linspace(2.4, 4.0, 10)
TARGET_RADIUS = 0.05
SIGMA = {"sigma_w": 6.0, "sigma_g": 0.15, "sigma_y0": 0.15}
GRAVITY, RELEASE_HEIGHT = 9.81, 1.6


def release(theta: np.ndarray) -> tuple[float, float]:
    """Release speed (m/s) and angle (rad) of the stand-in throw: smooth in all parts of θ."""
    w, g, y0 = LAYOUT.unpack(theta)
    speed = 4.45 + 0.05 * w[0].mean() + 0.5 * (g[0] - y0[0]) + 0.02 * math.sin(w[0, 1] / 4)
    angle = 0.6 + 0.02 * w[1].mean() + 0.3 * g[1] - 0.2 * y0[1]
    return speed, angle


def landing(theta: np.ndarray) -> float:
    """Horizontal distance (m) where the drag-free ball reaches the floor."""
    speed, angle = release(theta)
    vx, vz = speed * math.cos(angle), speed * math.sin(angle)
    return vx * (vz + math.sqrt(vz * vz + 2 * GRAVITY * RELEASE_HEIGHT)) / GRAVITY


def learner(seed: int, **settings: object) -> PoWER:
    return PoWER(np.zeros(LAYOUT.size), LAYOUT, seed=seed, **{**SIGMA, **settings})  # type: ignore[arg-type]


def first_hit(reward_type: str, seed: int, iterations: int = 120) -> int | None:
    """Learn at one target with a simulated rater; the iteration of the first hit, or None."""
    target = TARGETS[seed % len(TARGETS)]
    rng = np.random.default_rng([seed, 1])
    raters: dict[str, Rater] = {
        "exact": ExactSensor(seed=rng),
        "unsigned": StarRater(TARGET_RADIUS, seed=rng),
        "signed": SignedRater(TARGET_RADIUS, seed=rng),
    }
    rate = raters[reward_type].rate
    power = learner(seed)
    for iteration in range(1, iterations + 1):
        theta = power.propose()
        error = landing(theta) - target
        if abs(error) <= TARGET_RADIUS:
            return iteration
        power.update(Rating(theta, reward_for(reward_type, rate(error, 0.0))))
    return None


def test_stand_in_starts_inside_the_target_range() -> None:
    assert 3.1 < landing(np.zeros(LAYOUT.size)) < 3.3


@pytest.mark.parametrize(("reward_type", "min_success", "max_median"), [
    ("exact", 0.95, 30),
    ("unsigned", 0.95, 35),
    ("signed", 0.80, 35),
])
def test_all_three_rewards_learn_to_hit_the_stand_in_target(
        reward_type: str, min_success: float, max_median: int) -> None:
    """100 seeds (10 per target) per reward, 120 iterations at most.

    Measured: exact 100/100 hit, median first hit 18.5; unsigned 100/100, median 21.5; signed
    90/100, median 21 (over 300 seeds: 100 %, 100 %, 91 %; medians 17, 20, 19). The signed
    misses are runs whose whole history is ``too_short`` or ``too_long``: every throw ties, so
    the mean random-walks (the paper's signed scale has no gradient beyond the too-short /
    too-long border).
    """
    hits = [first_hit(reward_type, seed) for seed in range(100)]
    success = [h for h in hits if h is not None]
    assert len(success) / len(hits) >= min_success
    assert np.median([h if h is not None else 121 for h in hits]) <= max_median


def test_propose_explores_each_part_with_its_own_sigma() -> None:
    power = PoWER(np.arange(LAYOUT.size, dtype=float), LAYOUT, sigma_w=[2.0, 0.0], sigma_g=0.1,
                  sigma_y0=0.01, seed=3)
    draws = np.array([power.propose() for _ in range(4000)])
    epsilon = draws - np.arange(LAYOUT.size)
    w, g, y0 = LAYOUT.unpack(epsilon)
    np.testing.assert_allclose(w[:, 0].std(axis=0), 2.0, rtol=0.05)
    np.testing.assert_array_equal(w[:, 1], 0.0)  # σ_w of joint 1 is zero: no exploration
    np.testing.assert_allclose(g.std(axis=0), 0.1, rtol=0.05)
    np.testing.assert_allclose(y0.std(axis=0), 0.01, rtol=0.05)
    # unbiased: each part's mean within z·σ/√n of 0, z = Φ⁻¹(1 − 10⁻⁶/2) ≈ 4.9 (a correct
    # sampler fails with probability ≤ 10⁻⁶ per parameter): 0.15 (σ 2), 0.0077 (σ 0.1), 0.00077
    # (σ 0.01) at n = 4000, where the measured means are at most 0.019, 0.00087 and 0.00019
    bound = 4.9 / np.sqrt(len(draws))
    assert np.all(np.abs(w[:, 0].mean(axis=0)) <= 2.0 * bound), w[:, 0].mean(axis=0)
    assert np.all(np.abs(g.mean(axis=0)) <= 0.1 * bound), g.mean(axis=0)
    assert np.all(np.abs(y0.mean(axis=0)) <= 0.01 * bound), y0.mean(axis=0)


def test_update_is_the_reward_weighted_mean_of_the_best() -> None:
    layout = ParameterLayout(n_joints=1, n_kernels=1)
    power = PoWER([0.0, 0.0, 0.0], layout, sigma_w=1, sigma_g=1, sigma_y0=1, n_best=2, seed=0)
    power.update(Rating([1.0, 0.0, 0.0], 0.2))
    np.testing.assert_allclose(power.mean, [1.0, 0.0, 0.0])  # one rollout: the mean jumps to it
    power.update(Rating([0.0, 2.0, 0.0], 0.6))
    # θ_m+1 = θ_m + Σ(θ_k − θ_m) r_k / Σ r_k over the two best = the weighted average of them.
    np.testing.assert_allclose(power.mean, [0.25, 1.5, 0.0])
    power.update(Rating([0.0, 0.0, 4.0], 0.4))  # evicts the 0.2 rollout
    np.testing.assert_array_equal(power.importance_sampler(), [1, 2])
    np.testing.assert_allclose(power.mean, [0.0, 1.2, 1.6])


def test_ties_break_newest_first_by_default_and_oldest_first_on_request() -> None:
    newest = learner(0, n_best=3)
    oldest = learner(0, n_best=3, tie_break="oldest")
    for k, reward in enumerate([0.6, 0.4, 0.6, 0.6, 0.8, 0.6]):
        newest.update(Rating(np.full(LAYOUT.size, float(k)), reward))
        oldest.update(Rating(np.full(LAYOUT.size, float(k)), reward))
    np.testing.assert_array_equal(newest.importance_sampler(), [4, 5, 3])
    np.testing.assert_array_equal(oldest.importance_sampler(), [4, 0, 2])


def test_signed_sampler_holds_the_best_of_each_side() -> None:
    power = learner(0, n_best=3)
    rewards = [-2 / 3, -2 / 3, 1 / 3, -2 / 3, -2 / 3, -1 / 3, 1 / 3]
    for k, reward in enumerate(rewards):
        power.update(Rating(np.full(LAYOUT.size, float(k)), reward))
    # By |r| alone the sampler would be three "short" throws; the newest of the weakly long
    # throws (1/3, rank 6 of 7) takes the place of the lowest-ranked short one.
    np.testing.assert_array_equal(power.importance_sampler(), [4, 3, 6])
    assert power.mean[0] == pytest.approx((4 * 2 / 3 + 3 * 2 / 3 + 6 / 3) / (5 / 3))


def test_a_hit_outranks_everything_and_is_never_evicted() -> None:
    power = learner(0, n_best=3)
    for k, reward in enumerate([2 / 3, 2 / 3, 1.0, -1 / 3]):
        power.update(Rating(np.full(LAYOUT.size, float(k)), reward))
    # The hit first, the best long throw, and the only short throw in place of the other long.
    np.testing.assert_array_equal(power.importance_sampler(), [2, 1, 3])
    tight = learner(0, n_best=2)
    for k, reward in enumerate([-2 / 3, 1.0, 2 / 3, -1 / 3]):
        tight.update(Rating(np.full(LAYOUT.size, float(k)), reward))
    # Two places: the hit keeps one, so only one side's best fits (by rank: newest of the 2/3).
    np.testing.assert_array_equal(tight.importance_sampler(), [1, 2])


def test_oldest_first_freezes_the_sampler_on_a_plateau_newest_first_keeps_moving() -> None:
    """A target 2 m beyond reach: every stand-in throw is ``too_short``, every reward ties."""
    runs = {}
    for tie_break in ("newest", "oldest"):
        power = learner(5, tie_break=tie_break)
        rater = SignedRater(TARGET_RADIUS, noise=0.0, seed=5)
        samplers, means = [], []
        for _ in range(60):
            theta = power.propose()
            label = rater.rate(landing(theta) - 5.2, 0.0)
            assert label == "too_short"
            power.update(Rating(theta, reward_for("signed", label)))
            samplers.append(tuple(power.importance_sampler()))
            means.append(power.mean)
        runs[tie_break] = samplers, np.array(means)
    frozen_samplers, frozen_means = runs["oldest"]
    assert set(frozen_samplers[9:]) == {tuple(range(10))}  # the first ten throws, forever
    assert np.all(frozen_means[9:] == frozen_means[9])  # the mean stops moving
    moving_samplers, moving_means = runs["newest"]
    assert len(set(moving_samplers[9:])) == 51  # a new member every iteration
    assert np.all(np.any(np.diff(moving_means[9:], axis=0) != 0, axis=1))


def test_json_round_trip_continues_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    original = learner(42)
    for _ in range(30):
        theta = original.propose()
        original.update(Rating(theta, float(rng.choice([-1 / 3, -2 / 3, 2 / 3, 1 / 3]))))
    state = original.to_json()
    restored = PoWER.from_json(state)
    assert restored.to_json() == state
    json.loads(state)  # plain JSON
    for _ in range(30):
        a, b = original.propose(), restored.propose()
        np.testing.assert_array_equal(a, b)
        reward = float(rng.choice([-1 / 3, -2 / 3, 2 / 3, 1 / 3]))
        original.update(Rating(a, reward))
        restored.update(Rating(b, reward))
        np.testing.assert_array_equal(original.mean, restored.mean)
    assert original.to_json() == restored.to_json()


def test_json_keeps_the_settings() -> None:
    power = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=[1.0, 2.0], sigma_g=0.5, sigma_y0=0.0,
                  n_best=4, tie_break="oldest", seed=1)
    restored = PoWER.from_json(power.to_json())
    assert (restored.layout, restored.n_best, restored.tie_break) == (LAYOUT, 4, "oldest")
    np.testing.assert_array_equal(restored.sigma, power.sigma)


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="10 values"):
        PoWER(np.zeros(3), LAYOUT, **SIGMA)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_best"):
        learner(0, n_best=0)
    with pytest.raises(ValueError, match="tie_break"):
        learner(0, tie_break="random")
    with pytest.raises(ValueError, match="sigma_g: .* ≥ 0"):
        learner(0, sigma_g=-1.0)
    with pytest.raises(ValueError, match="sigma_w takes a number or 2 "):
        learner(0, sigma_w=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        learner(0).update(Rating(np.zeros(LAYOUT.size), math.nan))
    with pytest.raises(ValueError, match="not a PoWER state"):
        PoWER.from_json('{"format": "other"}')


def _reference_sampler(rewards: list[float], n_best: int, tie_break: str) -> list[int]:
    """The importance sampler recomputed from the whole history (the rule as the docs state)."""
    quality = np.abs(rewards)
    order = np.arange(len(rewards))
    ranking = list(np.lexsort((order if tie_break == "newest" else -order, quality))[::-1])
    chosen = ranking[:n_best]
    short = next((k for k in ranking if -1 < rewards[k] < 0), None)
    long = next((k for k in ranking if 0 < rewards[k] < 1), None)
    if short is None or long is None:
        return [int(k) for k in chosen]
    for best in (short, long):
        evictable = [k for k in chosen if k not in (short, long) and quality[k] < 1]
        if best not in chosen and evictable:
            chosen.remove(evictable[-1])
            chosen.append(best)
    return [int(k) for k in sorted(chosen, key=ranking.index)]


@pytest.mark.parametrize("tie_break", ["newest", "oldest"])
@pytest.mark.parametrize("n_best", [1, 2, 5])
def test_incremental_history_matches_the_whole_history_rule(tie_break: str, n_best: int) -> None:
    """The learner keeps its ranking incrementally; it must equal the rule recomputed each time,
    and the mean the |r|-weighted average of the sampler (over 200 updates, history grown past
    its first allocation)."""
    rng = np.random.default_rng(n_best)
    power = learner(1, n_best=n_best, tie_break=tie_break)
    rewards: list[float] = []
    thetas: list[np.ndarray] = []
    values = [-1 / 3, -2 / 3, 1 / 3, 2 / 3, 1.0, 0.2, 0.4, 0.6, 0.8]
    for _ in range(200):
        theta = power.propose()
        reward = float(rng.choice(values))
        rewards.append(reward)
        thetas.append(theta)
        power.update(Rating(theta, reward))
        sampler = _reference_sampler(rewards, n_best, tie_break)
        assert power.importance_sampler().tolist() == sampler
        weights = np.abs(np.array(rewards)[sampler])
        np.testing.assert_array_equal(power.mean,
                                      weights @ np.array(thetas)[sampler] / weights.sum())
        assert len(power.kept) <= n_best + 2
        for k in power.kept:
            kept_theta, kept_reward = power.rollout(int(k))
            np.testing.assert_array_equal(kept_theta, thetas[k])
            assert kept_reward == rewards[k]
    assert power.n_rollouts == 200
    assert PoWER.from_json(power.to_json()).importance_sampler().tolist() == sampler


def test_state_stays_small_over_a_long_run() -> None:
    """Only the rollouts that can still enter the sampler are kept: the JSON the server reads
    and rewrites on every rating does not grow with the run."""
    rng = np.random.default_rng(3)
    power = learner(2, n_best=5)
    sizes = []
    for i in range(400):
        theta = power.propose()
        power.update(Rating(theta, float(rng.choice([-1 / 3, -2 / 3, 1 / 3, 2 / 3]))))
        if i in (10, 399):
            sizes.append(len(power.to_json()))
    assert sizes[1] <= sizes[0] * 1.05
    assert len(power.kept) <= 7


def test_a_state_that_stored_every_rollout_is_still_read() -> None:
    """``throwlab.power/1`` kept the whole history; restoring it continues bit for bit."""
    rng = np.random.default_rng(5)
    original = learner(9, n_best=3)
    thetas, rewards = [], []
    for _ in range(25):
        theta = original.propose()
        reward = float(rng.choice([-1 / 3, -2 / 3, 1 / 3, 2 / 3]))
        original.update(Rating(theta, reward))
        thetas.append(theta.tolist())
        rewards.append(reward)
    state = json.loads(original.to_json())
    del state["n_rollouts"], state["kept"]
    state.update(format="throwlab.power/1", thetas=thetas, rewards=rewards)
    restored = PoWER.from_json(json.dumps(state))
    assert restored.to_json() == original.to_json()
    for _ in range(10):
        a, b = original.propose(), restored.propose()
        np.testing.assert_array_equal(a, b)
        original.update(Rating(a, 2 / 3))
        restored.update(Rating(b, 2 / 3))
    np.testing.assert_array_equal(original.mean, restored.mean)


def test_peek_skip_and_batched_proposals_equal_proposing_one_by_one() -> None:
    a, b, c = learner(7), learner(7), learner(7)
    ahead = b.peek(5)
    assert b.to_json() == a.to_json()  # peeking draws nothing
    one_by_one = np.stack([a.propose() for _ in range(5)])
    np.testing.assert_array_equal(ahead, one_by_one)
    np.testing.assert_array_equal(c.propose(5), one_by_one)
    b.skip(5)
    assert b.to_json() == a.to_json() == c.to_json()
    np.testing.assert_array_equal(b.propose(), a.propose())


def test_signed_plateau_short_outranks_too_short_and_a_long_throw_joins_as_the_other_side() -> None:
    """Far short of the target every throw is ``too_short`` (r = −1/3): all tie. A throw close
    enough to be merely ``short`` (r = −2/3, |r| larger: closer) must rank first and pull the
    mean twice as hard as each too-short member; a first throw beyond the target (even
    ``too_long``, |r| = 1/3) must enter as the other side's best and stay."""
    assert reward_for("signed", "too_short") == -1 / 3 and reward_for("signed", "short") == -2 / 3
    assert reward_for("signed", "long") == 2 / 3 and reward_for("signed", "too_long") == 1 / 3
    power = learner(0, n_best=5)
    for k in range(8):
        power.update(Rating(np.full(LAYOUT.size, float(k)), reward_for("signed", "too_short")))
    power.update(Rating(np.full(LAYOUT.size, 100.0), reward_for("signed", "short")))  # rollout 8
    assert power.importance_sampler().tolist() == [8, 7, 6, 5, 4]
    assert power.mean[0] == pytest.approx((2 / 3 * 100 + 1 / 3 * (7 + 6 + 5 + 4)) / 2)
    power.update(Rating(np.full(LAYOUT.size, 200.0), reward_for("signed", "too_long")))  # rollout 9
    sampler = power.importance_sampler().tolist()
    assert sampler[0] == 8 and 9 in sampler  # the best of each side
    for k in range(10):  # more too-short throws: neither side's best is evicted
        power.update(Rating(np.full(LAYOUT.size, float(k)), reward_for("signed", "too_short")))
        assert {8, 9} <= set(power.importance_sampler().tolist())


def test_integer_parameters_become_floats() -> None:
    """θ given as integers is stored as floats (the mean and every kept rollout), so a JSON
    round trip and the update's arithmetic are those of floats."""
    layout = ParameterLayout(n_joints=1, n_kernels=1)
    power = PoWER([1, 2, 3], layout, sigma_w=1, sigma_g=1, sigma_y0=1, n_best=2, seed=0)
    assert power.mean.dtype == np.float64
    power.update(Rating([1, 0, 0], 0.5))
    assert power.rollout(0)[0].dtype == np.float64
    assert power.mean.dtype == np.float64


def test_skip_advances_past_exactly_n_proposals() -> None:
    for n in (0, 1, 3):
        a = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=1.0, sigma_g=0.1, sigma_y0=0.0, seed=8)
        b = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=1.0, sigma_g=0.1, sigma_y0=0.0, seed=8)
        for _ in range(n):
            b.propose()
        a.skip(n)
        np.testing.assert_array_equal(a.propose(), b.propose())


def test_update_refuses_a_bad_theta_with_its_reason_and_zero_rewards_keep_the_mean() -> None:
    power = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=1.0, sigma_g=0.1, sigma_y0=0.0, seed=8)
    with pytest.raises(ValueError, match=rf"^θ must be {LAYOUT.size} finite values, got \(3,\)$"):
        power.update(Rating([0.0, 0.0, 0.0], 0.5))
    theta = np.full(LAYOUT.size, 2.0)
    power.update(Rating(theta, 0.0))
    power.update(Rating(theta, 0.0))
    np.testing.assert_array_equal(power.mean, np.zeros(LAYOUT.size))  # no NaN from 0/0


def test_the_sides_of_a_signed_reward() -> None:
    """Short: negative and not a hit; long: positive and not a hit; 0 and ±1 (a hit) neither."""
    from study.learners.power import is_long as _is_long
    from study.learners.power import is_short as _is_short

    rewards = (-1.0, -0.5, 0.0, 0.5, 1.0)
    assert [_is_short(r) for r in rewards] == [False, True, False, False, False]
    assert [_is_long(r) for r in rewards] == [False, False, False, True, False]


def test_a_corrupt_state_is_refused() -> None:
    """Lists of different lengths (one short or one too long), or a rollout at or past the
    history's length, are no PoWER state (never silently truncated or accepted)."""
    power = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=1.0, sigma_g=0.1, sigma_y0=0.0, seed=8)
    for r in (0.3, -0.4, 0.6):
        power.update(Rating(power.propose(), r))
    good = json.loads(power.to_json())
    for field in ("index", "theta", "reward"):
        state = json.loads(json.dumps(good))
        state["kept"][field] = state["kept"][field][:-1]
        with pytest.raises(ValueError):
            PoWER.from_json(json.dumps(state))
    for field in ("theta", "reward"):  # one too many: a θ or a reward without its rollout
        state = json.loads(json.dumps(good))
        state["kept"][field].append(state["kept"][field][0])
        with pytest.raises(ValueError):
            PoWER.from_json(json.dumps(state))
    state = json.loads(json.dumps(good))
    state["kept"]["index"][0] = state["n_rollouts"]
    with pytest.raises(ValueError, match=r"^not a PoWER state \(rollout 3: θ of shape"):
        PoWER.from_json(json.dumps(state))
    old = {k: v for k, v in good.items() if k not in ("kept", "n_rollouts")}
    old.update(format="throwlab.power/1", thetas=good["kept"]["theta"],
               rewards=good["kept"]["reward"][:-1])
    with pytest.raises(ValueError):
        PoWER.from_json(json.dumps(old))


def test_integer_settings_are_stored_as_floats_and_an_empty_sampler_is_indices() -> None:
    power = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=1, sigma_g=[0, 2], sigma_y0=0, seed=1)
    sigma = json.loads(power.to_json())["sigma"]
    assert sigma == {"w": [1.0, 1.0], "g": [0.0, 2.0], "y0": [0.0, 0.0]}
    assert all(isinstance(v, float) for part in sigma.values() for v in part)
    assert power.importance_sampler().dtype == np.intp and power.importance_sampler().size == 0
