"""When the server cannot write (a full disk, a read-only database or recordings folder) or cannot
reach its database (restarting, shut down, the network to it cut).

Such a request is answered ``503 Service Unavailable`` with a JSON message and ``Retry-After``,
and the cause is logged. Nothing acknowledged is lost: a rating is acknowledged only after its
transaction committed, and a request that fails on the way rolls back (and deletes the recordings
it had written, :func:`server.participants.recording_files.cleanup`). The participant page
retries 5xx answers with backoff, keeping the rating, so it goes through once the storage is
writable again.

Recognised causes: ``OSError`` with ``ENOSPC``, ``EDQUOT``, ``EROFS``, ``EACCES`` or ``EPERM``
(writing a recording); SQLite's ``SQLITE_FULL``, ``SQLITE_READONLY*``, ``SQLITE_IOERR*`` and
``SQLITE_CANTOPEN``; PostgreSQL's ``disk_full`` (53100), ``insufficient_resources`` (53000) and
``read_only_sql_transaction`` (25006). The database out of reach: a connection SQLAlchemy found
dead (``connection_invalidated``: the server closed it, e.g. at a restart), PostgreSQL's
connection exceptions (class 08), ``admin_shutdown``, ``crash_shutdown`` and
``cannot_connect_now`` (57P01–57P03: "terminating connection due to administrator command", "the
database system is shutting down" / "is starting up"), a connection that could not be made at all
(psycopg's ``OperationalError`` without a state: "connection refused"), and a full connection pool
(SQLAlchemy's pool ``TimeoutError``). Each such request logs one line (no traceback). Anything
else stays a 500.

A rating whose connection broke during its ``COMMIT`` may have been stored or not; the 503 makes
the page send it again, and a repeated rating is answered with the same result and changes
nothing, so it is stored exactly once either way.
"""

from __future__ import annotations

import errno
import logging

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

from server.core.http import redact

log = logging.getLogger(__name__)

RETRY_AFTER_S = 5
"""What the 503 of a full disk or read-only storage tells a client to wait before trying again."""
UNREACHABLE_RETRY_AFTER_S = 2
"""What the 503 of an unreachable database tells a client to wait (a restart takes seconds)."""

STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM})
SQLITE_PREFIXES = ("SQLITE_FULL", "SQLITE_READONLY", "SQLITE_IOERR", "SQLITE_CANTOPEN")
POSTGRES_STATES = frozenset({"53100", "53000", "25006"})

POSTGRES_UNREACHABLE_STATES = frozenset({"57P01", "57P02", "57P03"})
POSTGRES_UNREACHABLE_CLASSES = ("08",)

MESSAGE = ("the server cannot save anything right now (its disk is full or its storage is "
           "read-only); nothing was changed: try again in a moment")
UNREACHABLE_MESSAGE = ("the server cannot reach its database right now (it may be restarting); "
                       "try again in a moment")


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


def _one_line(exc: BaseException | None) -> str:
    return " ".join(str(exc).split())[:300]


def unreachable_cause(exc: BaseException) -> str | None:
    """Why ``exc`` means the database cannot be reached (for the log); None if it does not."""
    if isinstance(exc, PoolTimeoutError):
        return f"connection pool: {_one_line(exc)}"
    if not isinstance(exc, DBAPIError):
        return None
    orig = exc.orig
    state = str(getattr(orig, "sqlstate", "") or getattr(orig, "pgcode", "") or "")
    if state in POSTGRES_UNREACHABLE_STATES or state.startswith(POSTGRES_UNREACHABLE_CLASSES):
        return f"SQLSTATE {state}: {_one_line(orig)}"
    if exc.connection_invalidated:
        return f"connection lost: {_one_line(orig)}"
    module = type(orig).__module__ or ""
    if not state and module.startswith("psycopg") and type(orig).__name__ == "OperationalError":
        return f"cannot connect: {_one_line(orig)}"
    return None


def unavailable(exc: BaseException) -> tuple[str, str] | None:
    """(what, cause) if ``exc`` is a storage failure or the database out of reach: the log's
    words; None for anything else."""
    cause = storage_cause(exc)
    if cause is not None:
        return "storage not writable", cause
    cause = unreachable_cause(exc)
    if cause is not None:
        return "database unreachable", cause
    return None


def answer_503(exc: BaseException) -> JSONResponse:
    """The 503 of :func:`unavailable` ``exc``."""
    full = storage_cause(exc) is not None
    retry = RETRY_AFTER_S if full else UNREACHABLE_RETRY_AFTER_S
    return JSONResponse({"detail": MESSAGE if full else UNREACHABLE_MESSAGE}, status_code=503,
                        headers={"Retry-After": str(retry), "Cache-Control": "no-store"})


def install(app: FastAPI) -> None:
    """Answer storage failures and an unreachable database with 503 (others are re-raised: a
    500)."""

    async def unwritable(request: Request, exc: Exception) -> JSONResponse:
        found = unavailable(exc)
        if found is None:
            raise exc
        what, cause = found
        # the path as the access log has it: participant tokens are secrets
        log.error("%s, %s %s answered 503: %s", what, request.method, redact(request.url.path),
                  cause)
        return answer_503(exc)

    app.add_exception_handler(OSError, unwritable)
    app.add_exception_handler(DBAPIError, unwritable)
    app.add_exception_handler(PoolTimeoutError, unwritable)


__all__ = ["MESSAGE", "RETRY_AFTER_S", "UNREACHABLE_MESSAGE", "UNREACHABLE_RETRY_AFTER_S",
           "answer_503", "install", "storage_cause", "unavailable", "unreachable_cause"]
