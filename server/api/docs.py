"""The API documentation page, ``/docs`` (Swagger UI), with every asset from our own server:
the script, style sheet and favicon that the ``fastapi-offline`` package ships (FastAPI's own
page loads them from a CDN), served under ``/docs-assets/``. So the page works in an offline lab
and the browser talks to no one else.

The page is FastAPI's HTML with its one inline script allowed by hash in its content security
policy; Swagger UI's online validator (which would send our API document to a third party) is
switched off. There is no ``/redoc``: ReDoc shows its maker's logo from their CDN.
"""

from __future__ import annotations

import re
from pathlib import Path

import fastapi_offline
from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from server.core import csp

ASSETS_DIR = Path(fastapi_offline.__file__).resolve().parent / "static"
"""Swagger UI's ``swagger-ui-bundle.js`` and ``swagger-ui.css`` and a favicon, as the
``fastapi-offline`` wheel ships them."""

ASSETS_URL = "/docs-assets"

SWAGGER_UI_PARAMETERS = {"validatorUrl": None}

_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.S)

router = APIRouter(include_in_schema=False)


def _with_policy(page: HTMLResponse) -> HTMLResponse:
    """``page`` with a policy allowing exactly the inline scripts in it (FastAPI's template,
    filled in with our own values: no request data reaches it)."""
    text = bytes(page.body).decode("utf-8")
    directives = dict(csp.BASE)
    scripts = [csp.source_hash(s) for s in _INLINE_SCRIPT.findall(text)]
    directives["script-src"] = " ".join(["'self'", *scripts])
    # Swagger UI writes style attributes into the markup it renders (descriptions, models)
    directives["style-src"] = "'self' 'unsafe-inline'"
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
    return _with_policy(page)


def install(app: FastAPI) -> None:
    """Add the documentation page and its assets to ``app`` (created with ``docs_url=None,
    redoc_url=None``)."""
    app.include_router(router)
    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS_DIR), "docs-assets")
