"""HTML entry points: the join link and the participant page shell."""

from __future__ import annotations

from html import escape
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

from server.api.deps import EnrolmentLimit, SessionDep, Token
from server.core import csp
from server.participants import protocol

WEB_DIR = Path(__file__).resolve().parent.parent.parent / "web"
PARTICIPANT_PAGE = WEB_DIR / "participant" / "index.html"
EXTERNAL_ID_PARAMS = ("PROLIFIC_PID", "external_id", "workerId", "participant")

BODY_STYLE = "font-family:sans-serif;max-width:40em;margin:3em auto"
"""The inline style of the short pages here (allowed by hash in their content security policy)."""

JOIN_SCRIPT = "document.forms[0].submit()"
"""The join page's one inline script (allowed by hash in its content security policy)."""

MESSAGE_POLICY = csp.page_policy(style_attributes=[BODY_STYLE])
JOIN_POLICY = csp.page_policy(scripts=[JOIN_SCRIPT], style_attributes=[BODY_STYLE])

router = APIRouter(include_in_schema=False)


def _message(status: int, title: str, text: str) -> HTMLResponse:
    html = (
        "<!doctype html><html lang=en><meta charset=utf-8>"
        f"<title>{escape(title)}</title>"
        f"<body style='{BODY_STYLE}'>"
        f"<h1>{escape(title)}</h1><p>{escape(text)}</p></body></html>"
    )
    return HTMLResponse(html, status_code=status,
                        headers={"Content-Security-Policy": MESSAGE_POLICY})


@router.get("/", name="root")
def root() -> Response:
    """The server's root: a short pointer to the join link."""
    return _message(200, "ThrowLab", "Open the study link you were given to take part.")


def _external_id(session: SessionDep, slug: str, request: Request) -> str | None:
    from server.core.studyconfig import external_id_param_names

    names = external_id_param_names(session, slug) or EXTERNAL_ID_PARAMS
    external_id = next((request.query_params[n] for n in names if request.query_params.get(n)),
                       None)
    return None if external_id is None else external_id[:200]


@router.get("/join/{slug}", name="join_page")
def join_page(slug: str, request: Request, session: SessionDep) -> Response:
    """The study link: a page that enrols the visitor by posting itself at once.

    A GET enrols no one: link previews, mail scanners and crawlers fetch links people share, and
    every participant they made would count in the counterbalancing. The page's form posts to
    the same URL (query included) as soon as it loads; a browser without scripts shows its
    button.
    """
    try:
        title = protocol.check_join(session, slug, _external_id(session, slug, request))
    except protocol.ProtocolError as exc:
        return _message(exc.status, "Cannot join", exc.detail)
    action = request.url.path + (f"?{request.url.query}" if request.url.query else "")
    page = (
        "<!doctype html><html lang=en><meta charset=utf-8>"
        "<meta name=viewport content='width=device-width,initial-scale=1'>"
        "<meta name=robots content=noindex>"
        f"<title>{escape(title)}</title>"
        f"<body style='{BODY_STYLE}'>"
        f"<h1>{escape(title)}</h1>"
        f"<form method=post action='{escape(action, quote=True)}'>"
        "<p>Opening the study…</p><button type=submit>Continue to the study</button></form>"
        f"<script>{JOIN_SCRIPT}</script></body></html>"
    )
    return HTMLResponse(page, headers={"Cache-Control": "no-store",
                                       "Content-Security-Policy": JOIN_POLICY})


@router.post("/join/{slug}", name="join", dependencies=[EnrolmentLimit])
def join(slug: str, request: Request, session: SessionDep) -> Response:
    """Enrol a participant from a study link and send them to their page.

    An external id may come as a query parameter (``PROLIFIC_PID`` or the name the study
    configuration sets); the same external id joining again resumes that participant.
    """
    from server.api.participants import base_url

    external_id = _external_id(session, slug, request)
    try:
        joined = protocol.join(session, slug, external_id, base_url(request))
    except protocol.ProtocolError as exc:
        return _message(exc.status, "Cannot join", exc.detail)
    return RedirectResponse(joined.url, status_code=303)


@router.get("/p/{token}", name="participant_page")
def participant_page(token: Token, session: SessionDep) -> Response:
    """The participant page (an app shell that reads ``GET /api/participants/{token}``)."""
    try:
        protocol.participant_by_token(session, token)
    except protocol.ProtocolError:
        return _message(404, "Link not valid", "This participant link is not known.")
    finally:
        session.rollback()
    if not PARTICIPANT_PAGE.is_file():
        return _message(503, "Page missing", "The participant page is not installed.")
    return FileResponse(PARTICIPANT_PAGE, media_type="text/html",
                        headers={"Cache-Control": "no-store",
                                 # the URL holds the token: never send it on as a Referer
                                 "Referrer-Policy": "no-referrer"})
