"""The study configuration as the server sees it.

A study's configuration is stored as TOML text, versioned
(:class:`server.core.models.StudyConfigVersion`), and parsed with :func:`study.config.parse_config`.
:class:`StudyParams` collects what the protocol needs from one version (conditions, targets,
iterations, labels, rewards, questionnaire), built once per configuration version and process:
versions never change. What the learning engine needs is the thrower's
(:meth:`study.thrower.ThrowerSettings.from_config`).
"""

from __future__ import annotations

import hashlib
import secrets
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any
from urllib.parse import quote

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.core.schemas import LabelOut, QuestionOut
from server.core.strings import EN, fill, missing_condition_keys, strings_for, unknown_keys
from study import conditions
from study.config import DEFAULT_STUDY_FILE, ConfigError, StudyConfig, default_config, parse_config
from study.texts import QuestionnaireItem


def condition_labels(condition: str, strings: Mapping[str, str] | None = None
                     ) -> tuple[LabelOut, ...]:
    """The labels of a rating condition in display order with their keyboard shortcuts
    (:mod:`study.conditions`), their texts from ``strings`` (the translation table's keys the
    condition names, ``label.*``; English if omitted)."""
    from study.rewards import labels

    spec = conditions.condition(condition)
    table = strings or EN
    return tuple(LabelOut(value=v, text=table.get(spec.text_keys.get(v, ""), v),
                          key=spec.keys.get(v, ""))
                 for v in labels(condition))


def condition_page(condition: str, strings: Mapping[str, str]) -> dict[str, Any]:
    """What the participant page's script knows of a condition beyond its labels
    (:mod:`study.conditions`): the hit label, and the spoken names of labels shown as symbols
    (stars), from ``strings``."""
    spec = conditions.condition(condition)
    return {"hit": spec.hit_label,
            "spoken": {label: fill(strings[key], n=label)
                       for label, key in spec.spoken_keys.items()}}


def question_out(item: QuestionnaireItem) -> QuestionOut:
    """A configured questionnaire item as the participant page gets it."""
    return QuestionOut.model_validate(item.model_dump())


@dataclass(frozen=True)
class StudyParams:
    """What the participant protocol needs from one configuration version."""

    config: StudyConfig
    conditions: tuple[str, ...]
    targets: tuple[tuple[float, float], ...]
    target_radius: float
    max_iterations: int
    questions: list[QuestionOut]
    completion_code: str | None
    external_id_params: tuple[str, ...]
    strings: dict[str, str]
    """The translation table's strings in the study's language, with its ``[strings]``."""

    def labels(self, condition: str) -> list[LabelOut]:
        """The allowed labels of ``condition`` in display order."""
        return list(condition_labels(condition, self.strings))

    def page_conditions(self) -> dict[str, dict[str, Any]]:
        """The study's conditions as the participant page's script gets them
        (:func:`condition_page`)."""
        return {c: condition_page(c, self.strings) for c in self.conditions}

    def completion_url(self, code: str) -> str | None:
        """Where the participant goes at the end: ``completion_url`` with the code filled in."""
        url = self.config.completion_url
        return None if url is None else url.replace("{code}", quote(code, safe=""))

    def ends_run(self, condition: str, label: str) -> bool:
        """Whether ``label`` ends a run (five stars / hit)."""
        from study.rewards import ends_run

        return ends_run(condition, label)

    def reward(self, condition: str, label: str) -> float:
        """The PoWER reward of ``label`` in ``condition``."""
        return float(self.config.reward(condition, label))

    def run_seed(self, run_number: int) -> int:
        """The PoWER seed of the study's ``run_number``-th run (participant seq × conditions +
        condition index): from the configured base seed, or fresh OS entropy without one (the
        seed is stored with the run either way)."""
        if self.config.power.seed is None:
            return secrets.randbits(62)
        return self.config.power.seed_for_run(run_number)


