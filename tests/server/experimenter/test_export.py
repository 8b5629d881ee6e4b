"""CSV export: every rating exactly once with the same values, formula injection neutralised,
UTF-8, stable columns described by the data dictionary, CLI = download buttons."""

from __future__ import annotations

import csv
import datetime as dt
import io
import re
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from server.cli import app as cli_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from server.core.settings import Settings
from server.experimenter import export
from tests.utils.admin import BEARER, admin_client, create_study, run_participant
from tests.utils.server import ScriptedEngine

DICTIONARY = Path(__file__).resolve().parents[3] / "docs" / "data-dictionary.md"


def read_csv(text: str) -> tuple[list[str], list[dict[str, str]]]:
    rows = list(csv.reader(io.StringIO(text, newline="")))
    return rows[0], [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]


def typed(table: str, row: dict[str, str]) -> dict[str, Any]:
    kinds = {c.name: c.kind for c in export.TABLES[table]}
    return {k: export.parse_cell(kinds[k], v) for k, v in row.items()}


# ------------------------------------------------------------------------------- cells


@pytest.mark.parametrize("text", ["=1+1", "+1", "-2+3", "@SUM(A1)", "\tx", "\rx",
                                  "=HYPERLINK(\"http://x\")", "'quoted"])
def test_text_that_could_start_a_formula_gets_an_apostrophe(text: str) -> None:
    cell = export.format_cell("text", text)
    assert cell == "'" + text
    assert export.parse_cell("text", cell) == text  # reversible


def test_plain_text_numbers_and_times_are_left_alone() -> None:
    assert export.format_cell("text", "too_short") == "too_short"
    assert export.format_cell("text", "Zoë 😀") == "Zoë 😀"
    # numbers stay numbers: a negative number is not a formula and is not prefixed
    assert export.format_cell("float", -0.123456789012345) == "-0.123456789012345"
    assert float(export.format_cell("float", -1e-7)) == -1e-7
    assert export.format_cell("int", -3) == "-3"
    assert export.format_cell("bool", True) == "1" and export.format_cell("bool", False) == "0"
    when = dt.datetime(2025, 5, 1, 9, 30, 12, 123456, tzinfo=dt.UTC)
    assert export.format_cell("datetime", when) == "2025-05-01T09:30:12.123456+00:00"
    assert export.parse_cell("datetime", "2025-05-01T09:30:12.123456+00:00") == when
    assert export.format_cell("float", None) == "" and export.parse_cell("float", "") is None
    # JSON that begins with a minus sign (a bare negative number) is neutralised like text
    assert export.format_cell("json", -1) == "'-1" and export.parse_cell("json", "'-1") == -1
    assert export.format_cell("json", {"b": 1, "a": [1.5]}) == '{"a":[1.5],"b":1}'


# ----------------------------------------------------------------------------- round trip


def _populate(c: Any) -> list[str]:
    create_study(c, "pilot")
    tokens = [
        run_participant(c, "pilot", succeed_at={0: 3, 1: None}, external_id="=1+2"),
        run_participant(c, "pilot", succeed_at={0: None, 1: 2}, external_id="-Zoë 😀, \"q\""),
        run_participant(c, "pilot", stop_after=3, external_id="@p3"),
        run_participant(c, "demo", stop_after=1),
    ]
    return tokens


