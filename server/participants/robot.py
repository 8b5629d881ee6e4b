"""The ``external`` executor: throws queued for a robot bridge, handed out under leases,
reported executed or aborted, and resumed by the experimenter.

With ``[throw] executor = "external"`` a run's shown throw (chosen, simulated and recorded by the
engine as always, within the ``[robot]`` limits: :class:`study.thrower.ThrowerSettings`) gets a
``robot_throws`` row in the same transaction that stores it (:func:`queue`). Then:

- **Hand-out** (:func:`claim`, ``GET /api/robot/next``): the oldest throw that is queued, or
  leased under a lease that has expired, is rolled out at ``[throw] dt``
  (:class:`study.trajectory.TrajectoryPlanner`), checked against the limits once more, and taken
  with a conditional ``UPDATE … WHERE status …``: of two bridges asking at once exactly one gets
  it, and a throw is handed out once per lease. A bridge that disappears loses its lease after
  ``[robot] lease_seconds`` and the next bridge gets the same throw under a new lease. A
  trajectory that leaves the limits is never handed out: its throw is marked aborted with the
  limit it broke (the run pauses), which the thrower's own check should make impossible.
- **Report** (:func:`report`, ``POST /api/robot/throws/{id}/executed``): only under the throw's
  current lease, once. ``executed`` stores the measured landing (if any) and sets the throw's
  ``shown_at``, which opens its rating on the participant page; ``aborted`` pauses the run.
- **Resume** (:func:`resume`, the dashboard): an aborted throw goes back to the queue, the same
  throw with the same θ; nothing of the run is lost.

Every step is logged in the event log (``robot_queued``, ``robot_handed_out``,
``robot_executed``, ``robot_aborted``, ``robot_refused``, ``robot_resumed``).
"""

from __future__ import annotations

import datetime as dt
import hmac
import secrets
from dataclasses import dataclass
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from server.core.db import begin_read, begin_write
from server.core.models import PARTICIPANTS as _P
from server.core.models import ROBOT_THROWS as _RT
from server.core.models import RUNS as _R
from server.core.models import STUDIES as _S
from server.core.models import THROWS as _T
from server.core.models import utcnow
from server.core.schemas import (
    JointTrajectoryOut,
    RobotReportOut,
    RobotReportRequest,
    RobotStatus,
    RobotThrowOut,
)
from server.participants.context import load_study_params
from server.participants.errors import ProtocolError
from server.participants.events import INSERT_EVENTS, event_row
from server.participants.state import ROBOT_STATUS
from study.config import StudyConfig
from study.trajectory import TrajectoryPlanner, UnsafeTrajectoryError

CLAIM_BATCH = 8
"""Candidates read per hand-out attempt (more than one: another bridge may win the first)."""


def is_external(config: StudyConfig) -> bool:
    """Whether a study's throws go to the robot bridge."""
    return config.throw.executor == "external"


_PLANNERS: dict[str, TrajectoryPlanner] = {}


def planner(config: StudyConfig) -> TrajectoryPlanner:
    """The (cached) trajectory planner of a configuration."""
    key = config.model_dump_json()
    found = _PLANNERS.get(key)
    if found is None:
        if len(_PLANNERS) >= 16:
            _PLANNERS.clear()
        found = _PLANNERS[key] = TrajectoryPlanner(config)
    return found


@dataclass(frozen=True)
class _Candidate:
    throw_id: int
    run_id: int
    participant_id: int
    config_id: int
    iteration: int
    theta: list[float]
    target_x: float
    target_y: float


def _available(now: dt.datetime) -> Any:
    """Queued, or leased under an expired lease."""
    return or_(_RT.c.status == "queued",
               and_(_RT.c.status == "leased", _RT.c.lease_expires_at < now))


