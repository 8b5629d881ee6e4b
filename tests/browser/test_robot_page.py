"""The participant page with a real robot (executor = "external"), in headless Chromium.

A real server (the real engine) with a robot token; the test plays the robot bridge over the
API. The page says the robot is about to throw, keeps the rating closed until the bridge reports
the throw executed, says the robot is paused after an abort until the experimenter resumes the
run, and stores every rating once. It measures the latency from the bridge's "executed" report to
the rating buttons enabled (printed; the figure is in the README's "Running with a real robot").
Screenshots go to the test's temporary directory.
"""

from __future__ import annotations

import re
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, RobotThrow, Throw
from server.core.studyconfig import default_config_toml
from tests.utils.browser import LiveServer, OpenPage, consent, study_server

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SLUG = "robot-page"
ITERATIONS = 4
ROBOT = {"Authorization": "Bearer browser-robot-token-0b8f27d1"}
ADMIN = {"Authorization": "Bearer browser-robot-admin-token-55a1"}
TIMEOUT_MS = 60_000

# Records, in the page, when the first rating button is next enabled (Date.now(), ms).
ARM = """() => {
  window.__enabledAt = null;
  const box = document.getElementById('label-buttons');
  const check = () => {
    if (window.__enabledAt === null && box.querySelector('button:not([disabled])')) {
      window.__enabledAt = Date.now();
    }
  };
  if (window.__observer) window.__observer.disconnect();
  window.__observer = new MutationObserver(check);
  window.__observer.observe(box, {subtree: true, attributes: true, childList: true});
}"""


def _toml() -> str:
    toml = default_config_toml()
    toml, n = re.subn(r"(?m)^max_iterations\s*=\s*\d+", f"max_iterations = {ITERATIONS}", toml)
    assert n == 1
    toml, n = re.subn(r'(?m)^executor = "pybullet"', 'executor = "external"', toml)
    assert n == 1
    return toml


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with study_server(tmp_path_factory.mktemp("data"), {SLUG: ("Robot page study", _toml())},
                      THROWLAB_ROBOT_TOKEN=ROBOT["Authorization"].split()[1],
                      THROWLAB_ADMIN_TOKEN=ADMIN["Authorization"].split()[1]) as live:
        yield live


def _claim(c: httpx.Client) -> dict[str, Any]:
    r = c.get("/api/robot/next", params={"wait": 30}, headers=ROBOT)
    assert r.status_code == 200, r.text
    job: dict[str, Any] = r.json()
    return job


def _resume_from_the_dashboard(open_page: OpenPage, server: LiveServer, tmp_path: Path) -> None:
    """The experimenter logs in, sees the paused run with the robot's reason, resumes it."""
    tab = open_page(1280, 900)
    admin = tab.page
    try:
        admin.goto(f"{server.url}/admin/studies/{SLUG}")
        admin.fill("#token", ADMIN["Authorization"].split()[1])
        admin.click("#login-button")
        admin.wait_for_selector("#robot-paused:not([hidden]) li button", timeout=TIMEOUT_MS)
        assert "light curtain" in admin.inner_text("#robot-paused")
        admin.wait_for_selector("tr[data-participant]", timeout=TIMEOUT_MS)
        admin.screenshot(path=str(tmp_path / "dashboard-paused.png"))
        admin.click("#robot-paused li button")
        admin.wait_for_selector("#robot-paused[hidden]", state="attached", timeout=TIMEOUT_MS)
        assert tab.errors == []
    finally:
        tab.context.close()