def test_every_rating_appears_exactly_once_with_the_same_values(
    settings: Settings, tmp_path: Path
) -> None:
    with admin_client(settings) as c:
        tokens = _populate(c)
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as session:
        # the scripted engine never lands within the 5 cm hit radius: move one rated throw in,
        # just inside it (the other one just outside), to see `hit` both ways
        inside, outside = session.scalars(select(Throw).where(Throw.rated_at.is_not(None))
                                          .order_by(Throw.id).limit(2)).all()
        inside.distance, outside.distance = 0.0499, 0.0501
        session.commit()
        written = export.export_all(session, tmp_path / "out")
    with make_sessionmaker(engine)() as session:
        throws = session.scalars(select(Throw)).all()
        rated = [t for t in throws if t.rated_at is not None]
        runs = session.scalars(select(Run)).all()
        n_runs = len(runs)
        current = {r.current_throw_id for r in runs if r.current_throw_id is not None}
        n_events = len(session.scalars(select(Event)).all())
        participants = {p.id: p for p in session.scalars(select(Participant))}
    engine.dispose()
    assert len(rated) >= 15 and len(throws) > len(rated)  # some are infeasible or current
    by_table = {r.table: r for r in written}
    assert [r.path.name for r in written] == [
        "participants.csv", "runs.csv", "throws.csv", "proposals.csv", "events.csv"]
    raw = (tmp_path / "out" / "throws.csv").read_bytes()
    assert not raw.startswith(b"\xef\xbb\xbf") and b"\r\n" in raw  # UTF-8 without BOM, RFC 4180
    text = raw.decode("utf-8")
    for token in tokens:
        assert token not in text
    cols, rows = read_csv(text)
    assert cols == export.header("throws")
    assert by_table["throws"].rows == len(rows) == len(rated)
    exported = {}
    for row in rows:
        t = typed("throws", row)
        assert t["throw_id"] not in exported, "a throw appears twice"
        exported[t["throw_id"]] = t
    pcols, prows = read_csv((tmp_path / "out" / "proposals.csv").read_text("utf-8"))
    assert pcols == export.header("proposals") and by_table["proposals"].rows == len(prows)
    proposals = {}
    for row in prows:
        t = typed("proposals", row)
        assert t["throw_id"] not in proposals and t["throw_id"] not in exported
        proposals[t["throw_id"]] = t
    assert proposals and {p["kind"] for p in proposals.values()} == {"infeasible"}
    # every stored throw exactly once: rated in throws.csv, rejected in proposals.csv, or the
    # throw its run is waiting on (runs.csv's current_throw_id); every stored field the same
    for t in throws:
        if t.kind not in ("explore", "mean"):
            e = proposals.pop(t.id)
            for field in ("iteration", "attempt", "kind", "feasible", "violation", "landing_x",
                          "distance", "created_at", "timings", "theta"):
                assert e[field] == getattr(t, field), (t.id, field)
            continue
        if t.rated_at is None:
            assert t.id in current and t.id not in exported, t.id
            continue
        e = exported[t.id]
        for field in ("iteration", "attempt", "kind", "feasible", "violation", "landing_x",
                      "landing_y", "signed_error", "lateral_error", "distance", "flight_time",
                      "label", "reward", "created_at", "shown_at", "replays", "rated_at",
                      "response_time_ms", "server_response_ms", "recording_path",
                      "recording_bytes", "timings", "theta", "mean_landing_x",
                      "mean_landing_y", "mean_distance"):
            assert e[field] == getattr(t, field), (t.id, field, e[field], getattr(t, field))
        assert e["run_id"] == t.run_id
        # the hit radius of the small configuration (10 cm target) and the true hit
        assert e["target_radius"] == 0.05
        assert e["hit"] is (t.distance is not None and t.distance <= 0.05)
        # the mean policy: the scripted engine's, for shown throws; empty for rejected ones
        if t.kind in ("explore", "mean"):
            off = ScriptedEngine.mean_offset(t.iteration - 1)
            assert e["mean_distance"] == pytest.approx(abs(off), abs=1e-12)
            assert e["mean_landing_x"] == pytest.approx(e["target_x"] + off, abs=1e-12)
            assert e["mean_landing_y"] == pytest.approx(e["target_y"], abs=1e-12)
    assert not proposals  # none left over
    assert sum(e["hit"] for e in exported.values()) == 1  # the one moved within 5 cm
    rated_rows = [r for r in exported.values() if r["rated_at"] is not None]
    assert sorted(r["throw_id"] for r in rated_rows) == sorted(t.id for t in rated)
    # the other files: one row per stored row, text neutralised, values back as stored
    _, prow = read_csv((tmp_path / "out" / "participants.csv").read_text("utf-8"))
    assert len(prow) == len(participants)
    ext = {typed("participants", r)["participant_id"]: r["external_id"] for r in prow}
    for pid, p in participants.items():
        assert export.parse_cell("text", ext[pid]) == p.external_id
    assert "'=1+2" in ext.values() and "'@p3" in ext.values()
    assert any(v.startswith("'-Zoë 😀") for v in ext.values())
    questionnaires = [typed("participants", r)["questionnaire"] for r in prow]
    assert {"easier": "buttons", "comments": "=cmd|' /C calc'!A0"} in questionnaires
    _, rrows = read_csv((tmp_path / "out" / "runs.csv").read_text("utf-8"))
    assert len(rrows) == n_runs == by_table["runs"].rows
    _, erows = read_csv((tmp_path / "out" / "events.csv").read_text("utf-8"))
    assert len(erows) == n_events == by_table["events"].rows
    rated_events = [typed("events", r) for r in erows if r["kind"] == "rated"]
    assert sorted(e["throw_id"] for e in rated_events) == sorted(t.id for t in rated)