def claim(session: Session, now: dt.datetime | None = None) -> RobotThrowOut | None:
    """Hand out the oldest available throw under a new lease, or ``None`` if there is none."""
    now = now or utcnow()
    begin_read(session)
    try:
        rows = session.execute(
            select(_RT.c.throw_id, _RT.c.run_id, _R.c.participant_id, _P.c.config_id,
                   _T.c.iteration, _T.c.theta, _R.c.target_x, _R.c.target_y)
            .select_from(_RT.join(_T, _T.c.id == _RT.c.throw_id)
                         .join(_R, _R.c.id == _RT.c.run_id)
                         .join(_P, _P.c.id == _R.c.participant_id))
            .where(_available(now)).order_by(_RT.c.throw_id).limit(CLAIM_BATCH)
        ).all()
        candidates = [_Candidate(**row._mapping) for row in rows]
        configs = {c.config_id: load_study_params(session, c.config_id).config
                   for c in candidates}
    finally:
        session.rollback()
    for cand in candidates:
        config = configs[cand.config_id]
        try:
            trajectory = planner(config).safe(cand.theta)
        except (UnsafeTrajectoryError, ValueError) as exc:
            _refuse(session, cand, str(exc), now)
            continue
        lease = secrets.token_urlsafe(24)
        expires = now + dt.timedelta(seconds=config.robot.lease_seconds)
        begin_write(session)
        conn = session.connection()
        won = conn.execute(
            update(_RT).where(_RT.c.throw_id == cand.throw_id, _available(now))
            .values(status="leased", lease=lease, lease_expires_at=expires,
                    handed_out=_RT.c.handed_out + 1)
        ).rowcount == 1
        if not won:  # another bridge took it first
            session.rollback()
            continue
        conn.execute(INSERT_EVENTS, [event_row(cand.participant_id, "robot_handed_out", now,
                                               cand.run_id, cand.throw_id,
                                               lease_expires_at=expires.isoformat())])
        session.commit()
        return RobotThrowOut(
            throw_id=cand.throw_id, run_id=cand.run_id, iteration=cand.iteration, lease=lease,
            lease_expires_at=expires.isoformat(), lease_seconds=config.robot.lease_seconds,
            theta=list(cand.theta), target=(cand.target_x, cand.target_y),
            scene="real" if config.targets.preset == "real" else "sim",
            trajectory=JointTrajectoryOut.model_validate(trajectory.to_message()),
        )
    return None


def _refuse(session: Session, cand: _Candidate, why: str, now: dt.datetime) -> None:
    """Never hand out ``cand``: mark it aborted with the reason (its run pauses)."""
    begin_write(session)
    conn = session.connection()
    if conn.execute(update(_RT).where(_RT.c.throw_id == cand.throw_id, _available(now))
                    .values(status="aborted", lease=None, lease_expires_at=None,
                            abort_reason=f"refused by the server: {why}")).rowcount == 1:
        conn.execute(INSERT_EVENTS, [event_row(cand.participant_id, "robot_refused", now,
                                               cand.run_id, cand.throw_id, reason=why)])
    session.commit()


