"""Studies and their configuration versions (the demo study ``throwlab serve`` makes)."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.core.db import begin_write
from server.core.models import Study, StudyConfigVersion
from server.core.studyconfig import check_config, config_sha256, default_config_toml

DEMO_SLUG = "demo"
DEMO_TITLE = "ThrowLab demo study"
"""The demo study ``throwlab serve`` makes: slug ``demo``, the default configuration."""


def create_study(session: Session, slug: str, title: str, toml_text: str) -> Study:
    """A new open study with configuration version 1 (validated first: ``ConfigError``)."""
    check_config(toml_text)
    begin_write(session)
    study = Study(slug=slug, title=title, is_open=True)
    session.add(study)
    session.flush()
    session.add(
        StudyConfigVersion(
            study_id=study.id, version=1, toml=toml_text, sha256=config_sha256(toml_text)
        )
    )
    session.commit()
    return study


def add_config_version(session: Session, study: Study, toml_text: str) -> StudyConfigVersion:
    """A new configuration version for ``study``; new participants get it, others keep theirs."""
    check_config(toml_text)
    begin_write(session)
    latest = session.scalar(
        select(func.max(StudyConfigVersion.version)).where(StudyConfigVersion.study_id == study.id)
    )
    row = StudyConfigVersion(
        study_id=study.id,
        version=(latest or 0) + 1,
        toml=toml_text,
        sha256=config_sha256(toml_text),
    )
    session.add(row)
    session.commit()
    return row


def ensure_demo_study(session: Session) -> Study:
    """The demo study (slug ``demo``, default configuration), made if missing."""
    existing = session.scalars(select(Study).where(Study.slug == DEMO_SLUG)).first()
    session.rollback()
    if existing is not None:
        return existing
    try:
        return create_study(session, DEMO_SLUG, DEMO_TITLE, default_config_toml())
    except IntegrityError:  # another process made it first
        session.rollback()
        study = session.scalars(select(Study).where(Study.slug == DEMO_SLUG)).one()
        session.rollback()
        return study
