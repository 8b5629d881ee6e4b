"""PostgreSQL restarted while simulated participants rate against two workers: every request
meanwhile is answered (503 with ``Retry-After`` while the database is away, never a 500), the
log has one line per such request and no traceback, and every acknowledged rating is stored
exactly once.

The database is a throwaway PostgreSQL server of this test (``pg_instance``), not the shared
cluster of ``tests/run.sh``: restarting that one would break the other PostgreSQL tests running
on this machine.
"""

from __future__ import annotations

import asyncio
import re
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Throw
from server.core.studyconfig import rater_factory
from server.loadtest.bots import BotsReport, run_bots
from tests.utils import pg_instance
from tests.utils.live import LiveServer
from tests.utils.server import prepare

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not pg_instance.available(),
                                 reason="no PostgreSQL binaries in /usr/lib/postgresql/*/bin")]

BOTS = 6
RESTARTS = 2


def _rated(sessions: object) -> int:
    with sessions() as s:  # type: ignore[operator]
        return int(s.scalar(select(func.count()).select_from(Throw)
                            .where(Throw.rated_at.is_not(None))) or 0)


def test_a_database_restart_is_503s_and_loses_or_doubles_no_rating(data_dir: Path) -> None:
    with pg_instance.own_postgres() as pg:
        prepare(pg.url, data_dir)
        db = make_engine(pg.url)
        sessions = make_sessionmaker(db)
        reports: list[BotsReport] = []
        server = LiveServer(data_dir, pg.url, workers=2)
        try:
            server.start()
            stop_at = time.perf_counter() + 600
            done = threading.Event()

            def bots() -> None:
                try:
                    reports.append(asyncio.run(run_bots(
                        server.url, "demo", BOTS, 0.05, rater_factory(None), seed=3,
                        duration=25.0)))
                finally:
                    done.set()

            thread = threading.Thread(target=bots, daemon=True)
            thread.start()
            took: list[float] = []
            for k in range(RESTARTS):
                # restart once the bots have rated (some more) throws: a condition, not a time
                want = 10 * (k + 1)
                while _rated(sessions) < want:
                    assert not done.is_set() and time.perf_counter() < stop_at, (
                        reports and reports[0].errors)
                    time.sleep(0.1)
                db.dispose()  # (the test's own connections would die in the restart too)
                took.append(pg.restart())
            thread.join(timeout=600)
            assert reports, "the bots did not finish"
            log = server.log()
        finally:
            server.stop()
        report = reports[0]
        try:
            with sessions() as s:
                rated = {t.id: t for t in s.scalars(select(Throw)
                                                    .where(Throw.rated_at.is_not(None)))}
                rated_events = Counter(s.scalars(select(Event.throw_id)
                                                 .where(Event.kind == "rated")))
        finally:
            db.dispose()

    # every request answered: no 500, and no error a participant could not go on from
    assert report.errors == [], report.errors
    statuses = Counter(re.findall(r'HTTP/1\.1" (\d{3})', log))
    assert statuses["500"] == 0 and "Traceback" not in log, log[-4000:]
    waited = sum(r.unavailable for r in report.results)
    unreachable = log.count("database unreachable, ")
    assert waited > 0 and statuses["503"] == waited, (waited, statuses)  # the restarts were met
    assert unreachable == waited, (unreachable, waited)  # one log line per 503
    # every acknowledged rating is stored, once; nothing was stored that was not acknowledged
    acks = [a for r in report.results for a in r.acknowledged]
    assert len(acks) >= 2 * 10
    assert len({a.throw_id for a in acks}) == len(acks)  # none acknowledged twice
    assert {a.throw_id: a.label for a in acks} == {i: t.label for i, t in rated.items()}
    assert set(rated_events.values()) == {1} and set(rated_events) == set(rated)
    print(f"restarts {[round(t, 2) for t in took]} s; {len(acks)} ratings; {waited} requests "
          f"waited out a 503; statuses {dict(statuses)}")
