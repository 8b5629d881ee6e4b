"""The robot bridge API (executor = "external"): the queue, leases, reports, tokens, safety,
pause and resume; on SQLite and PostgreSQL."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, event, select, update
from typer.testing import CliRunner

from server.cli import app as cli
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, RobotThrow, Throw, utcnow
from server.core.settings import Settings
from server.experimenter import export
from study.config import parse_config
from tests.utils.robot import (
    ADMIN,
    ADMIN_TOKEN,
    ROBOT,
    add_robot_study,
    robot_client,
    robot_config,
    start,
)

RATING = {"label": "3", "response_time_ms": 800.0}


def _rows(settings: Settings, model: Any) -> list[Any]:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return list(s.scalars(select(model)))
    finally:
        engine.dispose()


def _next(client: TestClient, wait: float = 0) -> dict[str, Any] | None:
    r = client.get(f"/api/robot/next?wait={wait}", headers=ROBOT)
    if r.status_code == 204:
        assert r.content == b""
        return None
    assert r.status_code == 200, r.text
    job: dict[str, Any] = r.json()
    return job


def _report(client: TestClient, job: dict[str, Any], **body: Any) -> Any:
    return client.post(f"/api/robot/throws/{job['throw_id']}/executed", headers=ROBOT,
                       json={"lease": job["lease"], **body})


def _state(client: TestClient, token: str) -> dict[str, Any]:
    r = client.get(f"/api/participants/{token}")
    assert r.status_code == 200
    out: dict[str, Any] = r.json()
    return out


def _check_within_limits(job: dict[str, Any]) -> None:
    """The handed-out trajectory: ROS 2 JointTrajectory's shape, within the margin limits."""
    traj = job["trajectory"]
    assert traj["joint_names"] == ["S1", "S2", "S3", "E1", "E2", "W1", "W2"]
    t = np.array([p["time_from_start"] for p in traj["points"]])
    q, qd, qdd = (np.array([p[k] for p in traj["points"]])
                  for k in ("positions", "velocities", "accelerations"))
    assert q.shape == qd.shape == qdd.shape == (t.size, 7)
    assert np.all(np.diff(t) > 0) and t[0] == 0.0
    config = parse_config(robot_config())
    assert np.allclose(np.diff(t), config.throw.dt)
    assert 0 < traj["release_time"] < t[-1]
    limits = config.robot.limits()
    assert np.all(np.abs(q) <= limits.position)
    assert np.all(np.abs(qd) <= limits.velocity)
    assert np.all(np.abs(qdd) <= limits.acceleration)
    # and the margin is real: 90 % of the data-sheet speed limits
    assert limits.velocity[1] == pytest.approx(0.9 * np.deg2rad(57.0))


@pytest.fixture
def robot_settings_db(settings: Settings) -> Settings:
    add_robot_study(settings)
    return settings


