"""HTTP plumbing of the app that is not a route: the request body limit and the security
headers (ASGI middleware), the access log's redaction of secrets and personal data, the JSON
error answers (429 of the rate limits included) and the OpenAPI document's description of
them."""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.core.ratelimit import RateLimited
from server.core.schemas import ErrorOut

RATE_LIMITED: dict[str, object] = {
    "model": ErrorOut,
    "description": "Too many requests from this client address (or into this study): wait "
                   "``Retry-After`` seconds",
    "headers": {"Retry-After": {"description": "Seconds to wait before trying again",
                                "schema": {"type": "integer", "minimum": 1}}},
}
"""The OpenAPI description of a rate limit's 429 (``responses={429: RATE_LIMITED}``)."""


class BodySizeLimit:
    """ASGI middleware: refuse request bodies larger than their limit with a JSON 413.

    ``limit`` bytes for every request, except ``uploads``: (method, path prefix) → a larger limit
    (the experimenter's configuration uploads). The body is read here, up to the limit, before
    the app sees it, so a body without ``Content-Length`` (chunked) is refused with 413 as well
    (an error raised from inside the app's body parsing would come out as a 400).
    """

    def __init__(
        self, app: ASGIApp, limit: int, uploads: dict[tuple[str, str], int] | None = None
    ) -> None:
        self.app = app
        self.limit = limit
        self.uploads = uploads or {}

    def limit_for(self, method: str, path: str) -> int:
        """The body limit of a request."""
        for (m, prefix), limit in self.uploads.items():
            if method == m and path.startswith(prefix):
                return limit
        return self.limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit_for(scope["method"], scope["path"])
        for name, value in scope.get("headers", []):
            if name == b"content-length" and value.isdigit() and int(value) > limit:
                await self._refuse(send, limit)
                return
        chunks: list[bytes] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                await self.app(scope, _replay([message], receive), send)
                return
            body = message.get("body", b"")
            seen += len(body)
            if seen > limit:
                await self._refuse(send, limit)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        whole: Message = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        await self.app(scope, _replay([whole], receive), send)

    async def _refuse(self, send: Send, limit: int) -> None:
        response = JSONResponse(
            {"detail": f"request body larger than {limit} bytes"}, status_code=413,
            headers={"Connection": "close"},
        )
        await response({"type": "http"}, _no_receive, send)


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """A ``receive`` that first returns ``messages``, then waits on the real one."""
    pending = list(messages)

    async def replay() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return replay


async def _no_receive() -> Message:  # pragma: no cover - a response never reads
    return {"type": "http.disconnect"}


class SecurityHeaders:
    """ASGI middleware: the security headers of every response.

    Every response gets ``X-Content-Type-Options: nosniff`` and ``Referrer-Policy: no-referrer``
    (participant tokens are in page, viewer and API URLs; external ids in join links: none of
    them may travel on in a ``Referer``). Every HTML response without a
    ``Content-Security-Policy`` of its own gets ``policy_for(path)`` and the matching
    ``X-Frame-Options`` (for browsers without ``frame-ancestors``). A route that needs another
    policy (say, one with the hash of its inline script) sets the header itself.
    """

    def __init__(self, app: ASGIApp, policy_for: Callable[[str], str]) -> None:
        self.app = app
        self.policy_for = policy_for

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        # the path within the app (Starlette's scope["path"] includes a proxy's root path)
        path = scope["path"].removeprefix(scope.get("root_path", ""))

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                headers.setdefault("X-Content-Type-Options", "nosniff")
                headers.setdefault("Referrer-Policy", "no-referrer")
                if headers.get("content-type", "").startswith("text/html"):
                    if "content-security-policy" not in headers:
                        headers["Content-Security-Policy"] = self.policy_for(path)
                    if "x-frame-options" not in headers:
                        framed = "frame-ancestors 'self'" in headers["content-security-policy"]
                        headers["X-Frame-Options"] = "SAMEORIGIN" if framed else "DENY"
            await send(message)

        await self.app(scope, receive, send_with_headers)


_TOKEN_PATH = re.compile(r"/(p|participants)/[A-Za-z0-9_-]{16,}")
_QUERY_VALUE = re.compile(r"([?&][^=&#\s]*=)[^&#\s]*")


def redact(text: str) -> str:
    """``text`` with participant tokens in paths and every query-string value replaced.

    Tokens are secrets (``/p/<token>``, ``/api/participants/<token>/...``); query values carry
    external participant ids (``/join/demo?PROLIFIC_PID=...``), which are personal data.
    """
    return _QUERY_VALUE.sub(r"\1<redacted>", _TOKEN_PATH.sub(r"/\1/<token>", text))


class RedactTokens(logging.Filter):
    """Keep participant tokens (secrets) and external ids out of the access log."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        return True


def document_errors(schema: dict[str, Any]) -> dict[str, Any]:
    """Make the OpenAPI document say what the app really answers on errors (in place).

    - Every 422 is the app's JSON error (``ErrorOut``: ``detail`` is a message, ``errors`` the
      pydantic errors), not FastAPI's default ``HTTPValidationError`` (whose ``detail`` is a list).
    - Every operation with a request body may answer 400 (the body cannot be parsed: not JSON,
      not UTF-8) and 413 (the body is larger than the limit).
    """
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    if "ErrorOut" not in components:
        components["ErrorOut"] = ErrorOut.model_json_schema(
            ref_template="#/components/schemas/{model}")
    error = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorOut"}}}
    for ops in schema.get("paths", {}).values():
        for op in ops.values():
            responses = op.setdefault("responses", {})
            if "422" in responses:
                responses["422"]["content"] = error
            if "requestBody" in op:
                responses.setdefault("400", {"description": "The body cannot be parsed",
                                             "content": error})
                responses.setdefault("413", {"description": "The body is larger than the "
                                                            "limit", "content": error})
    for unused in ("HTTPValidationError", "ValidationError"):
        if unused in components and unused not in json.dumps(schema["paths"]):
            del components[unused]
    return schema


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p not in ("body",))
        parts.append(f"{where}: {err.get('msg')}" if where else str(err.get("msg")))
    return "invalid request: " + "; ".join(parts)


def install_error_handlers(app: FastAPI) -> None:
    """Answer request validation errors (422), rate limits (429 with ``Retry-After``) and HTTP
    errors with the app's JSON error (``ErrorOut``)."""

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors: list[dict[str, Any]] = [
            {k: v for k, v in e.items() if k in ("loc", "msg", "type")} for e in exc.errors()
        ]
        return JSONResponse(
            {"detail": _validation_message(exc), "errors": errors}, status_code=422
        )

    @app.exception_handler(RateLimited)
    async def _rate_limited(request: Request, exc: RateLimited) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=429,
                            headers={"Retry-After": str(exc.retry_after),
                                     "Cache-Control": "no-store"})

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse(
            {"detail": str(exc.detail)}, status_code=exc.status_code, headers=exc.headers
        )
