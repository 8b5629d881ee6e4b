"""A ``speed`` study end to end through the real page in headless Chromium.

The participant rates both conditions by the throw's distance from the target, as a person who
sees where the ball landed would (the study's borders), until the hit ends each run; the speed
learner gets there within a few throws, and both runs are recorded with their learner. Elements
are found by id and by the ``data-phase`` / ``data-label`` attributes, never by their texts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import httpx
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Participant, Run
from tests.utils.browser import (
    LiveServer,
    OpenPage,
    study_server,
    wait_next_throw,
    wait_phase,
    wait_rateable,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SLUG = "speedy"
TOML = f"""
slug = "{SLUG}"
conditions = ["unsigned", "signed"]
max_iterations = 15
[learner]
kind = "speed"
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with study_server(tmp_path_factory.mktemp("data"), {SLUG: ("Speed study", TOML)}) as live:
        yield live


def _label(condition: str, state: dict[str, object]) -> str:
    throw = state["throw"]
    assert isinstance(throw, dict)
    (x, y), (tx, ty) = throw["landing"], throw["target"]
    d, signed = math.hypot(x - tx, y - ty), math.hypot(x, y) - math.hypot(tx, ty)
    if condition == "unsigned":
        return "5" if d <= 0.05 else "4" if d <= 0.25 else "3" if d <= 0.5 else \
            "2" if d <= 1.0 else "1"
    if d <= 0.05:
        return "hit"
    side = "short" if signed < 0 else "long"
    return f"too_{side}" if abs(signed) > 0.4 else side


def test_a_speed_study_runs_to_a_hit_in_each_condition(server: LiveServer,
                                                       open_page: OpenPage) -> None:
    token = httpx.post(f"{server.url}/api/studies/{SLUG}/participants",
                       json={"external_id": "BT-SPEED"}).json()["token"]
    httpx.post(f"{server.url}/api/participants/{token}/consent").raise_for_status()
    tab = open_page(1366, 768)
    page, errors = tab.page, tab.errors
    page.goto(f"{server.url}/p/{token}")
    wait_phase(page, "instructions")
    page.locator("#instructions-button").click()

    ratings = []
    for part in range(2):
        n = 0
        while True:
            state = wait_rateable(page)
            assert state["condition_index"] == part
            condition = str(state["condition"])
            label = _label(condition, state)
            n += 1
            page.locator(f'#label-buttons button[data-label="{label}"]').click()
            if label in ("5", "hit"):
                break
            assert n < 10, "no hit within 10 throws"
            wait_next_throw(page, int(state["throw"]["id"]))
        ratings.append(n)
        if part == 0:
            wait_phase(page, "break")
            page.locator("#break-button").click()
    wait_phase(page, "questionnaire")
    assert not errors, errors

    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            p = s.scalars(select(Participant).where(Participant.token == token)).one()
            runs = s.scalars(select(Run).where(Run.participant_id == p.id)
                             .order_by(Run.condition_index)).all()
            assert [(r.learner, r.end_reason, r.first_success_iteration) for r in runs] == [
                ("speed", "success", n) for n in ratings]
            assert all(json.loads(r.learner_state)["format"] == "throwlab.speed/1" for r in runs)
    finally:
        engine.dispose()
