"""The experimenter manages participants: test participants (Preview), exclusion and withdrawal
(erasure), on SQLite and PostgreSQL (:mod:`server.experimenter.participants`)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import String, Text, cast, func, select
from typer.testing import CliRunner

from server.cli import app as cli_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Base, Event, Participant, Run, Throw
from server.core.settings import Settings
from server.experimenter import export
from server.experimenter.participants import KEPT_AFTER_WITHDRAWAL
from tests.utils.admin import BEARER, admin_client, create_study, run_participant

SECRET_ID = "PID-5f3e-secret"
SECRET_ANSWER = "my cat is called Ferdinand"


def _participants(c: TestClient, slug: str = "small") -> list[dict[str, Any]]:
    r = c.get(f"/api/admin/studies/{slug}/participants", headers=BEARER)
    assert r.status_code == 200, r.text
    out: list[dict[str, Any]] = r.json()["participants"]
    return out


def _export(c: TestClient, table: str, **params: Any) -> list[dict[str, str]]:
    r = c.get(f"/api/admin/export/{table}.csv", headers=BEARER, params=params)
    assert r.status_code == 200, r.text
    return list(csv.DictReader(io.StringIO(r.text)))


def _preview(c: TestClient, slug: str = "small") -> str:
    r = c.post(f"/api/admin/studies/{slug}/preview", headers=BEARER)
    assert r.status_code == 201, r.text
    return str(r.json()["token"])


def _join(c: TestClient, slug: str = "small") -> str:
    r = c.post(f"/api/studies/{slug}/participants")
    assert r.status_code == 201, r.text
    return str(r.json()["token"])


def _order(c: TestClient, token: str) -> str:
    state = c.post(f"/api/participants/{token}/consent").json()
    return str(state["condition"])


def test_test_participants_are_not_counted_listed_apart_and_left_out(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.app.state.baseline_cache = None  # type: ignore[attr-defined]
        create_study(c)
        first = _order(c, _join(c))
        # three previews: all would take the least-used order, and none shifts the balance
        previews = [_preview(c) for _ in range(3)]
        assert {_order(c, t) for t in previews} == {"signed" if first == "unsigned"
                                                    else "unsigned"}
        second = _order(c, _join(c))
        assert second != first  # the real second participant gets the other order
        # a test participant goes through the whole real protocol
        run_participant_token = previews[0]
        assert c.get(f"/api/participants/{run_participant_token}").json()["phase"] == \
            "instructions"
        listed = _participants(c)
        assert sorted(p["is_test"] for p in listed) == [False, False, True, True, True]
        summary = c.get("/api/admin/studies", headers=BEARER).json()
        small = next(s for s in summary if s["slug"] == "small")
        assert (small["participants"], small["tests"]) == (2, 3)
        # export and results: without the test participants unless asked for
        assert len(_export(c, "participants", study="small")) == 2
        rows = _export(c, "participants", study="small", include_test="true")
        assert sorted(r["test"] for r in rows) == ["0", "0", "1", "1", "1"]
        res = c.get("/api/admin/studies/small/results", headers=BEARER).json()
        assert (res["participants"], res["participants_test"]) == (2, 3)
        res = c.get("/api/admin/studies/small/results?include_test=true", headers=BEARER).json()
        assert res["participants"] == 5 and res["include_test"] is True


def test_preview_works_in_a_closed_study_and_not_in_an_archived_one(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c)
        assert c.patch("/api/admin/studies/small", headers=BEARER,
                       json={"is_open": False}).status_code == 200
        assert c.post("/api/studies/small/participants").status_code == 409
        _preview(c)
        assert c.patch("/api/admin/studies/small", headers=BEARER,
                       json={"archived": True}).status_code == 200
        r = c.post("/api/admin/studies/small/preview", headers=BEARER)
        assert r.status_code == 409 and "archived" in r.json()["detail"]


def test_an_excluded_participant_is_kept_flagged_and_left_out_of_results(
    settings: Settings,
) -> None:
    with admin_client(settings) as c:
        c.app.state.baseline_cache = None  # type: ignore[attr-defined]
        create_study(c)
        run_participant(c, "small", succeed_at={0: 2, 1: 2})
        run_participant(c, "small", succeed_at={0: 4, 1: 4})
        ids = sorted(p["id"] for p in _participants(c))
        before = c.get("/api/admin/studies/small/results", headers=BEARER).json()
        assert before["participants_done"] == 2 and before["runs_finished"] == 4
        blank = c.put(f"/api/admin/participants/{ids[0]}/exclusion", headers=BEARER,
                      json={"reason": "   "})
        assert blank.status_code == 422
        r = c.put(f"/api/admin/participants/{ids[0]}/exclusion", headers=BEARER,
                  json={"reason": "did not watch the throws"})
        assert r.status_code == 200, r.text
        assert r.json()["progress"]["excluded"] is True
        assert r.json()["progress"]["exclusion_reason"] == "did not watch the throws"
        after = c.get("/api/admin/studies/small/results", headers=BEARER).json()
        assert (after["participants"], after["participants_done"], after["runs_finished"],
                after["participants_excluded"]) == (1, 1, 2, 1)
        rows = {int(r["participant_id"]): r for r in _export(c, "participants")
                if r["study_slug"] == "small"}
        assert rows[ids[0]]["excluded"] == "1"
        assert rows[ids[0]]["exclusion_reason"] == "did not watch the throws"
        assert rows[ids[1]]["excluded"] == "0" and rows[ids[1]]["exclusion_reason"] == ""
        throws = [t for t in _export(c, "throws") if int(t["participant_id"]) == ids[0]]
        assert throws and {t["excluded"] for t in throws} == {"1"}
        # lifted: counted again
        assert c.delete(f"/api/admin/participants/{ids[0]}/exclusion",
                        headers=BEARER).status_code == 200
        again = c.get("/api/admin/studies/small/results", headers=BEARER).json()
        assert again["participants_done"] == 2 and again["runs_finished"] == 4


def _everything(session: Any) -> list[str]:
    """Every cell of every table, as text."""
    out: list[str] = []
    for table in Base.metadata.sorted_tables:
        cols = [cast(col, Text) if not isinstance(col.type, String) else col
                for col in table.columns]
        for row in session.execute(select(*cols)):
            out.extend(str(v) for v in row if v is not None)
    return out


def test_withdrawal_erases_everything_of_the_participant(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.app.state.baseline_cache = None  # type: ignore[attr-defined]
        create_study(c)
        kept_token = run_participant(c, "small", external_id="PID-kept")
        token = run_participant(c, "small", external_id=SECRET_ID)
        base = f"/api/participants/{token}"
        listed = {p["external_id"]: p for p in _participants(c)}
        pid, kept_pid = listed[SECRET_ID]["id"], listed["PID-kept"]["id"]
        # a personal answer in the questionnaire (run_participant answered it already: edit the
        # stored answers like a second participant's would look)
        engine = make_engine(settings.database_url)
        factory = make_sessionmaker(engine)
        with factory() as s:
            p = s.get(Participant, pid)
            assert p is not None
            p.questionnaire = {"comments": SECRET_ANSWER}
            s.commit()
            run_ids = list(s.scalars(select(Run.id).where(Run.participant_id == pid)))
            n_throws = s.scalar(select(func.count()).select_from(Throw)
                                .where(Throw.run_id.in_(run_ids)))
            paths = list(s.scalars(select(Throw.recording_path)
                                   .where(Throw.run_id.in_(run_ids),
                                          Throw.recording_path.is_not(None))))
            kept_before = s.scalar(select(func.count()).select_from(Event)
                                   .where(Event.participant_id == kept_pid))
        assert len(run_ids) == 2 and n_throws and paths
        folder = settings.recordings_dir / f"p{pid}"
        assert all((settings.recordings_dir / p).is_file() for p in paths)

        sqlite_files: list[Path] = []
        if settings.database_url.startswith("sqlite"):
            db = Path(settings.database_url.removeprefix("sqlite:///"))
            sqlite_files = [db, db.with_name(db.name + "-wal")]
            # before: the values are in the database's files (so the check after means something)
            assert any(SECRET_ANSWER.encode() in f.read_bytes() for f in sqlite_files
                       if f.exists())

        r = c.delete(f"/api/admin/participants/{pid}", headers=BEARER)
        assert r.status_code == 200, r.text
        out = r.json()
        assert (out["runs"], out["throws"], out["recordings"]) == (2, n_throws, len(paths))

        # -- no table keeps anything of theirs but the stub and one event without personal data
        with factory() as s:
            for table in Base.metadata.sorted_tables:
                if "participant_id" in table.columns and table.name != "events":
                    n = s.scalar(select(func.count()).select_from(table)
                                 .where(table.c.participant_id == pid))
                    assert n == 0, table.name
            assert s.scalar(select(func.count()).select_from(Throw)
                            .where(Throw.run_id.in_(run_ids))) == 0
            events = list(s.scalars(select(Event).where(Event.participant_id == pid)))
            assert [(e.kind, e.run_id, e.throw_id) for e in events] == [("withdrawn", None, None)]
            assert set(events[0].data or {}) == {"phase", "seq", "test"}
            stub = s.get(Participant, pid)
            assert stub is not None and stub.phase == "withdrawn" and stub.token != token
            assert stub.withdrawn_at is not None
            for column in Participant.__table__.columns:
                if column.name not in KEPT_AFTER_WITHDRAWAL:
                    assert getattr(stub, column.key) is None, column.name
            cells = _everything(s)
            assert not [x for x in cells if SECRET_ID in x or SECRET_ANSWER in x or token in x]
            # the other participant is untouched
            assert s.scalar(select(func.count()).select_from(Event)
                            .where(Event.participant_id == kept_pid)) == kept_before
        engine.dispose()
        # -- no file: recordings gone, and on SQLite not even in the database's pages
        assert not folder.exists()
        assert not any((settings.recordings_dir / p).exists() for p in paths)
        for f in sqlite_files:
            if f.exists():
                data = f.read_bytes()
                assert SECRET_ID.encode() not in data and SECRET_ANSWER.encode() not in data, f
        # -- no export
        for table in export.TABLES:
            text = c.get(f"/api/admin/export/{table}.csv", headers=BEARER,
                         params={"include_test": "true"}).text
            assert SECRET_ID not in text and SECRET_ANSWER not in text, table
        rows = [r for r in _export(c, "participants") if int(r["participant_id"]) == pid]
        assert len(rows) == 1 and rows[0]["withdrawn"] == "1" and rows[0]["external_id"] == ""
        assert not [r for r in _export(c, "throws") if int(r["participant_id"]) == pid]
        assert [r["kind"] for r in _export(c, "events")
                if int(r["participant_id"]) == pid] == ["withdrawn"]
        # -- the old link is dead; the dashboard shows the stub; a second withdrawal is refused
        assert c.get(base).status_code == 404
        assert c.get(f"/api/participants/{kept_token}").status_code == 200
        assert {p["id"]: p["withdrawn"] for p in _participants(c)}[pid] is True
        again = c.delete(f"/api/admin/participants/{pid}", headers=BEARER)
        assert again.status_code == 409 and "withdrawn" in again.json()["detail"]
        assert c.delete("/api/admin/participants/999999", headers=BEARER).status_code == 404
        summary = c.get("/api/admin/studies", headers=BEARER).json()
        small = next(s for s in summary if s["slug"] == "small")
        assert (small["participants"], small["withdrawn"], small["done"]) == (1, 1, 1)


def test_the_cli_excludes_and_withdraws(settings: Settings,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    with admin_client(settings) as c:
        create_study(c)
        run_participant(c, "small", external_id=SECRET_ID, stop_after=3)
        pid = _participants(c)[0]["id"]
        monkeypatch.setenv("THROWLAB_DATABASE_URL", settings.database_url)
        monkeypatch.setenv("THROWLAB_DATA_DIR", str(settings.data_dir))
        cli = CliRunner()
        r = cli.invoke(cli_app, ["participants", "exclude", str(pid), "--reason", "pilot run"])
        assert r.exit_code == 0, r.output
        r = cli.invoke(cli_app, ["participants", "list", "--study", "small"])
        assert r.exit_code == 0 and f"{pid}\trating\texcluded\t{SECRET_ID}" in r.output
        r = cli.invoke(cli_app, ["participants", "withdraw", str(pid)], input="n\n")
        assert r.exit_code == 1  # not confirmed: nothing erased
        assert _participants(c)[0]["external_id"] == SECRET_ID
        r = cli.invoke(cli_app, ["participants", "withdraw", str(pid)], input="y\n")
        assert r.exit_code == 0, r.output
        # three ratings: the first run ended with the third (success), the second has its first
        # throw (the scripted engine rejects no proposal before the fourth iteration)
        assert "erased 2 runs, 4 throws" in r.output and "4 recording files" in r.output
        assert _participants(c)[0]["withdrawn"] is True
        r = cli.invoke(cli_app, ["participants", "withdraw", str(pid), "--yes"])
        assert r.exit_code == 2 and "withdrawn" in r.output
        r = cli.invoke(cli_app, ["participants", "withdraw", "424242", "--yes"])
        assert r.exit_code == 2 and "no participant 424242" in r.output
