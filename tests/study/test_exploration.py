"""study.learners.exploration: exploration that leaves the throw's start at rest."""

from __future__ import annotations

import json

import numpy as np
import pytest

from study.config import default_config
from study.dmp import DMP
from study.learners import LearnerSetup, Rating, Ratings, build_learner
from study.learners.exploration import keep_rest, rest_directions
from study.learners.power import PoWER
from study.learners.power_batch import BatchPoWER


@pytest.fixture(scope="module")
def dmp() -> DMP:
    t = np.linspace(0.0, 1.0, 200)
    q = np.stack([np.sin(np.pi * t * (j + 1) / 3) * (1 - np.cos(np.pi * t)) for j in range(7)],
                 axis=1)
    return DMP.fit(t, q, n_kernels=25)


SIGMA_W = (0.0, 39.794, 0.0, 79.587, 0.0, 251.327, 0.0)


def test_shaped_exploration_keeps_the_acceleration_at_the_start(dmp: DMP) -> None:
    sigma = dmp.slices.broadcast(SIGMA_W, 0.01, 0.0)
    rest = rest_directions(dmp.slices, sigma, dmp.alpha_z, dmp.alpha_x)
    noise = np.random.default_rng(0).standard_normal((50, dmp.slices.size))
    operator = dmp.operator(1 / 240)
    start = operator(dmp.theta).qdd[0]
    jump = np.abs(operator(dmp.theta + sigma * noise).qdd[:, 0] - start).max()
    shaped = keep_rest(noise, rest, dmp.slices)
    assert jump > 50.0  # rad/s²: the paper's exploration jumps at t = 0
    assert np.abs(operator(dmp.theta + sigma * shaped).qdd[:, 0] - start).max() < 1e-9
    # the joints that do not explore are untouched, row by row the same bits in any batch
    np.testing.assert_array_equal(shaped[:, sigma == 0], noise[:, sigma == 0])
    np.testing.assert_array_equal(keep_rest(noise[7], rest, dmp.slices), shaped[7])


def test_power_starts_at_rest_on_request_and_its_batch_form_matches_bit_for_bit(dmp: DMP
                                                                                ) -> None:
    power = default_config().power.model_copy(update={"start_at_rest": True})

    class Thrower:
        pass

    thrower = Thrower()
    thrower.dmp = dmp  # type: ignore[attr-defined]
    setups = [LearnerSetup(theta=dmp.theta, layout=dmp.slices, seed=s,
                           thrower=thrower)  # type: ignore[arg-type]
              for s in (3, 4)]
    learners = [build_learner("power", power, setup) for setup in setups]
    assert isinstance(learners[0], PoWER) and learners[0].rest is not None
    batch = BatchPoWER(np.stack([dmp.theta] * 2), dmp.slices, sigma_w=power.sigma_w,
                       sigma_g=power.sigma_g, sigma_y0=power.sigma_y0, seeds=[3, 4],
                       n_best=power.n_best, rest=learners[0].rest)
    operator = dmp.operator(1 / 240)
    for it in range(6):
        ahead = batch.peek(3, np.arange(2))
        for b, learner in enumerate(learners):
            np.testing.assert_array_equal(ahead[b], learner.peek(3))
            learner.skip(1)
        batch.skip(np.ones(2, dtype=np.int64), np.arange(2))
        thetas = ahead[:, 0]
        np.testing.assert_allclose(operator(thetas).qdd[:, 0], operator(dmp.theta).qdd[[0, 0]],
                                   atol=1e-9)
        rewards = np.array([0.2 + 0.1 * it, 0.5])
        for b, learner in enumerate(learners):
            learner.update(Rating(thetas[b], rewards[b]))
        batch.update(Ratings(theta=thetas, reward=rewards))
    for b, learner in enumerate(learners):
        assert batch.to_json(b) == learner.to_json()
        restored = PoWER.from_json(learner.to_json())
        np.testing.assert_array_equal(restored.peek(2), learner.peek(2))
    assert "rest" in json.loads(learners[0].to_json())
    plain = build_learner("power", default_config().power, setups[0])
    assert "rest" not in json.loads(plain.to_json())  # the paper's state is as it was
    with pytest.raises(ValueError, match="needs the thrower's DMP"):
        build_learner("power", power, LearnerSetup(theta=dmp.theta, layout=dmp.slices))
