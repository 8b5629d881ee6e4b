"""Nothing lost: a server killed with SIGKILL mid-run, and clients racing on one throw.

Both against a real ``throwlab serve`` (uvicorn, the real learning engine: PyBullet + viser
recording) on a loopback port, on SQLite and on PostgreSQL (the ``database_url`` fixture).

- **SIGKILL.** Simulated participants (:mod:`server.loadtest.bots`, no think time, so requests are
  always in flight) rate throws; after a number of acknowledged ratings the whole server process
  group gets SIGKILL (no shutdown code runs). The server is started again on the same database.
  Then: every rating the server acknowledged (answered 200) is in the database with its label and
  one ``rated`` event; every participant is where it was: the throw it was shown before the kill is
  still its current throw, or, if its rating of that throw was cut off by the kill and had
  already committed, the next one (each bot's case is asserted by
  :func:`check_resumed_at_the_right_throw`); nothing is half-written (``check_consistent``:
  the checks of ``test_kill_mid_rating.py``); the bots then finish the whole protocol from there.
  Where the kill lands is chance: in practice while a next throw is simulated, before the
  rating's transaction, so a cut rating is "not committed". The kill *inside* the write
  transaction and between its commit and the answer, each asserted, is
  ``test_kill_mid_rating.py``'s (pause points); this test adds the load: several participants
  at once, every acknowledged rating kept, and each resuming by their external id.
- **Concurrent ratings.** Several clients (threads, each its own connection) rate one throw at
  the same instant, over and over: exactly one update each time (one rated row, one ``rated``
  event, one new throw), every client gets the same answer; with different labels one wins and
  the others get 409.
"""

from __future__ import annotations

import asyncio
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from server.core.studyconfig import rater_factory
from server.loadtest.bots import Bot
from tests.utils.durability import STUDY, check_consistent, make_study, recording_files
from tests.utils.live import LiveServer
from tests.utils.server import prepare

pytestmark = pytest.mark.slow

PHASES = ["consent", "instructions", "rating", "break", "questionnaire", "done"]


async def drive(url: str, n: int, seed: int, kill_after: int | None = None,
                kill: Any = None) -> list[Bot]:
    """Run ``n`` bots (think time 0); with ``kill_after``, call ``kill()`` after that many
    acknowledged ratings and let the bots run into the dead server."""
    make_rater = rater_factory(None)
    async with httpx.AsyncClient(base_url=url, timeout=30) as client:
        bots = [Bot(client, STUDY, i, 0.0, make_rater, seed * 1000 + i) for i in range(n)]
        tasks = [asyncio.create_task(b.run()) for b in bots]
        if kill_after is not None:
            while sum(len(b.result.acknowledged) for b in bots) < kill_after:
                assert not all(t.done() for t in tasks), [b.result.errors for b in bots]
                await asyncio.sleep(0.002)
            kill()
        await asyncio.gather(*tasks)
    return bots


def _db(database_url: str) -> Any:
    return make_sessionmaker(make_engine(database_url))()


def check_resumed_at_the_right_throw(bot: Bot, state: dict[str, Any], s: Any) -> str:
    """The participant's state after the restart against what the bot saw before the kill.

    Returns how the bot's cut-off request (if any) ended: "no cut", "not committed", "committed".
    """
    r = bot.result
    last = r.last_state
    assert last is not None
    cut = r.unanswered[0] if r.unanswered else None
    if last["phase"] != "rating":
        if cut is not None and cut[1].endswith(("/consent", "/next")):
            assert state["phase"] in PHASES[PHASES.index(last["phase"]):][:2], (last, state)
            return "phase call cut"
        assert state["phase"] == last["phase"], (last["phase"], state["phase"])
        return "no cut"
    shown = last["throw"]
    cut_rating = cut is not None and cut[1].endswith(f"/throws/{shown['id']}/rating")
    row = s.get(Throw, shown["id"])
    if cut_rating and row.rated_at is not None:
        # the rating reached the server and committed, but its answer was cut off
        assert row.label == cut[2]["label"]
        if state["phase"] == "rating" and state["condition_index"] == last["condition_index"]:
            assert state["iteration"] == last["iteration"] + 1
            assert state["throw"]["id"] != shown["id"]
        else:
            assert state["phase"] in ("break", "questionnaire"), state  # that rating ended it
        return "committed"
    # never rated: the throw shown before the kill is still the current throw
    assert row.rated_at is None and row.label is None
    assert state["phase"] == "rating" and state["throw"]["id"] == shown["id"], (last, state)
    assert state["iteration"] == last["iteration"]
    return "not committed" if cut_rating else "no cut"


