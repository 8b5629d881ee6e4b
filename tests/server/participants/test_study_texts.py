"""A study's own texts, consent, questionnaire and platform links through the HTTP API (the
scripted engine; the browser test has the real page)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant
from server.core.settings import Settings
from server.experimenter import export
from server.experimenter.answers_export import ANSWERS_FILE, export_answers
from server.experimenter.studies import create_study
from tests.utils.server import ending, rate, to_rating

SLUG = "texts"
TITLE = "Teaching a robot to throw"
CONSENT = ("# Our consent\n\n<script>alert(1)</script> <img src=x onerror=alert(1)>\n\n"
           "[information sheet](https://example.org/sheet) [bad](javascript:alert(1))\n")
STUDY = f'''
name = "t"
slug = "{SLUG}"
max_iterations = 4
external_id_params = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]
completion_code = "C0DE 7"
completion_url = "https://app.prolific.com/submissions/complete?cc={{code}}"
return_url = "https://app.prolific.com/"
language = "en-GB"

[strings]
"consent.agree" = "Yes, I take part"

[texts]
consent = """{CONSENT}"""

[[questionnaire]]
id = "easier"
text = "Which was easier?"
kind = "choice"
choices = ["stars", "buttons"]
required = true

[[questionnaire]]
id = "effort"
text = "How hard was it?"
kind = "scale"
points = 7
low_label = "easy"
high_label = "hard"

[[questionnaire]]
id = "age"
text = "Age?"
kind = "number"
min = 18
max = 99
integer = true

[[questionnaire]]
id = "notes"
text = "Notes?"
kind = "text"
max_length = 10
'''


def _db(settings: Settings) -> Any:
    engine = make_engine(settings.database_url)
    return engine, make_sessionmaker(engine)


@pytest.fixture
def texts_study(settings: Settings) -> Settings:
    engine, sessions = _db(settings)
    try:
        with sessions() as session:
            create_study(session, SLUG, TITLE, STUDY)
    finally:
        engine.dispose()
    return settings


def _join(client: TestClient, query: str = "") -> str:
    r = client.post(f"/join/{SLUG}{query}", follow_redirects=False)
    assert r.status_code == 303, r.text
    return str(r.headers["location"].rsplit("/", 1)[1])


def _to_questionnaire(client: TestClient, token: str) -> dict[str, Any]:
    state = to_rating(client, token)
    state = rate(client, token, state, ending(state))
    assert state["phase"] == "break"
    state = client.post(f"/api/participants/{token}/next", json={"from_phase": "break"}).json()
    state = rate(client, token, state, ending(state))
    assert state["phase"] == "questionnaire"
    return state


def test_the_page_has_the_studys_language_title_and_sanitised_consent(
        client: TestClient, texts_study: Settings) -> None:
    token = _join(client)
    page = client.get(f"/p/{token}")
    assert page.status_code == 200
    header = page.headers["content-security-policy"]
    policy = dict(d.strip().split(" ", 1) for d in header.split(";"))
    # scripts only from our own files (default-src 'self'), no inline code of any kind
    assert policy["default-src"] == "'self'" and "script-src" not in policy
    assert "unsafe-inline" not in header
    html = page.text
    assert '<html lang="en-GB">' in html and f"<title>{TITLE}</title>" in html
    assert "<h1>Our consent</h1>" in html
    # the script and the image are text, not elements; no handler attribute anywhere
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html and "<img" not in html
    assert "onerror=" not in html.replace("onerror=alert(1)&gt;", "")
    assert ('<a href="https://example.org/sheet" target="_blank" rel="noopener noreferrer">'
            'information sheet</a>') in html
    assert "javascript:" not in html.replace("[bad](javascript:alert(1))", "")
    assert "Yes, I take part" in html  # [strings] override
    # the instructions say how a part really ends, with the study's maximum
    assert "or after 4 throws" in html and "<em>Hit</em>" in html


def test_all_external_ids_are_stored_and_exported(client: TestClient,
                                                  texts_study: Settings) -> None:
    token = _join(client, "?PROLIFIC_PID=P1&STUDY_ID=S1&SESSION_ID=X1&other=no")
    assert _join(client, "?PROLIFIC_PID=P1&SESSION_ID=X2") == token  # the first one resumes
    engine, sessions = _db(texts_study)
    try:
        with sessions() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.external_id == "P1"
            assert p.external_ids == {"PROLIFIC_PID": "P1", "STUDY_ID": "S1", "SESSION_ID": "X1"}
            rows = list(csv.DictReader(io.StringIO(export.csv_text(session, "participants"))))
    finally:
        engine.dispose()
    row = next(r for r in rows if r["external_id"] == "P1")
    assert export.parse_cell("json", row["external_ids"]) == {
        "PROLIFIC_PID": "P1", "SESSION_ID": "X1", "STUDY_ID": "S1"}


def test_consent_records_the_browser_and_focus_events_are_logged(
        client: TestClient, texts_study: Settings) -> None:
    token = _join(client)
    context = {"user_agent": "Mozilla/5.0 test", "viewport_width": 1366,
               "viewport_height": 768, "device_pixel_ratio": 1.5,
               "webgl_renderer": "ANGLE (SwiftShader)"}
    r = client.post(f"/api/participants/{token}/consent", json=context)
    assert r.status_code == 200 and r.json()["phase"] == "instructions"
    bad = client.post(f"/api/participants/{token}/consent", json={"viewport_width": -3})
    assert bad.status_code == 422
    for kind, at in (("blur", 1000.0), ("focus", 4500.0)):
        r = client.post(f"/api/participants/{token}/page-events",
                        json={"kind": kind, "client_time_ms": at})
        assert r.status_code == 204
    assert client.post(f"/api/participants/{token}/page-events",
                       json={"kind": "scroll"}).status_code == 422
    engine, sessions = _db(texts_study)
    try:
        with sessions() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert (p.user_agent, p.viewport_width, p.viewport_height, p.device_pixel_ratio,
                    p.webgl_renderer) == tuple(context.values())
            events = session.scalars(select(Event).where(Event.participant_id == p.id,
                                                         Event.kind.like("page_%"))
                                     .order_by(Event.id)).all()
            assert [(e.kind, e.data) for e in events] == [
                ("page_blur", {"client_time_ms": 1000.0}),
                ("page_focus", {"client_time_ms": 4500.0})]
            rows = list(csv.DictReader(io.StringIO(export.csv_text(session, "participants"))))
    finally:
        engine.dispose()
    row = next(r for r in rows if r["participant_id"] == str(p.id))
    assert (row["user_agent"], row["viewport_width"], row["viewport_height"],
            row["device_pixel_ratio"], row["webgl_renderer"]) == (
        "Mozilla/5.0 test", "1366", "768", "1.5", "ANGLE (SwiftShader)")


def test_declining_leaves_only_the_declined_event(client: TestClient,
                                                  texts_study: Settings) -> None:
    token = _join(client, "?PROLIFIC_PID=NO-THANKS&STUDY_ID=S1")
    state = client.post(f"/api/participants/{token}/decline").json()
    assert state["phase"] == "declined" and state["return_url"] == "https://app.prolific.com/"
    assert client.post(f"/api/participants/{token}/decline").json() == state  # a repeat
    for path in ("consent", "next"):
        client.post(f"/api/participants/{token}/{path}")
    assert client.post(f"/api/participants/{token}/page-events",
                       json={"kind": "blur"}).status_code == 409
    engine, sessions = _db(texts_study)
    try:
        with sessions() as session:
            p = session.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.phase == "declined" and p.consent_at is None
            assert p.external_id is None and p.external_ids is None
            events = session.scalars(select(Event).where(Event.participant_id == p.id)).all()
            assert [(e.kind, e.data) for e in events] == [("declined", None)]
    finally:
        engine.dispose()
    # the same person may come back and take part after all; a declined one counts in no order
    again = _join(client, "?PROLIFIC_PID=NO-THANKS")
    assert again != token
    started = to_rating(client, again)
    assert started["phase"] == "rating"
    r = client.post(f"/api/participants/{again}/decline")
    assert r.status_code == 409 and "consent form" in r.json()["detail"]


@pytest.mark.parametrize(("answers", "message"), [
    ({}, "answer to 'easier' is required"),
    ({"easier": "both"}, "answer to 'easier' must be one of: stars, buttons"),
    ({"easier": "stars", "effort": 8}, "answer to 'effort' must be a whole number from 1 to 7"),
    ({"easier": "stars", "effort": 2.5}, "answer to 'effort' must be a whole number from 1 to 7"),
    ({"easier": "stars", "effort": "3"}, "answer to 'effort' must be a whole number from 1 to 7"),
    ({"easier": "stars", "age": 17}, "answer to 'age' must be at least 18 and at most 99"),
    ({"easier": "stars", "age": 30.5}, "answer to 'age' must be a whole number"),
    ({"easier": "stars", "age": True}, "answer to 'age' must be a number"),
    ({"easier": "stars", "notes": "x" * 11}, "answer to 'notes' must be at most 10 characters"),
    ({"easier": "stars", "colour": "red"}, "unknown question(s) colour"),
])
def test_answers_are_checked_against_their_item(
        client: TestClient, texts_study: Settings, answers: dict[str, Any], message: str) -> None:
    token = _join(client)
    _to_questionnaire(client, token)
    r = client.post(f"/api/participants/{token}/next",
                    json={"from_phase": "questionnaire", "answers": answers})
    assert r.status_code == 422 and r.json()["detail"].startswith(message), r.text
    state = client.get(f"/api/participants/{token}").json()
    assert state["phase"] == "questionnaire"  # nothing lost: the participant answers again


def test_answers_are_stored_exported_one_column_per_item_and_the_end_redirects(
        client: TestClient, texts_study: Settings, tmp_path: Path) -> None:
    token = _join(client, "?PROLIFIC_PID=DONE-1")
    state = _to_questionnaire(client, token)
    items = state["questionnaire"]
    assert [q["id"] for q in items] == ["easier", "effort", "age", "notes"]
    assert items[1]["points"] == 7 and items[1]["low_label"] == "easy" and items[0]["required"]
    assert (items[2]["min"], items[2]["max"], items[2]["integer"]) == (18, 99, True)
    answers = {"easier": "buttons", "effort": 6, "age": 41, "notes": "=1+1"}
    done = client.post(f"/api/participants/{token}/next",
                       json={"from_phase": "questionnaire", "answers": answers}).json()
    assert done["phase"] == "done" and done["completion_code"] == "C0DE 7"
    assert done["completion_url"] == \
        "https://app.prolific.com/submissions/complete?cc=C0DE%207"
    engine, sessions = _db(texts_study)
    try:
        with sessions() as session:
            rows = export_answers(session, tmp_path, SLUG)
    finally:
        engine.dispose()
    assert rows == 1
    table = list(csv.reader(io.StringIO((tmp_path / ANSWERS_FILE).read_text("utf-8"))))
    assert table[0] == ["study_slug", "participant_id", "external_id", "q_easier", "q_effort",
                        "q_age", "q_notes"]
    assert table[1][2:] == ["DONE-1", "buttons", "6", "41", "'=1+1"]  # formulas neutralised


def test_error_pages_show_the_title_and_the_way_back(client: TestClient,
                                                     texts_study: Settings) -> None:
    engine, sessions = _db(texts_study)
    try:
        with sessions() as session:
            from server.core.models import Study

            study = session.scalars(select(Study).where(Study.slug == SLUG)).one()
            study.is_open = False
            session.commit()
    finally:
        engine.dispose()
    closed = client.get(f"/join/{SLUG}?PROLIFIC_PID=LATE")
    assert closed.status_code == 409
    assert f'<span class="brand">{TITLE}</span>' in closed.text and SLUG not in closed.text
    assert "This study is closed" in closed.text
    assert '<a href="https://app.prolific.com/">Return to the platform</a>' in closed.text
    unknown = client.get("/join/nowhere")
    assert unknown.status_code == 404 and "not known" in unknown.text
    bad_token = client.get("/p/not-a-token")
    assert bad_token.status_code == 404 and "join again from the study link" in bad_token.text
