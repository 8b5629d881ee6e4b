"""A withdrawal leaves a stub with exactly the columns it names, and on SQLite no trace of the
erased values in the database's files even where the connection would not overwrite deleted
pages by itself (:func:`server.experimenter.participants.withdraw`)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from sqlalchemy import event, select, update

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Participant
from server.core.settings import Settings
from server.experimenter.participants import withdraw
from tests.utils.admin import BEARER, admin_client, create_study, run_participant

EXTERNAL_ID = "PID-77c1-withdrawn"
USER_AGENT = "Mozilla/5.0 (X11) SecretBrowser/4.2.1-b7e9"
WEBGL = "ANGLE (SecretGPU 9c1d-Renderer)"

STUB_COLUMNS = {"id", "study_id", "config_id", "token", "seq", "condition_order", "order_key",
                "target_index", "phase", "created_at", "last_activity_at", "is_test",
                "withdrawn_at"}
"""The columns a withdrawn participant's row keeps a value in: written out here, not read from
``KEPT_AFTER_WITHDRAWAL`` (a personal column added to that set must fail this test)."""


def _participants_csv(c: Any) -> dict[int, dict[str, str]]:
    r = c.get("/api/admin/export/participants.csv", headers=BEARER,
              params={"include_test": "true"})
    assert r.status_code == 200, r.text
    return {int(row["participant_id"]): row for row in csv.DictReader(io.StringIO(r.text))}


def test_the_stub_keeps_no_personal_column_and_no_deleted_page_keeps_the_values(
        settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c)
        token = run_participant(c, "small", external_id=EXTERNAL_ID)
        engine = make_engine(settings.database_url)
        sqlite = engine.dialect.name == "sqlite"
        if sqlite:  # the test's connections do not zero deleted pages: only withdraw()'s pragma
            @event.listens_for(engine, "connect")
            def _no_secure_delete(dbapi_connection: Any, _record: Any) -> None:
                dbapi_connection.execute("PRAGMA secure_delete = OFF")

        factory = make_sessionmaker(engine)
        try:
            with factory() as s:
                if sqlite:
                    assert s.connection().exec_driver_sql(
                        "PRAGMA secure_delete").scalar() == 0
                p = s.scalars(select(Participant).where(Participant.token == token)).one()
                pid, code = p.id, p.completion_code
                assert p.phase == "done" and code and len(code) >= 6
                s.execute(update(Participant).where(Participant.id == pid).values(
                    user_agent=USER_AGENT, viewport_width=1234, viewport_height=567,
                    device_pixel_ratio=1.75, webgl_renderer=WEBGL))
                s.commit()
            before = _participants_csv(c)[pid]
            assert (before["external_id"], before["completion_code"], before["user_agent"],
                    before["viewport_width"], before["viewport_height"],
                    before["device_pixel_ratio"], before["webgl_renderer"]) == (
                EXTERNAL_ID, code, USER_AGENT, "1234", "567", "1.75", WEBGL)
            secrets = [EXTERNAL_ID, code, USER_AGENT, WEBGL, token]
            files: list[Path] = []
            if sqlite:
                db = Path(settings.database_url.removeprefix("sqlite:///"))
                files = [db, db.with_name(db.name + "-wal")]
                data = b"".join(f.read_bytes() for f in files if f.exists())
                assert all(v.encode() in data for v in secrets)  # (so the check below counts)

            with factory() as s:
                out = withdraw(s, pid, settings.recordings_dir)
            assert out.participant_id == pid and out.runs == 2

            with factory() as s:
                stub = s.get(Participant, pid)
                assert stub is not None
                kept = {col.name for col in Participant.__table__.columns
                        if getattr(stub, col.key) is not None}
                assert kept == STUB_COLUMNS
                assert (stub.phase, stub.is_test, stub.completion_code, stub.external_id,
                        stub.user_agent, stub.viewport_width, stub.viewport_height,
                        stub.device_pixel_ratio, stub.webgl_renderer) == (
                    "withdrawn", False, None, None, None, None, None, None, None)
                assert stub.token != token
        finally:
            engine.dispose()
        row = _participants_csv(c)[pid]
        assert row["withdrawn"] == "1"
        for name in ("external_id", "completion_code", "completed_at", "consent_at",
                     "user_agent", "viewport_width", "viewport_height", "device_pixel_ratio",
                     "webgl_renderer", "questionnaire", "external_ids", "current_run"):
            assert row[name] == "", name
        for f in files:
            if f.exists():
                data = f.read_bytes()
                assert not [v for v in secrets if v.encode() in data], f

