"""Handing a throw to the robot bridge, with the time given (``claim(now=...)``, not slept) and
two bridges asking at once (:func:`server.participants.robot.claim`); on SQLite and PostgreSQL."""

from __future__ import annotations

import datetime as dt
from typing import Any

import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import RobotThrow
from server.core.settings import Settings
from server.participants import robot
from server.participants.robot import TrajectoryPlanner
from tests.utils.robot import ROBOT, add_robot_study, robot_client, start


def _rows(settings: Settings) -> list[Any]:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return [(r.throw_id, r.status, r.handed_out, r.lease, r.measured_landing_x)
                    for r in s.scalars(select(RobotThrow))]
    finally:
        engine.dispose()


def test_a_lease_expires_after_its_seconds_and_not_before(settings: Settings) -> None:
    """A 0.5 s lease: at 0.499 s the throw is still the first bridge's, at 0.501 s a second
    bridge gets the same throw under a new lease, and only its report counts."""
    add_robot_study(settings, lease_seconds=0.5)
    with robot_client(settings) as client:
        token, _ = start(client)
        engine = make_engine(settings.database_url)
        factory = make_sessionmaker(engine)
        t0 = dt.datetime(2030, 1, 1, 12, 0, tzinfo=dt.UTC)  # after anything queued by now
        try:
            with factory() as s:
                first = robot.claim(s, now=t0)
            assert first is not None and first.lease_seconds == 0.5
            assert first.lease_expires_at == "2030-01-01T12:00:00.500000+00:00"
            with factory() as s:
                assert robot.claim(s, now=t0 + dt.timedelta(seconds=0.499)) is None
                assert robot.claim(s, now=t0 + dt.timedelta(seconds=0.5)) is None  # at expiry
            with factory() as s:
                second = robot.claim(s, now=t0 + dt.timedelta(seconds=0.501))
            assert second is not None and second.throw_id == first.throw_id
            assert second.lease != first.lease and second.trajectory == first.trajectory
            assert second.lease_expires_at == "2030-01-01T12:00:01.001000+00:00"
        finally:
            engine.dispose()
        url = f"/api/robot/throws/{first.throw_id}/executed"
        r = client.post(url, headers=ROBOT, json={"lease": first.lease, "landing": [3.0, 0.0]})
        assert r.status_code == 409 and "stale lease" in r.json()["detail"]
        r = client.post(url, headers=ROBOT, json={"lease": second.lease, "landing": [3.1, 0.0]})
        assert r.status_code == 200 and r.json() == {"throw_id": first.throw_id,
                                                     "status": "executed"}
        throw = client.get(f"/api/participants/{token}").json()["throw"]
        assert throw["id"] == first.throw_id and throw["shown"] is True
    assert _rows(settings) == [(first.throw_id, "executed", 2, second.lease, 3.1)]


def test_of_two_bridges_asking_at_once_exactly_one_gets_the_throw(
        settings: Settings, monkeypatch: pytest.MonkeyPatch) -> None:
    """A second bridge's claim runs between the first claim's SELECT (the throw is available)
    and its UPDATE: the second gets the throw, the first gets nothing, it is handed out once."""
    add_robot_study(settings)
    with robot_client(settings) as client:
        start(client)
    engine = make_engine(settings.database_url)
    factory = make_sessionmaker(engine)
    now = dt.datetime(2030, 1, 1, 12, 0, tzinfo=dt.UTC)
    others: list[Any] = []
    real_safe = TrajectoryPlanner.safe

    def safe_then_another_bridge(self: TrajectoryPlanner, theta: Any) -> Any:
        out = real_safe(self, theta)
        if not others:  # the first claim, after its SELECT, before its UPDATE
            others.append(None)
            with factory() as s2:
                others[0] = robot.claim(s2, now=now)
        return out

    monkeypatch.setattr(TrajectoryPlanner, "safe", safe_then_another_bridge)
    try:
        with factory() as s:
            first = robot.claim(s, now=now)
    finally:
        engine.dispose()
    assert len(others) == 1 and others[0] is not None, "the probe did not run a second claim"
    assert first is None
    (row,) = _rows(settings)
    assert row == (others[0].throw_id, "leased", 1, others[0].lease, None)
