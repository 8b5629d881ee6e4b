"""axe-core on every participant page, in headless Chromium: no moderate, serious or critical
violation in our pages, no serious or critical one in the viser client's document.

A real server (the real engine and viser recordings) with the default study, two throws per run.
One participant goes through the whole session and axe checks each page as it is shown: the join
page (its form is held so the page stays), consent, instructions, the throw page while the throw
loads and once it can be rated (at 1366×768 and on a phone, 375×812), the break, the
questionnaire and the end with its code; a second participant declines; and the pages that say
why not (the server's root, an unknown participant link, an unknown study). The findings that
do not fail are printed (``pytest -s``). The dashboard's pages are checked in ``test_dashboard.py``.

The 3D view is the viser client in an iframe: the page around it is checked with the iframe
(its title), and the client's own document on its own, as third-party content: its moderate
findings (no ``main`` landmark, no level-one heading, content outside landmarks: viser's React
app, which we do not write) are printed, not failed.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest

from server.core.studyconfig import default_config_toml
from tests.utils.axe import VIEWER_IFRAME, check_accessible
from tests.utils.browser import (
    LiveServer,
    OpenPage,
    Tab,
    consent,
    join,
    page_state,
    study_server,
    wait_phase,
    wait_rateable,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SLUG = "a11y"
CODE = "A11Y-CODE-1"
ENDING = {"unsigned": "5", "signed": "hit"}
"""The label that ends a run at once (the session is short)."""


def _study_toml() -> str:
    toml = default_config_toml()
    toml, n = re.subn(r"(?m)^max_iterations\s*=\s*\d+", "max_iterations = 2", toml)
    assert n == 1
    toml, n = re.subn(r"(?m)^#\s*completion_code\s*=.*$", f'completion_code = "{CODE}"', toml)
    assert n == 1
    return toml


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    studies = {SLUG: ("Accessibility study", _study_toml())}
    with study_server(tmp_path_factory.mktemp("data"), studies) as live:
        yield live


def _axe_page(open_page: OpenPage, width: int = 1366, height: int = 768) -> Tab:
    """A page whose context lets axe's script tag in (the pages' policies allow only their own
    scripts; ``test_page_policies.py`` checks those)."""
    return open_page(width, height, bypass_csp=True)


def _check_throw_page(page: Any, where: str) -> None:
    """The page around the 3D view, then the view's own document: the viewer in front. The one
    behind it (loading the next throw) is ``inert`` and ``aria-hidden``, so no assistive
    technology reaches it; its viser client shows a loading bar without a name there."""
    check_accessible(page, where, exclude=[VIEWER_IFRAME])
    frames = [f for f in page.frames if "/viser/" in f.url
              and f.frame_element().get_attribute("aria-hidden") != "true"]
    assert len(frames) == 1, "not exactly one viser client in front on the throw page"
    for frame in frames:
        check_accessible(frame, f"{where}, the viser client", third_party=True)


def test_every_participant_page_passes_axe(server: LiveServer, open_page: OpenPage) -> None:
    tab = _axe_page(open_page)
    page = tab.page

    # The join page posts itself at once: hold the POST (204: the browser stays on the page).
    page.route(f"{server.url}/join/**", lambda route: route.fulfill(status=204)
               if route.request.method == "POST" else route.continue_())
    with page.expect_request(lambda req: req.method == "POST" and "/join/" in req.url):
        page.goto(f"{server.url}/join/{SLUG}?PROLIFIC_PID=AX-1", wait_until="commit")
    page.wait_for_selector("form[method=post] button[type=submit]")  # posted (and held)
    check_accessible(page, "join page")
    page.unroute(f"{server.url}/join/**")

    join(page, server.url, SLUG, PROLIFIC_PID="AX-1")
    wait_phase(page, "consent")
    check_accessible(page, "consent")
    consent(page)
    check_accessible(page, "instructions")
    page.locator("#instructions-button").click()

    for part in range(2):
        wait_phase(page, "rating")
        if part == 0:  # while the throw loads: the buttons are off, the view says so
            assert page.locator("#label-buttons button:not([disabled])").count() == 0
            check_accessible(page, "throw page, loading", exclude=[VIEWER_IFRAME])
        state = wait_rateable(page)
        _check_throw_page(page, f"throw page, part {part + 1}")
        page.locator(f'#label-buttons button[data-label="{ENDING[state["condition"]]}"]').click()
        if part == 0:
            wait_phase(page, "break")
            check_accessible(page, "break")
            page.locator("#break-button").click()

    wait_phase(page, "questionnaire")
    check_accessible(page, "questionnaire")
    page.locator("#questionnaire-skip").click()  # the default items are all optional
    wait_phase(page, "done")
    assert page.locator("#completion-code").inner_text() == CODE
    check_accessible(page, "done")
    assert page_state(page)["phase"] == "done"
    assert tab.errors == []

    # A participant who declines.
    declined = _axe_page(open_page).page
    join(declined, server.url, SLUG, PROLIFIC_PID="AX-2")
    declined.locator("#decline-button").click()
    wait_phase(declined, "declined")
    check_accessible(declined, "declined")

    # The pages that say why not.
    for path, status in (("/", 200), ("/p/" + "x" * 32, 404), ("/join/no-such-study", 404)):
        response = declined.goto(server.url + path)
        assert response is not None and response.status == status, path
        check_accessible(declined, f"message page {path}")


def test_the_throw_page_on_a_phone_passes_axe(server: LiveServer, open_page: OpenPage) -> None:
    page = _axe_page(open_page, 375, 812).page
    join(page, server.url, SLUG, PROLIFIC_PID="AX-PHONE")
    consent(page)
    page.locator("#instructions-button").click()
    wait_rateable(page)
    _check_throw_page(page, "throw page, 375×812")
