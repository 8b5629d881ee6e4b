"""The participant protocol on top of the database: joining, phases, throws, ratings.

consent → instructions → rating (condition 1) → break → rating (condition 2) → questionnaire →
done. Every function here takes a :class:`~sqlalchemy.orm.Session` whose transaction it ends
(commit or rollback) and returns the participant's :class:`~server.schemas.ParticipantState` or
raises :class:`ProtocolError` (turned into a JSON error with its status by the API).

Design decisions (also in the README's "Participant protocol" section):

- **Counterbalancing.** The orders are the permutations of the study's rating conditions. A new
  participant gets the order used least so far among *all* the study's participants (finished,
  in progress or abandoned), ties going to the first order. The count is read in the same write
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
- **Ratings.** A rating is accepted only for the current throw of the current run, after the
  client reported it shown. It is written with ``UPDATE throws ... WHERE id = :id AND rated_at IS
  NULL``: of two clients rating one throw at once (threads, workers or hosts) exactly one
  updates; the other sees 0 rows and answers like a repeat (same label: the current state;
  another label: 409). The rating, the learner state, the next throw and the events are committed
  in one transaction before the answer.
- The learner is computed *outside* the write transaction (no lock held during simulation), and
  the new recordings are written before it too (an SQLite writer holds the write lock only for
  the statements); the write is guarded by the conditional UPDATE, so a lost race only wastes
  the computation (and its files are deleted).
- **The hot path** (a throw shown, rated, its recording fetched: every few seconds per person or
  bot) reads the participant, the run and the throw in one Core statement and writes with Core
  statements; the answer is made from what the request read and wrote, not read back: a won
  conditional UPDATE proves the throw was still the current one, and only rating it changes a
  participant's runs or phase. (A repeat, or a lost race, answers with a fresh read.)
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import os
import secrets
import time
import uuid
from dataclasses import dataclass
from itertools import permutations
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, bindparam, func, insert, select, update
from sqlalchemy.orm import Session

from server.db import begin_read, begin_write
from server.engine import Attempt, Engine, Iteration
from server.models import (
    Base,
    Event,
    Participant,
    Run,
    Study,
    StudyConfigVersion,
    Throw,
    utcnow,
)
from server.schemas import (
    JoinOut,
    NextRequest,
    ParticipantState,
    Phase,
    QuestionOut,
    RatingRequest,
    RunSummary,
    StudyOut,
    ThrowOut,
)
from server.studyconfig import StudyParams, study_params

log = logging.getLogger(__name__)

# The tables, for the Core statements of the throw requests (the hot path: a bot or a person
# reports a throw shown and rates it every few seconds; the ORM's unit of work costs more there
# than the statements themselves).
_P = Base.metadata.tables["participants"]
_R = Base.metadata.tables["runs"]
_T = Base.metadata.tables["throws"]
_E = Base.metadata.tables["events"]
_S = Base.metadata.tables["studies"]
_C = Base.metadata.tables["study_configs"]
_INSERT_EVENTS = insert(_E)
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
    """What the protocol functions share: the engine and where recordings go."""

    engine: Engine
    recordings_dir: Path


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


def _event_row(
    participant_id: int,
    kind: str,
    now: dt.datetime,
    run_id: int | None = None,
    throw_id: int | None = None,
    **data: Any,
) -> dict[str, Any]:
    """An ``events`` row for a Core insert (what :func:`_event` adds through the ORM)."""
    return {
        "participant_id": participant_id,
        "run_id": run_id,
        "throw_id": throw_id,
        "kind": kind,
        "server_time": now,
        "data": data or None,
    }


def load_config(session: Session, config_id: int) -> StudyParams:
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


def _runs(session: Session, participant: Participant) -> list[Run]:
    return list(
        session.scalars(
            select(Run).where(Run.participant_id == participant.id).order_by(Run.condition_index)
        )
    )


def recording_url(token: str, throw_id: int) -> str:
    """Where a participant's throw recording is served (relative: works behind a proxy)."""
    return f"/api/participants/{token}/throws/{throw_id}/recording"


def _throw_out(
    params: StudyParams,
    token: str,
    throw_id: int,
    iteration: int,
    landing: tuple[float | None, float | None],
    target: tuple[float, float],
    shown: bool,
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
    )