def test_a_throw_goes_to_the_robot_and_its_rating_opens_when_executed(
        robot_settings_db: Settings) -> None:
    settings = robot_settings_db
    with robot_client(settings) as client:
        token, state = start(client)
        throw = state["throw"]
        assert throw["robot"] == "waiting" and throw["shown"] is False
        base = f"/api/participants/{token}/throws/{throw['id']}"
        # the page cannot open the rating itself, nor rate before the robot threw
        r = client.post(f"{base}/shown")
        assert r.status_code == 409 and "robot" in r.json()["detail"]
        assert client.post(f"{base}/rating", json=RATING).status_code == 409

        job = _next(client)
        assert job is not None and job["throw_id"] == throw["id"] and job["iteration"] == 1
        _check_within_limits(job)
        assert _state(client, token)["throw"]["robot"] == "executing"
        assert _next(client) is None  # handed out once: nothing else waits

        r = _report(client, job, landing=[3.05, -0.02])
        assert r.status_code == 200 and r.json() == {"throw_id": throw["id"],
                                                     "status": "executed"}
        now = _state(client, token)["throw"]
        assert now["robot"] == "executed" and now["shown"] is True
        # a second report of the same throw: 409, changes nothing
        again = _report(client, job, landing=[9.0, 9.0])
        assert again.status_code == 409 and "already reported executed" in again.json()["detail"]

        r = client.post(f"{base}/rating", json=RATING)
        assert r.status_code == 200, r.text
        nxt = r.json()["throw"]
        assert nxt["iteration"] == 2 and nxt["robot"] == "waiting" and not nxt["shown"]
        job2 = _next(client)
        assert job2 is not None and job2["throw_id"] == nxt["id"] and job2["iteration"] == 2
        assert _report(client, job2).status_code == 200  # executed without a measured landing

    robots = {r.throw_id: r for r in _rows(settings, RobotThrow)}
    first = robots[throw["id"]]
    assert (first.status, first.measured_landing_x, first.measured_landing_y) == \
        ("executed", 3.05, -0.02)
    assert first.handed_out == 1
    assert robots[nxt["id"]].measured_landing_x is None
    rated = next(t for t in _rows(settings, Throw) if t.id == throw["id"])
    assert rated.label == "3" and rated.shown_at == first.executed_at
    kinds = [e.kind for e in _rows(settings, Event) if e.throw_id == throw["id"]]
    assert kinds[:3] == ["throw_created", "robot_queued", "robot_handed_out"]
    assert "robot_executed" in kinds and "rated" in kinds
    # throws.csv carries the robot's side beside each throw
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            table = list(csv.DictReader(io.StringIO(export.csv_text(s, "throws"))))
    finally:
        engine.dispose()
    by_id = {int(r["throw_id"]): r for r in table}
    assert (by_id[throw["id"]]["robot_status"], by_id[throw["id"]]["measured_landing_x"],
            by_id[throw["id"]]["robot_handed_out"]) == ("executed", "3.05", "1")
    assert nxt["id"] not in by_id  # not rated yet: throws.csv holds the rated throws only


def test_a_state_read_sees_the_throw_and_its_robot_status_from_one_moment(
        robot_settings_db: Settings) -> None:
    """A bridge's report sets the robot status and the throw's ``shown_at`` in one transaction;
    a participant's state read while it commits must not see one without the other (on
    PostgreSQL each statement of a read has its own snapshot). The report is committed right
    after the read's first statement on the throws table."""
    settings = robot_settings_db
    writer = make_engine(settings.database_url)
    committed: list[str] = []

    def report_after_the_throw_read(conn: Any, cursor: Any, statement: str, *_: Any) -> None:
        if committed or "FROM throws" not in statement or conn.engine is writer:
            return
        committed.append(statement)
        with writer.begin() as w:
            w.execute(update(RobotThrow).where(RobotThrow.throw_id == throw["id"])
                      .values(status="executed", executed_at=utcnow()))
            w.execute(update(Throw).where(Throw.id == throw["id"]).values(shown_at=utcnow()))

    try:
        with robot_client(settings) as client:
            token, state = start(client)
            throw = state["throw"]
            job = _next(client)
            assert job is not None and job["throw_id"] == throw["id"]
            event.listen(Engine, "after_cursor_execute", report_after_the_throw_read)
            try:
                seen = _state(client, token)["throw"]
            finally:
                event.remove(Engine, "after_cursor_execute", report_after_the_throw_read)
            assert len(committed) == 1  # the report landed inside the read
            assert (seen["robot"], seen["shown"]) in (("executing", False), ("executed", True))
            now = _state(client, token)["throw"]
            assert (now["robot"], now["shown"]) == ("executed", True)
    finally:
        writer.dispose()


def test_a_pybullet_study_queues_nothing_and_its_page_opens_the_rating(
        robot_settings_db: Settings) -> None:
    with robot_client(robot_settings_db) as client:
        r = client.post("/api/studies/demo/participants")
        token = r.json()["token"]
        client.post(f"/api/participants/{token}/consent")
        state = client.post(f"/api/participants/{token}/next",
                            json={"from_phase": "instructions"}).json()
        assert state["throw"]["robot"] is None
        assert client.post(f"/api/participants/{token}/throws/{state['throw']['id']}/shown"
                           ).status_code == 200
        assert _next(client) is None
    assert _rows(robot_settings_db, RobotThrow) == []


