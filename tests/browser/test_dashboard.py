"""The experimenter dashboard in headless Chromium (Playwright), against a live server.

``throwlab serve`` runs in a subprocess on a free loopback port (real engine: PoWER, PyBullet,
viser recordings) with a known experimenter token. The test logs in through the log-in form,
creates a study with few iterations through the Studies page form, lets simulated participants
(:mod:`server.loadtest.bots`) finish it over HTTP while two slower ones are still rating, and then:
sees the finished participants and the live progress of the others update without a reload,
opens a participant's runs, replays a throw in the viser view, downloads ``throws.csv`` and
checks it against the database, and opens the results page once the simulated-rater baseline is
computed. Screenshots of the participant list and the results page go to ``docs/`` when
``THROWLAB_UPDATE_SCREENSHOT=1`` (else to the test's temporary directory).
"""

from __future__ import annotations

import asyncio
import csv
import io
import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import httpx
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Study, Throw
from server.core.studyconfig import default_config_toml, rater_factory
from server.experimenter import export
from server.loadtest.bots import BotsReport, run_bots
from server.loadtest.live import live_server
from server.participants.recording import HOLD_SECONDS
from tests.utils.axe import VIEWER_IFRAME, check_accessible
from tests.utils.browser import OpenPage, frames_drawn, settled, shot_path

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TOKEN = "dashboard-test-token-9f2c41d7e8"
SLUG = "pilot"
ITERATIONS = 12
FINISHED_BOTS = 6
SLOW_BOTS = 2
TIMEOUT_MS = 90_000


def study_toml() -> str:
    text = default_config_toml()
    text, n = re.subn(r"(?m)^max_iterations = \d+", f"max_iterations = {ITERATIONS}", text)
    assert n == 1
    text, n = re.subn(r'(?m)^name = "[^"]*"', 'name = "Pilot: stars vs. signed buttons"', text)
    assert n == 1
    text, n = re.subn(r"(?m)^distances = \[[^\]]*\]", "distances = [2.6, 3.0, 3.4]", text)
    assert n == 1
    return text


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    data = tmp_path_factory.mktemp("dashboard")
    with live_server(data, env={"THROWLAB_ADMIN_TOKEN": TOKEN}) as url:
        yield url, data
    assert TOKEN not in (data / "server.log").read_text()  # never logged


def run_bots_sync(url: str, n: int, think: float, seed: int) -> BotsReport:
    """Bots on their own event loop (Playwright's sync API holds this thread's loop)."""
    return asyncio.run(run_bots(url, SLUG, n, think, rater_factory(study_toml()), seed=seed))


def in_thread(url: str, n: int, think: float, seed: int) -> tuple[threading.Thread,
                                                                   list[BotsReport]]:
    out: list[BotsReport] = []
    thread = threading.Thread(target=lambda: out.append(run_bots_sync(url, n, think, seed)))
    thread.start()
    return thread, out


# The viser client's own playback bar in the replay's iframe: its time and length.
CLIENT_CLOCK = """() => { const d = document.getElementById('viewer').contentDocument;
  const s = d && d.querySelector('[role=slider]');
  return s ? [parseFloat(s.getAttribute('aria-valuenow')),
              parseFloat(s.getAttribute('aria-valuemax')),
              getComputedStyle(s.closest('.mantine-Paper-root')).display] : null; }"""


def _replay_bar(page: Any) -> tuple[float, float, str]:
    """Our replay bar: its time, its end (s) and the clock it shows."""
    value, top = page.eval_on_selector("#replay-time", "el => [el.value, el.max]")
    return float(value), float(top), page.inner_text("#replay-clock")


