"""study.learners: the one learner protocol, the registry a study chooses from, PoWER behind it."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from study.batch.runner import run_trials
from study.batch.settings import settings_from_config
from study.config import ConfigError, default_config, parse_config
from study.dmp import ParameterLayout
from study.learners import (
    LEARNERS,
    LearnerKind,
    LearnerList,
    LearnerSetup,
    Rating,
    Ratings,
    build_batch,
    build_learner,
    learner_from_json,
    register,
    unregister,
)
from study.learners.power import PoWER
from study.learners.power_batch import BatchPoWER

LAYOUT = ParameterLayout(n_joints=2, n_kernels=3)
SETTINGS = default_config().power.model_copy(update={"sigma_w": 0.5, "sigma_g": 0.1,
                                                     "sigma_y0": 0.0, "n_best": 3})


def _setup(seed: int) -> LearnerSetup:
    return LearnerSetup(theta=np.zeros(LAYOUT.size), layout=LAYOUT, seed=seed, condition="signed",
                        target=(3.0, 0.0))


def test_power_is_the_default_kind_and_builds_what_its_section_says() -> None:
    config = default_config()
    assert config.learner.kind == "power" and set(LEARNERS) >= {"power"}
    assert config.learner_settings() is config.power
    built = build_learner("power", SETTINGS, _setup(7))
    direct = PoWER(np.zeros(LAYOUT.size), LAYOUT, sigma_w=0.5, sigma_g=0.1, sigma_y0=0.0,
                   n_best=3, seed=7)
    assert built.kind == "power" and built.to_json() == direct.to_json()


def test_an_unknown_learner_kind_is_a_clear_configuration_error() -> None:
    with pytest.raises(ConfigError, match=r"learner\.kind: unknown learner 'nope'; choose from "
                                          r"power"):
        parse_config('[learner]\nkind = "nope"\n')


def test_a_state_of_any_kind_resumes_bit_for_bit_and_a_foreign_one_says_why_not() -> None:
    learner = build_learner("power", SETTINGS, _setup(3))
    for k in range(4):
        theta = learner.peek(1)[0]
        learner.skip(1)
        learner.update(Rating(theta, (-1) ** k * 0.5, label="short" if k % 2 else "long"))
    restored = learner_from_json(learner.to_json())
    assert restored.to_json() == learner.to_json()
    assert np.array_equal(restored.peek(5), learner.peek(5))
    with pytest.raises(ValueError, match=r"^not a learner state: not a PoWER state"):
        learner_from_json(json.dumps({"n": 0, "rewards": []}))


def test_the_batch_form_and_the_list_of_single_learners_are_the_same_learners() -> None:
    """build_batch gives PoWER's vectorised form; the generic LearnerList of per-trial learners
    proposes and updates exactly alike (what a learner without a vectorised form runs as)."""
    setups = [_setup(seed) for seed in (1, 2, 3)]
    batch = build_batch("power", SETTINGS, setups)
    assert isinstance(batch, BatchPoWER)
    singles = LearnerList([build_learner("power", SETTINGS, s) for s in setups])
    rng = np.random.default_rng(0)
    trials = np.arange(3)
    for _ in range(12):
        thetas = batch.peek(2, trials)
        assert np.array_equal(thetas, singles.peek(2, trials))
        used = rng.integers(1, 3, size=3)
        batch.skip(used, trials)
        singles.skip(used, trials)
        ratings = Ratings(theta=thetas[trials, used - 1], reward=rng.choice([-2 / 3, 1 / 3], 3),
                          label=np.array(["short", None, "too_long"], dtype=object),
                          mask=rng.random(3) < 0.8)
        batch.update(ratings)
        singles.update(ratings)
        assert np.array_equal(batch.means, singles.means)
    assert [batch.to_json(b) for b in trials] == [singles.to_json(b) for b in trials]


@pytest.fixture
def plain_power() -> Iterator[str]:
    """PoWER registered a second time as a kind without a vectorised form (``plain``)."""
    power = LEARNERS["power"]
    register(replace(power, kind="plain", build_batch=None))
    yield "plain"
    unregister("plain")


def test_a_kind_without_a_batch_form_runs_the_batch_study_as_a_list(plain_power: str) -> None:
    """A registered kind is chosen by ``[learner] kind`` and reaches the lockstep runner; without
    a batch form it runs as LearnerList, with the same throws as the vectorised PoWER."""
    assert isinstance(LEARNERS[plain_power], LearnerKind)
    power = parse_config("[throw]\nmode = \"kinematic\"\n")
    plain = parse_config(f"[learner]\nkind = \"{plain_power}\"\n[throw]\nmode = \"kinematic\"\n")
    assert plain.learner_settings() is plain.power
    results = {}
    for name, config in (("power", power), ("plain", plain)):
        settings = settings_from_config(config, conditions=("signed", "unsigned"), n_targets=2,
                                        trials=2, iterations=15, seed=11)
        results[name] = run_trials(settings, settings.grid.keys())
    for a, b in zip(results["power"], results["plain"], strict=True):
        assert a.key == b.key
        assert np.array_equal(a.reward, b.reward, equal_nan=True)
        assert np.array_equal(a.landing_x, b.landing_x, equal_nan=True)
        assert np.array_equal(a.mean_distance, b.mean_distance, equal_nan=True)
