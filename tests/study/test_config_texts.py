"""The participant-facing parts of a study configuration (study/texts.py): texts, questionnaire,
language, strings and the platform links, with clear messages for bad values."""

from __future__ import annotations

from pathlib import Path

import pytest

from study.config import ConfigError, StudyConfig, load_config, parse_config
from study.texts import DEFAULT_QUESTIONNAIRE, ChoiceItem, NumberItem, ScaleItem, TextItem

EXAMPLE = Path(__file__).resolve().parents[2] / "study" / "examples" / "prolific_study.toml"

ITEM = '[[questionnaire]]\nid = "q1"\ntext = "Why?"\n'


@pytest.mark.parametrize(("text", "message"), [
    (ITEM + 'kind = "slider"\n',
     'questionnaire[0].kind: unknown item kind "slider"; kinds: choice, scale, text, number'),
    (ITEM, "questionnaire[0].kind: required (choice, scale, text, number)"),
    (ITEM + 'kind = "choice"\n', "questionnaire[0].choices: required"),
    (ITEM + 'kind = "choice"\nchoices = ["only"]\n',
     "questionnaire[0].choices: must have at least 2 item(s)"),
    (ITEM + 'kind = "scale"\npoints = 1\n',
     "questionnaire[0].points: must be greater than or equal to 2 (got 1)"),
    (ITEM + 'kind = "number"\nmin = 5\nmax = 1\n',
     "questionnaire[0]: min 5.0 is greater than max 1.0"),
    (ITEM + 'kind = "text"\ncolour = "red"\n',
     "questionnaire[0].colour: unknown key; allowed: id, text, required, kind, max_length"),
    ('[[questionnaire]]\nid = "Bad Id"\ntext = "x"\nkind = "text"\n',
     "questionnaire[0].id: must match pattern"),
    (ITEM + 'kind = "text"\n' + ITEM + 'kind = "text"\n',
     "questionnaire: item ids must differ, q1 repeated"),
    ('completion_url = "https://app.prolific.com/submissions/complete?cc=XYZ"\n',
     "completion_url: must contain the placeholder {code} for the completion code"),
    ('completion_url = "javascript:alert(1)//{code}"\n',
     "completion_url: must be an http:// or https:// URL"),
    ('return_url = "ftp://example.org/"\n', "return_url: must be an http:// or https:// URL"),
    ('return_url = "example.org"\n', "return_url: must be an http:// or https:// URL"),
    ('language = "English"\n', "language: must be a language tag such as en, de or pt-BR"),
    ('[texts]\nconsnt = "x"\n',
     "texts.consnt: unknown key; allowed: consent, instructions, conditions, break, done, "
     "declined"),
    ('[texts]\nconsent = ""\n', "texts.consent: must have at least 1 character"),
])
def test_bad_participant_settings_name_the_key_and_the_reason(text: str, message: str) -> None:
    with pytest.raises(ConfigError) as raised:
        parse_config(text)
    assert any(problem.startswith(message) for problem in raised.value.problems), \
        raised.value.problems


def test_a_syntax_error_in_a_text_gives_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text('name = "ok"\n[texts]\nconsent = """\n# Consent\n\nfine\n"""\ndone = "x\n')
    with pytest.raises(ConfigError, match=r"invalid TOML: .*line 8, column 10"):
        load_config(path)


def test_defaults_are_todays_texts_corrected_to_the_protocol() -> None:
    config = StudyConfig()
    assert config.language == "en" and config.strings == {}
    assert config.completion_url is None and config.return_url is None
    assert config.questionnaire == DEFAULT_QUESTIONNAIRE
    assert [q.kind for q in config.questionnaire] == ["choice", "scale", "text"]
    assert not any(q.required for q in config.questionnaire)
    # a part ends at five stars / Hit or after max_iterations, whatever the landing
    assert "five stars" in config.texts.instructions and "*Hit*" in config.texts.instructions
    assert "{max_iterations} throws" in config.texts.instructions
    assert "hits the target or" not in config.texts.instructions
    assert config.texts.break_.startswith("# Part one is done")


def test_the_example_parses_and_reads_back_equal() -> None:
    config = load_config(EXAMPLE)
    assert config.external_id_params == ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
    assert config.completion_url == "https://app.prolific.com/submissions/complete?cc={code}"
    assert config.return_url == "https://app.prolific.com/"
    kinds = [type(item) for item in config.questionnaire]
    assert kinds == [ChoiceItem, ScaleItem, ScaleItem, NumberItem, TextItem]
    scale = config.questionnaire[1]
    assert isinstance(scale, ScaleItem) and (scale.points, scale.low_label) == (7, "very low")
    assert [item.required for item in config.questionnaire] == [True, True, False, False, False]
    assert "Data controller" in config.texts.consent
    assert config.strings["done.continue"] == "Back to Prolific now"
    assert parse_config(config.to_toml()) == config  # texts, items and [strings] round-trip


def test_no_questionnaire() -> None:
    assert parse_config("questionnaire = []\n").questionnaire == ()