def _check_replay_bar(page: Any) -> None:
    """The replay's bar spans the throw (the recording without its 60 s hold on the landing),
    plays to the landing and stops there, seeks, and plays again from the start."""
    page.wait_for_selector("#replay-bar:not([hidden])", timeout=TIMEOUT_MS)
    page.wait_for_function(f"() => {{ const c = ({CLIENT_CLOCK})(); return c && c[1] > 0; }}",
                           timeout=TIMEOUT_MS)
    now, length, display = page.evaluate(CLIENT_CLOCK)
    assert display == "none"  # the client's own bar (the throw in its first 5 %) is hidden
    _, end, _ = _replay_bar(page)
    assert end == pytest.approx(length - HOLD_SECONDS, abs=0.01)
    assert 1.0 < end < 6.0, end  # lead-in and one throw
    # It plays to the landing and stops there (not into the hold).
    page.wait_for_function("() => { const r = document.getElementById('replay-time');"
                           " return parseFloat(r.value) >= parseFloat(r.max); }",
                           timeout=TIMEOUT_MS)
    page.wait_for_selector("#replay-play:text-is('Play')", timeout=TIMEOUT_MS)
    stopped = page.evaluate(CLIENT_CLOCK)[0]
    # stopped once past the landing (the page stops the client from half a second after it),
    # early in the hold rather than played through it
    assert end + 0.5 - 0.01 <= stopped < end + HOLD_SECONDS / 2, (stopped, end)
    frames_drawn(page, 30, "#viewer")  # 30 frames in which a running client would move on
    assert page.evaluate(CLIENT_CLOCK)[0] == stopped
    # the clock shows the landing to 0.1 s (the page rounds its unrounded time, `end` is the
    # bar's 0.01 s value, so a half-way value may round either way)
    at, _, landing, unit = _replay_bar(page)[2].split()
    assert at == landing and unit == "s" and abs(float(landing) - end) <= 0.05 + 1e-9, (at, end)
    # Dragging our bar seeks the client (and pauses it).
    page.fill("#replay-time", f"{end / 2:.2f}")
    page.wait_for_function(f"() => Math.abs(({CLIENT_CLOCK})()[0] - {end / 2:.2f}) < 0.02")
    frames_drawn(page, 30, "#viewer")  # paused there: it does not move on
    assert abs(page.evaluate(CLIENT_CLOCK)[0] - end / 2) < 0.02
    # Play goes on from there; at the end, Play starts the throw again.
    page.click("#replay-play")
    page.wait_for_function(f"() => ({CLIENT_CLOCK})()[0] > {end / 2 + 0.2:.2f}", timeout=TIMEOUT_MS)
    # stopped at the landing: the client's clock there and the button back to Play (the label
    # alone also flips when a starved client draws nothing for 300 ms)
    page.wait_for_function(f"() => ({CLIENT_CLOCK})()[0] >= {end + 0.49:.2f} && document"
                           ".getElementById('replay-play').textContent === 'Play'",
                           timeout=TIMEOUT_MS)
    page.click("#replay-play")
    page.wait_for_function(f"() => ({CLIENT_CLOCK})()[0] < {end / 2:.2f}", timeout=TIMEOUT_MS)


def _check_proposal_in_words(page: Any, url: str, data: Path) -> None:
    """A throw shown after the robot could not execute its iteration's first proposal reads
    "iteration i, proposal k" in the throws table (attempt counts from 0)."""
    engine = make_engine(f"sqlite:///{data / 'throwlab.sqlite3'}")
    try:
        with make_sessionmaker(engine)() as s:
            found = s.execute(
                select(Throw.id, Throw.iteration, Throw.attempt, Participant.id)
                .join(Run, Throw.run_id == Run.id).join(Participant)
                .join(Study, Participant.study_id == Study.id)
                .where(Study.slug == SLUG, Throw.attempt > 0, Throw.recording_path.is_not(None))
                .order_by(Throw.id)).first()
    finally:
        engine.dispose()
    assert found is not None, "no re-proposal among the bots' throws: nothing to show in words"
    throw_id, iteration, attempt, participant_id = found
    page.goto(f"{url}/admin/participants/{participant_id}")
    cell = page.locator(f"tr[data-throw='{throw_id}'] td").first
    cell.wait_for(timeout=TIMEOUT_MS)
    assert cell.inner_text() == f"iteration {iteration}, proposal {attempt + 1}"
    first = page.locator("tr[data-throw] td:first-child").first.inner_text()
    assert re.fullmatch(r"\d+|iteration \d+, proposal \d+", first), first
    assert not page.locator("tr[data-throw] td:first-child", has_text=re.compile(r"^\d+\.\d+$")
                            ).count()


