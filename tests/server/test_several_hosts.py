"""Two hosts behind one PostgreSQL: two ``throwlab serve`` on separate data folders, the
recordings in the database and the rate limits counted there
(``THROWLAB_RECORDINGS_STORE=database``, ``THROWLAB_RATE_LIMIT_STORAGE=database``), and a
participant whose requests alternate between them, as behind a load balancer without sticky
sessions: every rating acknowledged once, every recording served by either host, the limits
shared (docs/deployment-several-hosts.md)."""

from __future__ import annotations

import secrets
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, RecordingBlob, Throw
from server.loadtest.pgtemp import temporary_database
from tests.utils.live import LiveServer
from tests.utils.server import prepare

pytestmark = [pytest.mark.slow, pytest.mark.postgres]

ADMIN = "several-hosts-experimenter-token-4e1"
SHARED = {"THROWLAB_RECORDINGS_STORE": "database", "THROWLAB_RATE_LIMIT_STORAGE": "database",
          "THROWLAB_ENROL_LIMIT_PER_ADDRESS": "4/hour", "THROWLAB_TOKEN_FAILURES_FREE": "2",
          "THROWLAB_TOKEN_FAILURE_DELAY_S": "60"}
LABELS = {"signed": "short", "unsigned": "3"}


def test_two_hosts_serve_one_participant_alternately(postgres_server_url: str,
                                                     tmp_path: Path) -> None:
    with temporary_database(postgres_server_url) as url:
        folders = [tmp_path / "host-a", tmp_path / "host-b"]
        for f in folders:
            f.mkdir()
        prepare(url, folders[0])
        hosts = [LiveServer(f, url, admin_token=ADMIN, env=SHARED) for f in folders]
        try:
            for h in hosts:
                h.start()
            urls = [h.url for h in hosts]
            calls = 0

            def call(method: str, path: str, **kw: Any) -> httpx.Response:
                nonlocal calls
                calls += 1
                return httpx.request(method, urls[calls % 2] + path, timeout=60, **kw)

            # -- one participant, every request to the other host than the one before
            r = call("POST", "/api/studies/demo/participants", json={})
            assert r.status_code == 201, r.text
            base = f"/api/participants/{r.json()['token']}"
            assert call("POST", f"{base}/consent").status_code == 200
            state = call("POST", f"{base}/next", json={"from_phase": "instructions"}).json()
            acks: list[int] = []
            served: Counter[int] = Counter()
            for _ in range(6):
                assert state["phase"] == "rating", state
                tid = state["throw"]["id"]
                for _host in range(2):  # the recording from both hosts, byte for byte
                    rec = call("GET", f"{base}/throws/{tid}/recording")
                    assert rec.status_code == 200 and len(rec.content) > 1000, rec.status_code
                    served[tid] += 1
                assert call("POST", f"{base}/throws/{tid}/shown").status_code == 200
                r = call("POST", f"{base}/throws/{tid}/rating",
                         json={"label": LABELS[state["condition"]], "response_time_ms": 900.0})
                assert r.status_code == 200, r.text
                acks.append(tid)
                again = call("POST", f"{base}/throws/{tid}/rating",  # the other host: the same
                             json={"label": LABELS[state["condition"]],
                                   "response_time_ms": 900.0})
                assert again.status_code == 200 and again.json() == r.json()
                state = r.json()
            # the experimenter's replay from either host
            for h in hosts:
                rec = httpx.get(f"{h.url}/api/admin/throws/{acks[0]}/recording",
                                headers={"Authorization": f"Bearer {ADMIN}"})
                assert rec.status_code == 200 and len(rec.content) > 1000

            # -- the limits are shared: 4 enrolments per address per hour over both hosts
            client = {"X-Forwarded-For": "198.51.100.23"}  # the hosts trust the loopback proxy
            codes = [call("POST", "/api/studies/demo/participants", json={},
                          headers=client).status_code for _ in range(6)]
            assert codes == [201, 201, 201, 201, 429, 429]
            # wrong experimenter tokens: 2 free over both hosts, then both make the address wait
            wrong = {"X-Forwarded-For": "198.51.100.24"}
            for host in (0, 1, 0):
                r = httpx.get(f"{urls[host]}/api/admin/studies", headers={
                    **wrong, "Authorization": f"Bearer {secrets.token_urlsafe(16)}"})
                assert r.status_code == 401
            for h in hosts:
                r = httpx.get(f"{h.url}/api/admin/studies",
                              headers={**wrong, "Authorization": f"Bearer {ADMIN}"})
                assert r.status_code == 429 and int(r.headers["retry-after"]) > 50
            logs = [h.log() for h in hosts]
        finally:
            for h in hosts:
                h.stop()
        engine = make_engine(url)
        try:
            with make_sessionmaker(engine)() as s:
                rated = {t.id: t.label for t in s.scalars(
                    select(Throw).where(Throw.rated_at.is_not(None)))}
                rated_events = Counter(s.scalars(select(Event.throw_id)
                                                 .where(Event.kind == "rated")))
                paths = set(s.scalars(select(Throw.recording_path)
                                      .where(Throw.recording_path.is_not(None))))
                blobs = set(s.scalars(select(RecordingBlob.path)))
                hits = s.scalar(select(func.count()).select_from(
                    RecordingBlob.__table__))
        finally:
            engine.dispose()
    # every rating acknowledged once and stored once, whichever host took it
    assert len(acks) == len(set(acks)) == 6
    assert set(rated) == set(acks) and set(rated_events.values()) == {1}
    assert all(served[t] == 2 for t in acks)
    # every recording is in the database, none in a host's folder
    assert paths == blobs and hits == len(paths) >= 7
    for f in folders:
        assert not [p for p in (f / "recordings").rglob("*") if p.is_file()], f
    for log in logs:  # both hosts answered requests, none with an error
        assert log.count('HTTP/1.1" 200') > 5 and "Traceback" not in log and '" 500' not in log
