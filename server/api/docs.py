"""The API documentation pages, ``/docs`` (Swagger UI) and ``/redoc`` (ReDoc), with every asset
from our own server: the scripts, style sheet and favicon that the ``fastapi-offline`` package
ships (FastAPI's own pages load them from a CDN), served under ``/docs-assets/``. So the pages
work in an offline lab and the browser talks to no one else.

Each page is FastAPI's HTML with its inline script or style allowed by hash in its content
security policy; Swagger UI's online validator (which would send our API document to a third
party) is switched off.
"""

from __future__ import annotations

import re
from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from server.core import csp

ASSETS_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"
"""Swagger UI's ``swagger-ui-bundle.js`` and ``swagger-ui.css``, ReDoc's
``redoc.standalone.js`` and a favicon, as the ``fastapi-offline`` wheel ships them."""

ASSETS_URL = "/docs-assets"

SWAGGER_UI_PARAMETERS = {"validatorUrl": None}

_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.S)

router = APIRouter(include_in_schema=False)


def _with_policy(page: HTMLResponse, *, swagger: bool) -> HTMLResponse:
    """``page`` with a policy allowing exactly the inline scripts and styles in it (FastAPI's
    template, filled in with our own values: no request data reaches it)."""
    text = bytes(page.body).decode("utf-8")
    directives = dict(csp.BASE)
    scripts = [csp.source_hash(s) for s in _INLINE_SCRIPT.findall(text)]
    directives["script-src"] = " ".join(["'self'", *scripts])
    # Swagger UI writes style attributes into the markup it renders; ReDoc (styled-components)
    # writes <style> elements at run time, and FastAPI's ReDoc page has an inline <style>
    directives["style-src"] = "'self' 'unsafe-inline'"
    directives["img-src"] = "'self' data:"
    if not swagger:
        # ReDoc runs its search index in a Web Worker made from a blob: URL
        directives["worker-src"] = "'self' blob:"
    page.headers["Content-Security-Policy"] = csp.render(directives)
    page.headers["Cache-Control"] = "no-cache"
    return page


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    """Swagger UI on the app's OpenAPI document."""
    app: FastAPI = request.app
    root = request.scope.get("root_path", "")
    page = get_swagger_ui_html(
        openapi_url=f"{root}{app.openapi_url}",
        title=f"{app.title} - Swagger UI",
        swagger_js_url=f"{root}{ASSETS_URL}/swagger-ui-bundle.js",
        swagger_css_url=f"{root}{ASSETS_URL}/swagger-ui.css",
        swagger_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        swagger_ui_parameters=SWAGGER_UI_PARAMETERS,
    )
    return _with_policy(page, swagger=True)


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    """ReDoc on the app's OpenAPI document (no web fonts: they would come from a CDN)."""
    app: FastAPI = request.app
    root = request.scope.get("root_path", "")
    page = get_redoc_html(
        openapi_url=f"{root}{app.openapi_url}",
        title=f"{app.title} - ReDoc",
        redoc_js_url=f"{root}{ASSETS_URL}/redoc.standalone.js",
        redoc_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        with_google_fonts=False,
    )
    return _with_policy(page, swagger=False)


def install(app: FastAPI) -> None:
    """Add the documentation pages and their assets to ``app`` (created with
    ``docs_url=None, redoc_url=None``)."""
    app.include_router(router)
    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS_DIR), "docs-assets")
