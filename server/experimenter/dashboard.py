"""What the experimenter dashboard reads and changes: studies, participants' progress, one
participant's runs and throws (the logic behind :mod:`server.api.admin`).

Participants are named by their numeric id here, never by their token: the token is the
participant's credential and stays out of the dashboard and the exports.
"""

from __future__ import annotations

import datetime as dt
import re
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.core.db import begin_write
from server.core.models import Participant, Run, Study, StudyConfigVersion, Throw

if TYPE_CHECKING:
    from server.core.studyconfig import StudyParams
    from study.config import StudyConfig

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
TITLE_PATTERN = r"^[^\x00-\x1f\x7f]+$"
"""A title: any text without control characters."""
SLUG_PATTERN = r"^[a-z0-9]+(-[a-z0-9]+)*$"
"""A study slug: lower-case letters, digits and single hyphens (as in ``study.config``)."""


class DashboardError(Exception):
    """A dashboard request that cannot be done: HTTP ``status`` and a message."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


# ------------------------------------------------------------------------------- schemas


class StudySummary(BaseModel):
    """A study as the studies page lists it."""

    slug: str
    title: str
    is_open: bool
    created_at: dt.datetime
    config_version: int
    conditions: list[str]
    max_iterations: int
    join_path: str = Field(description="The participant link, relative to the server root.")
    archived: bool = Field(description="Archived: closed and hidden from the list, data kept.")
    max_participants: int | None = Field(description="The quota ([enrolment]); none if null.")
    participants: int = Field(description="Real participants: not test, not withdrawn.")
    in_progress: int = Field(description="Real participants past consent, not done, not dropped.")
    done: int
    dropped: int = Field(description="Real participants marked dropped (inactive).")
    excluded: int
    withdrawn: int
    tests: int = Field(description="Test participants (Preview, bots --test).")
    last_activity_at: dt.datetime | None


class ConfigVersionOut(BaseModel):
    """One configuration version of a study."""

    version: int
    created_at: dt.datetime
    sha256: str
    toml: str
    participants: int


class StudyDetail(StudySummary):
    """A study with its configuration versions."""

    configs: list[ConfigVersionOut]


class StudyCreate(BaseModel):
    """Body of ``POST /api/admin/studies``: a configuration file's text, slug and title."""

    model_config = ConfigDict(extra="forbid")

    config_toml: str = Field(max_length=60_000, description="The study configuration (TOML).")
    slug: str | None = Field(default=None, max_length=64, pattern=SLUG_PATTERN,
                             description="URL name; the configuration's `slug` if omitted.")
    title: str | None = Field(default=None, min_length=1, max_length=200, pattern=TITLE_PATTERN,
                              description="Title; the configuration's `name` if omitted.")
    source: str | None = Field(default=None, max_length=200,
                               description="File name the text came from (for messages).")


class StudyPatch(BaseModel):
    """Body of ``PATCH /api/admin/studies/{slug}``."""

    model_config = ConfigDict(extra="forbid")

    is_open: bool | None = Field(default=None, description="Open (participants may join).")
    title: str | None = Field(default=None, min_length=1, max_length=200, pattern=TITLE_PATTERN)
    archived: bool | None = Field(default=None, description="Archive (closes and hides the "
                                  "study, keeps its data) or bring back from the archive.")


class StudyDuplicate(BaseModel):
    """Body of ``POST /api/admin/studies/{slug}/duplicate``: the copy's slug and title."""

    model_config = ConfigDict(extra="forbid")

    slug: str = Field(max_length=64, pattern=SLUG_PATTERN)
    title: str | None = Field(default=None, min_length=1, max_length=200, pattern=TITLE_PATTERN,
                              description="The original's title with \"(copy)\" if omitted.")


class ConfigCreate(BaseModel):
    """Body of ``POST /api/admin/studies/{slug}/configs``: a new configuration version."""

    model_config = ConfigDict(extra="forbid")

    config_toml: str = Field(max_length=60_000)
    source: str | None = Field(default=None, max_length=200)


class DefaultConfigOut(BaseModel):
    """The default study configuration, to start a new one from."""

    config_toml: str


class RunProgress(BaseModel):
    """One run of a participant, in brief."""

    condition_index: int
    condition: str
    status: str
    end_reason: str | None
    iterations: int
    first_success_iteration: int | None


