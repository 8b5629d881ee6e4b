"""A full disk or read-only storage during a run: the participant gets a clear 503 (with
``Retry-After``) and retries; the cause is logged; no acknowledged rating is lost and nothing
half-written stays (SQLite and PostgreSQL).

The recordings folder is made really unwritable (``chattr +i`` as root, who ignores file modes;
``chmod`` otherwise). The database is switched to read-only by the database itself: SQLite's
``PRAGMA query_only`` and PostgreSQL's ``default_transaction_read_only`` on every connection the
app checks out (making the SQLite file immutable instead would crash SQLite, whose shared memory
is a mapped file).
"""

from __future__ import annotations

import logging
import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Throw
from server.core.settings import Settings
from server.core.unwritable import MESSAGE, RETRY_AFTER_S


@contextmanager
def unwritable_dir(path: Path) -> Iterator[None]:
    """``path`` refuses new files for the duration (checked)."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i", str(path)], check=True)
        undo = ["chattr", "-i", str(path)]
    else:
        path.chmod(0o555)
        undo = ["chmod", "755", str(path)]
    try:
        with pytest.raises(OSError):
            (path / "probe").write_bytes(b"x")
        yield
    finally:
        subprocess.run(undo, check=True)


@contextmanager
def read_only_database(client: TestClient) -> Iterator[None]:
    """Every connection the app checks out refuses writes, until the block ends."""
    engine = client.app.state.db_engine  # type: ignore[attr-defined]
    sqlite = engine.dialect.name == "sqlite"

    def on_checkout(dbapi_connection: Any, record: Any, proxy: Any) -> None:
        cur = dbapi_connection.cursor()
        cur.execute("PRAGMA query_only = ON" if sqlite
                    else "SET SESSION default_transaction_read_only = on")
        cur.close()
        if not sqlite:
            dbapi_connection.commit()

    def on_checkin(dbapi_connection: Any, record: Any) -> None:
        cur = dbapi_connection.cursor()
        cur.execute("PRAGMA query_only = OFF" if sqlite
                    else "SET SESSION default_transaction_read_only = off")
        cur.close()
        if not sqlite:
            dbapi_connection.commit()

    event.listen(engine, "checkout", on_checkout)
    event.listen(engine, "checkin", on_checkin)
    try:
        yield
    finally:
        event.remove(engine, "checkout", on_checkout)
        event.remove(engine, "checkin", on_checkin)
        engine.dispose()  # no connection keeps the setting


def _at_rating(client: TestClient) -> tuple[str, dict[str, Any]]:
    token = client.post("/api/studies/demo/participants").json()["token"]
    base = f"/api/participants/{token}"
    client.post(f"{base}/consent")
    state = client.post(f"{base}/next", json={"from_phase": "instructions"}).json()
    assert state["phase"] == "rating"
    client.post(f"{base}/throws/{state['throw']['id']}/shown")
    return base, state


def _rate(client: TestClient, base: str, throw_id: int, label: str = "2") -> Any:
    return client.post(f"{base}/throws/{throw_id}/rating",
                       json={"label": label, "response_time_ms": 900.0})


def _check_503(r: Any) -> None:
    assert r.status_code == 503, r.text
    assert r.json() == {"detail": MESSAGE}
    assert r.headers["retry-after"] == str(RETRY_AFTER_S)


def _rated(settings: Settings, throw_id: int) -> tuple[Any, int]:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            t = s.get(Throw, throw_id)
            n = s.scalar(select(func.count()).select_from(Event).where(
                Event.kind == "rated", Event.throw_id == throw_id))
            return (t.label if t else None), int(n or 0)
    finally:
        engine.dispose()


def test_unwritable_recordings_answer_503_and_the_retry_goes_through(
    client: TestClient, settings: Settings, caplog: pytest.LogCaptureFixture,
) -> None:
    base, state = _at_rating(client)
    throw_id = state["throw"]["id"]
    folder = next(settings.recordings_dir.glob("p*"))  # the participant's recordings
    files_before = sorted(p.name for p in folder.iterdir())
    with unwritable_dir(folder), caplog.at_level(logging.ERROR, "server.core.unwritable"):
        r = _rate(client, base, throw_id)
        _check_503(r)
        again = _rate(client, base, throw_id)  # the page retries: still refused, same answer
        _check_503(again)
    assert any("answered 503" in m and "/rating" in m and ("EPERM" in m or "EACCES" in m)
               for m in caplog.messages), caplog.messages
    # nothing changed: the throw is not rated, the participant is where they were
    assert _rated(settings, throw_id) == (None, 0)
    now = client.get(base).json()
    assert now["throw"]["id"] == throw_id and now["iteration"] == state["iteration"]
    assert sorted(p.name for p in folder.iterdir()) == files_before  # nothing half-written
    # writable again: the retried rating goes through, once
    ok = _rate(client, base, throw_id)
    assert ok.status_code == 200 and ok.json()["iteration"] == state["iteration"] + 1
    assert _rated(settings, throw_id) == ("2", 1)


def test_a_read_only_database_answers_503_and_loses_no_acknowledged_rating(
    client: TestClient, settings: Settings, caplog: pytest.LogCaptureFixture,
) -> None:
    base, state = _at_rating(client)
    first = state["throw"]["id"]
    acked = _rate(client, base, first, "3")
    assert acked.status_code == 200
    second = acked.json()["throw"]["id"]
    client.post(f"{base}/throws/{second}/shown")
    with read_only_database(client), caplog.at_level(logging.ERROR, "server.core.unwritable"):
        _check_503(_rate(client, base, second))
        _check_503(client.post("/api/studies/demo/participants"))  # joining needs a write too
        assert client.get(base).status_code == 200  # reading still works
    assert any("answered 503" in m and ("SQLITE_READONLY" in m or "25006" in m)
               for m in caplog.messages), caplog.messages
    assert _rated(settings, first) == ("3", 1)  # the acknowledged rating is there
    assert _rated(settings, second) == (None, 0)  # the refused one changed nothing
    ok = _rate(client, base, second)
    assert ok.status_code == 200
    assert _rated(settings, second) == ("2", 1)


def test_other_errors_stay_500(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    from server.participants import state

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise OSError(5, "Input/output error")  # EIO: not a storage-full/read-only cause

    monkeypatch.setattr(state, "participant_state", broken)
    token = client.post("/api/studies/demo/participants").json()["token"]
    with TestClient(client.app, raise_server_exceptions=False) as c:
        assert c.get(f"/api/participants/{token}").status_code == 500