def test_tokens(robot_settings_db: Settings) -> None:
    with robot_client(robot_settings_db) as client:
        token, _ = start(client)
        for headers in ({}, {"Authorization": "Bearer wrong-token-of-some-length"},
                        {"Authorization": f"Bearer {ADMIN_TOKEN}"},
                        {"Authorization": f"Bearer {token}"},
                        {"Authorization": ROBOT["Authorization"].replace("Bearer", "Basic")}):
            r = client.get("/api/robot/next?wait=0", headers=headers)
            assert r.status_code == 401 and "robot token" in r.json()["detail"], headers
            r = client.post("/api/robot/throws/1/executed", headers=headers,
                            json={"lease": "x"})
            assert r.status_code == 401, headers
        # the robot token opens nothing else
        assert client.get("/api/admin/studies", headers=ROBOT).status_code == 401
        assert client.post("/api/admin/runs/1/resume", headers=ROBOT).status_code == 401
        robot_secret = ROBOT["Authorization"].split()[1]
        assert client.get(f"/api/participants/{robot_secret}").status_code == 404
        assert client.get("/api/admin/studies", headers=ADMIN).status_code == 200
    with robot_client(robot_settings_db, robot_token=None) as client:
        r = client.get("/api/robot/next?wait=0", headers=ROBOT)
        assert r.status_code == 503 and "THROWLAB_ROBOT_TOKEN" in r.json()["detail"]


def test_settings_refuse_a_weak_or_shared_robot_token(data_dir: Any) -> None:
    with pytest.raises(ValueError, match="at least 16"):
        Settings(data_dir=data_dir, robot_token="short")
    with pytest.raises(ValueError, match="differ"):
        Settings(data_dir=data_dir, robot_token=ADMIN_TOKEN, admin_token=ADMIN_TOKEN)


def test_bad_reports(robot_settings_db: Settings) -> None:
    with robot_client(robot_settings_db) as client:
        start(client)
        job = _next(client)
        assert job is not None
        r = client.post("/api/robot/throws/999999/executed", headers=ROBOT,
                        json={"lease": job["lease"]})
        assert r.status_code == 404 and "999999" in r.json()["detail"]
        r = _report(client, job, landing=[1.0, 2.0], aborted="both")
        assert r.status_code == 422 and "either landing or aborted" in r.json()["detail"]
        r = _report(client, job, landing=[1.0])
        assert r.status_code == 422
        r = _report(client, {**job, "lease": "not-the-lease"})
        assert r.status_code == 409 and "stale lease" in r.json()["detail"]
        r = client.get("/api/robot/next?wait=61", headers=ROBOT)
        assert r.status_code == 422
        assert _report(client, job).status_code == 200  # nothing above changed anything