class ParticipantProgress(BaseModel):
    """One participant's progress (the live participants list)."""

    id: int
    seq: int
    external_id: str | None
    config_version: int = Field(description="The configuration version they started with.")
    is_test: bool
    excluded: bool
    exclusion_reason: str | None
    dropped: bool
    withdrawn: bool
    phase: str
    condition_order: list[str]
    condition: str | None = Field(description="Condition being rated, or next (break).")
    condition_index: int | None
    iteration: int | None = Field(description="Iteration of the throw being rated.")
    max_iterations: int
    target_index: int
    runs: list[RunProgress]
    created_at: dt.datetime
    last_activity_at: dt.datetime
    completed_at: dt.datetime | None


class ParticipantList(BaseModel):
    """A study's participants, newest activity first, and the server time of the answer."""

    study: StudySummary
    server_time: dt.datetime
    participants: list[ParticipantProgress]


class ThrowRow(BaseModel):
    """One throw in a participant's run table."""

    id: int
    iteration: int
    attempt: int
    kind: str
    feasible: bool
    violation: str | None
    landing: tuple[float, float] | None
    signed_error: float | None
    lateral_error: float | None
    distance: float | None
    flight_time: float | None
    label: str | None
    reward: float | None
    response_time_ms: float | None
    server_response_ms: float | None
    replays: int
    created_at: dt.datetime
    shown_at: dt.datetime | None
    rated_at: dt.datetime | None
    recording_url: str | None = Field(description="Experimenter URL of the .viser recording.")


class RunDetail(RunProgress):
    """One run with every throw."""

    id: int
    target: tuple[float, float]
    seed: int
    max_iterations: int
    started_at: dt.datetime
    finished_at: dt.datetime | None
    throws: list[ThrowRow]


class ParticipantDetail(BaseModel):
    """One participant for the experimenter: progress, questionnaire, runs with throws."""

    study_slug: str
    study_title: str
    config_version: int
    target_radius: float
    progress: ParticipantProgress
    consent_at: dt.datetime | None
    completion_code: str | None
    questionnaire: dict[str, Any] | None
    runs: list[RunDetail]


# ------------------------------------------------------------------------------- studies


def _params(config: StudyConfigVersion) -> StudyParams:
    from server.core.studyconfig import study_params

    return study_params(config.id, config.toml)


def study_by_slug(session: Session, slug: str) -> Study:
    """The study ``slug``; 404 otherwise."""
    study = session.scalars(select(Study).where(Study.slug == slug)).first()
    if study is None:
        raise DashboardError(404, f"unknown study '{slug}'")
    return study


def latest_config(session: Session, study: Study) -> StudyConfigVersion:
    """The study's newest configuration version."""
    config = session.scalars(
        select(StudyConfigVersion).where(StudyConfigVersion.study_id == study.id)
        .order_by(StudyConfigVersion.version.desc())
    ).first()
    if config is None:  # pragma: no cover - studies are made with a configuration
        raise DashboardError(409, f"study '{study.slug}' has no configuration")
    return config


def _summaries(session: Session, studies: list[Study]) -> list[StudySummary]:
    if not studies:
        return []
    ids = [s.id for s in studies]
    counts: dict[int, dict[str, int]] = {i: {} for i in ids}
    excluded = Participant.excluded_at.is_not(None)
    dropped = Participant.dropped_at.is_not(None)
    for sid, phase, is_test, is_excluded, is_dropped, n in session.execute(
        select(Participant.study_id, Participant.phase, Participant.is_test, excluded, dropped,
               func.count())
        .where(Participant.study_id.in_(ids))
        .group_by(Participant.study_id, Participant.phase, Participant.is_test, excluded,
                  dropped)
    ):
        c = counts[sid]
        key = "withdrawn" if phase == "withdrawn" else "tests" if is_test else "real"
        c[key] = c.get(key, 0) + n
        if key != "real":
            continue
        c["done"] = c.get("done", 0) + (n if phase == "done" else 0)
        c["excluded"] = c.get("excluded", 0) + (n if is_excluded else 0)
        c["dropped"] = c.get("dropped", 0) + (n if is_dropped else 0)
        if phase not in ("done", "consent", "declined") and not is_dropped:
            c["in_progress"] = c.get("in_progress", 0) + n
    last = dict(session.execute(
        select(Participant.study_id, func.max(Participant.last_activity_at))
        .where(Participant.study_id.in_(ids)).group_by(Participant.study_id)
    ).all())
    out = []
    for s in studies:
        config = latest_config(session, s)
        params = _params(config)
        c = counts[s.id]
        last_at = last.get(s.id)
        if isinstance(last_at, dt.datetime) and last_at.tzinfo is None:  # SQLite aggregate
            last_at = last_at.replace(tzinfo=dt.UTC)
        elif isinstance(last_at, str):
            last_at = dt.datetime.fromisoformat(last_at).replace(tzinfo=dt.UTC)
        out.append(StudySummary(
            slug=s.slug, title=s.title, is_open=s.is_open, created_at=s.created_at,
            config_version=config.version, conditions=list(params.conditions),
            max_iterations=int(params.max_iterations), join_path=f"/join/{s.slug}",
            archived=s.archived_at is not None,
            max_participants=params.config.enrolment.max_participants,
            participants=c.get("real", 0), in_progress=c.get("in_progress", 0),
            done=c.get("done", 0), dropped=c.get("dropped", 0), excluded=c.get("excluded", 0),
            withdrawn=c.get("withdrawn", 0), tests=c.get("tests", 0), last_activity_at=last_at,
        ))
    return out


