"""HTML entry points: the join link, the participant page and the pages that say why not."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from server.api.deps import EnrolmentLimit, SessionDep, Token
from server.core import csp
from server.core.studyconfig import StudyParams, newest_study_params
from server.participants import context, errors, pages, protocol

EXTERNAL_ID_PARAMS = ("PROLIFIC_PID", "external_id", "workerId", "participant")
"""Where an external id is looked for when the study is not known (the page says so anyway)."""

# The page's own scripts only: a text that slipped past the sanitiser still could not run.
PAGE_HEADERS = {"Cache-Control": "no-store", "Referrer-Policy": "no-referrer",
                "Content-Security-Policy": csp.page_policy()}

JOIN_POLICY = csp.page_policy(scripts=[pages.JOIN_SCRIPT])
"""The join page runs one inline script, the form that posts itself (allowed by hash)."""

router = APIRouter(include_in_schema=False)


@router.get("/", name="root")
def root() -> Response:
    """The server's root: a short pointer to the join link."""
    return HTMLResponse(pages.message_page(None, "message.home_text"))


def _external_ids(params: StudyParams | None, request: Request) -> dict[str, str]:
    """Every configured external-id parameter the link carries (at most 200 characters each)."""
    names = params.external_id_params if params is not None else EXTERNAL_ID_PARAMS
    return {n: request.query_params[n][:200] for n in names if request.query_params.get(n)}


def _refusal(exc: errors.ProtocolError, known: tuple[str, StudyParams] | None) -> Response:
    """Why the study link cannot be followed, with the study's title and what to do next."""
    title, params = known if known is not None else (None, None)
    text = "message.unknown_study" if exc.status == 404 else "message.closed"
    return HTMLResponse(pages.message_page("message.cannot_join", text, title=title,
                                           params=params), status_code=exc.status)


@router.get("/join/{slug}", name="join_page")
def join_page(slug: str, request: Request, session: SessionDep) -> Response:
    """The study link: a page that enrols the visitor by posting itself at once.

    A GET enrols no one: link previews, mail scanners and crawlers fetch links people share, and
    every participant they made would count in the counterbalancing. The page's form posts to
    the same URL (query included) as soon as it loads; a browser without scripts shows its
    button.
    """
    known = newest_study_params(session, slug)
    ids = _external_ids(known[1] if known else None, request)
    try:
        title = protocol.check_join(session, slug, next(iter(ids.values()), None))
    except errors.ProtocolError as exc:
        return _refusal(exc, known)
    action = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    page = pages.message_page(None, None, title=title, params=known[1] if known else None,
                              form_action=action)
    return HTMLResponse(page, headers={"Cache-Control": "no-store",
                                       "Content-Security-Policy": JOIN_POLICY})


@router.post("/join/{slug}", name="join", dependencies=[EnrolmentLimit])
def join(slug: str, request: Request, session: SessionDep) -> Response:
    """Enrol a participant from a study link and send them to their page.

    External ids come as query parameters (the names the study configuration's
    ``external_id_params`` sets, e.g. ``PROLIFIC_PID``, ``STUDY_ID``, ``SESSION_ID``): all are
    stored; the first one present finds a returning participant, who resumes.
    """
    from server.api.participants import base_url

    known = newest_study_params(session, slug)
    ids = _external_ids(known[1] if known else None, request)
    try:
        joined = protocol.join(session, slug, next(iter(ids.values()), None), base_url(request),
                               external_ids=ids)
    except errors.ProtocolError as exc:
        return _refusal(exc, known)
    return RedirectResponse(joined.url, status_code=303)


@router.get("/p/{token}", name="participant_page")
def participant_page(token: Token, session: SessionDep) -> Response:
    """The participant page (an app shell that reads ``GET /api/participants/{token}``), in the
    language and with the texts of the participant's configuration version."""
    try:
        participant = context.participant_by_token(session, token)
        params = context.load_study_params(session, participant.config_id)
        title = context.study_title(session, participant.study_id)
    except errors.ProtocolError:
        return HTMLResponse(pages.message_page("message.link_invalid",
                                               "message.unknown_participant"), status_code=404)
    finally:
        session.rollback()
    return HTMLResponse(pages.participant_page(params, title), headers=PAGE_HEADERS)
