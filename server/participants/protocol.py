"""The participant protocol on top of the database: joining, the phases, the state.

consent → instructions → rating (condition 1) → break → rating (condition 2) → questionnaire →
done. Every function here takes a :class:`~sqlalchemy.orm.Session` whose transaction it ends
(commit or rollback) and returns the participant's :class:`~server.core.schemas.ParticipantState` or
raises :class:`ProtocolError` (turned into a JSON error with its status by the API).

The requests about one throw (shown, replayed, rated, its recording fetched) are in
:mod:`server.participants.throws`, written with SQLAlchemy Core; this module has the phases (join,
consent, ``next``, the questionnaire, a run's start), the participant's state, and what both share:
the errors, :class:`Context`, the configuration, the state's composition, the throws' rows and
events.

Design decisions (also in the README's "Participant protocol" section):

- **Counterbalancing.** The orders are the permutations of the study's rating conditions. A new
  participant gets the order used least so far among the study's participants (finished,
  in progress or abandoned; never test participants, and neither dropouts nor withdrawn ones
  with ``enrolment.reuse_dropout_slots``: :mod:`server.participants.enrolment`), ties going to
  the first order. The count is read in the same write
  transaction that inserts the participant, after that transaction has bumped the study's
  ``participant_seq``: on PostgreSQL that UPDATE row-locks the study, on SQLite the write
  transaction is ``BEGIN IMMEDIATE``; either way two joins of one study run one after the other
  and the second sees the first.
- **Targets.** One target per participant, used for both conditions (so the two are
  comparable): the k-th participant to get a given condition order gets target ``k mod N`` of
  the study's participant targets, so targets rotate within each order and order × target stays
  balanced.
- **Seeds.** Each run gets its own PoWER seed, stored with the run: with a base seed in the
  configuration (``[power] seed``) run number ``participant seq × conditions + condition index``
  gets ``config.power.seed_for_run(n)`` (the whole study replays); without one, fresh entropy.
- The learner is computed *outside* the write transaction (no lock held during simulation), and
  the new recordings are written before it too (an SQLite writer holds the write lock only for
  the statements); the write is guarded by a conditional UPDATE, so a lost race only wastes
  the computation (and its files are deleted).
- **Ratings** and **the hot path**: see :mod:`server.participants.throws`.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import secrets
import time
import uuid
from dataclasses import dataclass
from itertools import permutations
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, delete, func, insert, select, update
from sqlalchemy.orm import Session

from server.core.db import begin_read, begin_write
from server.core.models import (
    Base,
    Event,
    Participant,
    RobotThrow,
    Run,
    Study,
    StudyConfigVersion,
    Throw,
    utcnow,
)
from server.core.recordings_store import BLOB_KEY, store_blobs
from server.core.schemas import (
    ClientContext,
    JoinOut,
    NextRequest,
    PageEventRequest,
    ParticipantState,
    Phase,
    RobotStatus,
    RunSummary,
    StudyOut,
    ThrowOut,
)
from server.core.studyconfig import StudyParams, study_params
from server.participants import enrolment
from server.participants.answers import answer_problem
from server.participants.engine import Attempt, Iteration, LearningEngineProtocol
from server.participants.events import INSERT_EVENTS, event_row
from server.participants.robot_queue import queue
from study.atomicfile import atomic_write_bytes

log = logging.getLogger(__name__)

ROBOT_STATUS = {
    "queued": RobotStatus.waiting,
    "leased": RobotStatus.executing,
    "executed": RobotStatus.executed,
    "aborted": RobotStatus.paused,
}
"""What the participant page is told of each status of a throw queued for the robot."""

# Core inserts of the throws and events a run's start and a rating make (the ones of
# :mod:`server.participants.throws`' statements are there).
_T = Base.metadata.tables["throws"]
# One statement for all of an iteration's attempts on PostgreSQL (SQLite: one per row); the ids
# come back in the order of the rows.
_INSERT_THROWS = insert(_T).returning(_T.c.id, sort_by_parameter_order=True)


class ProtocolError(Exception):
    """A request the protocol refuses: HTTP ``status`` with a human-readable ``detail``."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


