"""Simulated participants against a live ``throwlab serve`` (real engine, loopback port)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from server.core.studyconfig import rater_factory
from server.loadtest.bots import Bot, BotResult, EnrolmentOrder, run_bots, throw_errors
from server.loadtest.live import live_server

pytestmark = pytest.mark.slow


def test_throw_errors_sign_and_side() -> None:
    assert throw_errors((2.9, 0.1), (3.0, 0.0)) == pytest.approx((-0.1, 0.1))
    assert throw_errors((3.2, -0.05), (3.0, 0.0)) == pytest.approx((0.2, -0.05))


def test_bots_complete_the_protocol_against_a_live_server(data_dir: Path) -> None:
    with live_server(data_dir) as url:
        # the server printed its links and serves the pages' infrastructure
        assert httpx.get(f"{url}/api/studies/demo").json()["conditions"]
        report = asyncio.run(run_bots(url, "demo", 2, 0.0, rater_factory(None), seed=7))
        assert not report.errors, report.errors
        assert all(r.completed and r.completion_code for r in report.results)
        assert len(report.latencies_ms) > 0
        assert all(r.server_timings for r in report.results)
        # the state a finished bot sees matches what the server stored
        tokens = [r.token for r in report.results]
    log = (data_dir / "server.log").read_text()
    assert "/join/demo" in log and "/admin/" in log
    for token in tokens:
        assert token is not None and token not in log  # tokens are redacted from the log
    engine = make_engine(f"sqlite:///{data_dir / 'throwlab.sqlite3'}")
    with make_sessionmaker(engine)() as s:
        ps = s.scalars(select(Participant)).all()
        assert len(ps) == 2 and all(p.phase == "done" and p.completion_code for p in ps)
        # bots enrol in index order: bot i is the study's participant i
        assert [p.external_id for p in sorted(ps, key=lambda p: p.seq)] == [
            f"bot-{7 * 100_003 + i}-{i}" for i in range(2)]
        assert sorted(p.order_key for p in ps) == sorted(
            {",".join(p.condition_order) for p in ps})  # one of each order
        runs = s.scalars(select(Run)).all()
        assert len(runs) == 4 and all(r.status == "finished" for r in runs)
        assert all(r.end_reason in ("success", "max_iterations", "infeasible") for r in runs)
        rated = s.scalar(select(func.count()).select_from(Throw).where(Throw.rated_at.is_not(None)))
        assert rated == len(report.latencies_ms) == sum(r.iterations for r in runs)
        assert s.scalar(select(func.count()).select_from(Event).where(Event.kind == "rated")) \
            == rated
        for t in s.scalars(select(Throw).where(Throw.rated_at.is_not(None))):
            assert t.feasible and t.recording_path and t.landing_x is not None
            assert (data_dir / "recordings" / t.recording_path).is_file()
            assert t.timings is not None and t.timings["sim"] > 0
        for r in runs:
            state = json.loads(r.learner_state)
            assert state["n_rollouts"] == r.iterations
    engine.dispose()


def test_a_bot_that_loses_its_connection_reads_its_state_again_and_goes_on() -> None:
    """A connection cut on any request (here the first state read after joining) is an error
    the bot records, not one that ends the whole run of bots; it re-reads its state."""
    calls: list[str] = []

    def server(request: httpx.Request) -> httpx.Response:
        calls.append(f"{request.method} {request.url.path}")
        if request.method == "POST":
            return httpx.Response(200, json={"token": "t" * 43})
        if calls.count("GET /api/participants/" + "t" * 43) == 1:
            raise httpx.ReadError("connection reset", request=request)
        return httpx.Response(200, json={"phase": "done", "completion_code": "CODE-1"})

    async def go() -> BotResult:
        async with httpx.AsyncClient(transport=httpx.MockTransport(server),
                                     base_url="http://test") as client:
            return await Bot(client, "demo", 0, 0.0, rater_factory(None), 1).run()

    result = asyncio.run(go())
    assert result.completed and result.completion_code == "CODE-1"
    assert len(result.errors) == 1 and "ReadError" in result.errors[0]
    read = "GET /api/participants/" + "t" * 43
    assert calls == ["POST /api/studies/demo/participants", read, read]


def test_bots_enrol_in_index_order_whatever_the_server_answers_first() -> None:
    """The study numbers participants as they join, and the number chooses condition order and
    seeds: bot i joins after bots 0 … i−1, even when earlier joins are answered slowly, and a
    join that fails still lets the next bot join."""
    joined: list[str] = []

    async def server(request: httpx.Request) -> httpx.Response:
        if request.url.path.endswith("/participants"):
            bot = json.loads(request.content)["external_id"].rsplit("-", 1)[1]
            await asyncio.sleep(0.02 * (5 - int(bot)))  # later bots answered sooner
            joined.append(bot)
            if bot == "2":
                return httpx.Response(503, json={"detail": "busy"})
            return httpx.Response(200, json={"token": f"token{bot}"})
        return httpx.Response(200, json={"phase": "done", "completion_code": "CODE"})

    async def go() -> list[BotResult]:
        order = EnrolmentOrder()
        async with httpx.AsyncClient(transport=httpx.MockTransport(server),
                                     base_url="http://test") as client:
            bots = [Bot(client, "demo", i, 0.0, rater_factory(None), 1, enrolment=order)
                    for i in reversed(range(5))]  # started last-first
            return await asyncio.gather(*(b.run() for b in bots))

    results = asyncio.run(go())
    assert joined == ["0", "1", "2", "3", "4"]
    assert sorted(r.index for r in results if r.completed) == [0, 1, 3, 4]
    assert [r.errors for r in results if r.index == 2][0][0].startswith("POST studies/")