def _compose_state(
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
    )


def build_state(session: Session, participant: Participant) -> ParticipantState:
    """The participant's state as the API returns it (reads only)."""
    params = load_config(session, participant.config_id)
    study = session.get(Study, participant.study_id)
    assert study is not None
    runs = _runs(session, participant)
    phase = Phase(participant.phase)
    throw_out: ThrowOut | None = None
    if phase is Phase.rating:
        run = next((r for r in runs if r.condition_index == participant.current_run), None)
        throw = session.get(Throw, run.current_throw_id) if run and run.current_throw_id else None
        if run is not None and throw is not None:
            throw_out = _throw_out(params, participant.token, throw.id, throw.iteration,
                                   (throw.landing_x, throw.landing_y),
                                   (run.target_x, run.target_y), throw.shown_at is not None)
    return _compose_state(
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
    transaction (a read: :func:`~server.db.begin_read`) that ends here."""
    begin_read(session)
    return state(session, participant_by_token(session, token))


def _refetch(session: Session, token: str) -> ParticipantState:
    session.rollback()
    return participant_state(session, token)


# ------------------------------------------------------------------------------ recordings


def _write_recording(ctx: Context, participant_id: int, run_index: int, a: Attempt,
                     iteration: int) -> tuple[str, int]:
    """Write a recording atomically; returns (path relative to recordings/, size)."""
    assert a.recording is not None
    name = f"r{run_index}-i{iteration:03d}-{uuid.uuid4().hex[:12]}.viser"
    rel = Path(f"p{participant_id}") / name
    path = ctx.recordings_dir / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        fh.write(a.recording)
    os.replace(tmp, path)
    return rel.as_posix(), len(a.recording)


def _throw_rows(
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
            written.append(ctx.recordings_dir / rel)
            if timings is not None:
                timings["files"] = timings.get("files", 0.0) + _ms(tw)
        landing = a.landing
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
            "recording_path": rel,
            "recording_bytes": size,
            "timings": dict(it.timings) if a is it.shown else (a.timings or None),
        })
    return rows


def _insert_throws(
    conn: Connection,
    events: list[dict[str, Any]],
    participant_id: int,
    run_id: int,
    it: Iteration,
    rows: list[dict[str, Any]],
    now: dt.datetime,
) -> int | None:
    """Insert an iteration's attempts (``rows`` from :func:`_throw_rows`: infeasible ones, then
    the shown one) in one call and queue their events; returns the shown throw's id."""
    if not rows:
        return None
    for row in rows:
        row["run_id"] = run_id
        row["created_at"] = now
    ids = conn.execute(_INSERT_THROWS, rows).scalars().all()
    shown_id: int | None = None
    shown = it.shown
    for a, row, throw_id in zip(it.attempts, rows, ids, strict=True):
        if a is shown:
            shown_id = throw_id
            events.append(_event_row(participant_id, "throw_created", now, run_id, throw_id,
                                     iteration=row["iteration"], throw_kind=a.kind))
        else:
            events.append(_event_row(participant_id, "throw_rejected", now, run_id, throw_id,
                                     iteration=row["iteration"], throw_kind=a.kind,
                                     violation=a.violation))
    return shown_id


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


def _cleanup(paths: list[Path]) -> None:
    for p in paths:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


# ------------------------------------------------------------------------------------ join


