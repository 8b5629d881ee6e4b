"""When the server cannot write: a full disk, or a read-only database or recordings folder.

Such a request is answered ``503 Service Unavailable`` with a JSON message and ``Retry-After``,
and the cause is logged. Nothing acknowledged is lost: a rating is acknowledged only after its
transaction committed, and a request that fails on the way rolls back (and deletes the recordings
it had written, :func:`server.participants.recording_files.cleanup`). The participant page
retries 5xx answers with backoff, keeping the rating, so it goes through once the storage is
writable again.

Recognised causes: ``OSError`` with ``ENOSPC``, ``EDQUOT``, ``EROFS``, ``EACCES`` or ``EPERM``
(writing a recording); SQLite's ``SQLITE_FULL``, ``SQLITE_READONLY*``, ``SQLITE_IOERR*`` and
``SQLITE_CANTOPEN``; PostgreSQL's ``disk_full`` (53100), ``insufficient_resources`` (53000) and
``read_only_sql_transaction`` (25006). Anything else stays a 500.
"""

from __future__ import annotations

import errno
import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError

log = logging.getLogger(__name__)

RETRY_AFTER_S = 5
"""What the 503 tells a client to wait before trying again."""

STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM})
SQLITE_PREFIXES = ("SQLITE_FULL", "SQLITE_READONLY", "SQLITE_IOERR", "SQLITE_CANTOPEN")
POSTGRES_STATES = frozenset({"53100", "53000", "25006"})

MESSAGE = ("the server cannot save anything right now (its disk is full or its storage is "
           "read-only); nothing was changed: try again in a moment")


def storage_cause(exc: BaseException) -> str | None:
    """Why ``exc`` means the storage cannot be written (for the log); None if it does not."""
    if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
        return f"{errno.errorcode.get(exc.errno or 0, exc.errno)}: {exc}"
    if isinstance(exc, DBAPIError):
        orig = exc.orig
        name = str(getattr(orig, "sqlite_errorname", "") or "")
        if name.startswith(SQLITE_PREFIXES):
            return f"{name}: {orig}"
        state = str(getattr(orig, "sqlstate", "") or getattr(orig, "pgcode", "") or "")
        if state in POSTGRES_STATES:
            return f"SQLSTATE {state}: {orig}"
    return None


def install(app: FastAPI) -> None:
    """Answer storage failures with 503 (others are re-raised: a 500)."""

    async def unwritable(request: Request, exc: Exception) -> JSONResponse:
        cause = storage_cause(exc)
        if cause is None:
            raise exc
        log.error("storage not writable, %s %s answered 503: %s", request.method,
                  request.url.path, cause)
        return JSONResponse({"detail": MESSAGE}, status_code=503,
                            headers={"Retry-After": str(RETRY_AFTER_S),
                                     "Cache-Control": "no-store"})

    app.add_exception_handler(OSError, unwritable)
    app.add_exception_handler(DBAPIError, unwritable)


__all__ = ["MESSAGE", "RETRY_AFTER_S", "install", "storage_cause"]
