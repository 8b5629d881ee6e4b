"""``throwlab bench view``: rating click → the next throw playing, in the real page, in headless
Chromium, today's code against a baseline revision in the same run.

What is measured: two ``throwlab serve`` processes on fresh data directories (the demo study),
one running this checkout and one running the baseline revision (checked out into a temporary
``git worktree``), and one headless Chromium with a participant page on each. The pages are rated
in turn (new, old, old, new, …), so both see the same machine load; before each click the page
waits ``think`` seconds with its rating buttons on, as a participant reads the landing. The
probe ``view_probe.js``, injected into both pages, times each rating from outside the page's
code:

- **server answer**: click → the rating request's answer (the next throw is simulated and
  recorded before the server answers);
- **recording fetch**: → the next throw's recording has arrived;
- **viewer start**: → the viewer that fetched it has its playback running (viser's client
  started and the recording decoded, or the viewer in front has drawn its start);
- **first frame**: → that viewer is in front, its picture complete (robot and floor drawn) and
  its clock moving: the **total** is the click → next throw playing figure.

The machine is shared: the report gives the load average, p50 and p95 of each version over the
same number of ratings, and the servers' CPU time per rating; nothing asserts on time.
"""

from __future__ import annotations

import contextlib
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from server.loadtest.latency import cpu_seconds
from server.loadtest.live import live_server

ROOT = Path(__file__).resolve().parents[2]
PROBE = Path(__file__).with_name("view_probe.js")
PROBE_SCRIPTS = (ROOT / "web" / "static" / "view_pixels.js", PROBE)
"""What is injected into every page measured, in order: the pixel rule, then the probe."""
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
SEGMENTS = ("server answer", "recording fetch", "viewer start", "first frame")
TIMEOUT_MS = 90_000


@dataclass
class Arm:
    """One version of the page: its server, its page and what the probe measured."""

    name: str
    source: Path
    url: str = ""
    pid: int = 0
    page: Any = None
    ratings: list[dict[str, float]] = field(default_factory=list)
    cpu_s: float = 0.0
    timeouts: int = 0

    def totals(self) -> list[float]:
        """Click → next throw playing (ms) of every measured rating."""
        return [r["playing"] - r["click"] for r in self.ratings]

    def segments(self) -> dict[str, list[float]]:
        """The four consecutive parts of every rating (ms)."""
        out: dict[str, list[float]] = {s: [] for s in SEGMENTS}
        for r in self.ratings:
            marks = [r["click"], r["answer"], max(r["answer"], r["fetched"]),
                     max(r["answer"], r["fetched"], r["started"]), r["playing"]]
            for name, a, b in zip(SEGMENTS, marks, marks[1:], strict=False):
                out[name].append(max(0.0, b - a))
        return out


@contextlib.contextmanager
def baseline_checkout(revision: str) -> Iterator[Path]:
    """The ``revision`` of this repository in a temporary ``git worktree`` (removed after)."""
    tmp = Path(tempfile.mkdtemp(prefix="throwlab-view-baseline-"))
    tree = tmp / "tree"
    try:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet",
                        str(tree), revision], check=True)
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"cannot check out the baseline {revision!r}: {exc}") from exc
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                       check=False)
        with contextlib.suppress(OSError):
            tmp.rmdir()


def add_probe(context: Any) -> None:
    """Inject the probe (:data:`PROBE_SCRIPTS`) into every page of a Playwright ``context``."""
    for script in PROBE_SCRIPTS:
        context.add_init_script(script.read_text())


def _open_rating_page(browser: Any, arm: Arm, viewport: dict[str, int]) -> None:
    context = browser.new_context(viewport=viewport)
    add_probe(context)
    page = context.new_page()
    page.goto(f"{arm.url}/join/demo?PROLIFIC_PID=BENCH-{arm.name}")
    page.wait_for_url(re.compile(r".*/p/[A-Za-z0-9_-]{16,}$"))
    page.locator("#consent-checkbox").check()
    page.locator("#consent-button").click()
    page.locator("#instructions-button").click()
    arm.page = page


