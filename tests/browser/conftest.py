"""Fixtures of the browser tests: headless Chromium with the project's flags, and pages at a
viewport in contexts of their own. The helpers that are not fixtures (the live server, the
participant page's steps) are in :mod:`tests.utils.browser`."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.utils.browser import CHROMIUM, CHROMIUM_ARGS, OpenPage, Tab


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Debian's Chromium, headless, shared by the tests of a module (module scope: Playwright's
    sync API stops with the module, so no module inherits a running event loop)."""
    from playwright.sync_api import sync_playwright

    assert CHROMIUM.exists(), "Debian's chromium is needed (tests/run.sh installs it)"
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def open_page(browser: Any) -> Iterator[OpenPage]:
    """Opens pages, each in a new context at ``width`` × ``height`` (``context_options`` go to
    ``browser.new_context``); records their script errors and console errors; closes them all
    after the test."""
    tabs: list[Tab] = []

    def open_(width: int = 1366, height: int = 768, **context_options: Any) -> Tab:
        context = browser.new_context(viewport={"width": width, "height": height},
                                      **context_options)
        tab = Tab(context=context, page=context.new_page())
        tab.page.on("pageerror", lambda exc: tab.errors.append(str(exc)))
        tab.page.on("console", lambda m: tab.console_errors.append(m.text)
                    if m.type == "error" else None)
        tabs.append(tab)
        return tab

    yield open_
    for tab in tabs:
        tab.context.close()
