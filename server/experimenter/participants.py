"""The experimenter's decisions about participants: test participants (Preview), exclusion and
withdrawal (erasure).

- A **test participant** (a Preview, ``bots --test``, or one marked so later: :func:`mark_test`)
  goes through the real protocol but is flagged ``is_test``: not counted
  in counterbalancing or the quota, listed apart on the dashboard, and left out of results and
  export unless asked for.
- An **excluded** participant is kept with a reason and left out of results (not of the export,
  where ``excluded`` and ``exclusion_reason`` are columns).
- A **withdrawn** participant's data are erased: their throws, ratings, learner states (runs),
  events (which hold the questionnaire answers, the client context and the external id), their
  recordings (on disk or in the database), and every personal column of their row (external
  id, answers, completion code, times). What stays is a stub row (id, seq, condition order,
  target, the test flag) and one ``withdrawn`` event without personal data, so the study's
  counts stay explainable; the old participant link stops working (the token is replaced).
"""

from __future__ import annotations

import logging
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import delete, null, select
from sqlalchemy.orm import Session

from server.core.db import begin_write
from server.core.models import Event, Participant, Run, Throw, utcnow
from server.core.recordings_store import erase_blobs
from server.core.schemas import JoinOut
from server.experimenter.dashboard import DashboardError
from server.participants import protocol
from server.participants.errors import ProtocolError

log = logging.getLogger(__name__)

KEPT_AFTER_WITHDRAWAL = frozenset({
    "id", "study_id", "config_id", "token", "seq", "condition_order", "order_key",
    "target_index", "phase", "created_at", "last_activity_at", "is_test", "withdrawn_at",
})
"""The participant columns a withdrawal keeps (``token``, ``phase`` and the times are replaced);
every other (nullable) column is set to NULL, so a column added later is erased without a
change here; a test checks that no column outside this set keeps a value."""


class ExclusionIn(BaseModel):
    """Body of ``PUT /api/admin/participants/{id}/exclusion``."""

    model_config = ConfigDict(extra="forbid")

    reason: str = Field(min_length=1, max_length=2000, pattern=r"\S",
                        description="Why the participant is excluded (kept with the flag).")


class WithdrawalOut(BaseModel):
    """What a withdrawal erased."""

    participant_id: int
    runs: int
    throws: int
    events: int
    recordings: int = Field(description="Recordings deleted (files on disk, or rows in the "
                            "database with THROWLAB_RECORDINGS_STORE=database).")


@dataclass(frozen=True)
class _Erased:
    runs: int
    throws: int
    events: int
    recording_paths: list[str]
    recording_blobs: int  # recordings kept in the database (THROWLAB_RECORDINGS_STORE)


def preview(session: Session, slug: str, base_url: str) -> JoinOut:
    """A new test participant of study ``slug`` (open or closed): their link."""
    try:
        return protocol.join(session, slug, None, base_url, is_test=True)
    except ProtocolError as exc:
        raise DashboardError(exc.status, exc.detail) from None


def _participant(session: Session, participant_id: int) -> Participant:
    p = session.get(Participant, participant_id)
    if p is None:
        raise DashboardError(404, f"no participant {participant_id}")
    if p.withdrawn_at is not None:
        raise DashboardError(409, f"participant {participant_id} was withdrawn: nothing of "
                                  "theirs is left to change")
    return p


def exclude(session: Session, participant_id: int, reason: str) -> None:
    """Flag a participant excluded with ``reason`` (again: the reason is replaced)."""
    begin_write(session)
    try:
        p = _participant(session, participant_id)
        now = utcnow()
        p.excluded_at = p.excluded_at or now
        p.exclusion_reason = reason.strip()
        session.add(Event(participant_id=p.id, kind="excluded", server_time=now,
                          data={"reason": p.exclusion_reason}))
        session.commit()
    except BaseException:
        session.rollback()
        raise


def include(session: Session, participant_id: int) -> None:
    """Lift a participant's exclusion."""
    begin_write(session)
    try:
        p = _participant(session, participant_id)
        if p.excluded_at is not None:
            p.excluded_at = None
            p.exclusion_reason = None
            session.add(Event(participant_id=p.id, kind="included", server_time=utcnow()))
        session.commit()
    except BaseException:
        session.rollback()
        raise


