"""The requests about one throw, the hot path: reported shown, replayed, rated, its recording
fetched.

A bot or a person reports a throw shown and rates it every few seconds, and fetches its recording
before that; here the ORM's unit of work cost more than the statements themselves, so these
requests are written with SQLAlchemy Core statements built once, at import (the phases, which
happen a few times per participant, stay with the ORM in :mod:`server.participants.protocol`).
Like the functions there, each takes a :class:`~sqlalchemy.orm.Session` whose transaction it ends
(commit or rollback) and returns the participant's :class:`~server.core.schemas.ParticipantState`
or raises :class:`~server.participants.errors.ProtocolError`.

- **One joined read.** The participant (with their study and the hash of their configuration),
  the throw's run and the throw are read in one statement (:data:`_SELECT_CURRENT`; for a rating
  with the run's learner state), in a read transaction of :func:`~server.core.db.begin_read` (on
  PostgreSQL in autocommit: no BEGIN/ROLLBACK, so psycopg keeps its prepared statements); the
  runs before the current one are read only from the second run on. The parsed configuration is
  cached by id and hash.
- **Ratings.** A rating is accepted only for the current throw of the current run, after the
  client reported it shown. It is written with ``UPDATE throws ... WHERE id = :id AND rated_at IS
  NULL``: of two clients rating one throw at once (threads, workers or hosts) exactly one
  updates; the other sees 0 rows and answers like a repeat (same label: the current state;
  another label: 409). The rating, the learner state, the next throw and the events are committed
  in one transaction before the answer.
- **Five statements at most in one write transaction.** The learner step runs outside any
  transaction and the new recordings are written before the write transaction too, so an SQLite
  writer holds the write lock only for the statements: the conditional UPDATE of the throw first
  (the loser of a race stops there), the next throws in one insert call (one statement on
  PostgreSQL, one a row on SQLite), one update of the run, one of the participant, the events in
  one insert. (A throw reported shown or replayed: its update, the participant's, the event.)
- **The answer without a re-read.** The answer is made from what the request read and wrote,
  not read back: a won conditional UPDATE proves the throw was still the current one, and only
  rating it changes a participant's runs or phase. (A repeat, or a lost race, answers with a
  fresh read.)

``tests/server/bench_protocol.py`` measures this in-process against the ORM version (the figures
are in the README's "Scale" paragraph and ``docs/server-measurements.md``).
"""

from __future__ import annotations

import datetime as dt
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import bindparam, select, update
from sqlalchemy.orm import Session

from server.core.db import begin_read, begin_write
from server.core.faults import RATING_AFTER_COMMIT, RATING_BEFORE_COMMIT, pause_point
from server.core.models import PARTICIPANTS as _P
from server.core.models import RUNS as _R
from server.core.models import STUDIES as _S
from server.core.models import STUDY_CONFIGS as _C
from server.core.models import THROWS as _T
from server.core.models import utcnow
from server.core.schemas import (
    ParticipantState,
    Phase,
    RatingRequest,
    RobotStatus,
    RunSummary,
    StudyOut,
    ThrowOut,
)
from server.core.studyconfig import StudyParams
from server.participants import robot
from server.participants.context import Context, load_study_params, participant_by_token
from server.participants.errors import ProtocolError, has_control_chars, not_found
from server.participants.events import INSERT_EVENTS, event_row
from server.participants.protocol import phase_after_run
from server.participants.recording_files import cleanup
from server.participants.robot_queue import queue
from server.participants.state import compose_state, compose_throw, refetch
from server.participants.throw_rows import elapsed_ms, insert_throws, throw_rows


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
        params = load_study_params(session, config_id)
        if len(_PARAMS) >= 256:
            _PARAMS.clear()
        _PARAMS[key] = params
    return params


_PARAMS: dict[tuple[int, str], StudyParams] = {}


