"""Participant API: every status code, the phase flow, idempotent ratings, recordings."""

from __future__ import annotations

from typing import Any

import pytest
import sqlalchemy
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Study, Throw
from server.core.settings import Settings
from server.participants.engine import Attempt, Iteration
from tests.utils.server import (
    SIGNED,
    UNSIGNED,
    ScriptedEngine,
    ending,
    join,
    non_ending,
    rate,
    rows,
    show,
    to_rating,
)


def test_join_gives_a_secret_token_and_the_page_url(client: TestClient) -> None:
    r = client.post("/api/studies/demo/participants")
    assert r.status_code == 201
    body = r.json()
    assert len(body["token"]) >= 43  # token_urlsafe(32): 256 random bits
    assert body["url"].endswith(f"/p/{body['token']}")
    state = client.get(f"/api/participants/{body['token']}").json()
    assert state["phase"] == "consent"
    assert state["condition"] in ("unsigned", "signed")
    assert state["throw"] is None and state["completion_code"] is None


def test_unknown_study_and_token_are_404_json(client: TestClient) -> None:
    r = client.post("/api/studies/nope/participants")
    assert r.status_code == 404 and "nope" in r.json()["detail"]
    for method, path in [
        ("GET", "/api/participants/not-a-token"),
        ("POST", "/api/participants/not-a-token/consent"),
        ("POST", "/api/participants/not-a-token/next"),
        ("POST", "/api/participants/not-a-token/throws/1/shown"),
        ("POST", "/api/participants/not-a-token/throws/1/replayed"),
        ("GET", "/api/participants/not-a-token/throws/1/recording"),
    ]:
        r = client.request(method, path)
        assert r.status_code == 404, (method, path)
        assert r.json() == {"detail": "unknown participant token"}
    r = client.post("/api/participants/not-a-token/throws/1/rating", json={"label": "3"})
    assert r.status_code == 404


def test_phase_flow_and_wrong_phase_409(client: TestClient) -> None:
    token = join(client)
    base = f"/api/participants/{token}"
    r = client.post(f"{base}/next")
    assert r.status_code == 409 and "consent" in r.json()["detail"]
    s1 = client.post(f"{base}/consent").json()
    assert s1["phase"] == "instructions"
    assert client.post(f"{base}/consent").json() == s1  # repeat: unchanged
    state = client.post(f"{base}/next", json={"from_phase": "instructions"}).json()
    assert state["phase"] == "rating" and state["iteration"] == 1
    assert state["throw"]["shown"] is False
    assert state["condition_index"] == 0
    assert [lab["value"] for lab in state["labels"]] == (
        SIGNED if state["condition"] == "signed" else UNSIGNED
    )
    assert all(lab["key"] and lab["text"] for lab in state["labels"])
    # a double click on "continue": the second one is a repeat
    again = client.post(f"{base}/next", json={"from_phase": "instructions"})
    assert again.status_code == 200 and again.json()["throw"]["id"] == state["throw"]["id"]
    r = client.post(f"{base}/next")
    assert r.status_code == 409 and "rate" in r.json()["detail"]


