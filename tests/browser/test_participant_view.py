"""The throw view as a participant sees it, in headless Chromium: never blank, never half-built,
controls off while a throw loads and during a replay, and usable by touch and by keyboard.

The real server (``throwlab serve``, the demo study, a temporary data directory) and the real
page. The view is sampled two ways while the next throw loads and during a replay:

- every 50 ms inside the page: which element is in front in the view box and whether its picture
  is complete (the benchmark's probe, ``server/loadtest/view_probe.js``, reads the front viewer's
  canvas), with the state of the rating buttons and the viewer's playback clock;
- every frame Chromium paints (the DevTools screencast), each picture cut to the view and checked
  with the pixel rule of ``web/static/view_pixels.js`` (:mod:`tests.utils.view_pixels`).
"""

from __future__ import annotations

import base64
import io
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from server.loadtest.live import live_server
from server.loadtest.view import add_probe
from tests.utils.browser import join_and_consent
from tests.utils.view_pixels import censuses

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_MS = 90_000  # software WebGL on a shared machine

# Every 50 ms: the element in front of the view, its picture, the controls, the playback clock.
SAMPLER = """() => {
  window.__samples = [];
  const box = document.querySelector('.viewer-wrap');
  const probe = window.__viewProbe;
  window.__sampler = setInterval(() => {
    const f = probe.front(box);
    const s = { t: performance.now(), front: f ? (f.id || f.className) : null, complete: false,
                clock: null, doc: null };
    if (f && f.tagName === 'IFRAME' && f.contentDocument) {
      const d = f.contentDocument;
      d.__sampleId = d.__sampleId || Math.random();
      s.doc = d.__sampleId;
      s.complete = probe.complete(d);
      if (!s.complete) s.census = probe.census(d);
      const player = f.contentWindow.throwlabPlayer;
      const clock = player && player.clock();
      s.clock = clock ? clock.now : null;
      s.landing = clock ? clock.max - 60 : null; // the recordings hold the landing for 60 s
      s.recording = clock ? new URL(clock.url, location.href).pathname : null;
    }
    const st = window.throwlab.state;
    s.throwId = st && st.throw ? st.throw.id : null;
    s.enabled = document.querySelectorAll('#label-buttons button:not([disabled])').length;
    s.replayEnabled = !document.getElementById('replay-button').disabled;
    window.__samples.push(s);
  }, 50);
}"""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with live_server(tmp_path_factory.mktemp("data")) as url:
        yield url


def _start_rating(context: Any, server: str, pid: str) -> Any:
    add_probe(context)
    page = context.new_page()
    join_and_consent(page, server, "demo", PROLIFIC_PID=pid)
    page.locator("#instructions-button").click()
    _wait_rateable(page)
    return page


def _wait_rateable(page: Any) -> None:
    page.wait_for_selector("#label-buttons button:not([disabled])", timeout=TIMEOUT_MS)


def _samples(page: Any) -> list[dict[str, Any]]:
    samples = page.evaluate("() => { clearInterval(window.__sampler); return window.__samples; }")
    assert isinstance(samples, list)
    return samples


class Screencast:
    """Every frame Chromium paints (DevTools ``Page.startScreencast``), as RGB arrays."""

    def __init__(self, page: Any) -> None:
        self.session = page.context.new_cdp_session(page)
        self.frames: list[np.ndarray] = []
        self.session.on("Page.screencastFrame", self._frame)
        self.session.send("Page.startScreencast", {"format": "png", "everyNthFrame": 1})

    def _frame(self, event: dict[str, Any]) -> None:
        from PIL import Image

        self.session.send("Page.screencastFrameAck", {"sessionId": event["sessionId"]})
        image = Image.open(io.BytesIO(base64.b64decode(event["data"]))).convert("RGB")
        self.frames.append(np.asarray(image))

    def stop(self) -> list[np.ndarray]:
        self.session.send("Page.stopScreencast")
        return self.frames


def _view_of(frame: np.ndarray, box: dict[str, float], viewport: dict[str, int]) -> np.ndarray:
    sx, sy = frame.shape[1] / viewport["width"], frame.shape[0] / viewport["height"]
    x0, y0 = int(box["x"] * sx) + 2, int(box["y"] * sy) + 2
    x1, y1 = int((box["x"] + box["width"]) * sx) - 2, int((box["y"] + box["height"]) * sy) - 2
    return frame[y0:y1, x0:x1]


def _assert_all_complete(samples: list[dict[str, Any]], what: str) -> None:
    # Asked every 50 ms; a sample is late only while the page's main thread is busy (the viewers
    # run on it too), and then nothing new is painted either: the screencast has those frames.
    assert len(samples) >= 10, f"{what}: only {len(samples)} samples"
    bad = [s for s in samples if not (s["front"] in ("viewer-a", "viewer-b") and s["complete"])]
    assert not bad, f"{what}: {len(bad)} of {len(samples)} samples blank or half-built: {bad[:3]}"


