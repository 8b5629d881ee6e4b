"""The FastAPI application: ``create_app(settings)``.

``throwlab serve`` upgrades the database and makes sure the demo study exists, then runs this
app under uvicorn (``server.app:create_app`` as a factory, so ``--workers N`` works: every worker
keeps its state in the database only).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from server.api import admin, docs, health, pages, participants, robot, studies
from server.core import csp, unwritable, viser_seam
from server.core.db import make_engine, make_sessionmaker
from server.core.http import (
    BodySizeLimit,
    RedactTokens,
    SecurityHeaders,
    document_errors,
    install_error_handlers,
)
from server.core.ratelimit import RateLimits
from server.core.settings import Settings, get_settings
from server.core.shared_limits import database_rate_limits
from server.participants.engine import LearningEngineProtocol
from server.participants.errors import ProtocolError

log = logging.getLogger(__name__)

WEB_DIR = Path(__file__).resolve().parent.parent / "web"


class _StaticFiles(StaticFiles):
    """``web/static``, with the feed script as :func:`server.core.viser_seam.feed_js` writes it
    (the viser client's names it relies on filled in)."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        if path == "viewer_feed.js":
            return Response(viser_seam.feed_js(), media_type="text/javascript")
        return await super().get_response(path, scope)


def policy_for(path: str) -> str:
    """The content security policy of an HTML response at ``path`` (:mod:`server.core.csp`):
    the viser client's under ``/viser/``, the pages' everywhere else."""
    if path.startswith("/viser"):
        return csp.viewer_policy(viser_seam.index_path())
    return csp.page_policy()


def create_app(
    settings: Settings | None = None, *,
    engine_factory: Callable[[], LearningEngineProtocol] | None = None,
) -> FastAPI:
    """The ThrowLab app for ``settings`` (from the environment if omitted).

    The database must already be at the newest migration (``throwlab serve`` and the tests run
    :func:`server.core.migrations.upgrade_to_head` first). ``engine_factory`` builds the learning
    engine on first use; the real :class:`server.participants.engine.LearningEngine` by default.
    """
    settings = settings or get_settings()
    settings.ensure_dirs()
    db_engine = make_engine(settings.database_url,
                            sqlite_synchronous=settings.sqlite_synchronous)
    lock = threading.Lock()
    built: list[LearningEngineProtocol] = []

    def get_learning_engine() -> LearningEngineProtocol:
        if not built:
            with lock:
                if not built:
                    if engine_factory is not None:
                        built.append(engine_factory())
                    else:
                        from server.participants.engine import LearningEngine

                        built.append(LearningEngine())
        return built[0]

    def warm_up() -> None:
        """Build the engine and its scene for every open study now, not at the first throw."""
        try:
            engine = get_learning_engine()
            warm = getattr(engine, "warm_up", None)
            if warm is None:
                return
            from server.core.studyconfig import open_study_configs

            with app.state.sessionmaker() as session:
                configs = open_study_configs(session)
            for config in configs:
                warm(config)
            policy_for("/viser/")  # decodes the viser client once, to hash its inline code
        except Exception:  # pragma: no cover - a failed warm-up only delays the first throw
            log.exception("engine warm-up failed; it will be built at the first throw")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        logging.getLogger("uvicorn.access").addFilter(RedactTokens())
        # the threads that run synchronous requests (and file reads) in this process
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        if engine_factory is None:
            threading.Thread(target=warm_up, name="throwlab-warm-up", daemon=True).start()
        try:
            yield
        finally:
            with lock:
                for engine in built:
                    close = getattr(engine, "close", None)
                    if close is not None:
                        close()
                built.clear()
            db_engine.dispose()

    app = FastAPI(
        title="ThrowLab",
        summary="Human-in-the-loop rating studies: a simulated PA-10 learns to throw.",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # server.api.docs: the same pages with assets of our own
        redoc_url=None,
    )

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = document_errors(FastAPI.openapi(app))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    app.state.settings = settings
    app.state.db_engine = db_engine
    app.state.sessionmaker = make_sessionmaker(db_engine)
    app.state.get_learning_engine = get_learning_engine
    app.state.engine_built = lambda: bool(built)
    app.state.rate_limits = (database_rate_limits(settings, db_engine)
                             if settings.rate_limit_storage == "database"
                             else RateLimits(settings))

    @app.exception_handler(ProtocolError)
    async def _protocol_error(request: Request, exc: ProtocolError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status)

    install_error_handlers(app)
    unwritable.install(app)  # a full disk or read-only storage: 503, the client retries

    app.include_router(health.router)
    app.include_router(participants.router)
    app.include_router(studies.router)
    app.include_router(robot.router)
    app.include_router(pages.router)
    docs.install(app)
    admin.install(app, settings)  # experimenter API and dashboard
    app.mount("/static", _StaticFiles(directory=WEB_DIR / "static", check_dir=False), "static")
    app.add_api_route("/viser/", lambda: HTMLResponse(viser_seam.viewer_index_html()),
                      methods=["GET"], include_in_schema=False)
    app.mount("/viser", StaticFiles(directory=viser_seam.client_dir(), html=True,
                                    check_dir=False), "viser")
    app.add_middleware(
        BodySizeLimit,
        limit=settings.max_body_bytes,
        uploads={("POST", "/api/admin/studies"): settings.max_upload_bytes},
    )
    app.add_middleware(SecurityHeaders, policy_for=policy_for)
    # outermost: the client address (rate limits) and scheme (Secure cookie) from the trusted
    # proxies' X-Forwarded-For / X-Forwarded-Proto only (`throwlab serve` leaves them to us)
    app.add_middleware(ProxyHeadersMiddleware, trusted_hosts=settings.trusted_proxies)
    return app