def test_no_cell_of_any_file_can_start_a_formula(settings: Settings, tmp_path: Path) -> None:
    with admin_client(settings) as c:
        _populate(c)
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as session:
        export.export_all(session, tmp_path)
    engine.dispose()
    for table, columns in export.TABLES.items():
        kinds = {col.name: col.kind for col in columns}
        _, rows = read_csv((tmp_path / f"{table}.csv").read_text("utf-8"))
        for row in rows:
            for name, cell in row.items():
                if cell[:1] in ("=", "+", "@", "\t", "\r"):
                    raise AssertionError(f"{table}.{name}: {cell!r}")
                if cell.startswith("-"):  # only a number may start with a minus sign
                    assert kinds[name] in ("int", "float"), (table, name, cell)
                    float(cell)


def test_download_buttons_give_the_same_bytes_as_the_cli(
    settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with admin_client(settings) as c:
        _populate(c)
        monkeypatch.setenv("THROWLAB_DATABASE_URL", settings.database_url)
        monkeypatch.setenv("THROWLAB_DATA_DIR", str(settings.data_dir))
        result = CliRunner().invoke(cli_app, ["export", "--out", str(tmp_path / "all")])
        assert result.exit_code == 0, result.output
        assert "throws.csv: " in result.output and "data-dictionary" in result.output
        one = CliRunner().invoke(cli_app, ["export", "--out", str(tmp_path / "pilot"),
                                           "--study", "pilot"])
        assert one.exit_code == 0, one.output
        missing = CliRunner().invoke(cli_app, ["export", "--out", str(tmp_path / "x"),
                                               "--study", "nope"])
        assert missing.exit_code == 2 and "pilot" in missing.output
        for table in export.TABLES:
            r = c.get(f"/api/admin/export/{table}.csv", headers=BEARER)
            assert r.status_code == 200
            assert r.headers["content-type"] == "text/csv; charset=utf-8"
            assert re.match(rf'attachment; filename="{table}-\d{{8}}T\d{{6}}Z\.csv"',
                            r.headers["content-disposition"])
            assert r.content == (tmp_path / "all" / f"{table}.csv").read_bytes()
            r = c.get(f"/api/admin/export/{table}.csv?study=pilot", headers=BEARER)
            assert r.content == (tmp_path / "pilot" / f"{table}.csv").read_bytes()
            assert 'filename="pilot-' in r.headers["content-disposition"]
        _, rows = read_csv((tmp_path / "pilot" / "participants.csv").read_text("utf-8"))
        assert {r["study_slug"] for r in rows} == {"pilot"} and len(rows) == 3
        assert c.get("/api/admin/export/throws.csv?study=nope", headers=BEARER).status_code == 404
        assert c.get("/api/admin/export/secrets.csv", headers=BEARER).status_code == 422


def test_the_data_dictionary_describes_every_column_in_order() -> None:
    text = DICTIONARY.read_text("utf-8")
    for table, columns in export.TABLES.items():
        section = re.search(rf"^## `{table}\.csv`\n(.*?)(?=^## |\Z)", text, re.M | re.S)
        assert section is not None, f"no section for {table}.csv"
        kinds = "|".join(export.KINDS)
        names = re.findall(rf"^\| `([a-z_0-9]+)` \| (?:{kinds}) \|", section.group(1), re.M)
        assert names == [c.name for c in columns], table
        for c in columns:  # each row gives the column's kind
            assert re.search(rf"^\| `{c.name}` \| {c.kind} \|", section.group(1), re.M), c.name
    readme = (DICTIONARY.parents[1] / "README.md").read_text("utf-8")
    assert "docs/data-dictionary.md" in readme