def test_the_page_waits_for_the_robot(server: LiveServer, open_page: OpenPage,
                                      tmp_path: Path) -> None:
    latencies: list[float] = []
    rated: list[int] = []
    with httpx.Client(base_url=server.url, timeout=60) as c:
        token = c.post(f"/api/studies/{SLUG}/participants").json()["token"]
        page = open_page(1280, 800).page
        page.goto(f"{server.url}/p/{token}")
        consent(page)
        page.click("#instructions-button")
        aborted_once = False
        while True:
            page.wait_for_selector("#robot-status:not([hidden])", timeout=TIMEOUT_MS)
            page.wait_for_function("() => window.throwlab.state.throw.robot !== null")
            assert "about to throw" in page.inner_text("#robot-status")
            assert page.is_disabled("#label-buttons button >> nth=0")
            assert page.is_hidden("#replay-button")
            state = page.evaluate("() => window.throwlab.state")
            job = _claim(c)
            assert job["throw_id"] == state["throw"]["id"]
            if not rated:
                page.screenshot(path=str(tmp_path / "robot-about-to-throw.png"))
            if len(rated) == 1 and not aborted_once:  # the robot stops: the run pauses
                aborted_once = True
                r = c.post(f"/api/robot/throws/{job['throw_id']}/executed", headers=ROBOT,
                           json={"lease": job["lease"], "aborted": "light curtain"})
                assert r.status_code == 200
                page.wait_for_function(
                    "() => document.getElementById('robot-status').dataset.robot"
                    " === 'paused'", timeout=TIMEOUT_MS)
                assert "paused" in page.inner_text("#robot-status")
                assert page.is_disabled("#label-buttons button >> nth=0")
                page.screenshot(path=str(tmp_path / "robot-paused.png"))
                _resume_from_the_dashboard(open_page, server, tmp_path)
                page.wait_for_function(
                    "() => document.getElementById('robot-status').dataset.robot"
                    " === 'waiting'", timeout=TIMEOUT_MS)
                job = _claim(c)
            page.evaluate(ARM)
            sent = time.time()
            r = c.post(f"/api/robot/throws/{job['throw_id']}/executed", headers=ROBOT,
                       json={"lease": job["lease"], "landing": [3.0, 0.05]})
            assert r.status_code == 200
            page.wait_for_function("() => window.__enabledAt !== null", timeout=TIMEOUT_MS)
            latencies.append(page.evaluate("() => window.__enabledAt") / 1000.0 - sent)
            assert "has thrown" in page.inner_text("#robot-status")
            if len(rated) == 0:
                page.screenshot(path=str(tmp_path / "robot-thrown.png"))
            rated.append(job["throw_id"])
            page.click("#label-buttons button >> nth=1")  # "2" or "short": never ends a run
            page.wait_for_function(
                "(id) => { const s = window.throwlab.state;"
                " return s.phase !== 'rating' || s.throw.id !== id; }",
                arg=job["throw_id"], timeout=TIMEOUT_MS)
            phase = page.evaluate("() => window.throwlab.state.phase")
            if phase == "break":
                page.click("#break-button")
            elif phase != "rating":
                break
        assert page.evaluate("() => window.throwlab.state.phase") == "questionnaire"
        # baseline in the same run: one state request, the page's poll (from the browser)
        rtt = page.evaluate("""async (url) => { const out = [];
            for (let i = 0; i < 20; i++) { const t0 = performance.now();
              await (await fetch(url, {cache: 'no-store'})).json();
              out.push(performance.now() - t0); } return out; }""",
                            f"/api/participants/{token}")

    assert len(rated) == 2 * ITERATIONS
    ms = sorted(1000 * x for x in latencies)
    print(f"\nexecuted → rating buttons enabled: median {statistics.median(ms):.0f} ms, "
          f"min {ms[0]:.0f}, max {ms[-1]:.0f} ms over {len(ms)} throws; one state request "
          f"(baseline): median {statistics.median(rtt):.1f} ms; the page polls every 100 ms")
    assert statistics.median(ms) < 1000
    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            for throw_id in rated:
                t = s.get(Throw, throw_id)
                assert t is not None and t.label is not None and t.response_time_ms is not None
                robot = s.get(RobotThrow, throw_id)
                assert robot is not None and robot.status == "executed"
                assert robot.measured_landing_x == 3.0
                n = s.scalars(select(Event).where(Event.throw_id == throw_id,
                                                  Event.kind == "rated")).all()
                assert len(n) == 1
    finally:
        engine.dispose()
