"""What the browser tests share besides their fixtures (``tests/browser/conftest.py``): the
Chromium they drive, a live server for a prepared database, and the steps of a participant's page.

The steps find elements by id and ``data-*`` attributes, never by their words (a study may word
its texts differently).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlencode

import httpx

from server.core.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
"""Debian's Chromium (Playwright cannot download a browser here; ``tests/run.sh`` installs it)."""
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",  # software WebGL for the viser client
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
THROW_TIMEOUT_MS = 90_000
"""Software WebGL is slow; the throw itself takes ~2.5 s."""
TOKEN_PAGE = re.compile(r".*/p/[A-Za-z0-9_-]{16,}$")
"""A participant's own page (where the join link leads)."""


@dataclass
class LiveServer:
    """The real app under uvicorn in a subprocess; restartable on the same port and data."""

    settings: Settings
    port: int
    log: Path
    proc: subprocess.Popen[bytes] | None = None
    env: dict[str, str] = field(default_factory=dict)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        assert self.proc is None
        with self.log.open("ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory",
                 "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
                env=self.env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.log.read_text()[-3000:]
            try:
                if httpx.get(self.url + "/", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise AssertionError("server did not start:\n" + self.log.read_text()[-3000:])

    def stop(self) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung server
            self.proc.kill()
            self.proc.wait(timeout=5)
        self.proc = None


def server_env(settings: Settings, **extra: str) -> dict[str, str]:
    """This process's environment without any ``THROWLAB_*``, plus the data directory and the
    database of ``settings`` and ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
    env.update(THROWLAB_DATA_DIR=str(settings.data_dir),
               THROWLAB_DATABASE_URL=settings.database_url, THROWLAB_HOST="127.0.0.1", **extra)
    return env


@contextmanager
def study_server(data: Path, studies: dict[str, tuple[str, str]],
                 **env: str) -> Iterator[LiveServer]:
    """A live server on a fresh SQLite database in ``data`` with ``studies`` (slug → (title,
    configuration TOML)) created, and ``env`` added to its environment; stopped on exit."""
    from server.cli.serve import prepare_database
    from server.core.db import make_engine, make_sessionmaker
    from server.experimenter.studies import create_study
    from server.loadtest.live import free_port

    settings = Settings(data_dir=data, database_url=f"sqlite:///{data / 'throwlab.sqlite3'}")
    prepare_database(settings)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            for slug, (title, toml) in studies.items():
                create_study(session, slug, title, toml)
    finally:
        engine.dispose()
    live = LiveServer(settings=settings, port=free_port(), log=data / "server.log",
                      env=server_env(settings, **env))
    live.start()
    try:
        yield live
    finally:
        live.stop()


def shot_path(name: str, tmp_path: Path) -> Path:
    """Where a screenshot goes: ``docs/`` with ``THROWLAB_UPDATE_SCREENSHOT=1``, else the test's
    temporary directory."""
    return ROOT / "docs" / name if os.environ.get("THROWLAB_UPDATE_SCREENSHOT") else tmp_path / name


def join(page: Any, base_url: str, slug: str, **params: str) -> str:
    """Follow the study link (its page posts itself) with ``params`` as the query; the
    participant's token once their page is open."""
    query = f"?{urlencode(params)}" if params else ""
    page.goto(f"{base_url}/join/{slug}{query}")
    page.wait_for_url(TOKEN_PAGE)
    return str(page.url.rsplit("/", 1)[1])


def consent(page: Any) -> None:
    """Tick the consent box, agree, and wait for the instructions."""
    page.locator("#consent-checkbox").check()
    page.locator("#consent-button").click()
    wait_phase(page, "instructions")


def join_and_consent(page: Any, base_url: str, slug: str, **params: str) -> str:
    """:func:`join`, then :func:`consent`: the token, with the instructions on screen."""
    token = join(page, base_url, slug, **params)
    consent(page)
    return token


def wait_phase(page: Any, phase: str, timeout: float = THROW_TIMEOUT_MS) -> None:
    """Wait until the page shows the section of ``phase``."""
    page.wait_for_selector(f"section[data-phase={phase}]:not([hidden])", timeout=timeout)


def page_state(page: Any) -> dict[str, Any]:
    """The page's copy of the participant's state (``GET /api/participants/{token}``)."""
    got = page.evaluate("() => window.throwlab.state")
    assert isinstance(got, dict)
    return got


def wait_rateable(page: Any) -> dict[str, Any]:
    """Wait until the current throw has played and the rating buttons are on."""
    wait_phase(page, "rating")
    page.wait_for_selector("#label-buttons button:not([disabled])", timeout=THROW_TIMEOUT_MS)
    got = page_state(page)
    assert got["phase"] == "rating" and got["throw"]["shown"] is True
    return got


def wait_next_throw(page: Any, throw_id: int) -> None:
    """Wait until the page has left throw ``throw_id`` (another throw, or another phase)."""
    page.wait_for_function(
        "(id) => { const s = window.throwlab.state;"
        " return s && (s.phase !== 'rating' || (s.throw && s.throw.id !== id)); }",
        arg=throw_id, timeout=THROW_TIMEOUT_MS)


def frames_drawn(page: Any, n: int = 10, iframe: str | None = None) -> None:
    """Wait until the page (or the same-origin ``iframe`` of that selector) has drawn ``n``
    more animation frames: what a check that something did *not* change waits for (every frame
    was a chance to change it), instead of a fixed time."""
    page.evaluate(
        """([n, sel]) => new Promise((done) => {
             const win = sel ? document.querySelector(sel).contentWindow : window;
             let k = 0;
             const next = () => (++k >= n ? done() : win.requestAnimationFrame(next));
             win.requestAnimationFrame(next); })""", [n, iframe])


def settled(page: Any) -> None:
    """Wait until the page's fonts and images have loaded and it has drawn two frames since
    (before a screenshot or an accessibility check)."""
    page.evaluate(
        """async () => {
             await document.fonts.ready;
             await Promise.all([...document.images].map((img) => img.complete ? null
               : new Promise((r) => { img.onload = img.onerror = r; })));
             await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
           }""")


@dataclass
class Tab:
    """A page in a browser context of its own, with what went wrong in it so far."""

    context: Any
    page: Any
    errors: list[str] = field(default_factory=list)
    """Uncaught exceptions of the page's scripts."""
    console_errors: list[str] = field(default_factory=list)
    """Console messages of type error (a failed request among them)."""


class OpenPage(Protocol):
    """The ``open_page`` fixture: a new :class:`Tab` at a viewport (closed after the test)."""

    def __call__(self, width: int = 1366, height: int = 768, **context_options: Any) -> Tab: ...
