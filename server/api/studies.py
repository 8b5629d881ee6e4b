"""Public study information: ``GET /api/studies/{slug}``."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from server.api.deps import SessionDep
from server.core.models import Study, StudyConfigVersion
from server.core.schemas import ErrorOut, StudyInfo
from server.core.studyconfig import study_params
from server.participants import errors

router = APIRouter(prefix="/api", tags=["studies"], responses={404: {"model": ErrorOut}})


@router.get("/studies/{slug}", response_model=StudyInfo, summary="A study's public description")
def get_study(slug: str, session: SessionDep) -> StudyInfo:
    """Title, open or closed, configuration version and rating conditions of a study."""
    try:
        if errors.has_control_chars(slug):
            raise errors.not_found(f"unknown study {slug!r}")
        study = session.scalars(select(Study).where(Study.slug == slug)).first()
        if study is None:
            raise errors.not_found(f"unknown study '{slug}'")
        config = session.scalars(
            select(StudyConfigVersion)
            .where(StudyConfigVersion.study_id == study.id)
            .order_by(StudyConfigVersion.version.desc())
        ).first()
        if config is None:  # pragma: no cover - studies are made with a config
            raise errors.not_found(f"study '{slug}' has no configuration")
        params = study_params(config.id, config.toml)
        return StudyInfo(
            slug=study.slug,
            title=study.title,
            is_open=study.is_open,
            config_version=config.version,
            conditions=list(params.conditions),
        )
    finally:
        session.rollback()
