"""A study with its own consent, questionnaire and platform links, in headless Chromium.

The consent text carries a ``<script>``, an ``<img onerror>`` and a link: the page shows them as
text (and the link as a safe link), no script runs (no dialog opens) and no element has a handler
attribute. The agree button needs the checkbox; the questionnaire needs its required items and the
server refuses answers that do not fit their item; the end shows the code and navigates to the
completion URL with it. A participant who declines is sent to the return URL and leaves only the
``declined`` event.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from server.cli.serve import prepare_database
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant
from server.core.settings import Settings
from server.experimenter.answers_export import ANSWERS_FILE, export_answers
from server.experimenter.studies import create_study
from server.loadtest.live import free_port
from tests.utils.browser import (
    THROW_TIMEOUT_MS,
    LiveServer,
    OpenPage,
    join,
    page_state,
    server_env,
    shot_path,
    wait_next_throw,
    wait_rateable,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SLUG = "own-texts"
TITLE = "Teaching a robot to throw"
CODE = "TEXTS-OK-7"


def _study_toml(url: str) -> str:
    return f'''
max_iterations = 2
external_id_params = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]
completion_code = "{CODE}"
completion_url = "{url}/?finished={{code}}"
return_url = "{url}/?returned=1"

[texts]
consent = """
# Our own consent form

Contact: lab@example.org. <script>alert(1)</script> <img src=x onerror=alert(1)>