def join(session: Session, slug: str, external_id: str | None, base_url: str) -> JoinOut:
    """Enrol a participant in study ``slug`` (or find the one with this external id)."""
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
                .where(Participant.study_id == study.id, Participant.external_id == external_id)
                .order_by(Participant.id)
            ).first()
            if existing is not None:
                known = existing.token  # read before the rollback expires it
                session.rollback()
                return JoinOut(token=known, url=f"{base_url}p/{known}")
        if not study.is_open:
            raise ProtocolError(409, f"study '{slug}' is closed")
        config = session.scalars(
            select(StudyConfigVersion)
            .where(StudyConfigVersion.study_id == study.id)
            .order_by(StudyConfigVersion.version.desc())
        ).first()
        if config is None:  # pragma: no cover - studies are made with a config
            raise ProtocolError(409, f"study '{slug}' has no configuration")
        params = study_params(config.id, config.toml)
        orders = [list(p) for p in permutations(params.conditions)]
        counts = dict(
            session.execute(
                select(Participant.order_key, func.count())
                .where(Participant.study_id == study.id)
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
            seq=study.participant_seq - 1,
            condition_order=order,
            order_key=",".join(order),
            target_index=used % len(params.targets),
            phase=Phase.consent.value,
        )
        session.add(participant)
        session.flush()
        _event(session, participant, "joined", external_id=external_id, order=order,
               target_index=participant.target_index, config_version=config.version)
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


def consent(session: Session, token: str) -> ParticipantState:
    """Record consent (idempotent: later calls return the state unchanged)."""
    participant = participant_by_token(session, token)
    if participant.phase != Phase.consent.value:
        return state(session, participant)
    session.rollback()
    begin_write(session)
    now = utcnow()
    if _set_phase(session, participant, Phase.consent.value, Phase.instructions.value,
                  consent_at=now):
        _event(session, participant, "consent", now=now)
    session.commit()
    return _refetch(session, token)


def _start_run(
    session: Session, ctx: Context, participant: Participant, index: int, expect: str
) -> None:
    """Compute a run's first throw, then (guarded) store the run and enter ``rating``."""
    params = load_config(session, participant.config_id)
    target = params.targets[participant.target_index]
    seed = params.run_seed(participant.seq * len(params.conditions) + index)
    condition = participant.condition_order[index]
    participant_id = participant.id
    session.rollback()
    it = ctx.engine.start(params.config, target, seed)
    written: list[Path] = []
    try:
        rows = _throw_rows(ctx, participant_id, index, it, 1, written)
        begin_write(session)
        if not _set_phase(session, participant, expect, Phase.rating.value, current_run=index):
            session.rollback()
            _cleanup(written)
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
        shown_id = _insert_throws(session.connection(), events, participant_id, run.id, it, rows,
                                  now)
        if events:
            session.connection().execute(_INSERT_EVENTS, events)
        if shown_id is None:
            _finish_run(session, participant, run, "infeasible", now)
        else:
            run.current_throw_id = shown_id
        session.commit()
    except BaseException:
        session.rollback()
        _cleanup(written)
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
        params = load_config(session, participant.config_id)
        answers = _check_answers(params, body.answers or {})
        session.rollback()
        begin_write(session)
        now = utcnow()
        code = params.completion_code or secrets.token_hex(4).upper()
        if _set_phase(session, participant, phase, Phase.done.value, completed_at=now,
                      completion_code=code, questionnaire=answers or None):
            _event(session, participant, "questionnaire", now=now, answers=answers)
            _event(session, participant, "completed", now=now)
        session.commit()
    elif phase == Phase.consent.value:
        session.rollback()
        raise ProtocolError(409, "consent first: POST /api/participants/{token}/consent")
    elif phase == Phase.rating.value:
        session.rollback()
        raise ProtocolError(409, "rate the current throw to go on")
    else:
        session.rollback()
        raise ProtocolError(409, "the session is complete")
    return _refetch(session, token)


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
    }[phase]


def _check_answers(params: StudyParams, answers: dict[str, Any]) -> dict[str, Any]:
    known = {q.id: q for q in params.questions}
    unknown = sorted(set(answers) - set(known))
    if unknown:
        raise ProtocolError(
            422, f"unknown question(s) {', '.join(unknown)}; questions: {', '.join(known)}"
        )
    clean: dict[str, Any] = {}
    for key, value in answers.items():
        q: QuestionOut = known[key]
        if value is None or value == "":
            continue
        if isinstance(value, str) and len(value) > 2000:
            raise ProtocolError(422, f"answer to '{key}' is longer than 2000 characters")
        if q.kind == "scale" and not (isinstance(value, int) and 1 <= value <= 5):
            raise ProtocolError(422, f"answer to '{key}' must be an integer from 1 to 5")
        if q.kind == "choice" and q.choices is not None and value not in q.choices:
            raise ProtocolError(
                422, f"answer to '{key}' must be one of: {', '.join(q.choices)}"
            )
        clean[key] = value
    return clean


# ---------------------------------------------------------------------------------- throws


