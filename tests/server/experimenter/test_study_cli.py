"""A study from the command line (issue 25 item 10): ``throwlab study check`` / ``create`` /
``update`` with the dashboard's messages and exit statuses, ``throwlab serve --study FILE`` on the
real server, and a configuration error that names the key the user wrote."""

from __future__ import annotations

import re
from pathlib import Path

import httpx
import pytest
from typer.testing import CliRunner

from server.cli import app as cli_app
from server.core.settings import Settings
from server.core.studyconfig import default_config_toml
from server.loadtest.live import live_server
from tests.utils.admin import BEARER, admin_client


def _toml(slug: str = "cli-study", iterations: int = 7, distances: str = "[2.6, 3.4]") -> str:
    text = default_config_toml()
    text = re.sub(r'(?m)^slug = "[^"]*"', f'slug = "{slug}"', text)
    text = re.sub(r"(?m)^max_iterations = \d+", f"max_iterations = {iterations}", text)
    return re.sub(r"(?m)^distances = \[[^\]]*\]", f"distances = {distances}", text)


def test_study_check_create_and_update_say_what_the_dashboard_says(
    settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("THROWLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("THROWLAB_DATA_DIR", str(settings.data_dir))
    cli = CliRunner()
    good, far, bad = tmp_path / "study.toml", tmp_path / "far.toml", tmp_path / "bad.toml"
    good.write_text(_toml(), "utf-8")
    far.write_text(_toml(distances="[2.4, 30.0]"), "utf-8")  # a 30 m target
    bad.write_text(_toml().replace("max_iterations = 7", "max_iterations = -3\nspeed = 2"),
                   "utf-8")
    r = cli.invoke(cli_app, ["study", "check", str(good)])
    assert r.exit_code == 0 and "valid" in r.output and "slug cli-study" in r.output, r.output
    assert "at most 7 throws" in r.output and "2.6, 3.4 m" in r.output
    with admin_client(settings) as c:
        for path in (far, bad):
            r = cli.invoke(cli_app, ["study", "check", str(path)])
            assert r.exit_code == 1, r.output
            api = c.post("/api/admin/studies", headers=BEARER,
                         json={"config_toml": path.read_text("utf-8"), "source": path.name})
            assert api.status_code == 422
            assert r.output.strip() == api.json()["detail"].strip()  # the dashboard's messages
        far_out = cli.invoke(cli_app, ["study", "check", str(far)]).output
        assert "targets.distances" in far_out and "throw.demonstration" not in far_out
        assert "max_iterations" in cli.invoke(cli_app, ["study", "check", str(bad)]).output
        missing = cli.invoke(cli_app, ["study", "check", str(tmp_path / "none.toml")])
        assert missing.exit_code == 2 and "cannot read" in missing.output

        r = cli.invoke(cli_app, ["study", "create", str(good)])
        assert r.exit_code == 0 and "/join/cli-study" in r.output, r.output
        r = cli.invoke(cli_app, ["study", "create", str(good)])
        assert r.exit_code == 2 and "exists already" in r.output
        r = cli.invoke(cli_app, ["study", "create", str(bad), "--slug", "other"])
        assert r.exit_code == 1
        r = cli.invoke(cli_app, ["study", "update", "cli-study", str(good)])
        assert r.exit_code == 0 and "v1 unchanged" in r.output, r.output
        good.write_text(_toml(iterations=9), "utf-8")
        r = cli.invoke(cli_app, ["study", "update", "cli-study", str(good)])
        assert r.exit_code == 0 and "v2 added" in r.output, r.output
        r = cli.invoke(cli_app, ["study", "update", "nope", str(good)])
        assert r.exit_code == 2 and "nope" in r.output
        detail = c.get("/api/admin/studies/cli-study", headers=BEARER).json()
        assert [v["version"] for v in detail["configs"]] == [1, 2]
        assert detail["configs"][-1]["toml"] == good.read_text("utf-8")
        assert c.get("/api/admin/studies/other", headers=BEARER).status_code == 404


@pytest.mark.slow
def test_serve_with_a_study_file_makes_then_updates_the_study(tmp_path: Path) -> None:
    study = tmp_path / "mine.toml"
    study.write_text(_toml(slug="mine", iterations=4), "utf-8")
    data = tmp_path / "data"
    data.mkdir()
    expected = ["study 'mine' made from mine.toml (configuration v1)",
                "study 'mine': mine.toml is configuration v2 (new)"]  # the same: `study update`
    for iterations, said in zip((4, 6), expected, strict=True):
        study.write_text(_toml(slug="mine", iterations=iterations), "utf-8")
        with live_server(data, args=("--study", str(study))) as url:
            info = httpx.get(f"{url}/api/studies/mine", timeout=10)
            assert info.status_code == 200, info.text
            assert httpx.get(f"{url}/join/mine", timeout=10).status_code == 200
        log = (data / "server.log").read_text()  # each start writes it anew
        assert said in log, log[-2000:]
        assert "participant link (mine):" in log and "/join/mine" in log