def mark_test(session: Session, participant_id: int, is_test: bool) -> None:
    """Mark a participant as a test participant (or back): from then on counted (or not) like one
    in counterbalancing, the quota, the results and the export. Each change is a ``marked_test``
    event with the new value; marking what is already so changes nothing."""
    begin_write(session)
    try:
        p = _participant(session, participant_id)
        if p.is_test != is_test:
            p.is_test = is_test
            session.add(Event(participant_id=p.id, kind="marked_test", server_time=utcnow(),
                              data={"test": is_test}))
        session.commit()
    except BaseException:
        session.rollback()
        raise


def _erase_rows(session: Session, p: Participant) -> _Erased:
    run_ids = list(session.scalars(select(Run.id).where(Run.participant_id == p.id)))
    paths: list[str] = []
    n_throws = 0
    if run_ids:
        rows = session.execute(select(Throw.id, Throw.recording_path)
                               .where(Throw.run_id.in_(run_ids))).all()
        n_throws = len(rows)
        paths = [path for _, path in rows if path]
    n_events = session.execute(delete(Event).where(Event.participant_id == p.id)
                               ).rowcount  # type: ignore[attr-defined]
    if run_ids:
        session.execute(delete(Throw).where(Throw.run_id.in_(run_ids)))
        session.execute(delete(Run).where(Run.id.in_(run_ids)))
    blobs = erase_blobs(session, p.id)
    return _Erased(len(run_ids), n_throws, int(n_events or 0), paths, blobs)


def _erase_files(recordings_dir: Path, participant_id: int, paths: list[str]) -> int:
    """Delete the participant's recordings (and their folder); how many files went."""
    root = recordings_dir.resolve()
    deleted = 0
    for rel in paths:
        path = (root / rel).resolve()
        if path.is_relative_to(root) and path.is_file():
            path.unlink()
            deleted += 1
    folder = root / f"p{participant_id}"
    if folder.is_dir():
        deleted += sum(1 for f in folder.rglob("*") if f.is_file())
        shutil.rmtree(folder)
    return deleted


def withdraw(session: Session, participant_id: int, recordings_dir: Path) -> WithdrawalOut:
    """Erase a participant's data and keep a stub with one ``withdrawn`` event (see the module).

    The rows go in one transaction; the recordings after it has committed (a failed erase leaves
    nothing half-deleted in the database). On SQLite the deleted pages are overwritten
    (``secure_delete``) and the write-ahead log is checkpointed, so the erased values do not
    linger in the database files either.
    """
    begin_write(session)
    sqlite = session.get_bind().dialect.name == "sqlite"
    try:
        if sqlite:
            session.connection().exec_driver_sql("PRAGMA secure_delete = ON")
        p = _participant(session, participant_id)
        previous_phase = p.phase
        erased = _erase_rows(session, p)
        now = utcnow()
        for column in Participant.__table__.columns:
            if column.nullable and column.name not in KEPT_AFTER_WITHDRAWAL:
                setattr(p, column.key, null())  # SQL NULL, also for JSON columns
        p.token = secrets.token_urlsafe(32)  # the old link stops working
        p.phase = "withdrawn"
        p.created_at = now
        p.last_activity_at = now
        p.withdrawn_at = now
        session.add(Event(participant_id=p.id, kind="withdrawn", server_time=now,
                          data={"phase": previous_phase, "seq": p.seq, "test": p.is_test}))
        session.commit()
    except BaseException:
        session.rollback()
        raise
    if sqlite:
        with session.get_bind().connect() as conn:  # type: ignore[union-attr]
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    files = _erase_files(recordings_dir, participant_id, erased.recording_paths) \
        + erased.recording_blobs
    log.info("participant %d withdrawn: %d runs, %d throws, %d events, %d recordings erased",
             participant_id, erased.runs, erased.throws, erased.events, files)
    return WithdrawalOut(participant_id=participant_id, runs=erased.runs, throws=erased.throws,
                         events=erased.events, recordings=files)


__all__ = [
    "KEPT_AFTER_WITHDRAWAL",
    "ExclusionIn",
    "WithdrawalOut",
    "exclude",
    "include",
    "mark_test",
    "preview",
    "withdraw",
]