def list_studies(session: Session, include_archived: bool = False) -> list[StudySummary]:
    """Every study (not the archived ones unless asked for), newest first."""
    query = select(Study).order_by(Study.created_at.desc(), Study.id.desc())
    if not include_archived:
        query = query.where(Study.archived_at.is_(None))
    return _summaries(session, list(session.scalars(query)))


def study_summary(session: Session, study: Study) -> StudySummary:
    """One study's summary."""
    return _summaries(session, [study])[0]


def study_detail(session: Session, slug: str) -> StudyDetail:
    """One study with its configuration versions."""
    study = study_by_slug(session, slug)
    summary = study_summary(session, study)
    per_config = dict(session.execute(
        select(Participant.config_id, func.count()).where(Participant.study_id == study.id)
        .group_by(Participant.config_id)
    ).all())
    configs = [
        ConfigVersionOut(version=c.version, created_at=c.created_at, sha256=c.sha256,
                         toml=c.toml, participants=int(per_config.get(c.id, 0)))
        for c in session.scalars(select(StudyConfigVersion)
                                 .where(StudyConfigVersion.study_id == study.id)
                                 .order_by(StudyConfigVersion.version))
    ]
    return StudyDetail(**summary.model_dump(), configs=configs)


def validate_config(text: str, source: str | None = None) -> StudyConfig:
    """Parse a configuration like the CLI does; 422 with ``study.config``'s message if invalid."""
    from server.core.studyconfig import check_config
    from study.config import ConfigError

    try:
        # the CLI's messages, the file named, and what a participant study needs (a non-empty
        # configuration, its two rating conditions)
        config = check_config(text, _clean_source(source))
    except ConfigError as exc:
        raise DashboardError(422, str(exc)) from None
    return config


def _clean_source(source: str | None) -> str:
    if not source:
        return "study configuration"
    return re.sub(r"[^\w.\- ]", "_", source.rsplit("/", 1)[-1].rsplit("\\", 1)[-1])[:100]


def add_study(session: Session, body: StudyCreate) -> StudySummary:
    """A new open study from a configuration text (validated as by the CLI)."""
    from server.experimenter import studies

    config = validate_config(body.config_toml, body.source)
    slug = body.slug or config.slug
    title = body.title or config.name
    if len(slug) > 64:
        raise DashboardError(422, f"slug: at most 64 characters, got {len(slug)}; give a shorter "
                                  "slug")
    if len(title) > 200:
        raise DashboardError(422, f"name: at most 200 characters for a title, got {len(title)}; "
                                  "give a shorter title")
    if _CONTROL.search(title):
        raise DashboardError(422, "name: a title cannot contain control characters")
    if session.scalar(select(Study.id).where(Study.slug == slug)) is not None:
        session.rollback()
        raise DashboardError(409, f"a study with slug '{slug}' exists already")
    session.rollback()
    try:
        study = studies.create_study(session, slug, title, body.config_toml)
    except IntegrityError:
        session.rollback()
        raise DashboardError(409, f"a study with slug '{slug}' exists already") from None
    return study_summary(session, study)


