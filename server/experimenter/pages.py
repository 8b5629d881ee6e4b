"""The experimenter's HTML pages (``web/admin``), rendered on the server (Jinja2, autoescaped):
each extends ``base.html``, the one ``<head>`` they share. The dashboard pages take no values
(their scripts fetch everything) and are rendered once; the log-in form takes where to go next and
the error of a wrong token."""

from __future__ import annotations

import html
from functools import lru_cache
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape
from markupsafe import Markup

ADMIN_DIR = Path(__file__).resolve().parent.parent.parent / "web" / "admin"

PAGES = ("studies.html", "participants.html", "results.html", "participant.html")
"""The dashboard's pages (behind the experimenter token)."""


@lru_cache(maxsize=1)
def _environment() -> Environment:
    return Environment(loader=FileSystemLoader(ADMIN_DIR), autoescape=select_autoescape(["html"]),
                       undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                       keep_trailing_newline=True)


@lru_cache(maxsize=len(PAGES))
def dashboard_page(name: str) -> str:
    """The dashboard page ``name`` (one of :data:`PAGES`)."""
    if name not in PAGES:
        raise KeyError(name)
    return _environment().get_template(name).render()


def login_page(next_path: str, error: str | None) -> str:
    """The log-in form, going on to ``next_path`` (already checked), with ``error`` if any
    (both escaped by :func:`html.escape`, as the form always was)."""
    return _environment().get_template("login.html").render(
        next=Markup(html.escape(next_path, quote=True)),
        error=Markup(html.escape(error)) if error else "", error_hidden="" if error else "hidden")


__all__ = ["PAGES", "dashboard_page", "login_page"]