def test_rating_status_codes(client: TestClient, settings: Settings) -> None:
    token = join(client)
    base = f"/api/participants/{token}"
    state = to_rating(client, token)
    tid = state["throw"]["id"]
    # not shown yet
    r = client.post(f"{base}/throws/{tid}/rating", json={"label": non_ending(state)})
    assert r.status_code == 409 and "shown" in r.json()["detail"]
    show(client, token, state)
    # a bad label names the allowed ones
    r = client.post(f"{base}/throws/{tid}/rating", json={"label": "great"})
    assert r.status_code == 422
    allowed = [lab["value"] for lab in state["labels"]]
    assert all(a in r.json()["detail"] for a in allowed)
    # the other condition's labels are bad labels too
    other = "3" if state["condition"] == "signed" else "short"
    assert client.post(f"{base}/throws/{tid}/rating", json={"label": other}).status_code == 422
    # a malformed body is a 422 with a message
    r = client.post(f"{base}/throws/{tid}/rating", json={"lable": "3"})
    assert r.status_code == 422 and isinstance(r.json()["detail"], str)
    # unknown throw id
    assert client.post(f"{base}/throws/999999/rating", json={"label": "3"}).status_code == 404
    # the rating: 200 with the next throw ready
    label = non_ending(state)
    nxt = rate(client, token, state, label)
    assert nxt["phase"] == "rating" and nxt["iteration"] == 2
    assert nxt["throw"]["id"] != tid
    counts = (rows(settings, Throw), rows(settings, Event))
    # the same rating again: the same answer, nothing changes
    r = client.post(f"{base}/throws/{tid}/rating", json={"label": label,
                                                        "response_time_ms": 1234.5})
    assert r.status_code == 200 and r.json() == nxt
    assert (rows(settings, Throw), rows(settings, Event)) == counts
    # another label for the rated throw: 409
    r = client.post(f"{base}/throws/{tid}/rating", json={"label": ending(state)})
    assert r.status_code == 409 and "already rated" in r.json()["detail"]
    # a throw that is not current (never shown, rated)... of another participant: 404
    token2 = join(client)
    s2 = to_rating(client, token2)
    r = client.post(f"{base}/throws/{s2['throw']['id']}/rating", json={"label": label})
    assert r.status_code == 404


def test_stale_throw_is_409(client: TestClient, settings: Settings) -> None:
    token = join(client)
    state = to_rating(client, token)
    # throws 1..4 of the scripted engine: the 4th iteration has an infeasible proposal first
    for _ in range(3):
        state = rate(client, token, state, non_ending(state))
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        rejected = s.scalars(select(Throw).where(Throw.kind == "infeasible")).all()
    engine.dispose()
    assert len(rejected) == 1 and rejected[0].feasible is False
    assert rejected[0].iteration == state["iteration"] == 4
    r = client.post(f"/api/participants/{token}/throws/{rejected[0].id}/rating",
                    json={"label": non_ending(state)})
    assert r.status_code == 409 and "not the current throw" in r.json()["detail"]
    assert client.post(f"/api/participants/{token}/throws/{rejected[0].id}/shown"
                       ).status_code == 409


def test_whole_session_to_completion_code(client: TestClient, settings: Settings) -> None:
    token = join(client, external_id="PID-1")
    base = f"/api/participants/{token}"
    state = to_rating(client, token)
    first = state["condition"]
    state = rate(client, token, state, non_ending(state))
    r = client.post(f"{base}/throws/{state['throw']['id']}/replayed")
    assert r.status_code == 200
    state = rate(client, token, state, ending(state))
    assert state["phase"] == "break" and state["throw"] is None
    assert state["condition_index"] == 1 and state["condition"] != first
    assert state["runs"][0] == {"condition": first, "iterations": 2, "status": "finished",
                                "end_reason": "success"}
    state = client.post(f"{base}/next", json={"from_phase": "break"}).json()
    assert state["phase"] == "rating" and state["condition_index"] == 1
    assert state["iteration"] == 1
    state = rate(client, token, state, ending(state))
    assert state["phase"] == "questionnaire" and state["questionnaire"]
    r = client.post(f"{base}/next", json={"answers": {"no_such_question": 1}})
    assert r.status_code == 422
    answers = {"easier": "buttons", "confidence": 4, "comments": "fun"}
    done = client.post(f"{base}/next", json={"from_phase": "questionnaire",
                                             "answers": answers}).json()
    assert done["phase"] == "done" and done["completion_code"]
    assert client.get(base).json() == done
    repeat = client.post(f"{base}/next", json={"from_phase": "questionnaire"})
    assert repeat.status_code == 200 and repeat.json() == done
    assert client.post(f"{base}/next").status_code == 409

    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        p = s.scalars(select(Participant).where(Participant.token == token)).one()
        assert p.external_id == "PID-1" and p.consent_at and p.completed_at
        assert p.questionnaire == answers and p.completion_code == done["completion_code"]
        runs = s.scalars(select(Run).where(Run.participant_id == p.id)).all()
        assert [r.end_reason for r in runs] == ["success", "success"]
        assert [r.first_success_iteration for r in runs] == [2, 1]
        assert runs[0].target_x == runs[1].target_x  # one target for both conditions
        assert runs[0].seed != runs[1].seed
        throws = s.scalars(select(Throw).join(Run).where(Run.participant_id == p.id)).all()
        rated = [t for t in throws if t.rated_at is not None]
        assert len(rated) == 3
        assert all(t.shown_at and t.response_time_ms == 1234.5 and t.reward is not None
                   for t in rated)
        assert all(t.server_response_ms is not None and t.server_response_ms >= 0
                   for t in rated)
        kinds = [e.kind for e in s.scalars(
            select(Event).where(Event.participant_id == p.id).order_by(Event.id))]
    engine.dispose()
    for kind in ("joined", "consent", "phase", "run_started", "throw_created", "shown",
                 "replayed", "rated", "run_finished", "questionnaire", "completed"):
        assert kind in kinds, kind
    assert kinds.count("rated") == 3