def patch_study(session: Session, slug: str, body: StudyPatch) -> StudySummary:
    """Open or close a study, change its title, archive it (closed and hidden, data kept) or
    bring it back from the archive (closed: open it explicitly). An archived study cannot be
    opened (409)."""
    begin_write(session)
    study = study_by_slug(session, slug)
    if body.archived is True and study.archived_at is None:
        study.archived_at = dt.datetime.now(dt.UTC)
        study.is_open = False
    elif body.archived is False:
        study.archived_at = None
    if body.is_open is not None:
        if body.is_open and study.archived_at is not None:
            raise DashboardError(409, f"study '{slug}' is archived: bring it back from the "
                                      "archive before opening it")
        study.is_open = body.is_open
    if body.title is not None:
        study.title = body.title
    session.commit()
    return study_summary(session, study)


def duplicate_study(session: Session, slug: str, body: StudyDuplicate) -> StudySummary:
    """A new open study with the newest configuration of ``slug`` (no participants)."""
    from server.experimenter import studies

    original = study_by_slug(session, slug)
    toml_text = latest_config(session, original).toml
    title = body.title or f"{original.title} (copy)"[:200]
    if session.scalar(select(Study.id).where(Study.slug == body.slug)) is not None:
        session.rollback()
        raise DashboardError(409, f"a study with slug '{body.slug}' exists already")
    session.rollback()
    try:
        study = studies.create_study(session, body.slug, title, toml_text)
    except IntegrityError:
        session.rollback()
        raise DashboardError(409, f"a study with slug '{body.slug}' exists already") from None
    return study_summary(session, study)


def add_config(session: Session, slug: str, body: ConfigCreate) -> StudyDetail:
    """A new configuration version: participants joining from now on get it."""
    from server.experimenter import studies

    validate_config(body.config_toml, body.source)
    study = study_by_slug(session, slug)
    session.rollback()
    studies.add_config_version(session, study, body.config_toml)
    return study_detail(session, slug)


def default_config_toml() -> str:
    """The shipped default configuration file, comments included."""
    from server.core.studyconfig import default_config_toml as text

    return text()


# -------------------------------------------------------------------------- participants


def _progress(p: Participant, runs: list[Run], current_iteration: int | None,
              max_iterations: int, config_version: int) -> ParticipantProgress:
    cond_index: int | None = None
    if p.phase == "rating":
        cond_index = p.current_run
    elif p.phase == "break":
        cond_index = len(runs)
    elif p.phase in ("consent", "instructions"):
        cond_index = 0
    order = list(p.condition_order)
    return ParticipantProgress(
        id=p.id, seq=p.seq, external_id=p.external_id, config_version=config_version,
        is_test=p.is_test, excluded=p.excluded_at is not None,
        exclusion_reason=p.exclusion_reason, dropped=p.dropped_at is not None,
        withdrawn=p.withdrawn_at is not None, phase=p.phase, condition_order=order,
        condition=order[cond_index] if cond_index is not None and cond_index < len(order)
        else None,
        condition_index=cond_index,
        iteration=current_iteration if p.phase == "rating" else None,
        max_iterations=max_iterations, target_index=p.target_index,
        runs=[RunProgress(condition_index=r.condition_index, condition=r.condition,
                          status=r.status, end_reason=r.end_reason, iterations=r.iterations,
                          first_success_iteration=r.first_success_iteration) for r in runs],
        created_at=p.created_at, last_activity_at=p.last_activity_at,
        completed_at=p.completed_at,
    )


def _mark_dropouts(session: Session, study: Study) -> None:
    """Mark the study's idle participants dropped (a write only if there are any)."""
    from server.participants import enrolment

    params = _params(latest_config(session, study))
    now = dt.datetime.now(dt.UTC)
    if not enrolment.dropout_candidates(session, study.id, params, now):
        return
    session.rollback()
    begin_write(session)
    enrolment.mark_dropouts(session, study.id, params, now)
    session.commit()


def list_participants(session: Session, slug: str) -> ParticipantList:
    """A study's participants with their progress, most recently active first (idle ones are
    marked dropped first: :mod:`server.participants.enrolment`)."""
    study = study_by_slug(session, slug)
    _mark_dropouts(session, study)
    summary = study_summary(session, study)
    participants = list(session.scalars(
        select(Participant).where(Participant.study_id == study.id)
        .order_by(Participant.last_activity_at.desc(), Participant.id.desc())
    ))
    ids = [p.id for p in participants]
    runs: dict[int, list[Run]] = {i: [] for i in ids}
    current: dict[int, int] = {}
    if ids:
        for r in session.scalars(select(Run).where(Run.participant_id.in_(ids))
                                 .order_by(Run.participant_id, Run.condition_index)):
            runs[r.participant_id].append(r)
        throw_ids = [r.current_throw_id for rs in runs.values() for r in rs
                     if r.current_throw_id is not None]
        if throw_ids:
            current = dict(session.execute(
                select(Throw.id, Throw.iteration).where(Throw.id.in_(throw_ids))
            ).all())
    max_it: dict[int, tuple[int, int]] = {}
    out = []
    for p in participants:
        if p.config_id not in max_it:
            config = session.get(StudyConfigVersion, p.config_id)
            assert config is not None
            max_it[p.config_id] = (int(_params(config).max_iterations), config.version)
        rs = runs[p.id]
        cur = next((r for r in rs if r.condition_index == p.current_run), None)
        it = current.get(cur.current_throw_id) if cur and cur.current_throw_id else None
        out.append(_progress(p, rs, it, *max_it[p.config_id]))
    return ParticipantList(study=summary, server_time=dt.datetime.now(dt.UTC), participants=out)