@dataclass(frozen=True, slots=True)
class _Current:
    """What a request about one throw reads in one statement: the participant, the throw's run
    and the throw (``learner_state`` only for a rating)."""

    participant_id: int
    phase: str
    current_run: int | None
    condition_order: list[str]
    config_id: int
    config_sha256: str
    study_slug: str
    study_title: str
    run_id: int
    condition_index: int
    condition: str
    target_x: float
    target_y: float
    max_iterations: int
    version: int
    iterations: int
    status: str
    end_reason: str | None
    current_throw_id: int | None
    throw_id: int
    iteration: int
    theta: list[float]
    landing_x: float | None
    landing_y: float | None
    shown_at: dt.datetime | None
    rated_at: dt.datetime | None
    label: str | None
    learner_state: str | None = None

    def require_current(self) -> None:
        """409 unless this is the throw waiting for the participant's rating."""
        if (
            self.phase != Phase.rating.value
            or self.current_run != self.condition_index
            or self.current_throw_id != self.throw_id
        ):
            raise ProtocolError(409, f"throw {self.throw_id} is not the current throw")


_CURRENT_COLUMNS = (
    _P.c.id.label("participant_id"),
    _P.c.phase,
    _P.c.current_run,
    _P.c.condition_order,
    _P.c.config_id,
    _C.c.sha256.label("config_sha256"),
    _S.c.slug.label("study_slug"),
    _S.c.title.label("study_title"),
    _R.c.id.label("run_id"),
    _R.c.condition_index,
    _R.c.condition,
    _R.c.target_x,
    _R.c.target_y,
    _R.c.max_iterations,
    _R.c.version,
    _R.c.iterations,
    _R.c.status,
    _R.c.end_reason,
    _R.c.current_throw_id,
    _T.c.id.label("throw_id"),
    _T.c.iteration,
    _T.c.theta,
    _T.c.landing_x,
    _T.c.landing_y,
    _T.c.shown_at,
    _T.c.rated_at,
    _T.c.label,
)
_CURRENT_FROM = (
    _T.join(_R, _T.c.run_id == _R.c.id)
    .join(_P, _R.c.participant_id == _P.c.id)
    .join(_S, _S.c.id == _P.c.study_id)
    .join(_C, _C.c.id == _P.c.config_id)
)
_CURRENT_WHERE = (_T.c.id == bindparam("throw_id"), _P.c.token == bindparam("token"))
_SELECT_CURRENT = select(*_CURRENT_COLUMNS).select_from(_CURRENT_FROM).where(*_CURRENT_WHERE)
_SELECT_CURRENT_FOR_RATING = (
    select(*_CURRENT_COLUMNS, _R.c.learner_state).select_from(_CURRENT_FROM).where(*_CURRENT_WHERE)
)
_SELECT_EARLIER_RUNS = (
    select(_R.c.condition, _R.c.iterations, _R.c.status, _R.c.end_reason)
    .where(_R.c.participant_id == bindparam("participant_id"),
           _R.c.condition_index < bindparam("condition_index"))
    .order_by(_R.c.condition_index)
)
_SELECT_RECORDING = (
    select(_T.c.recording_path)
    .select_from(_T.join(_R, _T.c.run_id == _R.c.id).join(_P, _R.c.participant_id == _P.c.id))
    .where(*_CURRENT_WHERE)
)
_SELECT_LABEL = select(_T.c.label).where(_T.c.id == bindparam("throw_id"))
# The SET clauses come from the parameters' names; the WHERE parameters are named b_*.
_SHOW_THROW = update(_T).where(_T.c.id == bindparam("b_throw"), _T.c.shown_at.is_(None))
_RATE_THROW = update(_T).where(_T.c.id == bindparam("b_throw"), _T.c.rated_at.is_(None))
_REPLAY_THROW = (
    update(_T).where(_T.c.id == bindparam("b_throw")).values(replays=_T.c.replays + 1)
)
_UPDATE_RUN = update(_R).where(_R.c.id == bindparam("b_run"),
                               _R.c.version == bindparam("b_version"))
_TOUCH_PARTICIPANT = update(_P).where(_P.c.id == bindparam("b_participant"))
_MOVE_PARTICIPANT = _TOUCH_PARTICIPANT.where(_P.c.phase == bindparam("b_phase"))


