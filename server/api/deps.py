"""FastAPI dependencies: settings, database sessions, the engine, the participant, the
enrolment rate limit."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Request
from sqlalchemy.orm import Session, sessionmaker

from server.core.ratelimit import client_address, get_rate_limits
from server.core.settings import Settings
from server.participants.context import Context
from server.participants.engine import LearningEngineProtocol


def get_settings(request: Request) -> Settings:
    """The app's settings (set by :func:`server.app.create_app`)."""
    settings: Settings = request.app.state.settings
    return settings


def get_session(request: Request) -> Iterator[Session]:
    """A database session for one request; the protocol functions end its transactions."""
    factory: sessionmaker[Session] = request.app.state.sessionmaker
    with factory() as session:
        yield session


def get_learning_engine(request: Request) -> LearningEngineProtocol:
    """The process's learning engine (built on first use, then reused)."""
    engine: LearningEngineProtocol = request.app.state.get_learning_engine()
    return engine


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
LearningEngineDep = Annotated[LearningEngineProtocol, Depends(get_learning_engine)]


def get_context(settings: SettingsDep, engine: LearningEngineDep) -> Context:
    """What the protocol functions need besides the session."""
    return Context(engine=engine, recordings_dir=settings.recordings_dir,
                   test_pause_dir=settings.test_pause_dir,
                   recordings_in_database=settings.recordings_store == "database")


ContextDep = Annotated[Context, Depends(get_context)]

Token = Annotated[
    str,
    Path(description="The participant's token (from the join call); unknown ones are a 404."),
]

DbId = Annotated[int, Path(ge=1, le=2**31 - 1, description="A database id.")]
"""A row id in a path (ids are 32-bit integers on PostgreSQL): out-of-range values are a 422, not
an overflow in the database driver."""


def limit_enrolment(slug: str, request: Request) -> None:
    """Dependency of the enrolment routes: count the enrolment per client address and per
    study (:mod:`server.core.ratelimit`), before anything is read or written; 429 beyond."""
    get_rate_limits(request).check_enrolment(client_address(request), slug)


EnrolmentLimit = Depends(limit_enrolment)
"""``dependencies=[EnrolmentLimit]`` on a route that enrols a participant."""