def test_dashboard(server: tuple[str, Path], open_page: OpenPage, tmp_path: Path) -> None:
    url, data = server
    # bypass_csp: axe's script tag gets in (the pages allow only their own scripts)
    tab = open_page(1440, 900, accept_downloads=True, bypass_csp=True)
    context, page, errors = tab.context, tab.page, tab.errors
    requests: list[str] = []
    context.on("request", lambda req: requests.append(req.url))

    # -- log in: a dashboard page without the token sends the browser to the log-in form, which
    #    answers 200: the browser's console stays free of errors
    response = page.goto(f"{url}/admin/")
    assert response is not None and response.status == 200
    assert page.url == f"{url}/admin/login?next=%2Fadmin%2F"
    page.wait_for_load_state("load")
    assert tab.console_errors == [], tab.console_errors
    check_accessible(page, "log-in page")
    page.fill("#token", "not the token")
    page.click("#login-button")
    page.wait_for_selector("#login-error:not([hidden])")
    check_accessible(page, "log-in page, wrong token")
    wrong_token_errors = list(tab.console_errors)
    page.fill("#token", TOKEN)
    page.click("#login-button")
    page.wait_for_selector("tr[data-slug=demo]")
    page.wait_for_load_state("networkidle")  # the studies page's requests have all answered
    assert tab.console_errors == wrong_token_errors, tab.console_errors
    check_accessible(page, "studies page")
    cookies = {c["name"]: c for c in context.cookies()}
    session = cookies["throwlab_admin"]
    assert session["httpOnly"] and session["sameSite"] == "Strict" and TOKEN not in session["value"]

    # -- create a study from a configuration through the form (a bad one first)
    page.fill("#config-text", study_toml().replace("max_iterations = 12", "max_iterations = 0"))
    page.fill("#new-slug", SLUG)
    page.click("#create-button")
    page.wait_for_selector("#create-error:not([hidden])")
    assert "max_iterations" in page.inner_text("#create-error")
    config_file = tmp_path / "pilot.toml"  # the good one as an uploaded file
    config_file.write_text(study_toml())
    page.set_input_files("#config-file", str(config_file))
    page.wait_for_function("() => document.getElementById('config-text').value.includes("
                           "'Pilot: stars vs. signed buttons')")
    page.click("#create-button")
    page.wait_for_selector(f"tr[data-slug={SLUG}]")
    row = f"tr[data-slug={SLUG}]"
    assert f"/join/{SLUG}" in page.inner_text(row) and "Open" in page.inner_text(row)
    # close it (nobody can join), then open it again
    page.click(f"{row} button.toggle")
    page.wait_for_function(f"() => document.querySelector('{row}').textContent.includes('Closed')")
    assert httpx.post(f"{url}/api/studies/{SLUG}/participants").status_code == 409
    page.click(f"{row} button.toggle")
    page.wait_for_function(f"() => !document.querySelector('{row}').textContent.includes('Closed')")
    check_accessible(page, "studies page with a new study")

    # -- participants: some finish, two are still rating while we watch
    fast_thread, fast = in_thread(url, FINISHED_BOTS, 0.0, seed=11)
    fast_thread.join(timeout=600)
    assert fast and not fast[0].errors, fast and fast[0].errors
    assert all(r.completed for r in fast[0].results)
    slow_thread, slow = in_thread(url, SLOW_BOTS, 0.6, seed=12)
    try:
        page.click(f"tr[data-slug={SLUG}] a[href='/admin/studies/{SLUG}']")
        page.wait_for_url(f"{url}/admin/studies/{SLUG}", timeout=TIMEOUT_MS)
        page.wait_for_function(
            "(n) => document.querySelectorAll('tr[data-phase=done]').length >= n",
            arg=FINISHED_BOTS, timeout=TIMEOUT_MS)
        # live progress: a participant who is rating moves on without a reload
        row = page.wait_for_selector("tr[data-phase=rating]", timeout=TIMEOUT_MS)
        assert row is not None
        pid = row.get_attribute("data-participant")
        cell = f"tr[data-participant='{pid}'] td:nth-child(8)"  # the iteration
        before = page.inner_text(cell)
        page.wait_for_function(
            "([sel, old]) => { const c = document.querySelector(sel);"
            " return !c || c.textContent !== old; }", arg=[cell, before], timeout=TIMEOUT_MS)
        assert page.inner_text("#live").startswith("Live")
        check_accessible(page, "participants page")
        settled(page)
        page.screenshot(path=str(shot_path("dashboard-participants.png", tmp_path)),
                        full_page=True)
    finally:
        slow_thread.join(timeout=600)
    assert slow and not slow[0].errors and all(r.completed for r in slow[0].results)

    # -- one finished participant: runs, throws, plot, replay
    done_row = page.locator("tr[data-phase=done]").first
    done_id = done_row.get_attribute("data-participant")
    done_row.locator("a").first.click()
    page.wait_for_url(f"{url}/admin/participants/{done_id}", timeout=TIMEOUT_MS)
    page.wait_for_selector("section.run table.throws tbody tr")
    assert page.locator("section.run").count() == 2
    svg = page.locator("#distance-chart svg")
    assert svg.locator("path").count() >= 2  # one line per run
    chart_text = page.eval_on_selector("#distance-chart svg", "el => el.textContent")
    assert "Iteration" in chart_text and "Distance to target (m)" in chart_text
    labels = page.locator("section.run table.throws td.label").all_inner_texts()
    assert any(lab in ("★", "★★", "★★★", "★★★★", "★★★★★") for lab in labels)
    assert any(lab in ("Too short", "Short", "Hit", "Long", "Too long") for lab in labels)
    replay = page.locator("section.run button.replay").nth(1)
    throw_id = replay.locator("xpath=ancestor::tr").get_attribute("data-throw")
    with page.expect_response(lambda r: r.url.endswith(f"/api/admin/throws/{throw_id}/recording")
                              ) as rec_info:
        replay.click()
    assert rec_info.value.status == 200
    recording = context.request.get(f"{url}/api/admin/throws/{throw_id}/recording")  # the cookie
    assert recording.status == 200 and len(recording.body()) > 1000
    src = page.get_attribute("#viewer", "src") or ""
    assert src.startswith("/viser/?playbackPath=") and "hideViserLogo" in src
    assert f"%2Fapi%2Fadmin%2Fthrows%2F{throw_id}%2Frecording" in src
    _check_replay_bar(page)
    assert page.locator(f"tr[data-throw='{throw_id}'].selected").count() == 1
    check_accessible(page, "participant page with a replay", exclude=[VIEWER_IFRAME])
    page.screenshot(path=str(tmp_path / "dashboard-participant.png"), full_page=True)
    _check_proposal_in_words(page, url, data)

    # -- download throws.csv from the participants page and parse it
    page.goto(f"{url}/admin/studies/{SLUG}")
    with page.expect_download() as dl_info:
        page.click("a[data-table=throws]")
    download = dl_info.value
    saved = tmp_path / "throws.csv"
    download.save_as(saved)
    assert re.fullmatch(rf"{SLUG}-throws-\d{{8}}T\d{{6}}Z\.csv", download.suggested_filename)
    rows = list(csv.DictReader(io.StringIO(saved.read_text("utf-8"), newline="")))
    assert rows and list(rows[0]) == export.header("throws")
    engine = make_engine(f"sqlite:///{data / 'throwlab.sqlite3'}")
    try:
        with make_sessionmaker(engine)() as s:
            study = s.scalars(select(Study).where(Study.slug == SLUG)).one()
            rated = s.scalars(
                select(Throw).join(Run).join(Participant)
                .where(Participant.study_id == study.id, Throw.rated_at.is_not(None))).all()
            n_participants = len(s.scalars(select(Participant)
                                           .where(Participant.study_id == study.id)).all())
    finally:
        engine.dispose()
    assert n_participants == FINISHED_BOTS + SLOW_BOTS
    by_id = {int(r["throw_id"]): r for r in rows}
    assert len(by_id) == len(rows)
    assert len([r for r in rows if r["rated_at"]]) == len(rated)
    for t in rated:
        r = by_id[t.id]
        assert r["label"] == t.label and float(r["reward"]) == t.reward
        assert float(r["distance"]) == t.distance
        assert float(r["response_time_ms"]) == t.response_time_ms

    # -- results against the simulated-rater baseline
    page.click("#nav-results")
    page.wait_for_url(f"{url}/admin/studies/{SLUG}/results", timeout=TIMEOUT_MS)
    page.wait_for_selector("#baseline-status.ok", timeout=600_000)
    page.wait_for_function(
        "() => document.querySelectorAll('#curve-chart svg path[stroke-dasharray]').length >= 2")
    curve = page.eval_on_selector("#curve-chart svg", "el => el.textContent")
    assert "Iteration" in curve and "Mean distance to target (m)" in curve
    assert "simulated raters" in curve and "participants" in curve
    first = page.locator("#first-table tbody tr")
    assert first.count() == 4  # two conditions × (participants, simulated)
    assert page.locator("#order-table tbody tr").count() == 4
    assert page.locator("#order-chart svg rect").count() >= 4
    settled(page)
    page.screenshot(path=str(shot_path("dashboard-results.png", tmp_path)), full_page=True)
    check_accessible(page, "results page")
    page.click("#report-make")  # the report: the paper's figures from this study
    page.wait_for_selector("#report-figures img", timeout=TIMEOUT_MS)
    page.wait_for_function("() => [...document.querySelectorAll('#report-figures img')]"
                           ".every((img) => img.complete && img.naturalWidth > 0)",
                           timeout=TIMEOUT_MS)
    settled(page)
    check_accessible(page, "results page with the report")

    assert not errors, errors
    hosts = {urlparse(u).netloc for u in requests if urlparse(u).scheme in ("http", "https",
                                                                           "ws", "wss")}
    assert hosts == {urlparse(url).netloc}, hosts  # nothing from any other host