Read the [information sheet](https://example.org/sheet).
"""

[[questionnaire]]
id = "easier"
text = "Which way of rating was easier?"
kind = "choice"
choices = ["stars", "buttons", "no difference"]
required = true

[[questionnaire]]
id = "effort"
text = "How demanding was it?"
kind = "scale"
points = 7
low_label = "very low"
high_label = "very high"

[[questionnaire]]
id = "age"
text = "Your age in years"
kind = "number"
min = 18
max = 99
integer = true
'''


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    data = tmp_path_factory.mktemp("data")
    settings = Settings(data_dir=data, database_url=f"sqlite:///{data / 'throwlab.sqlite3'}")
    prepare_database(settings)
    port = free_port()
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            create_study(session, SLUG, TITLE, _study_toml(f"http://127.0.0.1:{port}"))
    finally:
        engine.dispose()
    live = LiveServer(settings=settings, port=port, log=data / "server.log",
                      env=server_env(settings))
    live.start()
    try:
        yield live
    finally:
        live.stop()


def _ending(state: dict[str, Any]) -> str:
    return "5" if state["condition"] == "unsigned" else "hit"


def _screenshot(page: Any, name: str, tmp_path: Path) -> None:
    page.screenshot(path=str(shot_path(name, tmp_path)), full_page=True)


def test_own_consent_questionnaire_and_completion_redirect(
        server: LiveServer, open_page: OpenPage, tmp_path: Path) -> None:
    tab = open_page(1280, 900)
    page, errors = tab.page, tab.errors
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))

    token = join(page, server.url, SLUG, PROLIFIC_PID="BX-1", STUDY_ID="ST-9", SESSION_ID="SE-3")
    page.get_by_role("heading", name="Our own consent form").wait_for()
    assert page.title() == TITLE

    # The script and the image are shown as text; nothing ran, no handler attribute anywhere.
    consent = page.locator("#consent-text")
    assert "<script>alert(1)</script>" in consent.inner_text()
    assert "<img src=x onerror=alert(1)>" in consent.inner_text()
    assert consent.locator("script, img").count() == 0
    handlers = page.evaluate("""() => [...document.querySelectorAll('*')].flatMap(
        (el) => [...el.attributes].filter((a) => a.name.startsWith('on'))
                                 .map((a) => el.tagName + ' ' + a.name))""")
    assert handlers == []
    scripts = page.evaluate("() => [...document.scripts].map((s) => s.type || s.src)")
    assert scripts == ["application/json", "application/json", "application/json",
                       f"{server.url}/static/view_camera.js",
                       *(f"{server.url}/static/{m}.js" for m in
                         ("participant.text", "participant.questionnaire", "view_pixels",
                          "participant.viewer", "participant"))]
    link = consent.get_by_role("link", name="information sheet")
    assert link.get_attribute("href") == "https://example.org/sheet"
    assert link.get_attribute("rel") == "noopener noreferrer"
    assert link.get_attribute("target") == "_blank"
    _screenshot(page, "consent-page.png", tmp_path)

    # "I agree" needs the checkbox.
    agree = page.get_by_role("button", name="I agree, start the study")
    assert agree.is_disabled()
    page.get_by_label("I have read the information above and I agree to take part.").check()
    assert agree.is_enabled()
    agree.click()
    page.get_by_role("heading", name="How it works").wait_for()
    help_text = page.locator("#instructions-controls").inner_text()
    assert "Click a button or press its key" in help_text
    assert page.locator("#instructions-controls .label-button").count() == 5
    assert "or after 2 throws" in page.locator("section[data-phase=instructions]").inner_text()
    page.evaluate("() => { window.dispatchEvent(new Event('blur'));"
                  " window.dispatchEvent(new Event('focus')); }")
    page.get_by_role("button", name="Start", exact=True).click()

    for part in range(2):  # five stars / Hit ends each part at its first throw
        state = wait_rateable(page)
        assert page.locator("#progress").inner_text().endswith("Throw 1 of 2")
        page.locator(f'#label-buttons button[data-label="{_ending(state)}"]').click()
        wait_next_throw(page, state["throw"]["id"])
        if part == 0:
            page.get_by_role("heading", name="Part one is done").wait_for()
            page.get_by_role("button", name="Start part two").click()

    # The questionnaire: the required item first, then the server's own check.
    page.get_by_role("heading", name="A few last questions").wait_for()
    assert page.locator("#questionnaire-skip").is_hidden()
    # the browser refuses the form itself (the required item is unanswered): nothing is sent
    page.evaluate("() => { window.__refused = 0; document.getElementById('questionnaire-form')"
                  ".addEventListener('invalid', () => { window.__refused += 1; }, true); }")
    sent: list[str] = []
    page.on("request", lambda req: sent.append(req.url) if req.method == "POST" else None)
    page.get_by_role("button", name="Send answers").click()
    page.wait_for_function("() => window.__refused > 0")
    assert page_state(page)["phase"] == "questionnaire"
    assert not [u for u in sent if u.endswith("/next")], sent
    refused = page.evaluate("""async (token) => {
        const r = await fetch(`/api/participants/${token}/next`, {method: 'POST',
          headers: {'Content-Type': 'application/json'},
          body: JSON.stringify({from_phase: 'questionnaire',
                                answers: {easier: 'stars', effort: 9}})});
        return [r.status, (await r.json()).detail]; }""", token)
    assert refused == [422, "answer to 'effort' must be a whole number from 1 to 7"]
    page.get_by_label("buttons", exact=True).check()
    page.get_by_label("6", exact=True).check()
    assert page.locator("fieldset[data-question=effort]").inner_text().count("very") == 2
    page.get_by_label("Your age in years").fill("34")
    _screenshot(page, "questionnaire-page.png", tmp_path)
    page.get_by_role("button", name="Send answers").click()

    # The end: the code, then the platform's completion URL with it.
    page.get_by_role("heading", name="Thank you!").wait_for()
    assert page.locator("#completion-code").inner_text() == CODE
    page.wait_for_url(f"{server.url}/?finished={CODE}", timeout=THROW_TIMEOUT_MS)
    assert dialogs == [] and errors == []

    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.phase == "done" and p.questionnaire == {"easier": "buttons", "effort": 6,
                                                              "age": 34}
            assert p.external_ids == {"PROLIFIC_PID": "BX-1", "STUDY_ID": "ST-9",
                                      "SESSION_ID": "SE-3"}
            assert p.user_agent and "Chrome" in p.user_agent
            assert (p.viewport_width, p.viewport_height) == (1280, 900)
            assert p.device_pixel_ratio == 1.0 and p.webgl_renderer
            events = session.scalars(
                select(Event).where(Event.participant_id == p.id).order_by(Event.id)).all()
            kinds = [e.kind for e in events]
            # the two requests may arrive in either order: the browser's clock orders them
            times = {kind: [e.data["client_time_ms"] for e in events if e.kind == kind]
                     for kind in ("page_blur", "page_focus")}
            assert times["page_blur"] and times["page_focus"]
            assert min(times["page_blur"]) <= max(times["page_focus"])
            assert kinds[-2:] == ["questionnaire", "completed"]
        with make_sessionmaker(engine)() as session:
            export_answers(session, tmp_path, SLUG)
    finally:
        engine.dispose()
    lines = (tmp_path / ANSWERS_FILE).read_text("utf-8").splitlines()
    assert lines[0] == "study_slug,participant_id,external_id,q_easier,q_effort,q_age"
    assert lines[1] == f"{SLUG},{p.id},BX-1,buttons,6,34"


def test_declining_sends_back_and_keeps_only_the_declined_event(
        server: LiveServer, open_page: OpenPage) -> None:
    page = open_page(1280, 800).page
    token = join(page, server.url, SLUG, PROLIFIC_PID="BX-NO")
    page.get_by_role("button", name="I do not want to take part").click()
    page.wait_for_url(f"{server.url}/?returned=1", timeout=30_000)

    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.phase == "declined" and p.external_id is None and p.consent_at is None
            events = session.scalars(select(Event).where(Event.participant_id == p.id)).all()
            assert [e.kind for e in events] == ["declined"]
    finally:
        engine.dispose()
