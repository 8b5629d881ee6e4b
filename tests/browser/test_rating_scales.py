"""Each rating scale in one row on every screen from 320 px up, and no button looking selected
before the participant acts (issue 25 items 2 and 3), in headless Chromium on the real server.

At 1366×768, 375×812 and 320×640: the five signed buttons, the five stars (on the rating screen
and in the instructions' preview) and the questionnaire's 5-point scale, each judged by the
pixel boxes of its elements: one top edge, left to right in the scale's order, without overlap,
inside the screen; the questionnaire's answers 44 px high on a phone. The steps between the
screens go through the participant API (the page is reloaded at each), so no throw has to play
except the one where the buttons are judged switched on: there, all five look alike (background,
border, outline, shadow) until a key is used, and a ring shows on the focused one after Tab.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.core.studyconfig import default_config_toml
from tests.utils.browser import (
    LiveServer,
    OpenPage,
    join,
    shot_path,
    study_server,
    wait_phase,
    wait_rateable,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SLUG = "scales"
VIEWPORTS = [(1366, 768), (375, 812), (320, 640)]

# the boxes of a scale's elements, in document order
BOXES = """(selector) => [...document.querySelectorAll(selector)].map((e) => {
  const r = e.getBoundingClientRect();
  return { left: r.left, right: r.right, top: r.top, bottom: r.bottom,
           key: e.dataset.label || (e.querySelector('input') || {}).value || '' };
})"""

LOOKS = """() => [...document.querySelectorAll('#label-buttons button')].map((b) => {
  const s = getComputedStyle(b);
  return [s.backgroundColor, s.borderColor, s.color, s.outlineStyle, s.outlineWidth,
          s.boxShadow].join(' | ');
})"""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    toml = re.sub(r"(?m)^max_iterations = \d+", "max_iterations = 2", default_config_toml())
    with study_server(tmp_path_factory.mktemp("scales"), {SLUG: ("Scales", toml)}) as live:
        yield live


def _one_row(page: Any, selector: str, order: list[str], width: int, what: str) -> None:
    boxes = page.evaluate(BOXES, selector)
    assert [b["key"] for b in boxes] == order, (what, boxes)
    tops = [b["top"] for b in boxes]
    assert max(tops) - min(tops) <= 1, f"{what} at {width} px: not one row: {boxes}"
    for a, b in zip(boxes, boxes[1:], strict=False):
        assert a["right"] <= b["left"] + 0.5, f"{what} at {width} px: overlap {a} {b}"
    assert boxes[0]["left"] >= 0 and boxes[-1]["right"] <= width, f"{what}: off screen {boxes}"


class _Api:
    """The participant API of one token."""

    def __init__(self, server: LiveServer, token: str) -> None:
        self.base = f"{server.url}/api/participants/{token}"
        self.client = httpx.Client(timeout=60)

    def get(self, path: str) -> Any:
        return self.client.get(self.base + path)

    def post(self, path: str, **kw: Any) -> Any:
        return self.client.post(self.base + path, **kw)


def _api(server: LiveServer, token: str) -> Any:
    return _Api(server, token)


def _rate_to_end(api: Any) -> dict[str, Any]:
    """Rate the current run's throw as its success label: the run ends."""
    state = api.get("").json()
    tid = state["throw"]["id"]
    assert api.post(f"/throws/{tid}/shown").status_code == 200
    label = "hit" if state["condition"] == "signed" else "5"
    r = api.post(f"/throws/{tid}/rating", json={"label": label})
    assert r.status_code == 200, r.text
    return dict(r.json())


def _labels(state: dict[str, Any]) -> list[str]:
    return [str(label["value"]) for label in state["labels"]]


def _one_row_everywhere(page: Any, selector: str, order: list[str], what: str,
                        shot: Path | None = None) -> None:
    """:func:`_one_row` at each of :data:`VIEWPORTS` (the page resized); a screenshot at 375 px."""
    for width, height in VIEWPORTS:
        page.set_viewport_size({"width": width, "height": height})
        _one_row(page, selector, order, width, what)
        if shot is not None and width == 375:
            page.screenshot(path=shot, full_page=True)


