"""The database out of reach (refused connections, a restart, a dropped connection): every route
answers 503 with ``Retry-After`` and a JSON message, never a 500, and logs one line without a
traceback (:mod:`server.core.unwritable`). The restart under load: ``test_database_restart.py``."""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

from server.app import create_app
from server.core import unwritable
from server.core.settings import Settings
from server.loadtest.live import free_port
from tests.utils.live import ADMIN_TOKEN, BEARER
from tests.utils.server import ScriptedEngine, routes

TOKEN = "A" * 43
BODIES: dict[str, Any] = {
    "/api/participants/{token}/throws/{throw_id}/rating": {"label": "3",
                                                            "response_time_ms": 800.0},
}


def _fill(path: str) -> str:
    values = {"token": TOKEN, "slug": "demo", "throw_id": "1", "participant_id": "1",
              "run_id": "1", "table": "throws", "path": "index.html", "name": "x"}
    return re.sub(r"\{([^}:]+)(?::[^}]*)?\}", lambda m: values.get(m.group(1), "1"), path)


@pytest.mark.parametrize(("orig", "why"), [
    (psycopg.errors.AdminShutdown("terminating connection due to administrator command"),
     "SQLSTATE 57P01"),
    (psycopg.errors.CannotConnectNow("the database system is shutting down"), "SQLSTATE 57P03"),
    (psycopg.errors.CrashShutdown("crash"), "SQLSTATE 57P02"),
    (psycopg.errors.ConnectionFailure("connection failure"), "SQLSTATE 08006"),
    (psycopg.OperationalError("connection refused"), "cannot connect: connection refused"),
])
def test_what_counts_as_the_database_out_of_reach(orig: Exception, why: str) -> None:
    exc = OperationalError("SELECT 1", {}, orig)
    cause = unwritable.unreachable_cause(exc)
    assert cause is not None and cause.startswith(why), cause
    assert unwritable.unavailable(exc) == ("database unreachable", cause)
    r = unwritable.answer_503(exc)
    assert r.status_code == 503 and r.headers["retry-after"] == "2"


def test_what_does_not_count() -> None:
    lost = DBAPIError("SELECT 1", {}, Exception("server closed the connection"),
                      connection_invalidated=True)
    assert unwritable.unreachable_cause(lost) == "connection lost: server closed the connection"
    assert unwritable.unreachable_cause(PoolTimeoutError("QueuePool limit")) is not None
    for other in (psycopg.errors.UniqueViolation("duplicate key"),
                  psycopg.errors.SyntaxError("syntax error"), Exception("?")):
        assert unwritable.unavailable(OperationalError("SELECT 1", {}, other)) is None
    assert unwritable.unavailable(ValueError("x")) is None


def test_every_route_answers_503_while_the_database_refuses_connections(
        data_dir: Path, caplog: pytest.LogCaptureFixture) -> None:
    nowhere = f"postgresql+psycopg://throwlab@127.0.0.1:{free_port()}/throwlab"
    settings = Settings(data_dir=data_dir, database_url=nowhere,
                        admin_token=SecretStr(ADMIN_TOKEN))
    app = create_app(settings, engine_factory=ScriptedEngine)
    answers: dict[tuple[str, str], Any] = {}
    with TestClient(app, raise_server_exceptions=False) as client, \
            caplog.at_level(logging.INFO):
        for method, path in routes(app):
            url = _fill(path)
            body = BODIES.get(path, {}) if method != "GET" else None
            answers[method, path] = client.request(method, url, headers=BEARER, json=body)
    statuses = {key: r.status_code for key, r in answers.items()}
    assert 500 not in statuses.values(), statuses
    unavailable = {key: r for key, r in answers.items() if r.status_code == 503}
    # the participant, experimenter and robot routes all read the database first
    for must in [("GET", "/api/participants/{token}"), ("POST", "/api/studies/{slug}/participants"),
                 ("GET", "/p/{token}"), ("GET", "/api/admin/studies"),
                 ("POST", "/api/participants/{token}/throws/{throw_id}/rating")]:
        assert must in unavailable, (must, statuses.get(must))
    unreachable = [key for key, r in unavailable.items()
                   if r.json() == {"detail": unwritable.UNREACHABLE_MESSAGE}]
    for key in unreachable:
        assert answers[key].headers["retry-after"] == "2", key
    # the others say so in their own words: the health check, the robot API without a token
    assert set(unavailable) - set(unreachable) == {
        ("GET", "/api/health"), ("GET", "/api/robot/next"),
        ("POST", "/api/robot/throws/{throw_id}/executed")}
    lines = [rec for rec in caplog.records if "database unreachable" in rec.getMessage()]
    assert len(lines) == len(unreachable) >= 20
    assert not [rec for rec in caplog.records if rec.exc_info], "a traceback was logged"
    assert not [rec for rec in lines if TOKEN in rec.getMessage()]  # tokens are redacted
