"""SQLAlchemy 2 models: what a study stores (design "Persistence").

Alembic (``alembic/``) owns the schema; a test checks that the migrations produce exactly these
tables. Every timestamp is UTC and comes back timezone-aware from every backend.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> dt.datetime:
    """The current time, UTC, timezone-aware."""
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timestamp stored as UTC and always returned timezone-aware (SQLite drops the zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given; use timezone-aware UTC times")
        return value.astimezone(dt.UTC)

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


class Base(DeclarativeBase):
    """Declarative base with a stable constraint naming convention (for migrations)."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dt.datetime: UTCDateTime, dict[str, Any]: JSON, list[Any]: JSON}


class Study(Base):
    """A study: a slug for its link, open/closed, and its configuration versions."""

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200))
    is_open: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    # How many participants ever joined: the row every join updates first, which serialises
    # joins of one study (counterbalancing and target rotation read a consistent count).
    participant_seq: Mapped[int] = mapped_column(Integer, default=0)
    # Archived: closed and hidden from the studies list; its data are kept.
    archived_at: Mapped[dt.datetime | None] = mapped_column()

    configs: Mapped[list[StudyConfigVersion]] = relationship(
        back_populates="study", order_by="StudyConfigVersion.version"
    )


class StudyConfigVersion(Base):
    """One version of a study's configuration, kept as the TOML text it was made from."""

    __tablename__ = "study_configs"
    __table_args__ = (UniqueConstraint("study_id", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    toml: Mapped[str] = mapped_column(Text)
    sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)

    study: Mapped[Study] = relationship(back_populates="configs")


class Participant(Base):
    """A person (or bot) taking part: token, external id, condition order, progress."""

    __tablename__ = "participants"
    __table_args__ = (Index("ix_participants_study_external", "study_id", "external_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    config_id: Mapped[int] = mapped_column(ForeignKey("study_configs.id"))
    # secrets.token_urlsafe(32): 256 bits of randomness, 43 characters.
    token: Mapped[str] = mapped_column(String(64), unique=True)
    external_id: Mapped[str | None] = mapped_column(String(200))
    # Every configured external-id parameter the link carried ({"PROLIFIC_PID": ..., ...});
    # ``external_id`` is the first of them, the key a returning participant is found by.
    external_ids: Mapped[dict[str, Any] | None] = mapped_column()
    seq: Mapped[int] = mapped_column(Integer)  # 0-based join order within the study
    condition_order: Mapped[list[Any]] = mapped_column()  # e.g. ["signed", "unsigned"]
    order_key: Mapped[str] = mapped_column(String(100))  # "signed,unsigned": for balancing
    target_index: Mapped[int] = mapped_column(Integer)
    phase: Mapped[str] = mapped_column(String(20), default="consent")
    current_run: Mapped[int | None] = mapped_column(Integer)  # condition index being rated
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    consent_at: Mapped[dt.datetime | None] = mapped_column()
    completed_at: Mapped[dt.datetime | None] = mapped_column()
    completion_code: Mapped[str | None] = mapped_column(String(64))
    questionnaire: Mapped[dict[str, Any] | None] = mapped_column()
    last_activity_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    # The browser at consent, as the page reported it.
    user_agent: Mapped[str | None] = mapped_column(Text)
    viewport_width: Mapped[int | None] = mapped_column(Integer)  # CSS pixels
    viewport_height: Mapped[int | None] = mapped_column(Integer)
    device_pixel_ratio: Mapped[float | None] = mapped_column(Float)
    webgl_renderer: Mapped[str | None] = mapped_column(Text)
    # The experimenter's flags (server.experimenter.participants): a test participant (Preview,
    # ``throwlab bots --test``) is not counted in counterbalancing, quotas, results or export;
    # an excluded one is kept but left out of results; a dropout was inactive for the study's
    # ``enrolment.inactive_after_minutes``; a withdrawn one is an erased stub.
    is_test: Mapped[bool] = mapped_column(Boolean, default=False, server_default="0")
    excluded_at: Mapped[dt.datetime | None] = mapped_column()
    exclusion_reason: Mapped[str | None] = mapped_column(Text)
    dropped_at: Mapped[dt.datetime | None] = mapped_column()
    withdrawn_at: Mapped[dt.datetime | None] = mapped_column()

    runs: Mapped[list[Run]] = relationship(
        back_populates="participant", order_by="Run.condition_index"
    )


class Run(Base):
    """One learning run: a participant in one rating condition, from the first throw to the end."""

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("participant_id", "condition_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    condition_index: Mapped[int] = mapped_column(Integer)  # 0 = first condition, 1 = second
    condition: Mapped[str] = mapped_column(String(20))  # reward type: unsigned | signed
    target_index: Mapped[int] = mapped_column(Integer)
    target_x: Mapped[float] = mapped_column(Float)
    target_y: Mapped[float] = mapped_column(Float)
    seed: Mapped[int] = mapped_column(BigInteger)  # PoWER seed, < 2**63
    # the learner of the run (study.learners): [learner] kind, or the participant's cell of
    # [learner] kinds; "power" for runs from before the column (revision 0006)
    learner: Mapped[str] = mapped_column(String(20), default="power", server_default="power")
    max_iterations: Mapped[int] = mapped_column(Integer)
    # PoWER.to_json() after the last rating, exactly as produced (text, for bit-exact resume).
    # Deferred: it grows with the run (every θ so far), so it is loaded only when asked for.
    learner_state: Mapped[str] = mapped_column(Text, deferred=True)
    version: Mapped[int] = mapped_column(Integer, default=0)  # bumped by every rating
    status: Mapped[str] = mapped_column(String(20), default="active")  # active | finished
    end_reason: Mapped[str | None] = mapped_column(String(20))  # success | max_iterations | ...
    iterations: Mapped[int] = mapped_column(Integer, default=0)  # rated throws
    # The throw waiting for a rating (None once the run is over). Not a foreign key, to keep
    # runs <-> throws free of a cycle; always one of this run's throws.
    current_throw_id: Mapped[int | None] = mapped_column(Integer)
    first_success_iteration: Mapped[int | None] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column()

    participant: Mapped[Participant] = relationship(back_populates="runs")


SHOWN_KINDS = ("explore", "mean")
"""Throw kinds that were shown to the participant (the others, ``infeasible`` and
``no_landing``, are proposals rejected before one was shown: never executed or never landed)."""


class Throw(Base):
    """One proposed throw of a run: parameters, simulated outcome, recording, rating."""

    __tablename__ = "throws"
    __table_args__ = (UniqueConstraint("run_id", "iteration", "attempt"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    iteration: Mapped[int] = mapped_column(Integer)  # 1-based; infeasible proposals share it
    attempt: Mapped[int] = mapped_column(Integer, default=0)  # proposal number in the iteration
    kind: Mapped[str] = mapped_column(String(20))  # explore | mean (fallback) | infeasible
    theta: Mapped[list[Any]] = mapped_column()
    feasible: Mapped[bool] = mapped_column(Boolean)
    violation: Mapped[str | None] = mapped_column(Text)
    landing_x: Mapped[float | None] = mapped_column(Float)
    landing_y: Mapped[float | None] = mapped_column(Float)
    signed_error: Mapped[float | None] = mapped_column(Float)
    lateral_error: Mapped[float | None] = mapped_column(Float)
    distance: Mapped[float | None] = mapped_column(Float)
    flight_time: Mapped[float | None] = mapped_column(Float)
    # Shown throws only (NULL for rejected proposals, and where θ_m is outside the limits or
    # does not come down): where the noise-free kinematic rollout of the learner's mean θ_m
    # lands, the mean this throw was drawn around, and its distance from the target centre (m).
    mean_landing_x: Mapped[float | None] = mapped_column(Float)
    mean_landing_y: Mapped[float | None] = mapped_column(Float)
    mean_distance: Mapped[float | None] = mapped_column(Float)
    reward: Mapped[float | None] = mapped_column(Float)
    label: Mapped[str | None] = mapped_column(String(20))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    shown_at: Mapped[dt.datetime | None] = mapped_column()
    replays: Mapped[int] = mapped_column(Integer, default=0)
    rated_at: Mapped[dt.datetime | None] = mapped_column()
    response_time_ms: Mapped[float | None] = mapped_column(Float)  # client: shown → click
    server_response_ms: Mapped[float | None] = mapped_column(Float)  # server: shown → rated
    recording_path: Mapped[str | None] = mapped_column(String(500))  # relative to recordings/
    recording_bytes: Mapped[int | None] = mapped_column(Integer)
    # Engine timings (ms) of the iteration that produced this throw, all its proposals together
    # (learner, rollout, sim, record); for a rejected proposal, its own rollout and sim.
    timings: Mapped[dict[str, Any] | None] = mapped_column()


class RobotThrow(Base):
    """A shown throw of an ``external``-executor study, queued for the robot bridge.

    ``status``: ``queued`` (waiting for a bridge) → ``leased`` (handed out with ``lease``, until
    ``lease_expires_at``; an expired lease is handed out again under a new one) → ``executed``
    (the bridge reported it; the throw's ``shown_at`` is set then, which opens its rating) or
    ``aborted`` (the run is paused until the experimenter resumes it: back to ``queued``).
    """

    __tablename__ = "robot_throws"

    throw_id: Mapped[int] = mapped_column(
        ForeignKey("throws.id", ondelete="CASCADE"), primary_key=True
    )
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    status: Mapped[str] = mapped_column(String(20), default="queued", index=True)
    lease: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column()
    handed_out: Mapped[int] = mapped_column(Integer, default=0)  # leases given so far
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    executed_at: Mapped[dt.datetime | None] = mapped_column()
    # Where the robot's ball landed, as the bridge measured it (m); NULL if it sent none.
    measured_landing_x: Mapped[float | None] = mapped_column(Float)
    measured_landing_y: Mapped[float | None] = mapped_column(Float)
    abort_reason: Mapped[str | None] = mapped_column(Text)  # the latest abort's reason


class Event(Base):
    """Append-only log: every thing a participant or the server did, with server time."""

    __tablename__ = "events"

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    throw_id: Mapped[int | None] = mapped_column(ForeignKey("throws.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(40))
    server_time: Mapped[dt.datetime] = mapped_column(default=utcnow)
    data: Mapped[dict[str, Any] | None] = mapped_column()


class RecordingBlob(Base):
    """A throw's ``.viser`` recording kept in the database (``THROWLAB_RECORDINGS_STORE=database``:
    every host behind one database serves every recording), under the throw's
    ``recording_path``. Written in the transaction that stores its throw; erased with the
    participant's data at a withdrawal."""

    __tablename__ = "recording_blobs"

    path: Mapped[str] = mapped_column(String(200), primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class RateLimitHit(Base):
    """One counted request of a rate limit's moving window (``THROWLAB_RATE_LIMIT_STORAGE=
    database``: the limits of every host behind one database counted together)."""

    __tablename__ = "rate_limit_hits"

    id: Mapped[int] = mapped_column(primary_key=True)
    key: Mapped[str] = mapped_column(String(300), index=True)
    at: Mapped[float] = mapped_column(Float)  # Unix time, s


class TokenFailureRow(Base):
    """One client address's wrong experimenter tokens (``THROWLAB_RATE_LIMIT_STORAGE=database``):
    :class:`server.core.ratelimit.TokenFailures`'s state, shared by every host."""

    __tablename__ = "token_failures"

    address: Mapped[str] = mapped_column(String(100), primary_key=True)
    count: Mapped[int] = mapped_column(Integer)
    seen: Mapped[list[Any]] = mapped_column()  # digests of the distinct wrong tokens
    wait_until: Mapped[float] = mapped_column(Float)  # Unix time, s
    last: Mapped[float] = mapped_column(Float, index=True)
# The tables as Core ``Table`` objects, for the Core statements of the hot path (the throw
# requests, the robot queue, the event log: there the ORM's unit of work costs more than the
# statements themselves).
STUDIES = Base.metadata.tables["studies"]
STUDY_CONFIGS = Base.metadata.tables["study_configs"]
PARTICIPANTS = Base.metadata.tables["participants"]
RUNS = Base.metadata.tables["runs"]
THROWS = Base.metadata.tables["throws"]
ROBOT_THROWS = Base.metadata.tables["robot_throws"]
EVENTS = Base.metadata.tables["events"]


__all__ = [
    "EVENTS",
    "PARTICIPANTS",
    "ROBOT_THROWS",
    "RUNS",
    "SHOWN_KINDS",
    "STUDIES",
    "STUDY_CONFIGS",
    "THROWS",
    "Base",
    "Event",
    "Participant",
    "RateLimitHit",
    "RecordingBlob",
    "RobotThrow",
    "Run",
    "Study",
    "StudyConfigVersion",
    "Throw",
    "TokenFailureRow",
    "utcnow",
]