def test_recordings_belong_to_their_participant(client: TestClient) -> None:
    token = join(client)
    state = to_rating(client, token)
    url = state["throw"]["recording_url"]
    r = client.get(url)
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/octet-stream"
    assert r.content.startswith(b"recording ")
    other = join(client)
    r = client.get(url.replace(token, other))
    assert r.status_code == 404


def test_external_id_resumes_and_join_link_redirects(client: TestClient) -> None:
    a = join(client, external_id="P-42")
    assert join(client, external_id="P-42") == a
    assert join(client, external_id="P-43") != a
    r = client.post("/join/demo?PROLIFIC_PID=P-42", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].endswith(f"/p/{a}")
    r = client.post("/join/demo?PROLIFIC_PID=P-44", follow_redirects=False)
    assert r.status_code == 303
    token = r.headers["location"].rsplit("/", 1)[1]
    assert token != a
    assert client.get(f"/api/participants/{token}").status_code == 200
    assert client.get("/join/nope", follow_redirects=False).status_code == 404
    assert client.post("/join/nope", follow_redirects=False).status_code == 404


def test_opening_the_study_link_enrols_no_one_until_the_page_posts(
        client: TestClient, settings: Settings) -> None:
    """Link previews and mail scanners GET shared links: a GET must not make a participant
    (each would count in the counterbalancing). The page posts itself to the same URL."""
    def participants() -> int:
        return rows(settings, Participant)

    before = participants()
    for _ in range(3):
        page = client.get("/join/demo?PROLIFIC_PID=P-77&x=<b>", follow_redirects=False)
        assert page.status_code == 200 and page.headers["cache-control"] == "no-store"
    assert participants() == before
    html = page.text
    assert '<form method="post" action="/join/demo?PROLIFIC_PID=P-77&amp;x=%3Cb%3E">' in html
    assert "document.forms[0].submit()" in html and "noindex" in html
    r = client.post("/join/demo?PROLIFIC_PID=P-77&x=<b>", follow_redirects=False)
    assert r.status_code == 303 and participants() == before + 1
    unknown = client.get("/join/<script>x", follow_redirects=False)
    assert unknown.status_code == 404 and "<script>" not in unknown.text
    assert client.get("/p/not-a-token").status_code == 404


def test_body_size_limit(client: TestClient) -> None:
    token = join(client)
    big = {"answers": {"comments": "x" * 100_000}}
    r = client.post(f"/api/participants/{token}/next", json=big)
    assert r.status_code == 413 and "larger" in r.json()["detail"]