def _current(session: Session, token: str, throw_id: int, *, rating: bool = False) -> _Current:
    """The participant holding ``token`` with their throw ``throw_id`` and its run; 404
    otherwise. Starts the session's transaction (a read: :func:`~server.core.db.begin_read`)."""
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
    params: StudyParams,
    earlier: list[RunSummary],
    run: RunSummary,
    phase: Phase,
    throw: ThrowOut | None,
) -> ParticipantState:
    """The state after a write to ``cur``'s run, from what the request knows (no re-read)."""
    return compose_state(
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
    if robot.is_external(params.config):  # the robot, not the page, says when it was shown
        status = robot.participant_status(session, cur.throw_id)
        session.rollback()
        if status is not RobotStatus.executed:
            raise ProtocolError(409, f"throw {cur.throw_id} is with the robot ({status}); its "
                                "rating opens when the robot bridge reports it executed")
        return refetch(session, token)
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
    conn.execute(INSERT_EVENTS, [event_row(cur.participant_id, "shown", now, cur.run_id,
                                           cur.throw_id, first=first)])
    session.commit()
    if not first:  # shown before: it may have been rated since, so read what is current now
        return refetch(session, token)
    # It was not shown until now, so not rated either: it is still the current throw and
    # nothing else of the participant has changed (only rating it moves them on).
    return _state_after(
        cur, params, earlier,
        RunSummary(condition=cur.condition, iterations=cur.iterations, status=cur.status,
                   end_reason=cur.end_reason),
        Phase.rating,
        compose_throw(params, token, cur.throw_id, cur.iteration, (cur.landing_x, cur.landing_y),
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
    conn.execute(INSERT_EVENTS, [event_row(cur.participant_id, "replayed", now, cur.run_id,
                                           cur.throw_id)])
    session.commit()
    return refetch(session, token)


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
    external = robot.is_external(params.config)
    timings["db_read"] = elapsed_ms(t0)

    it = ctx.engine.step(params.config, (cur.target_x, cur.target_y), cur.learner_state,
                         list(cur.theta), reward, propose=not (success or last))
    timings.update(it.timings)

    written: list[Path] = []
    try:
        rows = [] if success or last else throw_rows(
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
            cleanup(written)
            label = session.scalar(_SELECT_LABEL, {"throw_id": cur.throw_id})
            return _repeat(session, token, cur.throw_id, label, body.label)
        pid, run_id = cur.participant_id, cur.run_id
        events = [event_row(pid, "rated", now, run_id, cur.throw_id, label=body.label,
                            reward=reward, iteration=iteration,
                            response_time_ms=body.response_time_ms)]
        next_id: int | None = None
        reason: str | None = None
        if success:
            reason = "success"
        elif last:
            reason = "max_iterations"
        else:
            next_id = insert_throws(conn, events, pid, run_id, it, rows, now)
            if next_id is None:
                reason = "infeasible"
            elif external:
                queue(conn, events, pid, run_id, next_id, now)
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
            events.append(event_row(pid, "run_finished", now, run_id, end_reason=reason,
                                     iterations=iteration))
            phase = phase_after_run(cur.condition_index, len(cur.condition_order))
            events.append(event_row(pid, "phase", now, previous=Phase.rating.value,
                                     phase=phase.value))
        if conn.execute(_UPDATE_RUN, run_values).rowcount != 1:
            # the throw guard above already serialises the ratings of a run: only another kind
            # of write to the run meanwhile gets here (test_rating_transaction.py injects one)
            raise ProtocolError(409, "the run changed concurrently; fetch the state again")
        if reason is None:
            conn.execute(_TOUCH_PARTICIPANT, {"b_participant": pid, "last_activity_at": now})
        elif conn.execute(
            _MOVE_PARTICIPANT,
            {"b_participant": pid, "b_phase": Phase.rating.value, "phase": phase.value,
             "current_run": None, "last_activity_at": now},
        ).rowcount != 1:  # as above: the participant's phase changed meanwhile
            raise ProtocolError(409, "participant moved on concurrently")
        conn.execute(INSERT_EVENTS, events)
        pause_point(ctx.test_pause_dir, RATING_BEFORE_COMMIT, str(cur.throw_id))
        session.commit()
    except BaseException:
        session.rollback()
        cleanup(written)
        raise
    timings["db_write"] = elapsed_ms(t1)
    pause_point(ctx.test_pause_dir, RATING_AFTER_COMMIT, str(cur.throw_id))
    t2 = time.perf_counter()
    throw_out: ThrowOut | None = None
    if next_id is not None:
        shown_row = rows[-1]
        throw_out = compose_throw(params, token, next_id, iteration + 1,
                                  (shown_row["landing_x"], shown_row["landing_y"]),
                                  (cur.target_x, cur.target_y), shown=False,
                                  robot=RobotStatus.waiting if external else None)
    run = RunSummary(condition=cur.condition, iterations=iteration,
                     status="finished" if reason is not None else cur.status,
                     end_reason=reason if reason is not None else cur.end_reason)
    out = _state_after(cur, params, earlier, run, phase, throw_out)
    timings["state"] = elapsed_ms(t2)
    return out


def _repeat(
    session: Session, token: str, throw_id: int, stored: str | None, label: str
) -> ParticipantState:
    """A rating of a throw that is already rated: the current state if it is the same label."""
    if stored == label:
        return refetch(session, token)
    session.rollback()
    raise ProtocolError(
        409, f"throw {throw_id} was already rated '{stored}'; a throw is rated once"
    )


__all__ = [
    "rate",
    "recording_path",
    "replayed",
    "shown",
]
