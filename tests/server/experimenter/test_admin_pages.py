"""The experimenter's pages share one ``<head>`` (web/admin/base.html) and are served as they
were written before it: the same bytes, the log-in form's values escaped."""

from __future__ import annotations

import re
from pathlib import Path

from server.experimenter import pages

ADMIN = Path(__file__).resolve().parents[3] / "web" / "admin"


def test_every_admin_page_extends_the_one_head() -> None:
    names = sorted(p.name for p in ADMIN.glob("*.html") if p.name != "base.html")
    assert names == sorted([*pages.PAGES, "login.html"])
    for name in names:
        text = (ADMIN / name).read_text()
        assert text.startswith('{% extends "base.html" %}'), name
        assert "<head>" not in text and "<meta" not in text, name


def test_a_page_has_its_title_scripts_and_one_head() -> None:
    html = pages.dashboard_page("participant.html")
    assert html.startswith("<!doctype html>\n<html lang=\"en\">\n<head>\n")
    assert html.count("<head>") == 1 and html.endswith("</body>\n</html>\n")
    assert "<title>Participant · ThrowLab experimenter</title>" in html
    assert re.findall(r'<script src="/static/([a-z.]+)" defer></script>', html) == [
        "admin.charts.js", "admin.replay.js", "admin.js"]
    assert '<body data-page="participant">' in html


def test_the_login_form_escapes_what_it_is_given() -> None:
    html = pages.login_page('/admin/?a="><script>', "wrong <token>")
    assert 'value="/admin/?a=&quot;&gt;&lt;script&gt;"' in html
    assert ">wrong &lt;token&gt;</p>" in html and "hidden>" not in html
    assert pages.login_page("/admin/", None).count('role="alert" hidden></p>') == 1
