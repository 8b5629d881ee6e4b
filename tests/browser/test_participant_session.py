"""A whole participant session through the real pages, in headless Chromium (Playwright).

The real server runs in a subprocess (uvicorn on a free loopback port, a temporary data
directory, the real learning engine: PoWER, the PyBullet scene, the viser recordings). The study
has 3 iterations per run so the session is short. Along the way: a replay, a page reload in the
middle of a run (resumes at the same throw), a server restart while a rating is being sent (the
page shows "Reconnecting" and the rating arrives once), the questionnaire and the completion
code; then the database rows are checked, and that the browser fetched nothing from any host but
our server. A screenshot of the throw page is written (to ``docs/throw-page.png`` when
``THROWLAB_UPDATE_SCREENSHOT=1``, else to the test's temporary directory) and checked to show the
landing shot: the target, the ball and the landing cross.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from tests.utils.browser import (
    THROW_TIMEOUT_MS,
    LiveServer,
    OpenPage,
    consent,
    join,
    join_and_consent,
    page_state,
    shot_path,
    wait_next_throw,
    wait_phase,
    wait_rateable,
)
from tests.utils.session_study import COMPLETION_CODE, ITERATIONS, SLUG, server

pytestmark = [pytest.mark.browser, pytest.mark.slow]
__all__ = ["server"]  # the fixture (tests.utils.session_study), shared with test_run_ending_rating


def _label_for(state: dict[str, Any]) -> str:
    """A label that never ends the run (so every run has ITERATIONS throws), true to the side."""
    if state["condition"] == "unsigned":
        return "2"
    landing, target = state["throw"]["landing"], state["throw"]["target"]
    return "short" if landing is None or landing[0] < target[0] else "long"


def _key_of(state: dict[str, Any], label: str) -> str:
    return next(item["key"] for item in state["labels"] if item["value"] == label)


def _check_screenshot(path: Path, box: dict[str, float]) -> None:
    """The 3D view holds on the landing shot: the red target, the yellow ball and the dark
    landing cross under it (the robot is out of this shot; tests/browser/test_view_framing.py
    checks the framing itself)."""
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    x0, y0 = int(box["x"]), int(box["y"])
    view = img[y0 : y0 + int(box["height"]), x0 : x0 + int(box["width"])]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    red = (r > 150) & (g < 110) & (b < 110)  # the target disc
    yellow = (r > 170) & (g > 150) & (b < 110)  # the ball
    dark = (r < 70) & (g < 70) & (b < 90)  # the landing cross
    assert red.sum() > 200, f"target not drawn large ({red.sum()} red pixels)"
    assert yellow.sum() > 50, f"ball not drawn ({yellow.sum()} yellow pixels)"
    assert dark.sum() > 50, f"landing cross not drawn ({dark.sum()} dark pixels)"
    # The cross lies under the ball.
    ys, xs = np.nonzero(yellow)
    dys, dxs = np.nonzero(dark)
    assert abs(np.median(dxs) - np.median(xs)) < 40 and abs(np.median(dys) - np.median(ys)) < 40


def test_whole_session(server: LiveServer, open_page: OpenPage, tmp_path: Path) -> None:
    tab = open_page(1366, 768)
    context, page, errors = tab.context, tab.page, tab.errors
    requests: list[str] = []
    context.on("request", lambda req: requests.append(req.url))

    # Join from a recruiting-platform link: its page posts itself, the server enrols us and
    # sends us on to the token page.
    token = join(page, server.url, SLUG, PROLIFIC_PID="BT-0001")
    assert page.url.startswith(server.url + "/p/")

    page.get_by_role("heading", name="Welcome").wait_for()
    assert page.get_by_label("I have read the information above and I agree to take part."
                             ).is_visible()
    assert page.get_by_role("button", name="I agree, start the study").is_visible()
    consent(page)
    page.get_by_role("heading", name="How it works").wait_for()
    order = [page_state(page)["condition"]]
    assert page.locator("#instructions-controls .label-button").count() == 5
    page.get_by_role("button", name="Start", exact=True).click()

    shot = shot_path("throw-page.png", tmp_path)
    seen: list[tuple[int, int, str]] = []  # (throw id, iteration, condition)
    for part in range(2):
        for it in range(1, ITERATIONS + 1):
            wait_phase(page, "rating")
            # Until the new throw has played, the rating controls are off.
            assert not page_state(page)["throw"]["shown"]
            assert page.locator("#label-buttons button:not([disabled])").count() == 0
            state = wait_rateable(page)
            throw_id = state["throw"]["id"]
            assert state["iteration"] == it and state["condition_index"] == part
            seen.append((throw_id, it, state["condition"]))
            label = _label_for(state)

            if part == 0 and it == 1:
                # The screenshot: the throw page as the participant rates, the view holding on
                # the landing shot (ball at rest on the dark landing cross, the red target).
                shot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(shot))
                _check_screenshot(shot, page.locator(".viewer-wrap").bounding_box())
                # Replay (key R): the view plays again, rating is off until it has landed again.
                page.keyboard.press("r")
                page.wait_for_function("() => window.throwlab.view.replaying",
                                       timeout=THROW_TIMEOUT_MS)
                assert page.locator("#label-buttons button:not([disabled])").count() == 0
                wait_rateable(page)
                page.keyboard.press(_key_of(state, label))
            elif part == 0 and it == 2:
                # Reload in the middle of the run: the same throw comes back, ready to rate.
                page.reload()
                again = wait_rateable(page)
                assert again["throw"]["id"] == throw_id and again["iteration"] == it
                page.locator(f'#label-buttons button[data-label="{label}"]').click()
            elif part == 0 and it == 3:
                # The server goes away while the rating is sent: the page says so, keeps the
                # rating and sends it once the (restarted) server is back.
                server.stop()
                page.keyboard.press(_key_of(state, label))
                page.wait_for_selector("#notice:not([hidden])", timeout=15_000)
                assert "Reconnecting" in page.locator("#notice").inner_text()
                server.start()
                page.wait_for_selector("#notice", state="hidden", timeout=THROW_TIMEOUT_MS)
            else:
                page.locator(f'#label-buttons button[data-label="{label}"]').click()
            wait_next_throw(page, throw_id)
        if part == 0:
            page.get_by_role("heading", name="Part one is done").wait_for()
            order.append(page_state(page)["condition"])
            assert page.locator("#break-controls .label-button").count() == 5
            page.get_by_role("button", name="Start part two").click()

    page.get_by_role("heading", name="A few last questions").wait_for()
    page.get_by_label("buttons", exact=True).check()
    page.get_by_label("4", exact=True).check()
    page.get_by_label("Anything else you noticed?").fill("The robot got closer.")
    page.get_by_role("button", name="Send answers").click()
    page.get_by_role("heading", name="Thank you!").wait_for()
    assert page.locator("#completion-code").inner_text() == COMPLETION_CODE
    assert not errors, errors

    # Every request went to our server (no CDN, no fonts, no environment maps from outside).
    hosts = {urlparse(u).netloc for u in requests if urlparse(u).scheme in ("http", "https", "ws",
                                                                           "wss")}
    assert hosts == {f"127.0.0.1:{server.port}"}, hosts
    assert not [u for u in requests if urlparse(u).scheme not in ("http", "data", "blob")]
    assert any("/viser/" in u for u in requests)

    # The database.
    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.external_id == "BT-0001" and p.phase == "done"
            assert p.consent_at is not None and p.completed_at is not None
            assert p.completion_code == COMPLETION_CODE
            assert p.questionnaire == {"easier": "buttons", "confidence": 4,
                                       "comments": "The robot got closer."}
            assert list(p.condition_order) == order and sorted(order) == ["signed", "unsigned"]
            runs = session.scalars(select(Run).where(Run.participant_id == p.id)
                                   .order_by(Run.condition_index)).all()
            assert [r.condition for r in runs] == order
            assert all(r.status == "finished" and r.end_reason == "max_iterations"
                       and r.iterations == ITERATIONS for r in runs)
            shown = session.scalars(
                select(Throw).where(Throw.run_id.in_([r.id for r in runs]),
                                    Throw.shown_at.is_not(None)).order_by(Throw.id)).all()
            assert [(t.id, t.iteration) for t in shown] == [(i, it) for i, it, _ in seen]
            for t in shown:
                assert t.label is not None and t.rated_at is not None and t.feasible
                # "Shown" only after the playback reached the landing: lead-in + the throw.
                assert t.shown_at is not None and t.flight_time is not None
                assert (t.shown_at - t.created_at).total_seconds() > 0.4 + t.flight_time
                assert t.rated_at >= t.shown_at
                assert t.response_time_ms is not None and t.response_time_ms >= 0
                assert t.recording_path is not None and (t.recording_bytes or 0) > 0
            assert shown[0].replays >= 1
            kinds = [e.kind for e in session.scalars(
                select(Event).where(Event.participant_id == p.id).order_by(Event.id))]
            for kind in ("joined", "consent", "run_started", "throw_created", "shown",
                         "replayed", "rated", "run_finished", "questionnaire", "completed"):
                assert kind in kinds, kind
            assert kinds.count("rated") == 2 * ITERATIONS  # the re-sent rating counted once
            assert kinds.count("run_finished") == 2
    finally:
        engine.dispose()


def test_a_click_survives_a_reload_while_it_is_being_sent(server: LiveServer,
                                                          open_page: OpenPage) -> None:
    """The rating's request never gets through (network down); the participant reloads: the page
    sends the kept rating again and moves on to the next throw; the server stores it once."""
    tab = open_page(1280, 720)
    context, page = tab.context, tab.page
    # The network "goes down" for rating requests while `offline` is set. The route is in place
    # before the page loads anything, so no request can slip past it.
    offline = {"on": False}
    seen: list[str] = []

    def rating_route(route: Any) -> None:
        seen.append("aborted" if offline["on"] else "sent")
        if offline["on"]:
            route.abort("internetdisconnected")
        else:
            route.continue_()

    context.route("**/rating", rating_route)
    token = join_and_consent(page, server.url, SLUG, PROLIFIC_PID="BT-0002")
    page.locator("#instructions-button").click()
    state = wait_rateable(page)
    throw_id = state["throw"]["id"]
    label = _label_for(state)

    offline["on"] = True
    page.keyboard.press(_key_of(state, label))
    page.wait_for_selector("#notice:not([hidden])", timeout=15_000)
    kept = page.evaluate("(k) => localStorage.getItem(k)", f"throwlab:{token}:pending-rating")
    assert kept is not None and label in kept
    assert seen and set(seen) == {"aborted"}
    offline["on"] = False
    page.reload()
    page.wait_for_function(
        "(id) => { const s = window.throwlab.state; return s && s.throw && s.throw.id !== id; }",
        arg=throw_id, timeout=THROW_TIMEOUT_MS)
    assert page_state(page)["iteration"] == 2
    assert page.evaluate("(k) => localStorage.getItem(k)",
                         f"throwlab:{token}:pending-rating") is None

    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            throw = session.get(Throw, throw_id)
            assert throw is not None and throw.label == label and throw.rated_at is not None
            rated = session.scalars(select(Event).where(Event.kind == "rated",
                                                        Event.throw_id == throw_id)).all()
            assert len(rated) == 1
    finally:
        engine.dispose()
