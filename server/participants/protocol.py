"""The participant protocol on top of the database: joining, the phases, the state.

consent → instructions → rating (condition 1) → break → rating (condition 2) → questionnaire →
done. Every function here takes a :class:`~sqlalchemy.orm.Session` whose transaction it ends
(commit or rollback) and returns the participant's :class:`~server.core.schemas.ParticipantState` or
raises :class:`ProtocolError` (turned into a JSON error with its status by the API).

The requests about one throw (shown, replayed, rated, its recording fetched) are in
:mod:`server.participants.throws`, written with SQLAlchemy Core; this module has the phases (join,
consent, ``next``, the questionnaire, a run's start). What both share has a module per concept:
the errors (:mod:`~server.participants.errors`), the request context and lookups
(:mod:`~server.participants.context`), the participant's state
(:mod:`~server.participants.state`), the throws' rows (:mod:`~server.participants.throw_rows`),
their recordings on disk (:mod:`~server.participants.recording_files`) and the event log
(:mod:`~server.participants.events`).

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

import datetime as dt
import secrets
from itertools import permutations
from pathlib import Path
from typing import Any

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from server.core.db import begin_write
from server.core.models import (
    Event,
    Participant,
    Run,
    Study,
    StudyConfigVersion,
    utcnow,
)
from server.core.schemas import (
    ClientContext,
    JoinOut,
    NextRequest,
    PageEventRequest,
    ParticipantState,
    Phase,
)
from server.core.studyconfig import StudyParams, study_params
from server.participants import enrolment
from server.participants.answers import answer_problem
from server.participants.context import Context, load_study_params, participant_by_token
from server.participants.errors import ProtocolError, has_control_chars, not_found
from server.participants.events import INSERT_EVENTS
from server.participants.recording_files import cleanup
from server.participants.robot_queue import queue
from server.participants.state import refetch, state
from server.participants.throw_rows import insert_throws, throw_rows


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
    "advance",
    "check_join",
    "consent",
    "decline",
    "join",
    "page_event",
    "phase_after_run",
]