def not_found(what: str) -> ProtocolError:
    """404 for an unknown token, study or throw."""
    return ProtocolError(404, what)


@dataclass
class Context:
    """What the protocol functions share: the engine, where recordings go and (tests only) the
    directory arming the pause points of :mod:`server.core.faults`."""

    engine: LearningEngineProtocol
    recordings_dir: Path
    test_pause_dir: Path | None = None
    recordings_in_database: bool = False  # into recording_blobs with their throws, not files


# --------------------------------------------------------------------------------- helpers


def _event(
    session: Session,
    participant: Participant,
    kind: str,
    *,
    run: Run | None = None,
    throw_id: int | None = None,
    now: dt.datetime | None = None,
    **data: Any,
) -> None:
    session.add(
        Event(
            participant_id=participant.id,
            run_id=run.id if run is not None else None,
            throw_id=throw_id,
            kind=kind,
            server_time=now or utcnow(),
            data=data or None,
        )
    )


def load_study_params(session: Session, config_id: int) -> StudyParams:
    """The parsed configuration version ``config_id`` (cached: versions never change)."""
    row = session.get(StudyConfigVersion, config_id)
    if row is None:  # pragma: no cover - foreign key
        raise not_found(f"configuration {config_id} not found")
    return study_params(row.id, row.toml)


def has_control_chars(text: str) -> bool:
    """Whether ``text`` holds a control character (NUL cannot even be stored by PostgreSQL)."""
    return any(ord(ch) < 32 or ord(ch) == 127 for ch in text)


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


def _runs(session: Session, participant: Participant) -> list[Run]:
    return list(
        session.scalars(
            select(Run).where(Run.participant_id == participant.id).order_by(Run.condition_index)
        )
    )


def recording_url(token: str, throw_id: int) -> str:
    """Where a participant's throw recording is served (relative: works behind a proxy)."""
    return f"/api/participants/{token}/throws/{throw_id}/recording"


def compose_throw(
    params: StudyParams,
    token: str,
    throw_id: int,
    iteration: int,
    landing: tuple[float | None, float | None],
    target: tuple[float, float],
    shown: bool,
    robot: RobotStatus | None = None,
) -> ThrowOut:
    x, y = landing
    return ThrowOut(
        id=throw_id,
        iteration=iteration,
        recording_url=recording_url(token, throw_id),
        landing=(x, y) if x is not None and y is not None else None,
        target=target,
        target_radius=params.target_radius,
        shown=shown,
        robot=robot,
    )


def compose_state(
    params: StudyParams,
    phase: Phase,
    study: StudyOut,
    condition_order: list[str],
    current_run: int | None,
    runs: list[RunSummary],
    throw: ThrowOut | None,
    completion_code: str | None,
) -> ParticipantState:
    """The state from what is known of the participant (``runs`` in condition order)."""
    cond_index: int | None = None
    if phase in (Phase.consent, Phase.instructions):
        cond_index = 0
    elif phase in (Phase.rating, Phase.break_):
        cond_index = current_run if phase is Phase.rating else len(runs)
    condition = condition_order[cond_index] if cond_index is not None else None
    return ParticipantState(
        phase=phase,
        study=study,
        condition=condition,
        condition_index=cond_index,
        n_conditions=len(condition_order),
        iteration=throw.iteration if throw is not None else None,
        max_iterations=params.max_iterations,
        throw=throw,
        labels=params.labels(condition) if condition is not None else [],
        runs=runs,
        questionnaire=params.questions if phase is Phase.questionnaire else [],
        completion_code=completion_code if phase is Phase.done else None,
        completion_url=(params.completion_url(completion_code)
                        if phase is Phase.done and completion_code else None),
        return_url=params.config.return_url,
    )


