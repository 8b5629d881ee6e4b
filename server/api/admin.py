"""The experimenter's routes: the API under ``/api/admin/...`` and the dashboard pages under
``/admin/...``. Thin wrappers over :mod:`server.experimenter.dashboard`,
:mod:`server.experimenter.results`, :mod:`server.experimenter.report`,
:mod:`server.experimenter.export` and
:mod:`server.experimenter.auth`.

Every route here except the login page requires the experimenter token (``Authorization:
Bearer``) or a dashboard session cookie; a test enumerates the app's routes and checks each one
refuses requests without it: the API with 401, the pages by sending the browser to the login
form (303), which answers 200 (a 401 page would be an error in the browser's console).

A :class:`~server.experimenter.dashboard.DashboardError` raised by any route is answered by one
handler (:func:`install`) as the app's JSON error with its status.
"""

from __future__ import annotations

import asyncio
import datetime as dt
from enum import StrEnum
from typing import Annotated
from urllib.parse import parse_qs, urlencode

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Path, Query, Request, status
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    RedirectResponse,
    Response,
    StreamingResponse,
)
from pydantic import BaseModel
from sqlalchemy.orm import Session

from server.api.deps import SessionDep, SettingsDep
from server.core.http import RATE_LIMITED
from server.core.recordings_store import recording_response
from server.core.schemas import ErrorOut, JoinOut
from server.core.settings import Settings
from server.experimenter import auth, dashboard, export, report, results
from server.experimenter import pages as admin_pages
from server.experimenter import participants as participant_admin
from server.experimenter.answers_export import answers_csv_lines
from server.experimenter.dashboard import (
    ConfigCreate,
    DashboardError,
    DefaultConfigOut,
    ParticipantDetail,
    ParticipantList,
    StudyCreate,
    StudyDetail,
    StudyDuplicate,
    StudyPatch,
    StudySummary,
)
from server.experimenter.export_bundle import export_zip
from server.experimenter.participants import ExclusionIn, WithdrawalOut
from server.participants import robot

ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": ErrorOut, "description": "The experimenter token is missing or wrong"},
    404: {"model": ErrorOut, "description": "Unknown study, participant or throw"},
    429: RATE_LIMITED,
}

router = APIRouter(prefix="/api/admin", tags=["experimenter"], responses=ERRORS,
                   dependencies=[Depends(auth.require_admin)])


RowId = Annotated[int, Path(ge=1, le=2**31 - 1, description="A database id.")]
"""A row id in a path (the ids are 32-bit integers on PostgreSQL): out-of-range values are a 422,
not an overflow in the database driver."""


StudySlug = Annotated[str, Path(max_length=64, pattern=dashboard.SLUG_PATTERN,
                                description="The study's URL name.")]
"""A study slug in a path: lower-case letters, digits and single hyphens (else 422)."""


async def _dashboard_error(request: Request, exc: Exception) -> JSONResponse:
    """A dashboard request that cannot be done: its status and message as the app's error."""
    assert isinstance(exc, DashboardError)
    return JSONResponse({"detail": exc.detail}, status_code=exc.status)


class SessionOut(BaseModel):
    """Who is asking: always the experimenter (others get 401)."""

    experimenter: bool
    token_source: str


@router.get("/session", response_model=SessionOut, summary="Check the experimenter token")
def session_info(request: Request) -> SessionOut:
    """200 with the experimenter token or session; 401 otherwise."""
    return SessionOut(experimenter=True, token_source=auth.get_auth(request).source)


IncludeTest = Annotated[bool, Query(description="Include test participants (Preview, "
                                               "`throwlab bots --test`).")]


@router.get("/studies", response_model=list[StudySummary], summary="Every study")
def get_studies(
    session: SessionDep,
    include_archived: Annotated[bool, Query(description="Include archived studies.")] = False,
) -> list[StudySummary]:
    """Every study with its participant counts, newest first (archived ones only if asked)."""
    return dashboard.list_studies(session, include_archived)


@router.post("/studies", response_model=StudySummary, status_code=status.HTTP_201_CREATED,
             responses={409: {"model": ErrorOut}, 422: {"model": ErrorOut}},
             summary="Create a study from a configuration")
def post_study(body: StudyCreate, session: SessionDep) -> StudySummary:
    """Create an open study; the configuration is validated with the CLI's messages (422)."""
    return dashboard.add_study(session, body)


@router.get("/config/default", response_model=DefaultConfigOut,
            summary="The default configuration file")