def _rate_once(arm: Arm, think: float) -> None:
    """Wait until the page lets us rate, think, click a rating that never ends the run (the
    second button: two stars, or "short"), and wait until the probe has timed it."""
    page = arm.page
    page.wait_for_selector("#label-buttons button:not([disabled])", timeout=TIMEOUT_MS)
    time.sleep(think)
    before = page.evaluate("() => window.__viewProbe.ratings.length")
    cpu0 = cpu_seconds(arm.pid)
    try:
        page.locator("#label-buttons button").nth(1).click(timeout=TIMEOUT_MS)
        page.wait_for_function("(n) => window.__viewProbe.ratings.length > n", arg=before,
                               timeout=TIMEOUT_MS)
    except Exception as exc:  # noqa: BLE001 - a stuck rating is counted, not fatal
        arm.timeouts += 1
        print(f"  {arm.name}: rating timed out ({type(exc).__name__})", file=sys.stderr)
        page.evaluate("() => { window.__viewProbe.current = null; }")
        return
    arm.cpu_s += cpu_seconds(arm.pid) - cpu0
    rating = page.evaluate("() => window.__viewProbe.ratings.at(-1)")
    if "playing" in rating:
        arm.ratings.append(rating)


def _row(arm: Arm) -> str:
    totals = arm.totals()
    if not totals:
        return f"| {arm.name} | – | – | – | 0 | {arm.timeouts} | – |"
    p50, p95 = np.percentile(totals, [50, 95])
    cpu = arm.cpu_s * 1000.0 / len(totals)
    return (f"| {arm.name} | {p50:.0f} | {p95:.0f} | {max(totals):.0f} | {len(totals)} | "
            f"{arm.timeouts} | {cpu:.0f} |")


def bench_view(ratings: int, baseline: str, think: float, width: int, height: int) -> str:
    """Run the benchmark; returns a Markdown report (progress goes to standard error)."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise RuntimeError(f"{CHROMIUM} is needed (Debian's chromium; tests/run.sh installs it)")
    viewport = {"width": width, "height": height}
    load_before = os.getloadavg()
    loads: list[float] = []
    with baseline_checkout(baseline) as old_tree, contextlib.ExitStack() as stack:
        arms = [Arm("new", ROOT), Arm(f"baseline ({baseline})", old_tree)]
        for arm in arms:
            data = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="throwlab-view-")))
            info: dict[str, int] = {}
            # A loaded machine can take minutes to start a server (PyBullet, viser, the scene).
            arm.url = stack.enter_context(live_server(data, info=info, source=arm.source,
                                                      start_timeout=300.0))
            arm.pid = info["pid"]
        pw = stack.enter_context(sync_playwright())
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        stack.callback(browser.close)
        for arm in arms:
            _open_rating_page(browser, arm, viewport)
        for i in range(ratings):
            # new, old, old, new, …: neither version always goes first.
            for arm in arms if i % 2 == 0 else arms[::-1]:
                _rate_once(arm, think)
            loads.append(os.getloadavg()[0])
            print(f"  {i + 1}/{ratings}: " + ", ".join(
                f"{a.name} {a.totals()[-1]:.0f} ms" if a.ratings else f"{a.name} –"
                for a in arms), file=sys.stderr)
    med = statistics.median
    lines = [
        f"## throwlab bench view ({ratings} ratings per version, alternating; think time "
        f"{think:g} s; {width}×{height}; headless Chromium, software WebGL; "
        f"{os.cpu_count()} CPUs)",
        "",
        f"Machine load average (1 min): {load_before[0]:.1f} before, median "
        f"{med(loads) if loads else float('nan'):.1f} during, {os.getloadavg()[0]:.1f} after "
        "(the machine is shared; the figures spread with its load).",
        "",
        "Rating click → next throw playing (ms):",
        "",
        "| version | p50 | p95 | max | ratings | timed out | server CPU per rating (ms) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[_row(a) for a in arms],
        "",
        "Where the time goes (ms, median per rating; consecutive parts of the total):",
        "",
        "| version | " + " | ".join(SEGMENTS) + " |",
        "| --- |" + " ---: |" * len(SEGMENTS),
    ]
    for arm in arms:
        parts = arm.segments()
        lines.append(f"| {arm.name} | " + " | ".join(
            f"{med(parts[s]):.0f}" if parts[s] else "–" for s in SEGMENTS) + " |")
    lines += [
        "",
        "(server answer: the rating request, the next throw simulated and recorded; recording "
        "fetch: the next throw's recording; viewer start: a viewer playing it (viser's client "
        "started with it, or the viewer in front handed it and its start drawn); first frame: "
        "until its complete picture is in front and playing. A page whose viewer plays throw "
        "after throw (web/static/viewer_feed.js) builds the scene once; a page that starts a "
        "viser client per throw builds it for every throw, in its first frame.)",
    ]
    return "\n".join(lines)
