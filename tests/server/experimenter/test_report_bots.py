"""``throwlab report`` on a study filled by ``throwlab bots``: half the bots rate with the
configuration's absolute raters, half with the relative rater (against the previous throw); the
report's files are written, and the previous-throw analysis tells the two kinds apart."""

from __future__ import annotations

import asyncio
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from server.cli import app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Study
from server.core.studyconfig import rater_factory
from server.experimenter import report
from server.loadtest.bots import run_bots
from server.loadtest.live import live_server
from tests.utils.admin import BEARER, TOKEN, small_config

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::RuntimeWarning")]

BOTS = 6
"""Bots per kind of rater: enough runs long enough for the per-run models."""


def _config() -> str:
    # far and near targets (longer runs than mid-range ones), kinematic throws (fast)
    # the short demonstration: runs long enough (several ratings before the first success) for
    # the per-run models, whatever the shipped learner's speed
    text = small_config(max_iterations=30, distances="[2.6, 3.0]", slug="rep").replace(
        'demonstration = "centre"', 'demonstration = "short"')
    assert 'demonstration = "short"' in text
    # a base learner seed: the runs (and so the per-run models' data) are the same every time
    text = text.replace("[power]\n", "[power]\nseed = 1\n", 1)
    assert "seed = 1" in text
    return re.sub(r'(?m)^mode = "dynamic"', 'mode = "kinematic"', text)


def test_report_on_a_study_of_absolute_and_relative_bots(
        data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = _config()
    with live_server(data_dir, env={"THROWLAB_ADMIN_TOKEN": TOKEN}) as url:
        r = httpx.post(f"{url}/api/admin/studies", headers=BEARER, json={"config_toml": text})
        assert r.status_code == 201, r.text
        for seed, relative in ((1, False), (2, True)):
            done = asyncio.run(run_bots(url, "rep", BOTS, 0.0, rater_factory(text, relative),
                                        seed=seed, fetch_recordings=False))
            assert not done.errors and all(b.completed for b in done.results)

    monkeypatch.setenv("THROWLAB_DATA_DIR", str(data_dir))
    monkeypatch.delenv("THROWLAB_DATABASE_URL", raising=False)
    out = tmp_path / "report"
    result = CliRunner().invoke(app, ["report", "--study", "rep", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in report.FIGURE_NAMES:
        png = (out / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        svg = (out / f"{name}.svg").read_bytes()
        assert ET.fromstring(svg).tag.endswith("svg") and b"iteration" in svg
    md = (out / "report.md").read_text()
    for heading in ("## Participants", "## First success per condition", "## Within participants",
                    "## Condition order", "## Questionnaire",
                    "## Do people rate against the previous throw?"):
        assert heading in md
    assert f"{2 * BOTS} participants counted" in md and f"{2 * BOTS} finished" in md
    assert "Baseline: the simulated raters of this configuration" in md
    assert "Wilcoxon signed-rank" in md and "bootstrap" in md

    # the previous-throw analysis on each kind of bot
    engine = make_engine(f"sqlite:///{data_dir / 'throwlab.sqlite3'}")
    try:
        with make_sessionmaker(engine)() as session:
            study = session.scalar(select(Study).where(Study.slug == "rep"))
            assert study is not None
            rep = report.build_report(session, study, None)
    finally:
        engine.dispose()
    external = {p.id: p.external_id or "" for p in rep.participants}
    verdicts = {}
    for kind, prefix in (("absolute", "bot-1000"), ("relative", "bot-2000")):
        runs = [r for r in rep.runs if external[r.run.participant_id].startswith(prefix)]
        assert len(runs) == 2 * BOTS
        for res in report.previous_throw_analysis(runs, ["unsigned", "signed"], rep.params):
            s = res.participants
            assert s.fitted >= 3, s
            verdicts[kind, res.condition] = s
    for cond in ("unsigned", "signed"):
        absolute, relative = verdicts["absolute", cond], verdicts["relative", cond]
        assert absolute.verdict() == "no effect of the previous throw", absolute
        assert absolute.fisher_p is not None and absolute.fisher_p > 0.05
        assert relative.verdict() == "effect of the previous throw", relative
        assert relative.fisher_p is not None and relative.fisher_p < 1e-3
        assert relative.median_beta_change is not None and relative.median_beta_change < 0