def _assert_frames_complete(frames: list[np.ndarray], box: dict[str, float],
                            viewport: dict[str, int], what: str) -> None:
    assert len(frames) >= 5, f"{what}: only {len(frames)} painted frames"
    views = censuses([_view_of(f, box, viewport) for f in frames])
    bad = [(i, v) for i, v in enumerate(views) if not v.complete]
    assert not bad, f"{what}: {len(bad)} of {len(views)} painted frames incomplete: {bad[:3]}"


def test_the_view_is_never_blank_and_the_controls_wait(server: str, browser: Any) -> None:
    viewport = {"width": 1366, "height": 768}
    context = browser.new_context(viewport=viewport)
    page = _start_rating(context, server, "VIEW-1")
    box = page.locator(".viewer-wrap").bounding_box()
    assert box is not None
    first = page.evaluate("() => window.throwlab.state.throw.id")

    # A rating: the previous picture stays until the next throw's is complete; the controls are
    # off from the click until the next throw has been shown.
    page.evaluate(SAMPLER)
    cast = Screencast(page)
    page.locator("#label-buttons button").nth(1).click()
    assert page.locator("#label-buttons button:not([disabled])").count() == 0
    assert page.locator("#replay-button").is_disabled()
    page.wait_for_function("(id) => { const s = window.throwlab.state;"
                           " return s.throw && s.throw.id !== id; }", arg=first,
                           timeout=TIMEOUT_MS)
    _wait_rateable(page)
    time.sleep(0.2)
    # from the moment the click reached the page (between the input and its dispatch a sample
    # still sees the buttons on: the page has not been told yet)
    clicked = page.evaluate("() => (window.__viewProbe.current"
                            " || window.__viewProbe.ratings.at(-1)).dispatched")
    samples = [s for s in _samples(page) if s["t"] >= clicked]
    frames = cast.stop()
    _assert_all_complete(samples, "between two throws")
    _assert_frames_complete(frames, box, viewport, "between two throws")
    # The next throw plays in the same viewer (its scene kept: no new document), which goes
    # from the first throw's recording to the second's.
    assert len({s["doc"] for s in samples}) == 1, "the viewer was reloaded for the next throw"
    # ... and nothing of the scene made again: the robot's meshes, floor, lights, target and
    # marks (42 messages) were all the client had; only poses and the camera were sent.
    start = page.locator("iframe.viewer-frame.front").evaluate(
        "(f) => f.contentWindow.throwlabPlayer.lastStart")
    assert start["built"] == 0 and start["kept"] >= 40, start
    recordings = [s["recording"] for s in samples]
    second_url = page.evaluate("() => new URL(window.throwlab.state.throw.recording_url,"
                               " location.href).pathname")
    assert recordings[0] != second_url == recordings[-1], (recordings[0], recordings[-1])
    on = [i for i, s in enumerate(samples) if s["enabled"] or s["replayEnabled"]]
    assert on, "the controls never came back"
    # Off until the next throw is in front and has landed (its clock past the landing hold).
    assert all(not (s["enabled"] or s["replayEnabled"]) for s in samples[:on[0]])
    second = page.evaluate("() => window.throwlab.state.throw.id")
    assert samples[on[0]]["throwId"] == second != first
    assert samples[on[0]]["recording"] == second_url
    assert samples[on[0]]["clock"] > samples[on[0]]["landing"] > 0

    # A replay: the loaded recording is played again (the same document, its clock back to
    # the start), never blank; the controls are off until it has landed again.
    page.evaluate(SAMPLER)
    cast = Screencast(page)
    page.keyboard.press("r")
    page.wait_for_function("() => window.throwlab.view.replaying", timeout=TIMEOUT_MS)
    assert page.locator("#label-buttons button:not([disabled])").count() == 0
    page.wait_for_function("() => !window.throwlab.view.replaying", timeout=TIMEOUT_MS)
    _wait_rateable(page)
    time.sleep(0.2)
    samples = _samples(page)
    frames = cast.stop()
    _assert_all_complete(samples, "during a replay")
    _assert_frames_complete(frames, box, viewport, "during a replay")
    assert len({s["doc"] for s in samples}) == 1, "the replay reloaded the viewer"
    clocks = [s["clock"] for s in samples if s["clock"] is not None]
    assert min(clocks) < 0.5 < max(clocks), f"no replay from the start: {clocks[:5]}…"
    replaying = [s for s in samples if s["clock"] is not None and s["clock"] < 1.5]
    assert replaying and not any(s["enabled"] or s["replayEnabled"] for s in replaying)
    context.close()