MANAGED = "managed"


def test_preview_exclusion_and_withdrawal(server: tuple[str, Path], open_page: OpenPage,
                                          tmp_path: Path) -> None:
    """The experimenter previews a study as a test participant, excludes a participant with a
    reason and withdraws another (confirmed), all from the dashboard."""
    url, data = server
    auth = {"Authorization": f"Bearer {TOKEN}"}
    toml = study_toml().replace(f"max_iterations = {ITERATIONS}", "max_iterations = 4")
    r = httpx.post(f"{url}/api/admin/studies", headers=auth,
                   json={"config_toml": toml, "slug": MANAGED, "title": "Managed study"})
    assert r.status_code == 201, r.text
    tab = open_page(1440, 900)
    context, page, errors = tab.context, tab.page, tab.errors
    page.goto(f"{url}/admin/login?next=/admin/studies/{MANAGED}")
    page.fill("#token", TOKEN)
    page.click("#login-button")
    page.wait_for_url(f"{url}/admin/studies/{MANAGED}", timeout=TIMEOUT_MS)

    # -- Preview: a test participant in a new tab, listed apart, not among the participants
    with context.expect_page() as popup_info:
        page.click("#preview-button")
    popup = popup_info.value
    popup.wait_for_load_state()
    assert "/p/" in popup.url
    popup.wait_for_selector("#consent-button", timeout=TIMEOUT_MS)
    popup.close()
    page.wait_for_selector("#test-table tbody tr[data-participant]", timeout=TIMEOUT_MS)
    assert page.is_visible("#test-table")
    assert page.locator("#participants-table tbody tr[data-participant]").count() == 0

    # -- two real participants finish
    reports: list[BotsReport] = []  # on their own loop (Playwright's holds this thread's)
    thread = threading.Thread(target=lambda: reports.append(asyncio.run(
        run_bots(url, MANAGED, 2, 0.0, rater_factory(toml), seed=21))))
    thread.start()
    thread.join(timeout=600)
    report = reports[0]
    assert not report.errors and all(b.completed for b in report.results), report.errors
    page.wait_for_function(
        "() => document.querySelectorAll('#participants-table tr[data-phase=done]').length == 2",
        timeout=TIMEOUT_MS)
    ids = [page.locator("#participants-table tr[data-phase=done]").nth(i)
           .get_attribute("data-participant") for i in range(2)]
    excluded, withdrawn = sorted(int(i or 0) for i in ids)

    # -- exclude one with a reason
    page.goto(f"{url}/admin/participants/{excluded}")
    page.wait_for_selector("section.run table.throws tbody tr")
    page.click("#exclude-button")  # without a reason: refused with a message
    page.wait_for_selector("#error:not([hidden])")
    assert "reason" in page.inner_text("#error")
    page.fill("#exclude-reason", "rated without watching")
    page.click("#exclude-button")
    page.wait_for_selector("#participant-sub .badge.flag:has-text('Excluded')")
    assert page.is_hidden("#error")

    # -- withdraw the other: a confirmation first, cancel once, then erase
    page.goto(f"{url}/admin/participants/{withdrawn}")
    page.wait_for_selector("section.run table.throws tbody tr")
    page.click("#withdraw-button")
    assert page.is_visible("#withdraw-confirm")
    page.click("#withdraw-no")
    assert page.is_hidden("#withdraw-confirm")
    assert httpx.get(f"{url}/api/admin/participants/{withdrawn}", headers=auth).json()[
        "runs"]  # still there
    page.click("#withdraw-button")
    page.click("#withdraw-yes")
    page.wait_for_url(re.compile(rf".*/admin/studies/{MANAGED}\?withdrawn={withdrawn}$"),
                      timeout=TIMEOUT_MS)
    page.wait_for_selector(f"#withdrawn-table tr[data-participant='{withdrawn}']",
                           timeout=TIMEOUT_MS)
    page.wait_for_selector(f"#participants-table tr[data-participant='{excluded}'] "
                           ".badge.flag:has-text('Excluded')")
    settled(page)
    page.screenshot(path=str(shot_path("dashboard-manage.png", tmp_path)), full_page=True)

    # -- what is left: the stub and its one event; no throws, runs or recordings
    engine = make_engine(f"sqlite:///{data / 'throwlab.sqlite3'}")
    try:
        with make_sessionmaker(engine)() as s:
            assert s.scalars(select(Run).where(Run.participant_id == withdrawn)).all() == []
            kinds = s.scalars(select(Event.kind).where(Event.participant_id == withdrawn)).all()
            stub = s.get(Participant, withdrawn)
            assert stub is not None and stub.external_id is None
            flagged = s.get(Participant, excluded)
            assert flagged is not None and flagged.exclusion_reason == "rated without watching"
    finally:
        engine.dispose()
    assert kinds == ["withdrawn"]
    assert not (data / "recordings" / f"p{withdrawn}").exists()
    assert (data / "recordings" / f"p{excluded}").is_dir()
    rows = list(csv.DictReader(io.StringIO(httpx.get(
        f"{url}/api/admin/export/participants.csv", headers=auth,
        params={"study": MANAGED}).text)))
    flags = {int(r["participant_id"]): (r["test"], r["excluded"], r["withdrawn"]) for r in rows}
    assert flags == {excluded: ("0", "1", "0"), withdrawn: ("0", "0", "1")}  # no test one
    assert not errors, errors
