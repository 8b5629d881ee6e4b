"""A run-ending rating in each condition, through the real page in headless Chromium.

The first throw of each condition gets the label that ends a run (five stars, or Hit): the page
goes to the break after the first, the second condition's run starts from the break, and the
second ends the session's rating part (the questionnaire). Elements are found by id and by the
``data-phase`` / ``data-label`` attributes, never by their texts (which the study may word
differently). The study is that of ``test_participant_session.py``
(:mod:`tests.utils.session_study`).
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from tests.utils.browser import LiveServer, OpenPage, page_state, wait_phase, wait_rateable
from tests.utils.session_study import SLUG, server

pytestmark = [pytest.mark.browser, pytest.mark.slow]
__all__ = ["server"]  # the fixture, shared with the whole-session test

ENDING = {"unsigned": "5", "signed": "hit"}


def test_a_run_ending_rating_in_each_condition_goes_to_the_break_then_to_the_end(
    server: LiveServer, open_page: OpenPage, tmp_path: Path
) -> None:
    # Enrol and consent through the API (the consent page's wording is the study's), then the
    # participant's own page from the instructions on.
    base = f"{server.url}/api/participants"
    token = httpx.post(f"{server.url}/api/studies/{SLUG}/participants",
                       json={"external_id": "BT-ENDING"}).json()["token"]
    httpx.post(f"{base}/{token}/consent").raise_for_status()
    tab = open_page(1366, 768)
    page, errors = tab.page, tab.errors
    page.goto(f"{server.url}/p/{token}")
    wait_phase(page, "instructions")
    page.locator("#instructions-button").click()

    conditions = []
    for part in range(2):
        state = wait_rateable(page)
        assert state["condition_index"] == part and state["iteration"] == 1
        condition = state["condition"]
        conditions.append(condition)
        page.locator(f'#label-buttons button[data-label="{ENDING[condition]}"]').click()
        if part == 0:
            wait_phase(page, "break")
            after = page_state(page)
            assert after["phase"] == "break" and after["throw"] is None
            assert [(r["condition"], r["iterations"], r["status"], r["end_reason"])
                    for r in after["runs"]] == [(condition, 1, "finished", "success")]
            page.screenshot(path=str(tmp_path / "break.png"))
            page.locator("#break-button").click()
            wait_phase(page, "rating")
    wait_phase(page, "questionnaire")
    final = page_state(page)
    assert final["phase"] == "questionnaire"
    assert [(r["condition"], r["iterations"], r["end_reason"]) for r in final["runs"]] == [
        (c, 1, "success") for c in conditions]
    assert sorted(conditions) == ["signed", "unsigned"]
    assert not errors, errors

    engine = make_engine(server.settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            p = s.scalars(select(Participant).where(Participant.token == token)).one()
            assert p.phase == "questionnaire" and list(p.condition_order) == conditions
            runs = s.scalars(select(Run).where(Run.participant_id == p.id)
                             .order_by(Run.condition_index)).all()
            assert [(r.condition, r.status, r.end_reason, r.iterations,
                     r.first_success_iteration, r.current_throw_id) for r in runs] == [
                (c, "finished", "success", 1, 1, None) for c in conditions]
            for r, c in zip(runs, conditions, strict=True):
                throws = s.scalars(select(Throw).where(Throw.run_id == r.id,
                                                       Throw.kind.in_(("explore", "mean")))).all()
                # the rated first throw and no other: a run-ending rating proposes nothing
                assert [(t.iteration, t.label) for t in throws] == [(1, ENDING[c])]
            phases = [e.data["phase"] for e in s.scalars(
                select(Event).where(Event.participant_id == p.id, Event.kind == "phase")
                .order_by(Event.id))]
            assert phases[-3:] == ["break", "rating", "questionnaire"]
    finally:
        engine.dispose()