def test_sigkill_mid_run_loses_no_acknowledged_rating(database_url: str, data_dir: Path
                                                      ) -> None:
    prepare(database_url, data_dir)
    make_study(database_url, max_iterations=6)
    with LiveServer(data_dir, database_url) as server:
        before = asyncio.run(drive(server.url, 4, seed=11, kill_after=10, kill=server.kill))
        assert server.proc is None  # it is dead
        acked = [a for b in before for a in b.result.acknowledged]
        assert len(acked) >= 10
        assert any(b.result.unanswered for b in before), "the kill cut no request off"

        server.start()  # same database, same port
        outcomes: Counter[str] = Counter()
        unowned_dirs: set[str] = set()
        with _db(database_url) as s:
            # every acknowledged rating is stored, with one 'rated' event
            for a in acked:
                t = s.get(Throw, a.throw_id)
                assert t is not None and t.rated_at is not None and t.label == a.label, a
                n = s.scalar(select(func.count()).select_from(Event).where(
                    Event.kind == "rated", Event.throw_id == a.throw_id))
                assert n == 1, a
            for b in before:
                assert b.result.token is not None
                state = httpx.get(f"{server.url}/api/participants/{b.result.token}").json()
                outcome = check_resumed_at_the_right_throw(b, state, s)
                outcomes[outcome] += 1
                if outcome in ("not committed", "phase call cut"):
                    # its recordings are written before its transaction: left behind, unowned
                    pid = s.scalar(select(Participant.id).where(
                        Participant.token == b.result.token))
                    unowned_dirs.add(f"p{pid}")
                s.rollback()
            assert outcomes.total() == len(before), outcomes  # each bot's state was checked
            check_consistent(s, data_dir, {f for f in recording_files(data_dir)
                                           if f.split("/", 1)[0] in unowned_dirs})

        # the same bots (same external ids: joining again resumes them) finish from there
        after = asyncio.run(drive(server.url, 4, seed=11))
        for b, old in zip(after, before, strict=True):
            assert b.result.token == old.result.token
            assert not b.result.errors, b.result.errors
            assert b.result.completed
        log = server.log()
    assert "Traceback" not in log, log[-3000:]

    with _db(database_url) as s:
        participants = s.scalars(select(Participant)).all()
        study_ps = [p for p in participants if p.external_id and p.external_id.startswith("bot-")]
        assert len(study_ps) == 4 and all(p.phase == "done" for p in study_ps)
        rated = s.scalars(select(Throw).where(Throw.rated_at.is_not(None))).all()
        committed_cut = outcomes["committed"]
        total_acked = len(acked) + sum(len(b.result.acknowledged) for b in after)
        assert len(rated) == total_acked + committed_cut
        events = s.scalars(select(Event).where(Event.kind == "rated")).all()
        assert sorted(e.throw_id for e in events) == sorted(t.id for t in rated)
        for run in s.scalars(select(Run)).all():
            assert run.status == "finished"
            assert run.iterations == sum(1 for t in rated if t.run_id == run.id)


