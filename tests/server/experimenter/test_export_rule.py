"""One rule for test participants in every export file (issue 25 item 1): ``throwlab export`` with
and without ``--include-test``, the dashboard's downloads and its zip (item 11), participants
marked as test (and back) from the dashboard and the CLI (item 9), the configuration versions
beside the export, and an export from a folder without a database (item 12)."""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from server.cli import app as cli_app
from server.core.settings import Settings
from server.experimenter.export_bundle import FILES
from tests.utils.admin import BEARER, admin_client, create_study, run_participant


def _ids(c: TestClient) -> dict[str, int]:
    r = c.get("/api/admin/studies/small/participants", headers=BEARER)
    assert r.status_code == 200, r.text
    return {p["external_id"] or f"preview-{p['id']}": p["id"]
            for p in r.json()["participants"]}


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text, newline="")))


def _participant_ids(folder: Path) -> dict[str, set[int]]:
    """The participant ids in each CSV file of an export folder."""
    return {name: {int(r["participant_id"]) for r in _rows((folder / name).read_text("utf-8"))}
            for name in FILES}


def test_every_file_follows_one_rule_for_test_participants(
    settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("THROWLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("THROWLAB_DATA_DIR", str(settings.data_dir))
    cli = CliRunner()
    with admin_client(settings) as c:
        create_study(c)
        for ext in ("REAL-1", "REAL-2", "TEST-DASH", "TEST-CLI", "TEST-GONE", "BACK-REAL"):
            run_participant(c, "small", external_id=ext)  # each answers the questionnaire
        preview = c.post("/api/admin/studies/small/preview", headers=BEARER)
        assert preview.status_code == 201
        assert c.post(f"/api/participants/{preview.json()['token']}/consent").status_code == 200
        ids = _ids(c)
        # marked from the dashboard, from the CLI, marked and withdrawn, marked and back
        r = c.put(f"/api/admin/participants/{ids['TEST-DASH']}/test", headers=BEARER)
        assert r.status_code == 200 and r.json()["progress"]["is_test"] is True
        out = cli.invoke(cli_app, ["participants", "mark-test", str(ids["TEST-CLI"])])
        assert out.exit_code == 0 and "is a test participant" in out.output, out.output
        assert c.put(f"/api/admin/participants/{ids['TEST-GONE']}/test",
                     headers=BEARER).status_code == 200
        assert c.delete(f"/api/admin/participants/{ids['TEST-GONE']}",
                        headers=BEARER).status_code == 200
        assert c.put(f"/api/admin/participants/{ids['BACK-REAL']}/test",
                     headers=BEARER).status_code == 200
        out = cli.invoke(cli_app, ["participants", "mark-test", "--undo", str(ids["BACK-REAL"])])
        assert out.exit_code == 0 and "is a real participant" in out.output, out.output
        r = c.delete(f"/api/admin/participants/{ids['REAL-2']}/test", headers=BEARER)
        assert r.status_code == 200 and r.json()["progress"]["is_test"] is False  # no change
        assert c.put("/api/admin/participants/424242/test", headers=BEARER).status_code == 404
        assert c.put(f"/api/admin/participants/{ids['TEST-GONE']}/test",
                     headers=BEARER).status_code == 409  # withdrawn: nothing left to change
        listed = cli.invoke(cli_app, ["participants", "list", "--study", "small"])
        assert listed.output.splitlines()[0] == "id\tphase\tflags\texternal_id"
        assert f"{ids['TEST-CLI']}\tdone\ttest\tTEST-CLI" in listed.output

        test_ids = {ids["TEST-DASH"], ids["TEST-CLI"], ids["TEST-GONE"],
                    *(v for k, v in ids.items() if k.startswith("preview-"))}
        real_ids = {ids["REAL-1"], ids["REAL-2"], ids["BACK-REAL"]}
        assert len(test_ids) == 4 and set(ids.values()) == test_ids | real_ids

        for flag, folder in (([], tmp_path / "real"), (["--include-test"], tmp_path / "all")):
            out = cli.invoke(cli_app, ["export", "--out", str(folder), "--study", "small", *flag])
            assert out.exit_code == 0, out.output
            assert f"{folder / 'questionnaire.csv'}: " in out.output
            # the dashboard: each file and the zip, the same bytes
            query = {"study": "small", **({"include_test": "true"} if flag else {})}
            for name in FILES:
                r = c.get(f"/api/admin/export/{name}", headers=BEARER, params=query)
                assert r.status_code == 200 and r.content == (folder / name).read_bytes(), name
            r = c.get("/api/admin/export.zip", headers=BEARER, params=query)
            assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
            assert 'filename="small-export-' in r.headers["content-disposition"]
            with zipfile.ZipFile(io.BytesIO(r.content)) as zf:
                assert zf.namelist() == [*FILES, "configs/small-v1.toml"]
                for name in zf.namelist():
                    assert zf.read(name) == (folder / name).read_bytes(), name
        # the configuration beside the export is the study's TOML as stored
        detail = c.get("/api/admin/studies/small", headers=BEARER).json()
        assert (tmp_path / "real" / "configs" / "small-v1.toml").read_text("utf-8") == \
            detail["configs"][0]["toml"]

    without, with_tests = _participant_ids(tmp_path / "real"), _participant_ids(tmp_path / "all")
    for name in FILES:  # not one row of a test participant in any file without the flag
        assert not without[name] & test_ids, name
        assert "TEST-" not in (tmp_path / "real" / name).read_text("utf-8"), name
    assert without["participants.csv"] == without["questionnaire.csv"] == real_ids
    # ... and every test participant with it (the withdrawn stub has neither runs nor throws)
    assert with_tests["participants.csv"] == with_tests["questionnaire.csv"] == \
        test_ids | real_ids
    assert with_tests["throws.csv"] >= {ids["TEST-DASH"], ids["TEST-CLI"]}
    flags = {int(r["participant_id"]): r["test"]
             for r in _rows((tmp_path / "all" / "participants.csv").read_text("utf-8"))}
    assert {p for p, t in flags.items() if t == "1"} == test_ids


def test_an_export_without_a_database_is_one_line_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("THROWLAB_DATABASE_URL", raising=False)
    monkeypatch.delenv("THROWLAB_DATA_DIR", raising=False)
    r = CliRunner().invoke(cli_app, ["export", "--out", "out"])
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and "THROWLAB_DATA_DIR" in lines[0], r.output
    assert str(tmp_path / "data" / "throwlab.sqlite3") in lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "data").exists()
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "throwlab.sqlite3").write_bytes(b"")  # a file, but no ThrowLab tables
    r = CliRunner().invoke(cli_app, ["participants", "list"])
    assert r.exit_code == 2 and "no ThrowLab tables" in r.output and "Traceback" not in r.output