def _params(session: Session, config_id: int, sha256: str) -> StudyParams:
    """The parsed configuration version ``config_id`` whose text has hash ``sha256``, without
    reading the text again once parsed (the hash is in the key: a database that reuses the id
    for another text, e.g. a test's fresh one, gets its own entry)."""
    key = (config_id, sha256)
    params = _PARAMS.get(key)
    if params is None:
        params = load_config(session, config_id)
        if len(_PARAMS) >= 256:
            _PARAMS.clear()
        _PARAMS[key] = params
    return params


_PARAMS: dict[tuple[int, str], StudyParams] = {}


def _current(session: Session, token: str, throw_id: int, *, rating: bool = False) -> _Current:
    """The participant holding ``token`` with their throw ``throw_id`` and its run; 404
    otherwise. Starts the session's transaction (a read: :func:`~server.db.begin_read`)."""
    if has_control_chars(token):  # never a token; PostgreSQL refuses a NUL in a query
        raise not_found("unknown participant token")
    begin_read(session)
    row = session.execute(
        _SELECT_CURRENT_FOR_RATING if rating else _SELECT_CURRENT,
        {"token": token, "throw_id": throw_id},
    ).first()
    if row is None:
        participant_by_token(session, token)  # 404 for an unknown token
        raise not_found(f"no throw {throw_id} for this participant")
    return _Current(**row._mapping)


def _earlier_runs(session: Session, cur: _Current) -> list[RunSummary]:
    """The runs before ``cur``'s (read while it is current). While run k is being rated, runs
    0..k-1 exist and are finished and no later one exists: a run is made only when the
    participant enters it from the phase before, and rating run k is what ends it."""
    if cur.condition_index == 0:
        return []
    rows = session.execute(
        _SELECT_EARLIER_RUNS,
        {"participant_id": cur.participant_id, "condition_index": cur.condition_index},
    )
    return [
        RunSummary(condition=r.condition, iterations=r.iterations, status=r.status,
                   end_reason=r.end_reason)
        for r in rows
    ]


def _state_after(
    cur: _Current,
    token: str,
    params: StudyParams,
    earlier: list[RunSummary],
    run: RunSummary,
    phase: Phase,
    throw: ThrowOut | None,
) -> ParticipantState:
    """The state after a write to ``cur``'s run, from what the request knows (no re-read)."""
    return _compose_state(
        params,
        phase,
        StudyOut(slug=cur.study_slug, title=cur.study_title),
        cur.condition_order,
        cur.condition_index if phase is Phase.rating else None,
        [*earlier, run],
        throw,
        None,
    )


def recording_path(session: Session, token: str, throw_id: int) -> str:
    """Where (relative to recordings/) a throw of the participant's is recorded (any of their
    throws, for replay); 404 if it is not theirs or has no recording. The read transaction
    ends here, so no database connection is held while the file is sent (that exhausted the
    pool under load)."""
    if has_control_chars(token):
        raise not_found("unknown participant token")
    try:
        begin_read(session)
        row = session.execute(_SELECT_RECORDING, {"token": token, "throw_id": throw_id}).first()
        if row is None:
            participant_by_token(session, token)  # 404 for an unknown token
            raise not_found(f"no throw {throw_id} for this participant")
    finally:
        session.rollback()
    if row.recording_path is None:
        raise not_found(f"throw {throw_id} has no recording")
    path: str = row.recording_path
    return path


def shown(session: Session, token: str, throw_id: int) -> ParticipantState:
    """The client played the throw to the end: rating is enabled (logged every time)."""
    cur = _current(session, token, throw_id)
    cur.require_current()
    params = _params(session, cur.config_id, cur.config_sha256)
    earlier = _earlier_runs(session, cur)
    session.rollback()
    begin_write(session)
    conn = session.connection()
    now = utcnow()
    first = conn.execute(
        _SHOW_THROW, {"b_throw": cur.throw_id, "shown_at": now}
    ).rowcount == 1
    conn.execute(_TOUCH_PARTICIPANT, {"b_participant": cur.participant_id,
                                      "last_activity_at": now})
    conn.execute(_INSERT_EVENTS, [_event_row(cur.participant_id, "shown", now, cur.run_id,
                                             cur.throw_id, first=first)])
    session.commit()
    if not first:  # shown before: it may have been rated since, so read what is current now
        return _refetch(session, token)
    # It was not shown until now, so not rated either: it is still the current throw and
    # nothing else of the participant has changed (only rating it moves them on).
    return _state_after(
        cur, token, params, earlier,
        RunSummary(condition=cur.condition, iterations=cur.iterations, status=cur.status,
                   end_reason=cur.end_reason),
        Phase.rating,
        _throw_out(params, token, cur.throw_id, cur.iteration, (cur.landing_x, cur.landing_y),
                   (cur.target_x, cur.target_y), shown=True),
    )