def race(url: str, n: int, labels: list[str]) -> list[httpx.Response]:
    """``len(labels)`` clients, each on its own connection, POST at the same instant."""
    barrier = threading.Barrier(len(labels))
    out: list[Any] = [None] * len(labels)
    clients = [httpx.Client(timeout=30) for _ in labels]
    for c in clients:  # connect first, so the POSTs leave together
        c.get(url.rsplit("/throws/", 1)[0])

    def one(i: int) -> None:
        barrier.wait()
        out[i] = clients[i].post(url, json={"label": labels[i], "response_time_ms": 900.0})

    threads = [threading.Thread(target=one, args=(i,)) for i in range(len(labels))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for c in clients:
        c.close()
    return out


def test_concurrent_ratings_of_one_throw_make_exactly_one_update(
    database_url: str, data_dir: Path
) -> None:
    prepare(database_url, data_dir)
    clients = 6
    with LiveServer(data_dir, database_url) as server, httpx.Client(base_url=server.url) as c:
        token = c.post("/api/studies/demo/participants", json={}).json()["token"]
        base = f"/api/participants/{token}"
        c.post(f"{base}/consent")
        state = c.post(f"{base}/next", json={"from_phase": "instructions"}).json()
        signed = state["condition"] == "signed"
        rated: list[tuple[int, str]] = []
        for round_ in range(4):
            tid = state["throw"]["id"]
            assert c.post(f"{base}/throws/{tid}/shown").status_code == 200
            if round_ < 3:  # everyone sends the same label: everyone gets the same answer
                label = "short" if signed else "3"
                answers = race(f"{server.url}{base}/throws/{tid}/rating", clients,
                               [label] * clients)
                assert [r.status_code for r in answers] == [200] * clients, \
                    [r.text for r in answers]
                bodies = [r.json() for r in answers]
                assert all(b == bodies[0] for b in bodies)
            else:  # different labels: exactly one is taken, the others are told 409
                labels = (["short", "long"] if signed else ["2", "4"]) * (clients // 2)
                answers = race(f"{server.url}{base}/throws/{tid}/rating", clients, labels)
                codes = Counter(r.status_code for r in answers)
                assert codes == Counter({200: clients // 2, 409: clients // 2}), codes
                winners = {labels[i] for i, r in enumerate(answers) if r.status_code == 200}
                assert len(winners) == 1  # only clients that sent the stored label got 200
                label = winners.pop()
                bodies = [r.json() for r in answers if r.status_code == 200]
                assert all(b == bodies[0] for b in bodies)
            rated.append((tid, label))
            state = bodies[0]
            assert state["phase"] == "rating" and state["throw"]["id"] != tid
            assert state["iteration"] == round_ + 2
        assert c.get(base).json() == state  # the stored state is the one everyone was told

    with _db(database_url) as s:
        run = s.scalars(select(Run)).one()
        assert run.iterations == 4 and run.version == 4
        for tid, label in rated:
            t = s.get(Throw, tid)
            assert t is not None and t.label == label and t.rated_at is not None
        rated_rows = s.scalars(select(Throw).where(Throw.rated_at.is_not(None))).all()
        assert sorted(t.id for t in rated_rows) == sorted(tid for tid, _ in rated)
        events = s.scalars(select(Event).where(Event.kind == "rated")).all()
        assert sorted(e.throw_id for e in events) == sorted(tid for tid, _ in rated)
        shown_throws = s.scalars(select(Throw).where(Throw.kind.in_(("explore", "mean")))).all()
        per_iteration = Counter(t.iteration for t in shown_throws)
        assert per_iteration == Counter({i: 1 for i in range(1, 6)})  # one new throw per rating


def test_a_recording_download_holds_no_database_connection_while_the_file_is_sent(
    settings: Any,
) -> None:
    """One connection, given back before the response: a slow download (or many) cannot
    exhaust the connection pool (they did under load: a reload after the rollback)."""
    from fastapi.testclient import TestClient
    from sqlalchemy import event

    from server.app import create_app
    from tests.utils.server import ScriptedEngine, join, to_rating

    app = create_app(settings, engine_factory=ScriptedEngine)
    pool = app.state.db_engine.pool
    out_during_send: list[int] = []

    class Watch:
        def __init__(self, inner: Any) -> None:
            self.inner = inner

        async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
            async def watched(message: Any) -> None:
                if message["type"] == "http.response.body" and "/recording" in scope["path"]:
                    out_during_send.append(pool.checkedout())
                await send(message)

            await self.inner(scope, receive, watched)

    app.add_middleware(Watch)
    with TestClient(app) as c:
        token = join(c)
        url = to_rating(c, token)["throw"]["recording_url"]
        checkouts: list[int] = []
        event.listen(pool, "checkout", lambda *a: checkouts.append(1))
        r = c.get(url)
        assert r.status_code == 200 and r.content
        assert len(checkouts) == 1  # one connection for the lookup, none after it
        assert out_during_send and max(out_during_send) == 0
