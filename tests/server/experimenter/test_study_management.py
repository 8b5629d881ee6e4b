"""Study management (edit = new version, duplicate, archive, empty/invalid configurations
refused), quotas and dropouts (``[enrolment]``), on SQLite and PostgreSQL."""

from __future__ import annotations

import datetime as dt
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import select, update

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant
from server.core.settings import Settings
from tests.utils.admin import BEARER, admin_client, create_study, run_participant, small_config


def _studies(c: TestClient, **params: Any) -> dict[str, dict[str, Any]]:
    r = c.get("/api/admin/studies", headers=BEARER, params=params)
    assert r.status_code == 200
    return {s["slug"]: s for s in r.json()}


def _with_enrolment(text: str, **keys: Any) -> str:
    lines = "\n".join(f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}"
                      for k, v in keys.items()).replace("'", '"')
    head, sep, _tail = text.partition("\n[enrolment]")
    assert sep, "the default configuration has an [enrolment] section"
    return f"{head}\n[enrolment]\n{lines}\n"


def _join(c: TestClient, slug: str) -> Any:
    return c.post(f"/api/studies/{slug}/participants")


def test_empty_and_invalid_configurations_are_refused_with_the_message(
    settings: Settings,
) -> None:
    with admin_client(settings) as c:
        for text in ("", "   \n", "# only a comment\n\n# and another\n"):
            r = c.post("/api/admin/studies", headers=BEARER,
                       json={"config_toml": text, "slug": "empty"})
            assert r.status_code == 422, text
            assert "the configuration is empty" in r.json()["detail"]
        r = c.post("/api/admin/studies", headers=BEARER,
                   json={"config_toml": "max_iterations = 0\n", "slug": "bad",
                         "source": "bad.toml"})
        assert r.status_code == 422
        assert "bad.toml" in r.json()["detail"] and "max_iterations" in r.json()["detail"]
        assert set(_studies(c)) == {"demo"}  # nothing was made, nothing opened
        create_study(c)
        r = c.post("/api/admin/studies/small/configs", headers=BEARER, json={"config_toml": ""})
        assert r.status_code == 422 and "empty" in r.json()["detail"]
        assert _studies(c)["small"]["config_version"] == 1


def test_editing_makes_a_version_and_participants_keep_theirs(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c)
        first = run_participant(c, "small", stop_after=1)
        r = c.post("/api/admin/studies/small/configs", headers=BEARER,
                   json={"config_toml": small_config(max_iterations=7)})
        assert r.status_code == 201 and r.json()["config_version"] == 2
        run_participant(c, "small", stop_after=1)
        listed = c.get("/api/admin/studies/small/participants", headers=BEARER).json()
        versions = sorted(p["config_version"] for p in listed["participants"])
        assert versions == [1, 2]
        assert c.get(f"/api/participants/{first}").json()["max_iterations"] == 5
        detail = c.get("/api/admin/studies/small", headers=BEARER).json()
        assert [(v["version"], v["participants"]) for v in detail["configs"]] == [(1, 1), (2, 1)]


def test_duplicate_and_archive(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c)
        run_participant(c, "small", stop_after=1)
        c.post("/api/admin/studies/small/configs", headers=BEARER,
               json={"config_toml": small_config(max_iterations=9)})
        r = c.post("/api/admin/studies/small/duplicate", headers=BEARER, json={"slug": "small-2"})
        assert r.status_code == 201, r.text
        copy = r.json()
        assert (copy["title"], copy["config_version"], copy["max_iterations"],
                copy["participants"], copy["is_open"]) == (
            "Throwing with ratings (copy)", 1, 9, 0, True)
        again = c.post("/api/admin/studies/small/duplicate", headers=BEARER,
                       json={"slug": "small-2"})
        assert again.status_code == 409 and "exists" in again.json()["detail"]

        r = c.patch("/api/admin/studies/small", headers=BEARER, json={"archived": True})
        assert r.status_code == 200 and r.json()["archived"] and not r.json()["is_open"]
        assert "small" not in _studies(c)
        assert _studies(c, include_archived="true")["small"]["participants"] == 1  # data kept
        assert _join(c, "small").status_code == 409
        r = c.patch("/api/admin/studies/small", headers=BEARER, json={"is_open": True})
        assert r.status_code == 409 and "archived" in r.json()["detail"]
        r = c.patch("/api/admin/studies/small", headers=BEARER, json={"archived": False})
        assert r.status_code == 200 and not r.json()["archived"] and not r.json()["is_open"]
        assert "small" in _studies(c)