def test_an_abort_pauses_the_run_until_the_experimenter_resumes_it(
        robot_settings_db: Settings) -> None:
    settings = robot_settings_db
    with robot_client(settings) as client:
        token, state = start(client)
        job = _next(client)
        assert job is not None
        r = _report(client, job, aborted="emergency stop pressed")
        assert r.status_code == 200 and r.json()["status"] == "aborted"
        paused = _state(client, token)["throw"]
        assert paused["robot"] == "paused" and paused["shown"] is False
        assert _next(client) is None  # a paused run hands nothing out
        assert _report(client, job).status_code == 409  # already reported
        r = client.get("/api/admin/robot/paused", headers=ADMIN)
        assert r.status_code == 200
        (entry,) = r.json()
        assert entry["throw_id"] == job["throw_id"]
        assert entry["abort_reason"] == "emergency stop pressed"
        run_id = entry["run_id"]
        r = client.post(f"/api/admin/runs/{run_id}/resume", headers=ADMIN)
        assert r.status_code == 200 and r.json() == {"run_id": run_id,
                                                     "throw_id": job["throw_id"]}
        assert client.post(f"/api/admin/runs/{run_id}/resume", headers=ADMIN).status_code == 409
        assert client.post("/api/admin/runs/999999/resume", headers=ADMIN).status_code == 404
        assert client.get("/api/admin/robot/paused", headers=ADMIN).json() == []
        assert _state(client, token)["throw"]["robot"] == "waiting"
        # the old lease is stale now; the same throw comes out again, and completes
        assert _report(client, job).status_code == 409
        again = _next(client)
        assert again is not None and again["throw_id"] == job["throw_id"]
        assert again["theta"] == job["theta"]
        assert _report(client, again, landing=[2.9, 0.1]).status_code == 200
        tid = state["throw"]["id"]
        assert client.post(f"/api/participants/{token}/throws/{tid}/rating",
                           json=RATING).status_code == 200
    kinds = [e.kind for e in _rows(settings, Event) if e.throw_id == job["throw_id"]]
    assert [k for k in kinds if k.startswith("robot_")] == [
        "robot_queued", "robot_handed_out", "robot_aborted", "robot_resumed", "robot_handed_out",
        "robot_executed"]


def test_an_unsafe_trajectory_never_leaves_the_server(robot_settings_db: Settings) -> None:
    """An engine that (unlike the thrower) lets a θ beyond the limits through: the hand-out
    refuses it, names the limit, and pauses the run."""
    settings = robot_settings_db
    with robot_client(settings, unsafe_at=1) as client:
        token, state = start(client)
        r = client.get("/api/robot/next?wait=0.3", headers=ROBOT)
        assert r.status_code == 204
        assert _state(client, token)["throw"]["robot"] == "paused"
        (entry,) = client.get("/api/admin/robot/paused", headers=ADMIN).json()
        assert entry["abort_reason"].startswith("refused by the server: outside the robot's "
                                                "limits: joint ")
        assert "beyond ±" in entry["abort_reason"]
        # resuming does not get it out either
        client.post(f"/api/admin/runs/{entry['run_id']}/resume", headers=ADMIN)
        assert client.get("/api/robot/next?wait=0", headers=ROBOT).status_code == 204
    kinds = [e.kind for e in _rows(settings, Event)]
    assert kinds.count("robot_refused") == 2 and "robot_handed_out" not in kinds
    # nor does `throwlab trajectory`
    runner = CliRunner()
    env = {"THROWLAB_DATABASE_URL": settings.database_url,
           "THROWLAB_DATA_DIR": str(settings.data_dir)}
    done = runner.invoke(cli, ["trajectory", "--throw", str(state["throw"]["id"])], env=env)
    assert done.exit_code == 3
    assert "outside the robot's limits: joint" in done.output and "nothing written" in done.output
    assert "points" not in done.output
    run_id = entry["run_id"]
    done = runner.invoke(cli, ["trajectory", "--run", str(run_id), "--mean", "--format", "csv"],
                         env=env)
    # the scripted engine's learner state is no PoWER state: a clear error, nothing written
    assert done.exit_code == 2 and "not a PoWER state" in done.output


def test_the_openapi_document_describes_the_robot_api(robot_settings_db: Settings) -> None:
    with robot_client(robot_settings_db) as client:
        doc = client.get("/openapi.json").json()
    nxt = doc["paths"]["/api/robot/next"]["get"]
    assert {"200", "204", "401", "503"} <= set(nxt["responses"])
    rep = doc["paths"]["/api/robot/throws/{throw_id}/executed"]["post"]
    assert {"200", "401", "404", "409", "422"} <= set(rep["responses"])
    assert {"JointTrajectoryOut", "TrajectoryPoint", "RobotThrowOut",
            "RobotReportRequest"} <= set(doc["components"]["schemas"])
    assert "/api/admin/runs/{run_id}/resume" in doc["paths"]
