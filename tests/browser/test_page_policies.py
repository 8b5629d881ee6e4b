"""The content security policies hold in a real browser, and the API docs work offline.

A real ``throwlab serve`` (the real engine, the viser recordings) runs on a loopback port; headless
Chromium (Playwright) goes through the pages under the policies the server sends, with every
request to any other host refused (an offline lab), and records every
``securitypolicyviolation`` event (in every frame: the viser client runs in an iframe), every
console error and every request:

- the join link (its page posts itself: an inline script allowed by hash), the participant page,
  two throws played in the viser client and a rating between them;
- the short message pages (``/``, an unknown participant link);
- ``/docs``: Swagger UI renders every operation of our API, with assets from our own server
  only.

Nothing may be blocked, and the browser may ask nothing of any origin but ours.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.loadtest.live import free_port
from server.participants.recording import HOLD_SECONDS
from tests.utils.browser import THROW_TIMEOUT_MS, OpenPage, Tab, join

pytestmark = [pytest.mark.browser, pytest.mark.slow]

THROWLAB = Path(sys.executable).parent / "throwlab"

WATCH = """
window.__violations = [];
document.addEventListener('securitypolicyviolation', (e) => {
  window.__violations.push({frame: location.pathname, directive: e.effectiveDirective,
                            blocked: e.blockedURI, sample: e.sample});
});
"""
"""Runs in every frame before its own scripts: collects the policy violations of that frame."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    data = tmp_path_factory.mktemp("data")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
    env.update(THROWLAB_DATA_DIR=str(data),
               THROWLAB_ADMIN_TOKEN="security-headers-browser-token-1234")
    with (data / "server.log").open("wb") as log:
        proc = subprocess.Popen([str(THROWLAB), "serve", "--host", "127.0.0.1", "--port",
                                 str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, (data / "server.log").read_text()[-3000:]
            try:
                if httpx.get(f"{url}/api/health", timeout=2).json().get("engine") == "ready":
                    break
            except (httpx.HTTPError, ValueError):
                pass
            assert time.monotonic() < deadline, "server not ready"
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung server
            proc.kill()
            proc.wait()


class Watched:
    """A page (not yet navigated) whose context is offline but for our server and records what
    happens."""

    def __init__(self, tab: Tab, origin: str) -> None:
        self.origin = origin
        self.context, self.page = tab.context, tab.page
        self.context.add_init_script(WATCH)
        self.requests: list[str] = []
        self.refused: list[str] = []
        self.context.on("request", lambda r: self.requests.append(r.url))
        self.context.route("**/*", self._route)
        self._tab = tab

    @property
    def errors(self) -> list[str]:
        """Console errors and uncaught exceptions of the page so far."""
        return self._tab.console_errors + self._tab.errors

    def _route(self, route: Any) -> None:
        url = route.request.url
        if url.startswith(self.origin + "/"):
            route.continue_()
        else:  # the lab is offline
            self.refused.append(url)
            route.abort()

    def violations(self) -> list[dict[str, Any]]:
        """The policy violations of every frame of the page so far."""
        found: list[dict[str, Any]] = []
        for frame in self.page.frames:
            found += frame.evaluate("() => window.__violations || []")
        return found

    def foreign_requests(self) -> list[str]:
        return [u for u in self.requests
                if not u.startswith(self.origin + "/") and not u.startswith(("data:", "blob:"))]


def _check_scene(png: bytes) -> None:
    """The viewer drew its landing shot: the red target, the yellow ball and the dark landing
    cross (the robot is out of this shot)."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > 150) & (g < 110) & (b < 110)).sum() > 200, "target not drawn"
    assert ((r > 170) & (g > 150) & (b < 110)).sum() > 50, "ball not drawn"
    assert ((r < 70) & (g < 70) & (b < 90)).sum() > 50, "landing cross not drawn"


def test_pages_and_the_viewer_run_under_their_policies(server: str, open_page: OpenPage,
                                                       tmp_path: Path) -> None:
    w = Watched(open_page(1280, 800), server)
    page = w.page
    token = join(page, server, "demo", PROLIFIC_PID="CSP-0001")  # posts itself (inline script)
    base = f"{server}/api/participants/{token}"
    assert httpx.post(f"{base}/consent").status_code == 200
    state = httpx.post(f"{base}/next", json={"from_phase": "instructions"}).json()
    assert state["phase"] == "rating"
    page.reload()  # the page now plays the first throw in the viser client
    for played in range(2):
        page.wait_for_selector("#label-buttons button:not([disabled])", timeout=THROW_TIMEOUT_MS)
        # the front viewer's player (web/static/viewer_feed.js) plays the state's throw
        clock = page.locator("iframe.viewer-frame.front").evaluate(
            "(f) => f.contentWindow.throwlabPlayer.clock()")
        assert clock["url"] == page.evaluate("() => window.throwlab.state.throw.recording_url")
        if played == 0:
            first = page.evaluate("() => window.throwlab.state.throw.id")
            page.locator("#label-buttons button:not([disabled])").first.click()
            page.wait_for_function("(id) => window.throwlab.state.throw.id !== id", arg=first,
                                   timeout=THROW_TIMEOUT_MS)
    # the second throw has played: the front viewer's clock is past its landing, in the hold
    page.wait_for_function(
        """(hold) => { const f = document.querySelector('iframe.viewer-frame.front');
             const player = f && f.contentWindow.throwlabPlayer;
             const c = player && player.clock();
             return c && c.url === window.throwlab.state.throw.recording_url
               && c.now >= c.max - hold + 0.2; }""", arg=HOLD_SECONDS, timeout=THROW_TIMEOUT_MS)
    frame = page.locator("iframe.viewer-frame.front")  # the one in view
    frame.evaluate("(f) => new Promise((r) => f.contentWindow.requestAnimationFrame("
                   "() => f.contentWindow.requestAnimationFrame(r)))")  # and drawn
    _check_scene(frame.screenshot(path=str(tmp_path / "viewer.png")))
    violations = w.violations()
    errors = [e[:300] for e in w.errors]
    assert errors == [], "\n".join(errors)
    for path in ("/", f"/p/{token}x"):  # the short pages (root, unknown link)
        page.goto(server + path)
        page.wait_for_load_state("load")
        violations += w.violations()
    assert violations == [], violations
    assert w.foreign_requests() == [] and w.refused == []


def test_api_docs_work_offline_with_our_assets_only(server: str, open_page: OpenPage) -> None:
    operations = len([op for ops in httpx.get(f"{server}/openapi.json").json()["paths"].values()
                      for op in ops])
    w = Watched(open_page(1280, 800), server)
    page = w.page
    page.goto(f"{server}/docs")
    page.wait_for_selector(".opblock", timeout=60_000)
    assert page.locator(".opblock").count() == operations
    page.locator(".opblock").first.click()  # an operation opens (its parameters, responses)
    page.wait_for_selector(".opblock-body", timeout=30_000)
    page.wait_for_load_state("networkidle")
    assert w.violations() == [], w.violations()
    assert not [e for e in w.errors if "Content Security Policy" in e], w.errors
    assert w.refused == [] and w.foreign_requests() == []
    ours = {u.split("?")[0].removeprefix(server) for u in w.requests}
    assert {"/docs", "/docs-assets/swagger-ui-bundle.js", "/docs-assets/swagger-ui.css",
            "/openapi.json"} <= ours