def test_the_quota_closes_the_study_counting_finished_participants(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.post("/api/admin/studies", headers=BEARER, json={
            "config_toml": _with_enrolment(small_config(), max_participants=2), "slug": "quota"})
        run_participant(c, "quota")
        unfinished = run_participant(c, "quota", stop_after=1)
        test = c.post("/api/admin/studies/quota/preview", headers=BEARER)
        assert test.status_code == 201
        # one finished, one in progress, a test participant: the third real one may join
        third = _join(c, "quota")
        assert third.status_code == 201
        run_participant(c, "quota")  # the second to finish: full
        r = _join(c, "quota")
        assert r.status_code == 409 and "full" in r.json()["detail"] and "2" in r.json()["detail"]
        assert _studies(c)["quota"]["is_open"] is False
        # those already in can finish; a preview still works
        assert c.get(f"/api/participants/{unfinished}").status_code == 200
        assert c.post("/api/admin/studies/quota/preview", headers=BEARER).status_code == 201


def test_the_quota_counting_all_participants(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.post("/api/admin/studies", headers=BEARER, json={"config_toml": _with_enrolment(
            small_config(), max_participants=2, quota_counts="all"), "slug": "quota"})
        assert _join(c, "quota").status_code == 201
        assert _join(c, "quota").status_code == 201
        r = _join(c, "quota")
        assert r.status_code == 409 and "full" in r.json()["detail"]


def _age(settings: Settings, minutes: float) -> None:
    """Every participant's last activity ``minutes`` ago."""
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            s.execute(update(Participant).values(
                last_activity_at=dt.datetime.now(dt.UTC) - dt.timedelta(minutes=minutes)))
            s.commit()
    finally:
        engine.dispose()


def _orders(c: TestClient, slug: str) -> list[str]:
    listed = c.get(f"/api/admin/studies/{slug}/participants", headers=BEARER).json()
    return [",".join(p["condition_order"]) for p in sorted(listed["participants"],
                                                           key=lambda p: p["id"])]


def test_dropouts_are_marked_and_their_slots_reused(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.app.state.baseline_cache = None  # type: ignore[attr-defined]
        c.post("/api/admin/studies", headers=BEARER, json={"config_toml": _with_enrolment(
            small_config(), inactive_after_minutes=30, reuse_dropout_slots=True),
            "slug": "drop"})
        run_participant(c, "drop")  # finished: never a dropout
        run_participant(c, "drop", stop_after=1)  # walks away
        _age(settings, 10)
        listed = c.get("/api/admin/studies/drop/participants", headers=BEARER).json()
        assert [p["dropped"] for p in listed["participants"]] == [False, False]  # 10 < 30 min
        _age(settings, 31)
        listed = c.get("/api/admin/studies/drop/participants", headers=BEARER).json()
        by_phase = {p["phase"]: p["dropped"] for p in listed["participants"]}
        assert by_phase == {"done": False, "rating": True}
        assert listed["study"]["dropped"] == 1 and listed["study"]["in_progress"] == 0
        orders = _orders(c, "drop")
        # the next participant takes the dropout's order (its slot), not the finished one's
        run_participant(c, "drop", stop_after=0)
        assert _orders(c, "drop")[2] == orders[1]
        res = c.get("/api/admin/studies/drop/results", headers=BEARER).json()
        assert res["participants_dropped"] == 1
        engine = make_engine(settings.database_url)
        try:
            with make_sessionmaker(engine)() as s:
                kinds = s.scalars(select(Event.kind).where(Event.kind == "dropped")).all()
        finally:
            engine.dispose()
        assert kinds == ["dropped"]  # marked once


def test_without_slot_reuse_a_dropout_keeps_its_slot(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.post("/api/admin/studies", headers=BEARER, json={"config_toml": _with_enrolment(
            small_config(), inactive_after_minutes=30), "slug": "drop"})
        run_participant(c, "drop")
        run_participant(c, "drop", stop_after=1)
        _age(settings, 31)
        run_participant(c, "drop", stop_after=0)
        orders = _orders(c, "drop")
        assert orders[2] == orders[0]  # both orders were used once: the first again