def build_state(session: Session, participant: Participant) -> ParticipantState:
    """The participant's state as the API returns it (reads only)."""
    params = load_study_params(session, participant.config_id)
    study = session.get(Study, participant.study_id)
    assert study is not None
    runs = _runs(session, participant)
    phase = Phase(participant.phase)
    throw_out: ThrowOut | None = None
    if phase is Phase.rating:
        run = next((r for r in runs if r.condition_index == participant.current_run), None)
        # the throw and its robot status in one statement: on PostgreSQL each statement of a
        # read sees its own snapshot (begin_read), and a robot report sets both at once
        row = session.execute(
            select(Throw, RobotThrow.status)
            .outerjoin(RobotThrow, RobotThrow.throw_id == Throw.id)
            .where(Throw.id == run.current_throw_id)
        ).first() if run is not None and run.current_throw_id else None
        if run is not None and row is not None:
            throw, robot_status = row
            throw_out = compose_throw(
                params, participant.token, throw.id, throw.iteration,
                (throw.landing_x, throw.landing_y), (run.target_x, run.target_y),
                throw.shown_at is not None,
                None if robot_status is None else ROBOT_STATUS[robot_status])
    return compose_state(
        params,
        phase,
        StudyOut(slug=study.slug, title=study.title),
        participant.condition_order,
        participant.current_run,
        [
            RunSummary(condition=r.condition, iterations=r.iterations, status=r.status,
                       end_reason=r.end_reason)
            for r in runs
        ],
        throw_out,
        participant.completion_code,
    )


def state(session: Session, participant: Participant) -> ParticipantState:
    """Read the state and end the (read) transaction."""
    try:
        return build_state(session, participant)
    finally:
        session.rollback()


def participant_state(session: Session, token: str) -> ParticipantState:
    """The state of the participant holding ``token`` (404 otherwise), read in a new
    transaction (a read: :func:`~server.core.db.begin_read`) that ends here."""
    begin_read(session)
    return state(session, participant_by_token(session, token))


def refetch(session: Session, token: str) -> ParticipantState:
    session.rollback()
    return participant_state(session, token)


# ------------------------------------------------------------------------------ recordings


def _write_recording(ctx: Context, participant_id: int, run_index: int, a: Attempt,
                     iteration: int) -> tuple[str, int]:
    """Write a recording atomically; returns (path relative to recordings/, size)."""
    assert a.recording is not None
    name = f"r{run_index}-i{iteration:03d}-{uuid.uuid4().hex[:12]}.viser"
    rel = Path(f"p{participant_id}") / name
    recording = a.recording
    # No fsync: this is on every rating's path; the file survives a killed server, as the rating.
    if not ctx.recordings_in_database:  # (else stored with its throw: insert_throws)
        atomic_write_bytes(ctx.recordings_dir / rel, lambda fh: fh.write(recording), fsync=False)
    return rel.as_posix(), len(recording)


def throw_rows(
    ctx: Context,
    participant_id: int,
    run_index: int,
    it: Iteration,
    iteration: int,
    written: list[Path],
    timings: dict[str, float] | None = None,
) -> list[dict[str, Any]]:
    """An iteration's attempts as ``throws`` rows (without ``run_id`` and ``created_at``), their
    recordings written (and listed in ``written``): all of it before the write transaction, so
    an SQLite writer holds the write lock only for the statements."""
    rows: list[dict[str, Any]] = []
    for n, a in enumerate(it.attempts):
        rel, size = (None, None)
        if a.recording is not None and a.showable:
            tw = time.perf_counter()
            rel, size = _write_recording(ctx, participant_id, run_index, a, iteration)
            if not ctx.recordings_in_database:
                written.append(ctx.recordings_dir / rel)
            if timings is not None:
                timings["files"] = timings.get("files", 0.0) + elapsed_ms(tw)
        landing, mean_landing = a.landing, a.mean_landing
        rows.append({
            "iteration": iteration,
            "attempt": n,
            "kind": a.kind,
            "theta": a.theta,
            "feasible": a.feasible,
            "violation": a.violation,
            "landing_x": landing[0] if landing is not None else None,
            "landing_y": landing[1] if landing is not None else None,
            "signed_error": a.signed_error,
            "lateral_error": a.lateral_error,
            "distance": a.distance,
            "flight_time": a.flight_time,
            "mean_landing_x": mean_landing[0] if mean_landing is not None else None,
            "mean_landing_y": mean_landing[1] if mean_landing is not None else None,
            "mean_distance": a.mean_distance,
            "recording_path": rel,
            "recording_bytes": size,
            "timings": dict(it.timings) if a is it.shown else (a.timings or None),
        })
        if rel is not None and ctx.recordings_in_database:
            rows[-1][BLOB_KEY] = a.recording
    return rows


