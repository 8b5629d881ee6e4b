"""A study that crosses the learner with the condition order (``[learner] kinds``), with the real
engine: the ``speed`` learner through the API, its runs recorded with their learner."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy import select

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Participant, Run
from server.experimenter.studies import create_study
from server.participants.enrolment import cells, learner_of
from tests.utils.admin import BEARER, with_token
from tests.utils.server import ending, prepare, rate, to_rating

CROSSED = """
slug = "crossed"
conditions = ["unsigned", "signed"]
[learner]
kinds = ["power", "speed"]
[throw]
mode = "kinematic"
"""


def test_cells_cross_learners_with_orders_and_name_the_learner() -> None:
    assert cells(["power"], ["unsigned", "signed"]) == [
        ("unsigned,signed", ["unsigned", "signed"]), ("signed,unsigned", ["signed", "unsigned"])]
    crossed = cells(["power", "speed"], ["unsigned", "signed"])
    assert [key for key, _ in crossed] == ["power:unsigned,signed", "power:signed,unsigned",
                                          "speed:unsigned,signed", "speed:signed,unsigned"]
    assert learner_of("speed:signed,unsigned", "power") == "speed"
    assert learner_of("signed,unsigned", "speed") == "speed"


def test_a_crossed_study_balances_the_cells_and_speed_runs_to_a_hit(
    database_url: str, data_dir: Path
) -> None:
    settings = with_token(prepare(database_url, data_dir))
    db = make_engine(settings.database_url)
    with make_sessionmaker(db)() as s:
        create_study(s, "crossed", "Crossed", CROSSED)
    with TestClient(create_app(settings)) as client:
        tokens = []
        for _ in range(4):
            r = client.post("/api/studies/crossed/participants")
            assert r.status_code == 201, r.text
            tokens.append(r.json()["token"])
        with make_sessionmaker(db)() as s:
            keys = sorted(s.scalars(select(Participant.order_key)).all())
        assert keys == ["power:signed,unsigned", "power:unsigned,signed",
                        "speed:signed,unsigned", "speed:unsigned,signed"]
        with make_sessionmaker(db)() as s:
            speed_token = s.scalars(select(Participant.token).where(
                Participant.order_key == "speed:unsigned,signed")).one()
        state = to_rating(client, speed_token)
        # rate as a person would: 5 stars for a hit, else by the distance (the study's borders)
        n = 0
        while n < 15:
            n += 1
            (x, y), (tx, ty) = state["throw"]["landing"], state["throw"]["target"]
            d = ((x - tx) ** 2 + (y - ty) ** 2) ** 0.5
            label = "5" if d <= 0.05 else "4" if d <= 0.25 else "3" if d <= 0.5 else \
                "2" if d <= 1.0 else "1"
            if label == "5":
                label = ending(state)
            before = state["condition_index"]
            state = rate(client, speed_token, state, label)
            if state.get("condition_index") != before or state["phase"] != "rating":
                break
        assert label == "5", f"no hit in {n} ratings"
        assert n <= 10
        # the dashboard names each run's learner
        listing = client.get("/api/admin/studies/crossed/participants", headers=BEARER).json()
        learners = [r["learner"] for p in listing["participants"] for r in p["runs"]]
        assert learners and set(learners) == {"speed"}  # only the speed participant has begun
    with make_sessionmaker(db)() as s:
        run = s.scalars(select(Run).join(Participant).where(
            Participant.token == speed_token).order_by(Run.condition_index)).first()
        assert run is not None and run.learner == "speed"
        assert json.loads(run.learner_state)["format"] == "throwlab.speed/1"
        assert run.end_reason == "success" and run.first_success_iteration == n
