"""What a participant request starts from: the :class:`Context` the protocol functions share
(the engine, where recordings go), the participant holding a token, the parsed configuration a
participant was enrolled under, and a study's title."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.models import Participant, Study, StudyConfigVersion
from server.core.studyconfig import StudyParams, study_params
from server.participants.engine import LearningEngineProtocol
from server.participants.errors import has_control_chars, not_found


@dataclass
class Context:
    """What the protocol functions share: the engine, where recordings go and (tests only) the
    directory arming the pause points of :mod:`server.core.faults`."""

    engine: LearningEngineProtocol
    recordings_dir: Path
    test_pause_dir: Path | None = None
    recordings_in_database: bool = False  # into recording_blobs with their throws, not files


def load_study_params(session: Session, config_id: int) -> StudyParams:
    """The parsed configuration version ``config_id`` (cached: versions never change)."""
    row = session.get(StudyConfigVersion, config_id)
    if row is None:  # pragma: no cover - foreign key
        raise not_found(f"configuration {config_id} not found")
    return study_params(row.id, row.toml)


def participant_by_token(session: Session, token: str) -> Participant:
    """The participant holding ``token``; 404 otherwise."""
    if has_control_chars(token):  # never a token; PostgreSQL refuses a NUL in a query
        raise not_found("unknown participant token")
    participant = session.scalars(select(Participant).where(Participant.token == token)).first()
    if participant is None:
        raise not_found("unknown participant token")
    return participant


def study_title(session: Session, study_id: int) -> str:
    """The title of study ``study_id``."""
    study = session.get(Study, study_id)
    if study is None:  # pragma: no cover - foreign key
        raise not_found(f"study {study_id} not found")
    return study.title


__all__ = ["Context", "load_study_params", "participant_by_token", "study_title"]