def insert_throws(
    conn: Connection,
    events: list[dict[str, Any]],
    participant_id: int,
    run_id: int,
    it: Iteration,
    rows: list[dict[str, Any]],
    now: dt.datetime,
) -> int | None:
    """Insert an iteration's attempts (``rows`` from :func:`throw_rows`: infeasible ones, then
    the shown one) in one call and queue their events; returns the shown throw's id."""
    if not rows:
        return None
    store_blobs(conn, rows, participant_id, now)  # THROWLAB_RECORDINGS_STORE=database
    for row in rows:
        row["run_id"] = run_id
        row["created_at"] = now
    ids = conn.execute(_INSERT_THROWS, rows).scalars().all()
    shown_id: int | None = None
    shown = it.shown
    for a, row, throw_id in zip(it.attempts, rows, ids, strict=True):
        if a is shown:
            shown_id = throw_id
            events.append(event_row(participant_id, "throw_created", now, run_id, throw_id,
                                    iteration=row["iteration"], throw_kind=a.kind))
        else:
            events.append(event_row(participant_id, "throw_rejected", now, run_id, throw_id,
                                    iteration=row["iteration"], throw_kind=a.kind,
                                    violation=a.violation))
    return shown_id


def elapsed_ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


def cleanup(paths: list[Path]) -> None:
    for p in paths:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


# ------------------------------------------------------------------------------------ join


def check_join(session: Session, slug: str, external_id: str | None) -> str:
    """What :func:`join` would refuse (unknown or closed study), without enrolling anyone; the
    study's title otherwise. A closed study still lets a known external id back in."""
    if has_control_chars(slug) or (external_id is not None and has_control_chars(external_id)):
        raise not_found(f"unknown study {slug!r}")
    try:
        study = session.scalars(select(Study).where(Study.slug == slug)).first()
        if study is None:
            raise not_found(f"unknown study '{slug}'")
        if not study.is_open and (external_id is None or session.scalar(
                select(Participant.id).where(Participant.study_id == study.id,
                                             Participant.external_id == external_id)) is None):
            raise ProtocolError(409, f"study '{slug}' is closed")
        return study.title
    finally:
        session.rollback()