def report(session: Session, throw_id: int, body: RobotReportRequest,
           now: dt.datetime | None = None) -> RobotReportOut:
    """A bridge's report on a throw it was handed: executed (with the measured landing, if
    any) or aborted. 404 for a throw never queued for the robot; 409 for a lease that is not
    the throw's current one (stale: handed out again, or resumed) and for a second report."""
    now = now or utcnow()
    begin_read(session)
    try:
        row = session.execute(
            select(_RT.c.status, _RT.c.lease, _RT.c.run_id, _R.c.participant_id)
            .select_from(_RT.join(_R, _R.c.id == _RT.c.run_id))
            .where(_RT.c.throw_id == throw_id)
        ).first()
    finally:
        session.rollback()
    if row is None:
        raise ProtocolError(404, f"no throw {throw_id} was queued for the robot")
    if row.lease is None or not hmac.compare_digest(row.lease.encode(), body.lease.encode()):
        raise ProtocolError(409, f"stale lease: throw {throw_id} is not held under this lease "
                            "(it expired and the throw was handed out again, or the run was "
                            "resumed); this report changes nothing")
    if row.status != "leased":
        raise ProtocolError(409, f"throw {throw_id} was already reported {row.status}; "
                            "a throw is reported once")
    aborted = body.aborted is not None
    values: dict[str, Any] = {"status": "aborted" if aborted else "executed"}
    if aborted:
        values.update(abort_reason=body.aborted, lease_expires_at=None)
    else:
        values.update(executed_at=now)
        if body.landing is not None:
            values.update(measured_landing_x=body.landing[0], measured_landing_y=body.landing[1])
    begin_write(session)
    try:
        conn = session.connection()
        won = conn.execute(
            update(_RT).where(_RT.c.throw_id == throw_id, _RT.c.lease == body.lease,
                              _RT.c.status == "leased").values(**values)
        ).rowcount == 1
        if not won:
            raise ProtocolError(409, f"throw {throw_id} was reported concurrently; "
                                "a throw is reported once")
        if aborted:
            event = event_row(row.participant_id, "robot_aborted", now, row.run_id, throw_id,
                              reason=body.aborted)
        else:  # the robot threw it: the participant has seen it, the rating opens
            conn.execute(update(_T).where(_T.c.id == throw_id, _T.c.shown_at.is_(None))
                         .values(shown_at=now))
            event = event_row(row.participant_id, "robot_executed", now, row.run_id, throw_id,
                              landing=list(body.landing) if body.landing else None)
        conn.execute(INSERT_EVENTS, [event])
        session.commit()
    except BaseException:
        session.rollback()
        raise
    return RobotReportOut(throw_id=throw_id, status=str(values["status"]))


def resume(session: Session, run_id: int, now: dt.datetime | None = None) -> int:
    """Put a paused run's aborted throw back in the queue (the same throw, nothing lost);
    returns its id. 404 for an unknown run, 409 unless the run is paused."""
    now = now or utcnow()
    begin_write(session)
    try:
        run = session.execute(select(_R.c.participant_id, _R.c.current_throw_id)
                              .where(_R.c.id == run_id)).first()
        if run is None:
            raise ProtocolError(404, f"unknown run {run_id}")
        throw_id = run.current_throw_id
        resumed = throw_id is not None and session.connection().execute(
            update(_RT).where(_RT.c.throw_id == throw_id, _RT.c.status == "aborted")
            .values(status="queued", lease=None, lease_expires_at=None)
        ).rowcount == 1
        if not resumed:
            raise ProtocolError(409, f"run {run_id} is not paused: only a run whose robot "
                                "throw was aborted can be resumed")
        session.connection().execute(INSERT_EVENTS, [event_row(run.participant_id,
                                                               "robot_resumed", now, run_id,
                                                               throw_id)])
        session.commit()
    except BaseException:
        session.rollback()
        raise
    assert throw_id is not None
    return int(throw_id)


def participant_status(session: Session, throw_id: int) -> RobotStatus | None:
    """Where a throw stands with the robot, for the participant (``None``: not a robot throw)."""
    status = session.scalar(select(_RT.c.status).where(_RT.c.throw_id == throw_id))
    return None if status is None else ROBOT_STATUS[status]


def paused_runs(session: Session, study_slug: str | None = None) -> list[dict[str, Any]]:
    """The runs waiting for the experimenter (of one study, or all): their aborted throw and
    its reason."""
    query = (select(_R.c.id.label("run_id"), _RT.c.throw_id, _T.c.iteration,
                    _RT.c.abort_reason, _P.c.id.label("participant_id"),
                    _P.c.external_id, _S.c.slug.label("study_slug"))
             .select_from(_RT.join(_R, _R.c.id == _RT.c.run_id)
                          .join(_T, _T.c.id == _RT.c.throw_id)
                          .join(_P, _P.c.id == _R.c.participant_id)
                          .join(_S, _S.c.id == _P.c.study_id))
             .where(_RT.c.status == "aborted", _R.c.current_throw_id == _RT.c.throw_id)
             .order_by(_R.c.id))
    if study_slug is not None:
        query = query.where(_S.c.slug == study_slug)
    return [dict(r._mapping) for r in session.execute(query)]


__all__ = [
    "claim",
    "is_external",
    "participant_status",
    "paused_runs",
    "planner",
    "report",
    "resume",
]