def get_default_config() -> DefaultConfigOut:
    """The shipped default configuration (commented TOML), to edit into a new study."""
    return DefaultConfigOut(config_toml=dashboard.default_config_toml())


@router.get("/studies/{slug}", response_model=StudyDetail, summary="One study")
def get_study(slug: StudySlug, session: SessionDep) -> StudyDetail:
    """A study with its configuration versions."""
    return dashboard.study_detail(session, slug)


@router.patch("/studies/{slug}", response_model=StudySummary,
              responses={409: {"model": ErrorOut}},
              summary="Open, close, rename or archive a study")
def patch_study(slug: StudySlug, body: StudyPatch, session: SessionDep) -> StudySummary:
    """Open (participants may join) or close a study, rename it, or archive it (closed and
    hidden from the list, data kept; 409 when opening an archived study)."""
    return dashboard.patch_study(session, slug, body)


@router.post("/studies/{slug}/configs", response_model=StudyDetail,
             status_code=status.HTTP_201_CREATED, responses={422: {"model": ErrorOut}},
             summary="Add a configuration version")
def post_config(slug: StudySlug, body: ConfigCreate, session: SessionDep) -> StudyDetail:
    """A new configuration version; participants who join from now on get it."""
    return dashboard.add_config(session, slug, body)


@router.post("/studies/{slug}/duplicate", response_model=StudySummary,
             status_code=status.HTTP_201_CREATED, responses={409: {"model": ErrorOut}},
             summary="Duplicate a study")
def post_duplicate(slug: StudySlug, body: StudyDuplicate, session: SessionDep) -> StudySummary:
    """A new open study with the newest configuration of this one and no participants."""
    return dashboard.duplicate_study(session, slug, body)


@router.post("/studies/{slug}/preview", response_model=JoinOut,
             status_code=status.HTTP_201_CREATED, responses={409: {"model": ErrorOut}},
             summary="Enrol a test participant (Preview)")
def post_preview(slug: StudySlug, request: Request, session: SessionDep) -> JoinOut:
    """A test participant who goes through the real protocol (also in a closed study) but is
    not counted in counterbalancing or the quota and is left out of results and export."""
    return participant_admin.preview(session, slug, str(request.url_for("root")))


@router.get("/studies/{slug}/participants", response_model=ParticipantList,
            summary="Participants with live progress")
def get_participants(slug: StudySlug, session: SessionDep) -> ParticipantList:
    """Every participant of the study: phase, condition, iteration, last activity."""
    return dashboard.list_participants(session, slug)


@router.get("/participants/{participant_id}", response_model=ParticipantDetail,
            summary="One participant with runs and throws")
def get_participant(participant_id: RowId, session: SessionDep) -> ParticipantDetail:
    """A participant's runs, each with every throw (label, reward, distance, times)."""
    return dashboard.participant_detail(session, participant_id)


@router.put("/participants/{participant_id}/exclusion", response_model=ParticipantDetail,
            responses={409: {"model": ErrorOut}, 422: {"model": ErrorOut}},
            summary="Exclude a participant")
def put_exclusion(participant_id: RowId, body: ExclusionIn, session: SessionDep
                  ) -> ParticipantDetail:
    """Flag the participant excluded with a reason: kept, left out of results, flagged in the
    export (again: the reason is replaced)."""
    participant_admin.exclude(session, participant_id, body.reason)
    return dashboard.participant_detail(session, participant_id)


@router.delete("/participants/{participant_id}/exclusion", response_model=ParticipantDetail,
               responses={409: {"model": ErrorOut}}, summary="Lift an exclusion")
def delete_exclusion(participant_id: RowId, session: SessionDep) -> ParticipantDetail:
    """The participant counts in the results again."""
    participant_admin.include(session, participant_id)
    return dashboard.participant_detail(session, participant_id)


@router.put("/participants/{participant_id}/test", response_model=ParticipantDetail,
            responses={409: {"model": ErrorOut}}, summary="Mark a participant as test")
def put_test(participant_id: RowId, session: SessionDep) -> ParticipantDetail:
    """From now on a test participant: not counted in counterbalancing or the quota, left out
    of results and export unless asked for."""
    participant_admin.mark_test(session, participant_id, True)
    return dashboard.participant_detail(session, participant_id)


@router.delete("/participants/{participant_id}/test", response_model=ParticipantDetail,
               responses={409: {"model": ErrorOut}}, summary="Mark a participant as real")
def delete_test(participant_id: RowId, session: SessionDep) -> ParticipantDetail:
    """No longer a test participant: counted, in results and export."""
    participant_admin.mark_test(session, participant_id, False)
    return dashboard.participant_detail(session, participant_id)