def admin_recording_url(throw_id: int) -> str:
    """Where the experimenter fetches a throw's recording."""
    return f"/api/admin/throws/{throw_id}/recording"


def participant_detail(session: Session, participant_id: int) -> ParticipantDetail:
    """One participant's runs with all their throws."""
    p = session.get(Participant, participant_id)
    if p is None:
        raise DashboardError(404, f"no participant {participant_id}")
    study = session.get(Study, p.study_id)
    config = session.get(StudyConfigVersion, p.config_id)
    assert study is not None and config is not None
    params = _params(config)
    runs = list(session.scalars(select(Run).where(Run.participant_id == p.id)
                                .order_by(Run.condition_index)))
    throws: dict[int, list[Throw]] = {r.id: [] for r in runs}
    if runs:
        for t in session.scalars(select(Throw).where(Throw.run_id.in_(list(throws)))
                                 .order_by(Throw.run_id, Throw.iteration, Throw.attempt)):
            throws[t.run_id].append(t)
    cur = next((r for r in runs if r.condition_index == p.current_run), None)
    cur_it = None
    if cur is not None and cur.current_throw_id is not None:
        cur_it = next((t.iteration for t in throws[cur.id] if t.id == cur.current_throw_id), None)
    details = []
    for r in runs:
        rows = [
            ThrowRow(
                id=t.id, iteration=t.iteration, attempt=t.attempt, kind=t.kind,
                feasible=t.feasible, violation=t.violation,
                landing=(t.landing_x, t.landing_y)
                if t.landing_x is not None and t.landing_y is not None else None,
                signed_error=t.signed_error, lateral_error=t.lateral_error,
                distance=t.distance, flight_time=t.flight_time, label=t.label, reward=t.reward,
                response_time_ms=t.response_time_ms, server_response_ms=t.server_response_ms,
                replays=t.replays, created_at=t.created_at, shown_at=t.shown_at,
                rated_at=t.rated_at,
                recording_url=admin_recording_url(t.id) if t.recording_path else None,
            )
            for t in throws[r.id]
        ]
        details.append(RunDetail(
            id=r.id, condition_index=r.condition_index, condition=r.condition, status=r.status,
            end_reason=r.end_reason, iterations=r.iterations,
            first_success_iteration=r.first_success_iteration, target=(r.target_x, r.target_y),
            seed=r.seed, max_iterations=r.max_iterations, started_at=r.started_at,
            finished_at=r.finished_at, throws=rows,
        ))
    return ParticipantDetail(
        study_slug=study.slug, study_title=study.title, config_version=config.version,
        target_radius=float(params.target_radius),
        progress=_progress(p, runs, cur_it, int(params.max_iterations), config.version),
        consent_at=p.consent_at, completion_code=p.completion_code,
        questionnaire=p.questionnaire, runs=details,
    )


def throw_recording_path(session: Session, throw_id: int) -> str:
    """The stored recording path (relative to the recordings directory) of a throw; 404 if none."""
    path = session.scalar(select(Throw.recording_path).where(Throw.id == throw_id))
    if path is None:
        raise DashboardError(404, f"throw {throw_id} has no recording")
    return path


__all__ = [
    "DashboardError",
    "ParticipantDetail",
    "ParticipantList",
    "StudyCreate",
    "StudyDetail",
    "StudyDuplicate",
    "StudyPatch",
    "StudySummary",
    "add_config",
    "add_study",
    "default_config_toml",
    "duplicate_study",
    "list_participants",
    "list_studies",
    "participant_detail",
    "patch_study",
    "study_by_slug",
    "study_detail",
    "throw_recording_path",
    "validate_config",
]
