"""``throwlab serve --workers 2``: two uvicorn worker processes serve the bots correctly.

The server keeps participants' state in the database only, so any worker can serve any request.
The test starts ``throwlab serve --workers 2`` on a fresh data directory (the parent upgrades the
database and makes the demo study once, before the workers start), drives simulated participants
through the whole protocol with a new connection for every request (so consecutive requests of
one participant land on either worker), and checks: every bot completed without an error, the
database holds exactly what they did, and both workers did part of the work (CPU time each).
On SQLite and on PostgreSQL.
"""

from __future__ import annotations

import asyncio
import os
import re
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select, text

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Study, Throw
from server.core.studyconfig import rater_factory
from server.loadtest.bots import Bot
from tests.utils.live import BEARER, LiveServer

pytestmark = pytest.mark.slow

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


BOTS = 8
"""Simulated participants: with 4 the kernel's hand-out of new connections once left one worker
0.19 s of CPU (the other 0.71 s), under the both-workers bound below."""


def uvicorn_workers(server: LiveServer) -> list[int]:
    """The worker processes of the server (its children that run the app)."""
    out = []
    for pid in server.worker_pids():
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        if b"resource_tracker" not in cmdline:
            out.append(pid)
    return out


async def run(url: str, n: int) -> list[Bot]:
    make_rater = rater_factory(None)
    limits = httpx.Limits(max_keepalive_connections=0)  # a new connection for each request
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:
        bots = [Bot(client, "short", i, 0.05, make_rater, 500 + i) for i in range(n)]
        await asyncio.gather(*(b.run() for b in bots))
    return bots


def test_two_workers_serve_the_bots(database_url: str, data_dir: Path) -> None:
    # a fresh data directory: `throwlab serve` itself migrates and makes the demo study
    with LiveServer(data_dir, database_url, workers=2) as server:
        workers = uvicorn_workers(server)
        assert len(workers) == 2, workers
        # both workers up with their engine built (each answers /api/health on new connections)
        ready = 0
        for _ in range(400):
            r = httpx.get(f"{server.url}/api/health", timeout=10)
            ready = ready + 1 if r.json()["engine"] == "ready" else 0
            if ready >= 20:
                break
        assert ready >= 20
        # a study with short runs so the bots finish quickly
        toml = re.sub(r"(?m)^max_iterations = \d+", "max_iterations = 3",
                      httpx.get(f"{server.url}/api/admin/config/default", headers=BEARER)
                      .json()["config_toml"])
        r = httpx.post(f"{server.url}/api/admin/studies", headers=BEARER,
                       json={"config_toml": toml, "slug": "short", "title": "Short"})
        assert r.status_code == 201, r.text
        cpu0 = {pid: cpu_seconds(pid) for pid in workers}
        bots = asyncio.run(run(server.url, BOTS))
        cpu = {pid: cpu_seconds(pid) - cpu0[pid] for pid in workers}
        log = server.log()
    for b in bots:
        assert not b.result.errors, b.result.errors
        assert b.result.completed and b.result.completion_code
    print(f"\nCPU seconds per worker while serving the bots: {cpu}")
    assert all(v >= 0.2 for v in cpu.values()), cpu  # both workers did real work
    assert log.count("ThrowLab: database") == 1  # migrations and the demo study: once, parent
    assert log.count("Started server process") == 2
    assert "Traceback" not in log
    assert "rate limit" not in log  # the default limits leave a bot run alone

    engine = make_engine(database_url)
    with make_sessionmaker(engine)() as s:
        assert s.scalar(select(func.count()).select_from(Study).where(Study.slug == "demo")) == 1
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM alembic_version")).scalar() == 1
        ps = s.scalars(select(Participant)).all()
        assert len(ps) == BOTS and all(p.phase == "done" for p in ps)
        assert len({p.token for p in ps}) == BOTS
        runs = s.scalars(select(Run)).all()
        assert len(runs) == 2 * BOTS and all(r.status == "finished" for r in runs)
        rated = s.scalars(select(Throw).where(Throw.rated_at.is_not(None))).all()
        acked = sum(len(b.result.acknowledged) for b in bots)
        assert len(rated) == acked == sum(r.iterations for r in runs)
        events = s.scalar(select(func.count()).select_from(Event).where(Event.kind == "rated"))
        assert events == acked
        for b in bots:
            for a in b.result.acknowledged:
                t = s.get(Throw, a.throw_id)
                assert t is not None and t.label == a.label
    engine.dispose()