def join(session: Session, slug: str, external_id: str | None, base_url: str,
         external_ids: dict[str, str] | None = None, *, is_test: bool = False) -> JoinOut:
    """Enrol a participant in study ``slug`` (or find the one with this external id).

    ``external_ids`` are all the configured external-id parameters the link carried (stored
    with the participant); ``external_id``, the first of them, finds a returning participant.
    Participants who declined count in neither the condition orders nor the targets. A test
    participant (``is_test``: the experimenter's Preview) may join a closed or full study and
    does not count in counterbalancing or the quota (:mod:`server.participants.enrolment`).
    """
    if has_control_chars(slug):
        raise not_found(f"unknown study {slug!r}")
    if external_id is not None and has_control_chars(external_id):
        raise ProtocolError(422, "the external id must not contain control characters")
    begin_write(session)
    try:
        bumped = session.execute(
            update(Study)
            .where(Study.slug == slug)
            .values(participant_seq=Study.participant_seq + 1)
        )
        study = session.scalars(select(Study).where(Study.slug == slug)).first()
        if bumped.rowcount == 0 or study is None:  # type: ignore[attr-defined]
            raise not_found(f"unknown study '{slug}'")
        if external_id is not None:
            existing = session.scalars(
                select(Participant)
                .where(Participant.study_id == study.id, Participant.external_id == external_id,
                       Participant.phase != Phase.declined.value)
                .order_by(Participant.id)
            ).first()
            if existing is not None:
                known = existing.token  # read before the rollback expires it
                session.rollback()
                return JoinOut(token=known, url=f"{base_url}p/{known}")
        if study.archived_at is not None:
            raise ProtocolError(409, f"study '{slug}' is archived")
        config = session.scalars(
            select(StudyConfigVersion)
            .where(StudyConfigVersion.study_id == study.id)
            .order_by(StudyConfigVersion.version.desc())
        ).first()
        if config is None:  # pragma: no cover - studies are made with a config
            raise ProtocolError(409, f"study '{slug}' has no configuration")
        params = study_params(config.id, config.toml)
        enrolment.mark_dropouts(session, study.id, params, utcnow())
        if not is_test and enrolment.close_when_full(session, study, params):
            session.commit()
            raise ProtocolError(409, f"study '{slug}' is full: it has the "
                                     f"{params.config.enrolment.max_participants} participants "
                                     "it was configured for")
        if not study.is_open and not is_test:
            raise ProtocolError(409, f"study '{slug}' is closed")
        orders = [list(p) for p in permutations(params.conditions)]
        balanced = enrolment.counted_in_balance(params.config.enrolment.reuse_dropout_slots)
        counts = dict(
            session.execute(
                select(Participant.order_key, func.count())
                .where(Participant.study_id == study.id, balanced,
                       Participant.phase != Phase.declined.value)
                .group_by(Participant.order_key)
            ).all()
        )
        keyed = [(counts.get(",".join(o), 0), i) for i, o in enumerate(orders)]
        used, best = min(keyed)
        order = orders[best]
        token = secrets.token_urlsafe(32)
        participant = Participant(
            study_id=study.id,
            config_id=config.id,
            token=token,
            external_id=external_id,
            external_ids=external_ids or None,
            seq=study.participant_seq - 1,
            condition_order=order,
            order_key=",".join(order),
            target_index=used % len(params.targets),
            phase=Phase.consent.value,
            is_test=is_test,
        )
        session.add(participant)
        session.flush()
        _event(session, participant, "joined", external_id=external_id,
               external_ids=external_ids or None, order=order,
               target_index=participant.target_index, config_version=config.version,
               test=is_test)
        session.commit()
    except BaseException:
        session.rollback()
        raise
    return JoinOut(token=token, url=f"{base_url}p/{token}")


# ---------------------------------------------------------------------------------- phases


def _set_phase(
    session: Session, participant: Participant, expect: str, new: str, **values: Any
) -> bool:
    """Conditionally move the participant from ``expect`` to ``new``; False if it had moved."""
    result = session.execute(
        update(Participant)
        .where(Participant.id == participant.id, Participant.phase == expect)
        .values(phase=new, last_activity_at=utcnow(), **values)
    )
    if result.rowcount != 1:  # type: ignore[attr-defined]
        return False
    _event(session, participant, "phase", previous=expect, phase=new)
    participant.phase = new
    for k, v in values.items():
        setattr(participant, k, v)
    return True


def consent(session: Session, token: str, client: ClientContext | None = None
            ) -> ParticipantState:
    """Record consent and the browser's context (idempotent: later calls change nothing)."""
    participant = participant_by_token(session, token)
    if participant.phase != Phase.consent.value:
        return state(session, participant)
    session.rollback()
    begin_write(session)
    now = utcnow()
    context = client.model_dump() if client is not None else {}
    if _set_phase(session, participant, Phase.consent.value, Phase.instructions.value,
                  consent_at=now, **context):
        _event(session, participant, "consent", now=now)
    session.commit()
    return refetch(session, token)


