"""Before/after screenshots of the throw page:
``python -m server.loadtest.view_shots [--baseline REV]``.

For this checkout ("after") and a baseline revision ("before", default ``main``, checked out into
a temporary git worktree), at 1366×768 and at 375×812 (a phone: touch, no hover), three pictures
each into ``docs/view/``: the throw held on its landing with the buttons on (``rating``), 150 ms
after a rating click or tap (``after-click``: the baseline's view is reloading), and the next
throw ready to rate (``next-throw``: on the phone the baseline's last tapped button still looks
chosen).
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
import time
from pathlib import Path

import typer

from server.loadtest.live import live_server
from server.loadtest.view import CHROMIUM, CHROMIUM_ARGS, ROOT, TIMEOUT_MS, baseline_checkout

OUT = ROOT / "docs" / "view"
SIZES = {"desktop": (1366, 768), "phone": (375, 812)}


def _shoot(url: str, when: str, browser: object) -> None:
    import re

    for size, (width, height) in SIZES.items():
        phone = size == "phone"
        context = browser.new_context(  # type: ignore[attr-defined]
            viewport={"width": width, "height": height}, has_touch=phone, is_mobile=phone,
            device_scale_factor=2 if phone else 1)
        page = context.new_page()
        page.goto(f"{url}/join/demo?PROLIFIC_PID=SHOT-{when}-{size}")
        page.wait_for_url(re.compile(r".*/p/[A-Za-z0-9_-]{16,}$"))
        page.locator("#consent-checkbox").check()
        page.locator("#consent-button").click()
        page.locator("#instructions-button").click()
        ready = "#label-buttons button:not([disabled])"
        page.wait_for_selector(ready, timeout=TIMEOUT_MS)
        page.screenshot(path=str(OUT / f"{when}-{size}-rating.png"))
        first = page.evaluate("() => window.throwlab.state.throw.id")
        button = page.locator("#label-buttons button").nth(1)
        button.tap() if phone else button.click()
        time.sleep(0.15)
        page.screenshot(path=str(OUT / f"{when}-{size}-after-click.png"))
        page.wait_for_function("(id) => window.throwlab.state.throw.id !== id", arg=first,
                               timeout=TIMEOUT_MS)
        page.wait_for_selector(ready, timeout=TIMEOUT_MS)
        page.screenshot(path=str(OUT / f"{when}-{size}-next-throw.png"))
        context.close()


def main(baseline: str = "main") -> None:
    """Write the before/after screenshots into docs/view/."""
    from playwright.sync_api import sync_playwright

    OUT.mkdir(parents=True, exist_ok=True)
    with baseline_checkout(baseline) as old, contextlib.ExitStack() as stack:
        pw = stack.enter_context(sync_playwright())
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        stack.callback(browser.close)
        for when, source in (("before", old), ("after", ROOT)):
            data = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="throwlab-shot-")))
            with live_server(data, source=source) as url:
                _shoot(url, when, browser)
    print(f"wrote {sorted(p.name for p in OUT.glob('*.png'))}", file=sys.stderr)


if __name__ == "__main__":
    typer.run(main)