@router.delete("/participants/{participant_id}", response_model=WithdrawalOut,
               responses={409: {"model": ErrorOut}},
               summary="Withdraw a participant (erase their data)")
def delete_participant(participant_id: RowId, session: SessionDep, settings: SettingsDep
                       ) -> WithdrawalOut:
    """Erase the participant's throws, ratings, learner states, recordings, answers, events,
    client context and external id; keep a stub and one ``withdrawn`` event without personal
    data (:mod:`server.experimenter.participants`). 409 if already withdrawn."""
    return participant_admin.withdraw(session, participant_id, settings.recordings_dir)


class PausedRunOut(BaseModel):
    """A run whose robot throw was aborted: it waits for the experimenter to resume it."""

    run_id: int
    throw_id: int
    iteration: int
    abort_reason: str | None
    participant_id: int
    external_id: str | None
    study_slug: str


class ResumedOut(BaseModel):
    """A resumed run: its aborted throw is queued for the robot again."""

    run_id: int
    throw_id: int


@router.get("/robot/paused", response_model=list[PausedRunOut],
            summary="Runs paused by an aborted robot throw")
def get_paused_runs(
    session: SessionDep,
    study: Annotated[str | None, Query(max_length=64, description="Only this study (slug).")]
    = None,
) -> list[PausedRunOut]:
    """Every run waiting for the experimenter, with the robot's reason."""
    try:
        return [PausedRunOut(**row) for row in robot.paused_runs(session, study)]
    finally:
        session.rollback()


@router.post("/runs/{run_id}/resume", response_model=ResumedOut,
             responses={409: {"model": ErrorOut, "description": "The run is not paused"}},
             summary="Resume a run paused by an aborted robot throw")
def resume_run(run_id: RowId, session: SessionDep) -> ResumedOut:
    """Queue the paused run's aborted throw for the robot again (the same throw and θ)."""
    return ResumedOut(run_id=run_id, throw_id=robot.resume(session, run_id))


@router.get("/throws/{throw_id}/recording", response_class=FileResponse,
            responses={200: {"content": {"application/octet-stream": {}},
                             "description": ".viser file"}},
            summary="A throw's 3D recording")
def get_recording(throw_id: RowId, session: SessionDep, settings: SettingsDep) -> Response:
    """The ``.viser`` recording of any throw (for the replay in the dashboard)."""
    rel = dashboard.throw_recording_path(session, throw_id)
    found = recording_response(session, settings, rel, {"Cache-Control": "private, no-store"})
    if found is None:
        raise HTTPException(404, f"the recording of throw {throw_id} is missing")
    return found


@router.get("/studies/{slug}/results", response_model=results.StudyResults,
            summary="Study results against the simulated baseline")
def get_results(
    slug: StudySlug,
    request: Request,
    response: Response,
    session: SessionDep,
    config_version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
    include_test: IncludeTest = False,
) -> results.StudyResults:
    """Mean distance against iteration per condition with the simulated-rater baseline,
    first-success statistics and the effect of condition order (see
    :mod:`server.experimenter.results`)."""
    try:
        study = dashboard.study_by_slug(session, slug)
        res = results.study_results(session, study, request.app.state.baseline_cache,
                                    config_version, include_test)
    except LookupError as exc:
        raise HTTPException(404, str(exc)) from None
    finally:
        session.rollback()
    response.headers["Cache-Control"] = "no-store"
    return res


class ReportFile(StrEnum):
    """The files of a study's report."""

    markdown = "report.md"
    fig2_png = "fig2_distance.png"
    fig2_svg = "fig2_distance.svg"
    fig3_png = "fig3_reward.png"
    fig3_svg = "fig3_reward.svg"
    fig5_png = "fig5_first_success.png"
    fig5_svg = "fig5_first_success.svg"
    participants_png = "participants.png"
    participants_svg = "participants.svg"


REPORT_TYPES = {".md": "text/markdown; charset=utf-8", ".png": "image/png",
                ".svg": "image/svg+xml"}


def _make_report(slug: str, request: Request, session: SessionDep, settings: Settings
                 ) -> report.ReportFiles:
    try:
        study = dashboard.study_by_slug(session, slug)
        return report.make_study_report(session, study, request.app.state.baseline_cache,
                                        settings.data_dir)
    except LookupError as exc:
        raise HTTPException(404, str(exc)) from None
    finally:
        session.rollback()


@router.get("/studies/{slug}/report", response_model=report.ReportFiles,
            summary="Make the study's report (figures and report.md)")