def decline(session: Session, token: str) -> ParticipantState:
    """The participant declines at the consent form: everything the join stored about them
    (external ids, the ``joined`` event) is erased, one ``declined`` event stays (so the
    experimenter can count refusals); idempotent."""
    participant = participant_by_token(session, token)
    if participant.phase != Phase.consent.value:
        if participant.phase == Phase.declined.value:
            return state(session, participant)
        session.rollback()
        raise ProtocolError(409, "only a participant at the consent form can decline")
    session.rollback()
    begin_write(session)
    result = session.execute(
        update(Participant)
        .where(Participant.id == participant.id, Participant.phase == Phase.consent.value)
        .values(phase=Phase.declined.value, external_id=None, external_ids=None,
                last_activity_at=utcnow())
    )
    if result.rowcount == 1:  # type: ignore[attr-defined]
        session.execute(delete(Event).where(Event.participant_id == participant.id))
        _event(session, participant, "declined")
    session.commit()
    return refetch(session, token)


def page_event(session: Session, token: str, body: PageEventRequest) -> None:
    """Log that the participant's page lost (``blur``) or regained (``focus``) the focus."""
    participant = participant_by_token(session, token)
    if participant.phase == Phase.declined.value:  # nothing more is kept about them
        session.rollback()
        raise ProtocolError(409, "the participant declined")
    session.rollback()
    begin_write(session)
    _event(session, participant, f"page_{body.kind}", client_time_ms=body.client_time_ms)
    session.commit()


def _start_run(
    session: Session, ctx: Context, participant: Participant, index: int, expect: str
) -> None:
    """Compute a run's first throw, then (guarded) store the run and enter ``rating``."""
    params = load_study_params(session, participant.config_id)
    target = params.targets[participant.target_index]
    seed = params.run_seed(participant.seq * len(params.conditions) + index)
    condition = participant.condition_order[index]
    participant_id = participant.id
    session.rollback()
    it = ctx.engine.start(params.config, target, seed)
    written: list[Path] = []
    try:
        rows = throw_rows(ctx, participant_id, index, it, 1, written)
        begin_write(session)
        if not _set_phase(session, participant, expect, Phase.rating.value, current_run=index):
            session.rollback()
            cleanup(written)
            return
        now = utcnow()
        run = Run(
            participant_id=participant_id,
            condition_index=index,
            condition=condition,
            target_index=participant.target_index,
            target_x=target[0],
            target_y=target[1],
            seed=seed,
            max_iterations=params.max_iterations,
            learner_state=it.learner_state,
            started_at=now,
        )
        session.add(run)
        session.flush()
        _event(session, participant, "run_started", run=run, condition=condition,
               target=list(target), seed=seed)
        session.flush()  # the events so far first, in order
        events: list[dict[str, Any]] = []
        shown_id = insert_throws(session.connection(), events, participant_id, run.id, it, rows,
                                 now)
        if shown_id is not None and params.config.throw.executor == "external":
            queue(session.connection(), events, participant_id, run.id, shown_id, now)
        if events:
            session.connection().execute(INSERT_EVENTS, events)
        if shown_id is None:
            _finish_run(session, participant, run, "infeasible", now)
        else:
            run.current_throw_id = shown_id
        session.commit()
    except BaseException:
        session.rollback()
        cleanup(written)
        raise