def test_openapi_lists_the_api(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for p in [
        "/api/studies/{slug}/participants",
        "/api/participants/{token}",
        "/api/participants/{token}/consent",
        "/api/participants/{token}/next",
        "/api/participants/{token}/throws/{throw_id}/shown",
        "/api/participants/{token}/throws/{throw_id}/replayed",
        "/api/participants/{token}/throws/{throw_id}/rating",
        "/api/participants/{token}/throws/{throw_id}/recording",
    ]:
        assert p in paths, p
    rating = paths["/api/participants/{token}/throws/{throw_id}/rating"]["post"]
    assert {"200", "404", "409", "422"} <= set(rating["responses"])


def _make_study(settings: Settings, slug: str, **changes: Any) -> None:
    from server.experimenter.studies import create_study
    from study.config import StudyConfig, default_config

    data = default_config().model_dump(mode="json")
    data.update(changes)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            create_study(s, slug, slug.title(), StudyConfig.model_validate(data).to_toml())
    finally:
        engine.dispose()


def test_run_ends_after_max_iterations(client: TestClient, settings: Settings) -> None:
    _make_study(settings, "short", max_iterations=2, completion_code="C0DE")
    token = client.post("/api/studies/short/participants").json()["token"]
    state = to_rating(client, token)
    assert state["max_iterations"] == 2
    state = rate(client, token, state, non_ending(state))
    state = rate(client, token, state, non_ending(state))
    assert state["phase"] == "break"
    assert state["runs"][0]["end_reason"] == "max_iterations"
    assert state["runs"][0]["iterations"] == 2
    state = client.post(f"/api/participants/{token}/next").json()
    state = rate(client, token, state, ending(state))
    done = client.post(f"/api/participants/{token}/next").json()
    assert done["phase"] == "done" and done["completion_code"] == "C0DE"


def test_studies_reject_conditions_people_cannot_rate(settings: Settings) -> None:
    from study.config import ConfigError

    with pytest.raises(ConfigError, match="conditions"):
        _make_study(settings, "sensor", conditions=["exact", "signed"])


def test_closed_study_refuses_new_participants(client: TestClient, settings: Settings) -> None:
    token = join(client, external_id="early")
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        s.execute(update(Study).where(Study.slug == "demo").values(is_open=False))
        s.commit()
    engine.dispose()
    r = client.post("/api/studies/demo/participants")
    assert r.status_code == 409 and "closed" in r.json()["detail"]
    assert join(client, external_id="early") == token  # a known participant still resumes
    info = client.get("/api/studies/demo").json()
    assert info["is_open"] is False and info["conditions"] == ["unsigned", "signed"]
    assert client.get("/api/studies/nope").status_code == 404


def test_any_unknown_token_is_404_and_the_viser_client_is_served(client: TestClient) -> None:
    assert client.get("/api/participants/" + "x" * 300).status_code == 404
    r = client.get("/viser/")
    assert r.status_code == 200 and "<html" in r.text.lower()


def test_double_click_on_continue_never_skips_a_phase(client: TestClient) -> None:
    token = join(client)
    base = f"/api/participants/{token}"
    state = to_rating(client, token)
    state = rate(client, token, state, ending(state))
    assert state["phase"] == "break"
    first = client.post(f"{base}/next", json={"from_phase": "break"})
    second = client.post(f"{base}/next", json={"from_phase": "break"})
    assert first.status_code == second.status_code == 200
    assert second.json() == first.json() and first.json()["condition_index"] == 1
    assert client.post(f"{base}/next", json={"from_phase": "questionnaire"}).status_code == 409
    assert client.post(f"{base}/next", json={"from_phase": "instructions"}).json() == first.json()


def test_every_answer_is_the_state_stored(client: TestClient) -> None:
    """The answers to shown and rating are made from what the request wrote, not read back: each
    equals the state read afterwards, through both runs (rejected proposals included) and the
    break, for first and repeated shown reports."""
    token = join(client)
    base = f"/api/participants/{token}"
    state = to_rating(client, token)
    assert client.get(base).json() == state
    while state["phase"] in ("rating", "break"):
        if state["phase"] == "break":
            state = client.post(f"{base}/next", json={"from_phase": "break"}).json()
            assert client.get(base).json() == state
            continue
        tid = state["throw"]["id"]
        for _ in range(2):  # first report, then a repeat
            shown = client.post(f"{base}/throws/{tid}/shown").json()
            assert shown["throw"]["shown"] is True and client.get(base).json() == shown
        label = non_ending(state) if state["iteration"] < 5 else ending(state)
        r = client.post(f"{base}/throws/{tid}/rating", json={"label": label})
        assert r.status_code == 200, r.text
        state = r.json()
        assert client.get(base).json() == state
    assert state["phase"] == "questionnaire"
    assert [(r["iterations"], r["end_reason"]) for r in state["runs"]] == [(5, "success")] * 2


class NoFeasibleThrow(ScriptedEngine):
    """Finds no feasible throw after ``after`` ratings of a run (0: not even the first)."""

    def __init__(self, after: int) -> None:
        super().__init__()
        self.after = after

    def _iteration(self, target: tuple[float, float], state: dict[str, Any]) -> Iteration:
        it = super()._iteration(target, state)
        if state["n"] < self.after:
            return it
        rejected = Attempt(kind="infeasible", theta=[9.0, 9.0], feasible=False,
                           violation="joint S1 beyond limit")
        return Iteration(learner_state=it.learner_state, attempts=[rejected, rejected])


def test_each_shown_throw_stores_where_the_mean_policy_lands(
    client: TestClient, settings: Settings
) -> None:
    """The shown throws keep the engine's mean landing and distance; rejected proposals none."""
    token = join(client)
    state = to_rating(client, token)
    for _ in range(4):
        state = rate(client, token, state, non_ending(state))
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        run = s.scalars(select(Run).order_by(Run.id)).first()
        assert run is not None
        throws = s.scalars(select(Throw).where(Throw.run_id == run.id).order_by(Throw.id)).all()
        target = (run.target_x, run.target_y)
    engine.dispose()
    assert [t.iteration for t in throws if t.kind == "explore"] == [1, 2, 3, 4, 5]
    assert any(t.kind == "infeasible" for t in throws)
    for t in throws:
        if t.kind == "infeasible":
            assert (t.mean_landing_x, t.mean_landing_y, t.mean_distance) == (None, None, None)
            continue
        off = ScriptedEngine.mean_offset(t.iteration - 1)
        assert (t.mean_landing_x, t.mean_landing_y) == (target[0] + off, target[1])
        assert t.mean_distance == abs(off)
        assert t.landing_x is not None and t.distance is not None  # the executed throw's, apart


@pytest.mark.parametrize("after", [0, 1])
def test_a_run_without_a_feasible_throw_ends(settings: Settings, after: int) -> None:
    app = create_app(settings, engine_factory=lambda: NoFeasibleThrow(after))
    with TestClient(app) as client:
        token = join(client)
        base = f"/api/participants/{token}"
        state = to_rating(client, token) if after else None
        if state is None:  # the first throw already: the run ends as it starts
            assert client.post(f"{base}/consent").status_code == 200
            state = client.post(f"{base}/next", json={"from_phase": "instructions"}).json()
        else:
            state = rate(client, token, state, non_ending(state))
        assert state["phase"] == "break" and state["throw"] is None
        assert state["runs"] == [{"condition": state["runs"][0]["condition"],
                                  "iterations": after, "status": "finished",
                                  "end_reason": "infeasible"}]
        assert client.get(base).json() == state
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        run = s.scalars(select(Run)).one()
        assert run.status == "finished" and run.current_throw_id is None
        rejected = s.scalars(select(Throw).where(Throw.iteration == after + 1)).all()
        assert [(t.kind, t.attempt, t.recording_path) for t in rejected] == [
            ("infeasible", 0, None), ("infeasible", 1, None)]
        kinds = [e.kind for e in s.scalars(select(Event).order_by(Event.id))]
    engine.dispose()
    assert kinds[-4:] == ["throw_rejected", "throw_rejected", "run_finished", "phase"]


def test_a_rating_is_one_write_transaction_and_reads_nothing_after_it(
    settings: Settings,
) -> None:
    app = create_app(settings, engine_factory=ScriptedEngine)
    with TestClient(app) as client:
        token = join(client)
        state = to_rating(client, token)
        for _ in range(2):  # rating the third throw makes a rejected proposal and the fourth
            state = rate(client, token, state, non_ending(state))
        statements: list[str] = []
        commits: list[int] = []
        db = app.state.db_engine
        sqlalchemy.event.listen(db, "before_cursor_execute",
                                lambda _c, _cur, sql, *_a: statements.append(sql))
        sqlalchemy.event.listen(db, "commit", lambda _c: commits.append(len(statements)))
        nxt = rate(client, token, state, non_ending(state))  # reports it shown, then rates
    assert nxt["iteration"] == 4 and len(commits) == 2  # shown's and the rating's
    assert commits[-1] == len(statements)  # each answer is made without reading it back
    shown, rating = statements[:commits[0]], statements[commits[0]:]
    for sqls in (shown, rating):  # one read (participant, run, throw), then the writes
        assert sum(sql.lstrip().upper().startswith("SELECT") for sql in sqls) == 1