def get_report(slug: StudySlug, request: Request, response: Response, session: SessionDep,
               settings: SettingsDep) -> report.ReportFiles:
    """Draw the paper's Figs. 2, 3, 5 from the study beside the simulated-rater baseline (if it
    is ready), one panel per participant, and write ``report.md`` (as ``throwlab report``); the
    files are then served by ``/report/{name}``. Takes a few seconds."""
    response.headers["Cache-Control"] = "no-store"
    return _make_report(slug, request, session, settings)


@router.get("/studies/{slug}/report.zip", response_class=Response,
            responses={200: {"content": {"application/zip": {}}, "description": "A zip"}},
            summary="Download the study's report as a zip")
def get_report_zip(slug: StudySlug, request: Request, session: SessionDep,
                   settings: SettingsDep) -> Response:
    """Make the report of the data as they are now (redrawn only if they changed) and answer
    its folder as a zip (figures as PNG and SVG, ``report.md``)."""
    _make_report(slug, request, session, settings)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    body = report.zip_folder(report.report_folder(settings.data_dir, slug))
    return Response(body, media_type="application/zip", headers={
        "Content-Disposition": f'attachment; filename="{slug}-report-{stamp}.zip"',
        "Cache-Control": "no-store"})


@router.get("/studies/{slug}/report/{name}", response_class=FileResponse,
            responses={200: {"content": {t: {} for t in REPORT_TYPES.values()},
                             "description": "A figure or report.md"}},
            summary="One file of the study's latest report")
def get_report_file(slug: StudySlug, name: ReportFile, settings: SettingsDep) -> FileResponse:
    """A file of the report last made by ``GET /studies/{slug}/report`` (404 before that)."""
    path = report.report_folder(settings.data_dir, slug) / name.value
    if not path.is_file():
        raise HTTPException(404, f"no report of study '{slug}' yet: make it first")
    return FileResponse(path, media_type=REPORT_TYPES[path.suffix],
                        headers={"Cache-Control": "private, no-store"})


class ExportFile(StrEnum):
    """The exported files."""

    participants = "participants.csv"
    runs = "runs.csv"
    throws = "throws.csv"
    proposals = "proposals.csv"
    events = "events.csv"
    questionnaire = "questionnaire.csv"


StudyQuery = Annotated[str | None, Query(max_length=64, pattern=dashboard.SLUG_PATTERN,
                                         description="One study's slug.")]


def _export_study(session: Session, study: str | None) -> int | None:
    if study is None:
        return None
    try:
        return export.study_id_for(session, study)
    except KeyError as exc:
        raise HTTPException(404, str(exc.args[0])) from None


def _export_name(study: str | None, name: str) -> str:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    stem, dot, suffix = name.rpartition(".")
    return f"{study + '-' if study else ''}{stem}-{stamp}{dot}{suffix}"


@router.get("/export/{name}", response_class=StreamingResponse,
            responses={200: {"content": {"text/csv": {}}, "description": "CSV, UTF-8"}},
            summary="Download a CSV export")
def get_export(
    name: ExportFile,
    session: SessionDep,
    study: StudyQuery = None,
    include_test: IncludeTest = False,
) -> StreamingResponse:
    """``participants.csv``, ``runs.csv``, ``throws.csv`` (shown and rated throws),
    ``proposals.csv`` (rejected proposals), ``events.csv`` or ``questionnaire.csv`` (all studies
    or one); the same bytes as ``throwlab export``. Columns: ``docs/data-dictionary.md``."""
    table = name.value.removesuffix(".csv")
    study_id = _export_study(session, study)

    def body() -> object:
        try:
            if name is ExportFile.questionnaire:
                yield "".join(answers_csv_lines(session, study_id, include_test)).encode("utf-8")
                return
            yield from (chunk.encode("utf-8") for chunk in export.iter_csv(
                session, table, study_id, include_test=include_test))
        finally:
            session.rollback()

    return StreamingResponse(
        body(),  # type: ignore[arg-type]
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{_export_name(study, name.value)}"',
                 "Cache-Control": "no-store"},
    )


@router.get("/export.zip", response_class=Response,
            responses={200: {"content": {"application/zip": {}}, "description": "a zip"}},
            summary="Download every export file in one zip")