def advance(session: Session, ctx: Context, token: str, body: NextRequest) -> ParticipantState:
    """Move past a phase that needs no rating: instructions, break, questionnaire."""
    participant = participant_by_token(session, token)
    phase = participant.phase
    if body.from_phase is not None and phase != body.from_phase.value:
        if (body.from_phase is not Phase.rating
                and _position(participant) > _position(participant, body.from_phase.value)):
            return state(session, participant)  # already past it: a repeat
        raise ProtocolError(409, f"participant is in phase '{phase}', not '{body.from_phase}'")
    if phase == Phase.instructions.value:
        _start_run(session, ctx, participant, 0, phase)
    elif phase == Phase.break_.value:
        _start_run(session, ctx, participant, 1, phase)
    elif phase == Phase.questionnaire.value:
        params = load_study_params(session, participant.config_id)
        answers = _check_answers(params, body.answers or {})
        session.rollback()
        begin_write(session)
        now = utcnow()
        code = params.completion_code or secrets.token_hex(4).upper()
        if _set_phase(session, participant, phase, Phase.done.value, completed_at=now,
                      completion_code=code, questionnaire=answers or None):
            _event(session, participant, "questionnaire", now=now, answers=answers)
            _event(session, participant, "completed", now=now)
            study = session.get(Study, participant.study_id)
            if study is not None and not participant.is_test:
                session.flush()
                enrolment.close_when_full(session, study, params)
        session.commit()
    elif phase == Phase.consent.value:
        session.rollback()
        raise ProtocolError(409, "consent first: POST /api/participants/{token}/consent")
    elif phase == Phase.declined.value:
        session.rollback()
        raise ProtocolError(409, "the participant declined to take part")
    elif phase == Phase.rating.value:
        session.rollback()
        raise ProtocolError(409, "rate the current throw to go on")
    else:
        session.rollback()
        raise ProtocolError(409, "the session is complete")
    return refetch(session, token)


def _position(participant: Participant, phase: str | None = None) -> int:
    """A place in the protocol (of the participant's phase, or of ``phase`` for them): consent 0,
    instructions 1, run k 2 + 2k, the break after run k 3 + 2k, questionnaire 2n + 1, done
    2n + 2 with n conditions. (Conditions are distinct and people rate two kinds, so there is at
    most one break, after the first run.)"""
    phase = participant.phase if phase is None else phase
    n = len(participant.condition_order)
    return {
        Phase.consent.value: 0,
        Phase.instructions.value: 1,
        Phase.rating.value: 2 + 2 * (participant.current_run or 0),
        Phase.break_.value: 3,
        Phase.questionnaire.value: 2 * n + 1,
        Phase.done.value: 2 * n + 2,
        Phase.declined.value: 2 * n + 3,
    }[phase]


def _check_answers(params: StudyParams, answers: dict[str, Any]) -> dict[str, Any]:
    """The answers, checked against the configured items (422 naming the item otherwise);
    empty answers are dropped."""
    known = {q.id: q for q in params.questions}
    unknown = sorted(set(answers) - set(known))
    if unknown:
        raise ProtocolError(
            422, f"unknown question(s) {', '.join(unknown)}; questions: {', '.join(known)}"
        )
    clean = {key: value for key, value in answers.items() if value is not None and value != ""}
    for item in params.questions:
        if item.id in clean:
            problem = answer_problem(item, clean[item.id])
        else:
            problem = "is required" if item.required else None
        if problem is not None:
            raise ProtocolError(422, f"answer to '{item.id}' {problem}")
    return clean


def _finish_run(
    session: Session, participant: Participant, run: Run, reason: str, now: dt.datetime
) -> None:
    run.status = "finished"
    run.end_reason = reason
    run.finished_at = now
    run.current_throw_id = None
    _event(session, participant, "run_finished", run=run, now=now, end_reason=reason,
           iterations=run.iterations)
    nxt = phase_after_run(run.condition_index, len(participant.condition_order))
    if not _set_phase(session, participant, Phase.rating.value, nxt.value, current_run=None):
        raise ProtocolError(409, "participant moved on concurrently")


def phase_after_run(condition_index: int, n_conditions: int) -> Phase:
    """The phase after run ``condition_index`` of ``n_conditions`` ends: the break, or the
    questionnaire after the last."""
    return Phase.break_ if condition_index + 1 < n_conditions else Phase.questionnaire


__all__ = [
    "Context",
    "ProtocolError",
    "advance",
    "build_state",
    "cleanup",
    "compose_state",
    "compose_throw",
    "consent",
    "decline",
    "elapsed_ms",
    "has_control_chars",
    "insert_throws",
    "join",
    "load_study_params",
    "not_found",
    "participant_by_token",
    "check_join",
    "page_event",
    "participant_state",
    "phase_after_run",
    "recording_url",
    "refetch",
    "state",
    "study_title",
    "throw_rows",
]