def _params_from(config: StudyConfig) -> StudyParams:
    person = conditions.person_conditions()
    bad = [c for c in config.conditions if c not in person]
    if bad:
        raise ConfigError(
            [f"conditions: participants rate in {' or '.join(person)} "
             f"conditions, not {', '.join(bad)}"]
        )
    if missing := missing_condition_keys(config.conditions):
        raise ConfigError([f"conditions: the translation table (server/core/strings.py) has no "
                           f"{key!r}, a string of these conditions" for key in missing])
    if unknown := unknown_keys(config.strings):
        raise ConfigError([f"strings.{key}: unknown string; the keys are those of "
                           f"server/core/strings.py" for key in unknown])
    return StudyParams(
        config=config,
        conditions=tuple(config.conditions),
        targets=tuple(config.targets.positions),
        target_radius=float(config.targets.radius),
        max_iterations=int(config.max_iterations),
        questions=[question_out(item) for item in config.questionnaire],
        completion_code=config.completion_code,
        external_id_params=tuple(config.external_id_params),
        strings=strings_for(config.language, config.strings),
    )


EMPTY_CONFIG_MESSAGE = ("the configuration is empty: it sets no key at all; start from the "
                        "default configuration (the dashboard's form, or "
                        "GET /api/admin/config/default) and change what your study needs")


def check_config(toml_text: str, source: str = "study configuration") -> StudyConfig:
    """Validate a configuration for a participant study (raises :class:`ConfigError`).

    An empty text (or one of comments only) is refused: it would silently open a study with
    every default, which is never what an experimenter who sent it meant.
    """
    config = parse_config(toml_text, source)
    if not tomllib.loads(toml_text):
        raise ConfigError([EMPTY_CONFIG_MESSAGE], source)
    _params_from(config)
    return config


@lru_cache(maxsize=256)
def study_params(config_id: int, toml_text: str) -> StudyParams:
    """Parsed parameters of configuration version ``config_id`` (cached per process)."""
    return _params_from(parse_config(toml_text))


def config_sha256(toml_text: str) -> str:
    """Fingerprint of a configuration text."""
    return hashlib.sha256(toml_text.encode()).hexdigest()


def default_config_toml() -> str:
    """The default configuration's text: the commented file shipped in the ``study`` package."""
    try:
        text = resources.files("study").joinpath(DEFAULT_STUDY_FILE).read_text(encoding="utf-8")
    except FileNotFoundError:  # pragma: no cover - the package ships the file
        return default_config().to_toml()
    return text


def newest_study_params(session: Session, slug: str) -> tuple[str, StudyParams] | None:
    """The title and newest configuration of study ``slug`` (None if there is no such study);
    ends the read transaction."""
    from server.core.models import Study, StudyConfigVersion

    row = session.execute(
        select(Study.title, StudyConfigVersion.id, StudyConfigVersion.toml)
        .join(Study, Study.id == StudyConfigVersion.study_id)
        .where(Study.slug == slug)
        .order_by(StudyConfigVersion.version.desc())
    ).first()
    session.rollback()
    if row is None:
        return None
    return row[0], study_params(row[1], row[2])


def open_study_configs(session: Session) -> list[StudyConfig]:
    """The newest configuration of every open study (to warm the engine up for)."""
    from server.core.models import Study, StudyConfigVersion

    newest = (
        select(StudyConfigVersion.study_id, func.max(StudyConfigVersion.version).label("v"))
        .group_by(StudyConfigVersion.study_id)
        .subquery()
    )
    rows = session.execute(
        select(StudyConfigVersion.id, StudyConfigVersion.toml)
        .join(newest, (newest.c.study_id == StudyConfigVersion.study_id)
              & (newest.c.v == StudyConfigVersion.version))
        .join(Study, Study.id == StudyConfigVersion.study_id)
        .where(Study.is_open.is_(True))
    ).all()
    session.rollback()
    out = []
    for config_id, toml_text in rows:
        try:
            out.append(study_params(config_id, toml_text).config)
        except ConfigError:  # pragma: no cover - stored configurations were validated
            continue
    return out


def rater_factory(toml_text: str | None, relative: bool = False) -> Callable[[str, int], Any]:
    """Simulated raters of a configuration (the default one if ``None``): (condition, seed);
    ``relative``: the condition's labels judged against the previous throw."""
    config = default_config() if toml_text is None else parse_config(toml_text)

    def make(condition: str, seed: int) -> Any:
        return config.rater(condition, seed, relative=relative)

    return make