def get_export_zip(session: SessionDep, study: StudyQuery = None,
                   include_test: IncludeTest = False) -> Response:
    """Every CSV file and the configuration versions (``configs/<slug>-v<version>.toml``), read
    in one transaction: what ``throwlab export`` writes into its folder."""
    try:
        body = export_zip(session, _export_study(session, study), include_test)
    finally:
        session.rollback()
    return Response(body, media_type="application/zip", headers={
        "Content-Disposition": f'attachment; filename="{_export_name(study, "export.zip")}"',
        "Cache-Control": "no-store"})


# ------------------------------------------------------------------------------- pages

pages = APIRouter(include_in_schema=False)

FAILED_LOGIN_DELAY_S = 0.5
"""A wrong token in the log-in form is answered after this pause."""

PAGE_HEADERS = {
    "Cache-Control": "no-store",
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data:; frame-src 'self'; object-src 'none'; "
        "base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
    ),
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
}


def _safe_next(target: str | None) -> str:
    """Where to go after logging in: a path of the dashboard only (no open redirect)."""
    if not target or not target.startswith("/admin") or target.startswith("//") \
            or "\\" in target or "\n" in target or "\r" in target:
        return "/admin/"
    return target


def login_page(next_path: str, error: str | None = None, status_code: int = 200) -> HTMLResponse:
    """The login form, then ``next_path``; 401 only after a wrong token."""
    text = admin_pages.login_page(_safe_next(next_path), error)
    headers = dict(PAGE_HEADERS)
    if status_code == 401:
        headers.update(auth.UNAUTHORIZED_HEADERS)
    return HTMLResponse(text, status_code=status_code, headers=headers)


def _page(request: Request, name: str) -> Response:
    """A dashboard page, or (without the token) a redirect to the login form and back."""
    if not auth.is_admin(request):
        path = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(f"/admin/login?{urlencode({'next': _safe_next(path)})}",
                                status_code=303, headers={"Cache-Control": "no-store"})
    return HTMLResponse(admin_pages.dashboard_page(name), headers=PAGE_HEADERS)


@pages.get("/admin")
def admin_root() -> RedirectResponse:
    """``/admin`` → ``/admin/``."""
    return RedirectResponse("/admin/", status_code=307)


@pages.get("/admin/", name="admin_studies")
def studies_page(request: Request) -> Response:
    """Studies: create, open/close, participant links."""
    return _page(request, "studies.html")


@pages.get("/admin/studies/{slug}")
def participants_page(slug: str, request: Request) -> Response:
    """A study's participants with live progress."""
    return _page(request, "participants.html")


@pages.get("/admin/studies/{slug}/results")
def results_page(slug: str, request: Request) -> Response:
    """A study's results against the simulated-rater baseline."""
    return _page(request, "results.html")


@pages.get("/admin/participants/{participant_id}")
def participant_page(participant_id: RowId, request: Request) -> Response:
    """One participant: runs, throws, plot, 3D replay."""
    return _page(request, "participant.html")


@pages.get("/admin/login", name="admin_login")
def get_login(next: str | None = None) -> HTMLResponse:  # noqa: A002 - the query name
    """The login form (public)."""
    return login_page(next or "/admin/")


@pages.post("/admin/login")
async def post_login(request: Request) -> Response:
    """Check the token from the form; on success set the session cookie and go on."""
    try:
        form = parse_qs((await request.body()).decode("utf-8", "replace"), max_num_fields=10)
    except ValueError:  # too many fields: not our form
        form = {}
    token = (form.get("token") or [""])[0].strip()
    target = _safe_next((form.get("next") or ["/admin/"])[0])
    if not token or not auth.check_presented_token(request, token):
        await asyncio.sleep(FAILED_LOGIN_DELAY_S)  # slows down guessing through the form
        return login_page(target, "That is not the experimenter token.", status_code=401)
    response = RedirectResponse(target, status_code=303)
    auth.set_session_cookie(response, request, auth.get_auth(request))
    response.headers["Cache-Control"] = "no-store"
    return response


@pages.post("/admin/logout")
def post_logout(request: Request) -> Response:
    """End the dashboard session."""
    response = RedirectResponse("/admin/login", status_code=303)
    auth.clear_session_cookie(response, request)
    return response


def install(app: FastAPI, settings: Settings) -> None:
    """Mount the experimenter's API and pages on ``app`` (called by :func:`server.app.create_app`).

    Loads (or, at the first start, makes and prints) the experimenter token and sets up the
    simulated-baseline cache in the data directory.
    """
    auth.install(app, settings)
    app.add_exception_handler(DashboardError, _dashboard_error)
    app.state.baseline_cache = results.BaselineCache(settings.data_dir / "baselines")
    app.include_router(router)
    app.include_router(pages)
