"""study/conditions.py is the one home of a rating condition: what reads it, and a fourth one.

The built-in conditions are pinned to the values the code had before the registry (rewards,
hit labels, grades, keys, seed codes), and a condition registered here (with its one new string)
is seen by the configuration, the simulated raters, the rewards, the batch study and the
participant page without a change anywhere else.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import get_args

import numpy as np
import pytest

from server.core import strings
from server.core.studyconfig import check_config, condition_labels
from server.participants.pages import participant_page
from study import conditions
from study.batch.runner import run_trials
from study.batch.settings import CONDITION_CODES, check_conditions, settings_from_config
from study.conditions import CONDITIONS, RatingCondition
from study.config import ConfigError, parse_config
from study.previous_throw import GRADES, HIT_GRADE, grade
from study.raters import CONDITIONS as RATER_CONDITIONS
from study.raters import Condition, SignedRater
from study.rewards import HIT_LABELS, REWARD_TYPES, ends_run, labels, reward_for

STEEP = "steep"


def test_the_built_in_conditions_are_what_the_code_had() -> None:
    assert tuple(CONDITIONS) == get_args(Condition) == RATER_CONDITIONS \
        == ("exact", "unsigned", "signed", "relative")
    assert REWARD_TYPES == ("exact", "unsigned", "signed")
    assert dict(CONDITION_CODES) == {"exact": 0, "unsigned": 1, "signed": 2, "relative": 3}
    assert dict(conditions.condition("unsigned").rewards) == \
        {"1": 1 / 5, "2": 2 / 5, "3": 3 / 5, "4": 4 / 5, "5": 1.0}
    assert dict(conditions.condition("signed").rewards) == \
        {"too_short": -1 / 3, "short": -2 / 3, "hit": 1.0, "long": 2 / 3, "too_long": 1 / 3}
    assert dict(HIT_LABELS) == {"unsigned": "5", "signed": "hit"}
    assert {c: dict(g) for c, g in GRADES.items()} == {
        "unsigned": {"1": 1, "2": 2, "3": 3, "4": 4, "5": 5},
        "signed": {"too_short": 1, "too_long": 1, "short": 2, "long": 2, "hit": 3}}
    assert dict(HIT_GRADE) == {"unsigned": 5, "signed": 3}
    assert [(label.value, label.key) for label in condition_labels("signed")] == [
        ("too_short", "a"), ("short", "s"), ("hit", "d"), ("long", "f"), ("too_long", "g")]
    assert [label.key for label in condition_labels("unsigned")] == ["1", "2", "3", "4", "5"]
    assert conditions.person_conditions() == ("unsigned", "signed")


def test_an_entry_that_contradicts_itself_is_refused() -> None:
    with pytest.raises(ValueError, match="every label needs a reward"):
        RatingCondition(name="x", code=9, rater="signed", labels=("a", "b"), rewards={"a": 1.0})
    with pytest.raises(ValueError, match="hit label 'c' is not one of its labels"):
        RatingCondition(name="x", code=9, rater="signed", labels=("a",), rewards={"a": 1.0},
                        hit_label="c")
    with pytest.raises(ValueError, match="code 2 is taken"):
        conditions.register(RatingCondition(name="x", code=2, rater="exact"))
    with pytest.raises(ValueError, match="'signed' is registered already"):
        conditions.register(conditions.condition("signed"))


@pytest.fixture
def steep(monkeypatch: pytest.MonkeyPatch) -> Iterator[RatingCondition]:
    """A fourth condition: the five signed buttons with steeper rewards and its own word for a
    hit ("Bullseye"), rated by the signed rater; its one new string in the translation table."""
    signed = conditions.condition("signed")
    entry = conditions.register(RatingCondition(
        name=STEEP, code=4, rater="signed", labels=signed.labels,
        rewards={"too_short": -0.1, "short": -0.5, "hit": 1.0, "long": 0.5, "too_long": 0.1},
        hit_label="hit", grades=signed.grades, keys=signed.keys,
        text_keys={**signed.text_keys, "hit": "label.bullseye"}, person=True,
        text="Say where the ball landed: a bullseye only on the target ({keys})."))
    try:
        with pytest.raises(ConfigError, match="has no 'label.bullseye'"):  # its string first
            check_config(f'conditions = ["unsigned", "{STEEP}"]\n')
        monkeypatch.setitem(strings.EN, "label.bullseye", "Bullseye")
        yield entry
    finally:
        conditions.unregister(STEEP)


def test_a_fourth_condition_is_seen_by_config_raters_rewards_and_the_page(
        steep: RatingCondition) -> None:
    # the configuration and the server's check of a participant study
    config = check_config(f'conditions = ["unsigned", "{STEEP}"]\n')
    assert config.conditions == ("unsigned", STEEP)
    # rewards, the end of a run, grades
    assert labels(STEEP) == steep.labels
    assert reward_for(STEEP, "short") == -0.5 and ends_run(STEEP, "hit")
    assert HIT_LABELS[STEEP] == "hit" and grade(STEEP, "too_long") == 1
    # the simulated raters
    rater = config.rater(STEEP, 3)
    assert isinstance(rater, SignedRater)
    model = config.rater_model()
    assert isinstance(model.rater(STEEP, 3), SignedRater)
    # the participant page: its labels with their texts and keys, its hit label and its text
    from server.core.studyconfig import study_params

    params = study_params(-1, config.to_toml())
    assert [(label.text, label.key) for label in params.labels(STEEP)] == [
        ("Too short", "a"), ("Short", "s"), ("Bullseye", "d"), ("Long", "f"), ("Too long", "g")]
    page = participant_page(params, "A study")
    served = json.loads(re.search(r'id="throwlab-conditions">(.*?)</script>', page).group(1))
    assert served == {"unsigned": {"hit": "5", "spoken": {"1": "1 star", "2": "2 stars",
                                                          "3": "3 stars", "4": "4 stars",
                                                          "5": "5 stars"}},
                      STEEP: {"hit": "hit", "spoken": {}}}
    assert "a bullseye only on the target (A S D F G)" in page


def test_a_fourth_condition_runs_in_the_batch_study(steep: RatingCondition) -> None:
    """Its seed code and its rewards reach the lockstep runner; the paper's conditions' trials
    are the same with it in the grid as without."""
    assert CONDITION_CODES[STEEP] == 4 and check_conditions([STEEP]) == (STEEP,)
    config = parse_config('[throw]\nmode = "kinematic"\n')
    both = settings_from_config(config, conditions=("signed", STEEP), n_targets=1, trials=2,
                                iterations=10, seed=3)
    alone = settings_from_config(config, conditions=("signed",), n_targets=1, trials=2,
                                 iterations=10, seed=3)
    results = run_trials(both, both.grid.keys())
    steep_results = [r for r in results if r.key.condition == STEEP]
    assert len(steep_results) == 2
    for r in steep_results:
        rated = [str(label) for label in r.label if label]
        assert rated and set(rated) <= set(steep.labels)
        assert [reward_for(STEEP, label) for label in rated] == \
            [float(x) for x in r.reward if np.isfinite(x)]
    signed = [r for r in results if r.key.condition == "signed"]
    for a, b in zip(signed, run_trials(alone, alone.grid.keys()), strict=True):
        assert np.array_equal(a.reward, b.reward, equal_nan=True)
