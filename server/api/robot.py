"""Robot bridge API: ``/api/robot/...``, robot token only (:mod:`server.participants.robot`)."""

from __future__ import annotations

import time
from typing import Annotated

import anyio
import anyio.to_thread
from fastapi import APIRouter, Depends, Query, Request, Response, status
from sqlalchemy.orm import Session, sessionmaker

from server.api.deps import DbId, SessionDep
from server.core.schemas import ErrorOut, RobotReportOut, RobotReportRequest, RobotThrowOut
from server.participants import robot
from server.participants.robot_auth import require_robot

ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": ErrorOut, "description": "The robot token is missing or wrong"},
    503: {"model": ErrorOut, "description": "No robot token is configured (THROWLAB_ROBOT_TOKEN)"},
}

router = APIRouter(prefix="/api/robot", tags=["robot"], responses=ERRORS,
                   dependencies=[Depends(require_robot)])

POLL_SECONDS = 0.1
"""How often a waiting ``next`` looks for a throw."""


@router.get(
    "/next",
    response_model=RobotThrowOut,
    responses={204: {"description": "No throw to execute within `wait` seconds: ask again"}},
    summary="The next throw to execute (long-poll)",
)
async def next_throw(
    request: Request,
    wait: Annotated[float, Query(ge=0, le=60, description="Seconds to wait for a throw.")] = 20,
) -> RobotThrowOut | Response:
    """The oldest throw waiting for the robot, handed out under a lease (send the lease back with
    the report); a throw is handed out once, and again only after its lease expired unreported.
    The trajectory is within the robot's limits with the configured margin."""
    factory: sessionmaker[Session] = request.app.state.sessionmaker

    def attempt() -> RobotThrowOut | None:
        with factory() as session:
            return robot.claim(session)

    deadline = time.monotonic() + wait
    while True:
        job = await anyio.to_thread.run_sync(attempt)
        if job is not None:
            return job
        if time.monotonic() >= deadline or await request.is_disconnected():
            return Response(status_code=status.HTTP_204_NO_CONTENT)
        await anyio.sleep(min(POLL_SECONDS, max(0.0, deadline - time.monotonic())))


@router.post(
    "/throws/{throw_id}/executed",
    response_model=RobotReportOut,
    responses={404: {"model": ErrorOut, "description": "No such throw was queued for the robot"},
               409: {"model": ErrorOut, "description": "Stale lease, or already reported"},
               422: {"model": ErrorOut, "description": "Invalid report"}},
    summary="Report a handed-out throw executed or aborted",
)
def throw_executed(throw_id: DbId, body: RobotReportRequest,
                   session: SessionDep) -> RobotReportOut:
    """``{"lease": …, "landing": [x, y]}`` (landing optional): the robot threw; the measured
    landing is stored and the participant's rating opens. ``{"lease": …, "aborted": "why"}``:
    it did not; the run pauses until the experimenter resumes it from the dashboard."""
    return robot.report(session, throw_id, body)