def replayed(session: Session, token: str, throw_id: int) -> ParticipantState:
    """The participant replayed the throw (logged)."""
    cur = _current(session, token, throw_id)
    cur.require_current()
    session.rollback()
    begin_write(session)
    conn = session.connection()
    now = utcnow()
    conn.execute(_REPLAY_THROW, {"b_throw": cur.throw_id})
    conn.execute(_TOUCH_PARTICIPANT, {"b_participant": cur.participant_id,
                                      "last_activity_at": now})
    conn.execute(_INSERT_EVENTS, [_event_row(cur.participant_id, "replayed", now, cur.run_id,
                                             cur.throw_id)])
    session.commit()
    return _refetch(session, token)


def _finish_run(
    session: Session, participant: Participant, run: Run, reason: str, now: dt.datetime
) -> None:
    run.status = "finished"
    run.end_reason = reason
    run.finished_at = now
    run.current_throw_id = None
    _event(session, participant, "run_finished", run=run, now=now, end_reason=reason,
           iterations=run.iterations)
    nxt = _phase_after_run(run.condition_index, len(participant.condition_order))
    if not _set_phase(session, participant, Phase.rating.value, nxt.value, current_run=None):
        raise ProtocolError(409, "participant moved on concurrently")


def _phase_after_run(condition_index: int, n_conditions: int) -> Phase:
    return Phase.break_ if condition_index + 1 < n_conditions else Phase.questionnaire