def test_each_scale_is_one_row(server: LiveServer, open_page: OpenPage, tmp_path: Path) -> None:
    page = open_page(*VIEWPORTS[0]).page
    token = join(page, server.url, SLUG, PROLIFIC_PID="ROW-1")
    api = _api(server, token)
    state = api.post("/consent").json()
    for part in range(2):
        page.reload()
        wait_phase(page, "instructions" if part == 0 else "break")
        box = "#instructions-controls" if part == 0 else "#break-controls"
        _one_row_everywhere(page, f"{box} .label-button", _labels(state),
                            f"preview {state['condition']}")
        state = api.post("/next", json={"from_phase": state["phase"]}).json()
        page.reload()
        wait_phase(page, "rating")
        page.wait_for_selector("#label-buttons .label-button")
        _one_row_everywhere(page, "#label-buttons .label-button", _labels(state),
                            state["condition"],
                            shot_path(f"online/scale-{state['condition']}-375.png", tmp_path))
        state = _rate_to_end(api)
    assert state["phase"] == "questionnaire"
    page.reload()
    wait_phase(page, "questionnaire")
    scale = next(q for q in state["questionnaire"] if q["kind"] == "scale")
    points = [str(i + 1) for i in range(scale["points"])]
    labels = f'fieldset[data-question="{scale["id"]}"] .choices label'

    _one_row_everywhere(page, labels, points, "questionnaire scale",
                        shot_path("online/scale-questionnaire-375.png", tmp_path))
    for width, height in VIEWPORTS:
        page.set_viewport_size({"width": width, "height": height})
        if width < 600:  # touch targets on a phone
            heights = [b["bottom"] - b["top"] for b in page.evaluate(
                BOXES, "#questions .choices label")]
            assert min(heights) >= 44, (width, heights)
        ends = page.evaluate(BOXES, f'fieldset[data-question="{scale["id"]}"] .scale-end')
        first, last = page.evaluate(BOXES, labels)[0], page.evaluate(BOXES, labels)[-1]
        assert ends[0]["left"] <= first["left"] + 1 and ends[-1]["right"] >= last["right"] - 1


def test_no_button_looks_selected_and_the_counter_waits_for_the_next_throw(
        server: LiveServer, open_page: OpenPage) -> None:
    page = open_page(1366, 768).page
    join(page, server.url, SLUG, PROLIFIC_PID="FOCUS-1")
    page.locator("#consent-checkbox").check()
    page.locator("#consent-button").click()
    wait_phase(page, "instructions")
    page.locator("#instructions-button").click()
    wait_rateable(page)
    looks = page.evaluate(LOOKS)
    assert len(set(looks)) == 1, looks  # the middle one (hit, 3 stars) too
    assert "none" in looks[0].split(" | ")[3]
    # a keyboard user gets the ring once a key is used: Tab to the first button
    first = page.locator("#label-buttons button").first
    for _ in range(12):
        page.keyboard.press("Tab")
        if page.evaluate("() => document.activeElement.closest('#label-buttons') !== null"):
            break
    focused = page.evaluate("() => document.activeElement.dataset.label")
    assert focused is not None
    looks = page.evaluate(LOOKS)
    ringed = [i for i, look in enumerate(looks) if re.search(r"\| solid \| [1-9]", look)]
    assert ringed == [page.evaluate(
        "(l) => [...document.querySelectorAll('#label-buttons button')]"
        ".findIndex((b) => b.dataset.label === l)", focused)], looks
    assert first.is_enabled()
    # Item 5: after a rating the header and the status name the throw in view (its landing
    # stays on screen while the next one loads behind it) and change when the next one starts.
    page.evaluate("""() => {
      window.__frames = [];
      const sample = () => {
        const tl = window.throwlab;
        window.__frames.push({ throwId: tl.state && tl.state.throw ? tl.state.throw.id : null,
          playing: Boolean(tl.view && tl.view.playing),
          header: document.getElementById('progress').textContent,
          status: document.getElementById('rating-status').textContent });
        requestAnimationFrame(sample);
      };
      requestAnimationFrame(sample);
    }""")
    before = page.evaluate("() => [window.throwlab.state.throw.id,"
                           " document.getElementById('progress').textContent]")
    watch = page.evaluate("() => window.ThrowLabText.t('rating.watch')")
    page.locator("#label-buttons button").nth(1).click()  # not the success label: a next throw
    page.wait_for_function("(id) => { const tl = window.throwlab;"
                           " return tl.view && tl.view.id !== id && tl.view.playing; }",
                           arg=before[0], timeout=90_000)
    page.wait_for_timeout(100)  # a few frames of the next throw
    frames = page.evaluate("() => window.__frames")
    loading = [f for f in frames if f["throwId"] != before[0] and not f["playing"]]
    playing = [f for f in frames if f["throwId"] != before[0] and f["playing"]]
    assert loading and playing, frames[-3:]
    assert {f["header"] for f in loading} == {before[1]}, loading[:3]
    assert watch not in {f["status"] for f in loading}, loading[:3]
    assert before[1] not in {f["header"] for f in playing} and playing[0]["status"] == watch
