"""Counterbalancing and concurrent requests: balanced orders, exactly one update per throw."""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

import httpx
from fastapi.testclient import TestClient
from sqlalchemy import select

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Participant, Run, Throw
from server.core.settings import Settings
from tests.utils.server import ScriptedEngine, join, non_ending, show, to_rating


def participants(settings: Settings) -> list[Participant]:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return list(s.scalars(select(Participant).order_by(Participant.id)))
    finally:
        engine.dispose()


def test_four_joins_give_two_of_each_order_counting_those_in_progress(
    client: TestClient, settings: Settings
) -> None:
    tokens = [join(client) for _ in range(2)]
    to_rating(client, tokens[0])  # one in progress, one not started: both count
    tokens += [join(client) for _ in range(2)]
    orders = Counter(p.order_key for p in participants(settings))
    assert sorted(orders.values()) == [2, 2] and len(orders) == 2
    # each order cycles through the targets on its own
    by_order: dict[str, list[int]] = {}
    for p in participants(settings):
        by_order.setdefault(p.order_key, []).append(p.target_index)
    assert all(v == [0, 1] for v in by_order.values())


def test_simultaneous_joins_stay_balanced(settings: Settings) -> None:
    app = create_app(settings, engine_factory=ScriptedEngine)
    barrier = threading.Barrier(8)
    tokens: list[str] = []
    errors: list[str] = []

    with TestClient(app) as client:
        def worker() -> None:
            barrier.wait()
            r = client.post("/api/studies/demo/participants", json={})
            if r.status_code == 201:
                tokens.append(r.json()["token"])
            else:
                errors.append(r.text)

        threads = [threading.Thread(target=worker) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not errors and len(set(tokens)) == 8
    ps = participants(settings)
    assert sorted(p.seq for p in ps) == list(range(8))
    assert sorted(Counter(p.order_key for p in ps).values()) == [4, 4]


def _race(client: TestClient, url: str, labels: list[str]) -> list[httpx.Response]:
    barrier = threading.Barrier(len(labels))
    out: list[Any] = [None] * len(labels)

    def worker(i: int) -> None:
        barrier.wait()
        out[i] = client.post(url, json={"label": labels[i]})

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(labels))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def test_two_clients_rating_one_throw_make_one_update(settings: Settings) -> None:
    engine = ScriptedEngine()
    app = create_app(settings, engine_factory=lambda: engine)
    with TestClient(app) as client:
        token = join(client)
        state = show(client, token, to_rating(client, token))
        url = f"/api/participants/{token}/throws/{state['throw']['id']}/rating"
        calls = engine.calls
        same = _race(client, url, [non_ending(state)] * 4)
        assert [r.status_code for r in same] == [200] * 4
        assert len({r.json()["throw"]["id"] for r in same}) == 1
        # another race with different labels on the next throw: one wins, the others 409
        state = show(client, token, same[0].json())
        url = f"/api/participants/{token}/throws/{state['throw']['id']}/rating"
        labels = ["short", "long"] if state["condition"] == "signed" else ["2", "4"]
        mixed = _race(client, url, labels)
        assert sorted(r.status_code for r in mixed) == [200, 409]
    db = make_engine(settings.database_url)
    with make_sessionmaker(db)() as s:
        run = s.scalars(select(Run)).one()
        assert run.iterations == 2 and run.version == 2
        rated = s.scalars(select(Throw).where(Throw.rated_at.is_not(None))).all()
        assert len(rated) == 2
        assert len(s.scalars(select(Event).where(Event.kind == "rated")).all()) == 2
        assert len(s.scalars(select(Throw).where(Throw.kind != "infeasible")).all()) == 3
    db.dispose()
    # one step per winner; a racing loser computes one too if it read before the winner wrote
    # (6 requests: at most 6 steps), but only the winners' results were stored
    assert calls + 2 <= engine.calls <= calls + 6