def rate(
    session: Session,
    ctx: Context,
    token: str,
    throw_id: int,
    body: RatingRequest,
    timings: dict[str, float] | None = None,
) -> ParticipantState:
    """Rate the current throw: update the learner, make the next throw, store all at once.

    ``timings`` (if given) receives where the time went, in ms: ``db_read``, the engine's parts
    (``learner``, ``rollout``, ``sim``, ``record``), ``files`` (writing the recording, before
    the write transaction), ``db_write`` (the write transaction with its commit) and ``state``
    (making the answer).

    One read (the participant, run and throw in one statement), the engine outside any
    transaction, the recordings written, then one write transaction: the conditional UPDATE of
    the throw first (the loser of a race stops there), the next throws, the run, the
    participant and the events. The answer is made from what this request read and wrote: the
    won UPDATE proves the throw was still the current one, and only rating it changes the
    participant's runs or phase.
    """
    t0 = time.perf_counter()
    timings = timings if timings is not None else {}
    cur = _current(session, token, throw_id, rating=True)
    params = _params(session, cur.config_id, cur.config_sha256)
    allowed = [lab.value for lab in params.labels(cur.condition)]
    if body.label not in allowed:
        raise ProtocolError(
            422,
            f"label '{body.label}' is not allowed in the {cur.condition} condition; "
            f"allowed labels: {', '.join(allowed)}",
        )
    if cur.rated_at is not None:
        return _repeat(session, token, cur.throw_id, cur.label, body.label)
    cur.require_current()
    if cur.shown_at is None:
        raise ProtocolError(
            409, f"throw {cur.throw_id} has not been shown yet: report it shown when it has played"
        )
    earlier = _earlier_runs(session, cur)
    session.rollback()
    reward = params.reward(cur.condition, body.label)
    iteration = cur.iteration
    success = params.ends_run(cur.condition, body.label)
    last = iteration >= cur.max_iterations
    assert cur.learner_state is not None
    timings["db_read"] = _ms(t0)

    it = ctx.engine.step(params.config, (cur.target_x, cur.target_y), cur.learner_state,
                         list(cur.theta), reward, propose=not (success or last))
    timings.update(it.timings)

    written: list[Path] = []
    try:
        rows = [] if success or last else _throw_rows(
            ctx, cur.participant_id, cur.condition_index, it, iteration + 1, written, timings)
        t1 = time.perf_counter()
        begin_write(session)
        conn = session.connection()
        now = utcnow()
        won = conn.execute(
            _RATE_THROW,
            {
                "b_throw": cur.throw_id,
                "rated_at": now,
                "label": body.label,
                "reward": reward,
                "response_time_ms": body.response_time_ms,
                "server_response_ms": (now - cur.shown_at).total_seconds() * 1000.0,
            },
        ).rowcount == 1
        if not won:
            session.rollback()
            _cleanup(written)
            label = session.scalar(_SELECT_LABEL, {"throw_id": cur.throw_id})
            return _repeat(session, token, cur.throw_id, label, body.label)
        pid, run_id = cur.participant_id, cur.run_id
        events = [_event_row(pid, "rated", now, run_id, cur.throw_id, label=body.label,
                             reward=reward, iteration=iteration,
                             response_time_ms=body.response_time_ms)]
        next_id: int | None = None
        reason: str | None = None
        if success:
            reason = "success"
        elif last:
            reason = "max_iterations"
        else:
            next_id = _insert_throws(conn, events, pid, run_id, it, rows, now)
            if next_id is None:
                reason = "infeasible"
        run_values: dict[str, Any] = {
            "b_run": run_id,
            "b_version": cur.version,
            "version": cur.version + 1,
            "iterations": iteration,
            "learner_state": it.learner_state,
            "current_throw_id": next_id,
        }
        phase = Phase.rating
        if reason is not None:
            run_values.update(status="finished", end_reason=reason, finished_at=now)
            if success:
                run_values["first_success_iteration"] = iteration
            events.append(_event_row(pid, "run_finished", now, run_id, end_reason=reason,
                                     iterations=iteration))
            phase = _phase_after_run(cur.condition_index, len(cur.condition_order))
            events.append(_event_row(pid, "phase", now, previous=Phase.rating.value,
                                     phase=phase.value))
        if conn.execute(_UPDATE_RUN, run_values).rowcount != 1:  # pragma: no cover
            # the throw guard above already serialises the ratings of a run
            raise ProtocolError(409, "the run changed concurrently; fetch the state again")
        if reason is None:
            conn.execute(_TOUCH_PARTICIPANT, {"b_participant": pid, "last_activity_at": now})
        elif conn.execute(
            _MOVE_PARTICIPANT,
            {"b_participant": pid, "b_phase": Phase.rating.value, "phase": phase.value,
             "current_run": None, "last_activity_at": now},
        ).rowcount != 1:  # pragma: no cover - as above
            raise ProtocolError(409, "participant moved on concurrently")
        conn.execute(_INSERT_EVENTS, events)
        session.commit()
    except BaseException:
        session.rollback()
        _cleanup(written)
        raise
    timings["db_write"] = _ms(t1)
    t2 = time.perf_counter()
    throw_out: ThrowOut | None = None
    if next_id is not None:
        shown_row = rows[-1]
        throw_out = _throw_out(params, token, next_id, iteration + 1,
                               (shown_row["landing_x"], shown_row["landing_y"]),
                               (cur.target_x, cur.target_y), shown=False)
    run = RunSummary(condition=cur.condition, iterations=iteration,
                     status="finished" if reason is not None else cur.status,
                     end_reason=reason if reason is not None else cur.end_reason)
    out = _state_after(cur, token, params, earlier, run, phase, throw_out)
    timings["state"] = _ms(t2)
    return out


def _repeat(
    session: Session, token: str, throw_id: int, stored: str | None, label: str
) -> ParticipantState:
    """A rating of a throw that is already rated: the current state if it is the same label."""
    if stored == label:
        return _refetch(session, token)
    session.rollback()
    raise ProtocolError(
        409, f"throw {throw_id} was already rated '{stored}'; a throw is rated once"
    )


__all__ = [
    "Context",
    "ProtocolError",
    "advance",
    "build_state",
    "consent",
    "join",
    "participant_by_token",
    "participant_state",
    "rate",
    "recording_path",
    "replayed",
    "shown",
    "state",
]