def test_touch_screen_targets_hints_and_no_stale_highlight(server: str, browser: Any) -> None:
    context = browser.new_context(viewport={"width": 375, "height": 812}, has_touch=True,
                                  is_mobile=True, device_scale_factor=2)
    page = _start_rating(context, server, "VIEW-2")
    assert page.evaluate("() => matchMedia('(pointer: coarse)').matches")
    buttons = page.locator("#label-buttons button")
    heights = [buttons.nth(i).bounding_box()["height"] for i in range(buttons.count())]
    heights.append(page.locator("#replay-button").bounding_box()["height"])
    assert min(heights) >= 44, heights
    # No key hints on a touch screen…
    assert page.locator("#label-buttons kbd").first.is_hidden()

    # A tap: on the next throw no button is focused or looks different from the others.
    first = page.evaluate("() => window.throwlab.state.throw.id")
    buttons.nth(1).tap()
    page.wait_for_function("(id) => { const s = window.throwlab.state;"
                           " return s.throw && s.throw.id !== id; }", arg=first,
                           timeout=TIMEOUT_MS)
    _wait_rateable(page)
    assert page.evaluate("() => document.activeElement.closest('#label-buttons') === null")
    looks = page.evaluate("""() => [...document.querySelectorAll('#label-buttons button')]
        .map((b) => { const s = getComputedStyle(b);
                      return [s.backgroundColor, s.borderColor, s.color].join(' '); })""")
    assert looks[1] == looks[0] == looks[3], looks  # [2] may be "hit", outlined on purpose

    # …until a key is pressed: then the hints show, and the keys rate.
    second = page.evaluate("() => window.throwlab.state.throw.id")
    key = page.evaluate("() => window.throwlab.state.labels[1].key")
    page.keyboard.press(key)
    assert page.locator("#label-buttons kbd").first.is_visible()
    page.wait_for_function("(id) => { const s = window.throwlab.state;"
                           " return s.throw && s.throw.id !== id; }", arg=second,
                           timeout=TIMEOUT_MS)
    context.close()


def test_a_client_the_feed_cannot_take_over_falls_back_to_visers_own_player(
        server: str, browser: Any) -> None:
    """A viser release whose client names its connection messages differently (simulated: the
    feed script is served with a renamed ``set_server``): the feed never gets the client
    (``throwlabPlayer.failed``), and the page plays each throw in viser's own player
    (``?playbackPath=``) instead of leaving the view dead; ratings and replays go on."""
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    feed = httpx.get(f"{server}/static/viewer_feed.js").text
    assert feed.count('"set_server"') == 1
    broken = feed.replace('"set_server"', '"renamed_by_a_viser_release"')
    context.route("**/static/viewer_feed.js", lambda route: route.fulfill(
        body=broken, content_type="text/javascript"))
    add_probe(context)
    page = context.new_page()
    join_and_consent(page, server, "demo", PROLIFIC_PID="FALLBACK-1")
    page.locator("#instructions-button").click()
    # the first throw shown and rateable: after the feed has given up (10 s) and a viewer of
    # viser's own has started, on a shared machine a while longer than a fed first throw
    page.wait_for_selector("#label-buttons button:not([disabled])", timeout=2 * TIMEOUT_MS)
    front = """() => {
      const f = window.__viewProbe.front(document.querySelector('.viewer-wrap'));
      const url = new URL(f.src);
      return { playback: url.searchParams.get('playbackPath'),
               complete: window.__viewProbe.complete(f.contentDocument),
               recording: window.throwlab.state.throw.recording_url };
    }"""
    first = page.evaluate(front)
    assert first["playback"] == first["recording"] and first["complete"], first
    first_id = page.evaluate("() => window.throwlab.state.throw.id")
    page.locator("#label-buttons button").nth(1).click()  # not a run-ending label
    page.wait_for_function("(id) => { const s = window.throwlab.state;"
                           " return s.throw && s.throw.id !== id; }", arg=first_id,
                           timeout=TIMEOUT_MS)
    _wait_rateable(page)
    second = page.evaluate(front)
    assert second["playback"] == second["recording"] != first["recording"], second
    assert second["complete"], second
    page.keyboard.press("r")  # a replay: a fresh player of the same recording
    page.wait_for_function("() => window.throwlab.view.replaying", timeout=TIMEOUT_MS)
    page.wait_for_function("() => !window.throwlab.view.replaying", timeout=TIMEOUT_MS)
    _wait_rateable(page)
    again = page.evaluate(front)
    assert again["playback"] == second["recording"] and again["complete"], again
    context.close()
