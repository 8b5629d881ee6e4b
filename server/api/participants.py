"""Participant API: ``/api/studies/{slug}/participants`` and ``/api/participants/{token}/...``."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Body, Request, Response, status
from fastapi.responses import FileResponse

from server.api.deps import ContextDep, DbId, EnrolmentLimit, SessionDep, SettingsDep, Token
from server.core.http import RATE_LIMITED
from server.core.recordings_store import recording_response
from server.core.schemas import (
    ClientContext,
    ErrorOut,
    JoinOut,
    JoinRequest,
    NextRequest,
    PageEventRequest,
    ParticipantState,
    RatingRequest,
)
from server.participants import errors, protocol, state, throws

ERRORS: dict[int | str, dict[str, object]] = {
    404: {"model": ErrorOut, "description": "Unknown participant token, study or throw"},
    409: {"model": ErrorOut, "description": "Not possible in the participant's current state"},
    422: {"model": ErrorOut, "description": "Invalid request (names what is allowed)"},
    503: {"model": ErrorOut, "description": "The server cannot save right now (disk full or "
                                            "storage read-only): nothing changed, retry after "
                                            "Retry-After seconds"},
}

router = APIRouter(prefix="/api", tags=["participants"], responses=ERRORS)


def base_url(request: Request) -> str:
    """The app's root URL as the client sees it (honours a proxy's root path)."""
    return str(request.url_for("root"))


@router.post(
    "/studies/{slug}/participants",
    status_code=status.HTTP_201_CREATED,
    response_model=JoinOut,
    summary="Enrol a participant",
    dependencies=[EnrolmentLimit],
    responses={429: RATE_LIMITED},
)
def join_study(
    slug: str,
    request: Request,
    session: SessionDep,
    body: Annotated[JoinRequest | None, Body()] = None,
) -> JoinOut:
    """Create a participant (condition order counterbalanced); a known external id resumes."""
    external_id = body.external_id if body is not None else None
    return protocol.join(session, slug, external_id, base_url(request))


@router.get("/participants/{token}", response_model=ParticipantState, summary="Current state")
def get_state(token: Token, session: SessionDep) -> ParticipantState:
    """Where the participant is: phase, condition, the current throw, the allowed labels."""
    return state.participant_state(session, token)


@router.post("/participants/{token}/consent", response_model=ParticipantState)
def give_consent(
    token: Token,
    session: SessionDep,
    body: Annotated[ClientContext | None, Body()] = None,
) -> ParticipantState:
    """Record consent (and the browser's context) and move to the instructions (repeats change
    nothing)."""
    return protocol.consent(session, token, body)


@router.post("/participants/{token}/decline", response_model=ParticipantState)
def decline_consent(token: Token, session: SessionDep) -> ParticipantState:
    """Decline at the consent form: only a ``declined`` event is kept (repeats change nothing)."""
    return protocol.decline(session, token)


@router.post("/participants/{token}/page-events", status_code=status.HTTP_204_NO_CONTENT)
def page_event(token: Token, body: PageEventRequest, session: SessionDep) -> Response:
    """Log that the page lost or regained the focus (tab switches)."""
    protocol.page_event(session, token, body)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/participants/{token}/next", response_model=ParticipantState)
def next_phase(
    token: Token,
    session: SessionDep,
    ctx: ContextDep,
    body: Annotated[NextRequest | None, Body()] = None,
) -> ParticipantState:
    """Move past instructions, the break or the questionnaire (with optional answers)."""
    return protocol.advance(session, ctx, token, body or NextRequest())


@router.post("/participants/{token}/throws/{throw_id}/shown", response_model=ParticipantState)
def throw_shown(token: Token, throw_id: DbId, session: SessionDep) -> ParticipantState:
    """The client played the throw to its end; rating it is now possible."""
    return throws.shown(session, token, throw_id)


@router.post("/participants/{token}/throws/{throw_id}/replayed", response_model=ParticipantState)
def throw_replayed(token: Token, throw_id: DbId, session: SessionDep) -> ParticipantState:
    """The participant replayed the throw (logged)."""
    return throws.replayed(session, token, throw_id)


@router.post("/participants/{token}/throws/{throw_id}/rating", response_model=ParticipantState)
def rate_throw(
    token: Token,
    throw_id: DbId,
    body: RatingRequest,
    session: SessionDep,
    ctx: ContextDep,
    response: Response,
) -> ParticipantState:
    """Rate the current throw; answers with the next state (the next throw is ready).

    The ``Server-Timing`` header says where the server's time went (ms): ``db_read``,
    ``learner``, ``rollout``, ``sim``, ``record``, ``files``, ``db_write``, ``state``, ``total``.
    """
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    out = throws.rate(session, ctx, token, throw_id, body, timings)
    timings["total"] = (time.perf_counter() - t0) * 1000.0
    response.headers["Server-Timing"] = ", ".join(
        f"{name};dur={value:.2f}" for name, value in timings.items()
    )
    return out


@router.get(
    "/participants/{token}/throws/{throw_id}/recording",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": ".viser file"}},
)
def throw_recording(
    token: Token, throw_id: DbId, session: SessionDep, settings: SettingsDep
) -> Response:
    """The throw's ``.viser`` scene recording (for the viser client's ``?playbackPath=``)."""
    found = recording_response(session, settings, throws.recording_path(session, token, throw_id),
                               {"Cache-Control": "private, max-age=31536000, immutable"})
    if found is None:
        raise errors.not_found(f"the recording of throw {throw_id} is missing")
    return found
