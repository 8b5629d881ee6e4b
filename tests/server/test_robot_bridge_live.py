"""A whole participant session with executor = "external" on a real ``throwlab serve`` and the
reference bridge (``throwlab robot``); a bridge killed mid-throw is replaced; then
``throwlab trajectory`` on the logged throws. SQLite and PostgreSQL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, RobotThrow, Run, Throw
from study.config import parse_config
from study.trajectory import TrajectoryPlanner
from tests.utils.live import THROWLAB, LiveServer
from tests.utils.robot import ROBOT_TOKEN, SLUG, add_robot_study
from tests.utils.server import prepare

pytestmark = pytest.mark.timeout(600)

# A bridge whose "robot" takes 3 s of wall-clock time per throw (a real arm takes its time too):
# it is killed while it holds a throw.
SLOW_BRIDGE = """
import sys, time
from server.participants.bridge import Bridge, execute_in_pybullet
def slow(job):
    time.sleep(3.0)
    return execute_in_pybullet(job)
Bridge(sys.argv[1], sys.argv[2], execute=slow, wait=5).run()
"""


def _bridge(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "ab") as out:
        return subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)


def _stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    proc.wait(timeout=30)


def _wait_for(c: httpx.Client, token: str, what: str, timeout: float = 60.0) -> dict[str, Any]:
    """Poll the participant's state until the current throw's robot status is ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        state: dict[str, Any] = c.get(f"/api/participants/{token}").json()
        throw = state.get("throw")
        if state["phase"] != "rating" or (throw and throw["robot"] == what):
            return state
        assert time.monotonic() < deadline, f"no '{what}' within {timeout} s: {state}"
        time.sleep(0.05)


def test_a_session_with_the_reference_bridge_and_a_bridge_killed_mid_throw(
        database_url: str, data_dir: Path) -> None:
    settings = prepare(database_url, data_dir)
    add_robot_study(settings, max_iterations=3, lease_seconds=2.0)
    env = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
    env["PYTHONPATH"] = os.environ.get("PYTHONPATH", "")
    acknowledged: list[tuple[int, str]] = []
    killed_throw: int | None = None
    with LiveServer(data_dir, database_url, env={"THROWLAB_ROBOT_TOKEN": ROBOT_TOKEN}) as server, \
            httpx.Client(base_url=server.url, timeout=60) as c:
        token = c.post(f"/api/studies/{SLUG}/participants").json()["token"]
        base = f"/api/participants/{token}"
        c.post(f"{base}/consent")
        state = c.post(f"{base}/next", json={"from_phase": "instructions"}).json()
        assert state["throw"]["robot"] == "waiting"

        slow = _bridge([sys.executable, "-c", SLOW_BRIDGE, server.url, ROBOT_TOKEN], env,
                       data_dir / "slow-bridge.log")
        state = _wait_for(c, token, "executing")
        killed_throw = state["throw"]["id"]
        _stop(slow, signal.SIGKILL)  # mid-throw: it holds the lease and never reports
        assert c.get(base).json()["throw"]["robot"] == "executing"

        bridge = _bridge([str(THROWLAB), "robot", "--url", server.url, "--token", ROBOT_TOKEN,
                          "--wait", "5"], env, data_dir / "bridge.log")
        try:
            while state["phase"] != "done":
                if state["phase"] in ("break", "questionnaire"):
                    state = c.post(f"{base}/next", json={"from_phase": state["phase"]}).json()
                    continue
                state = _wait_for(c, token, "executed")
                if state["phase"] != "rating":
                    continue
                throw = state["throw"]
                assert throw["shown"] is True
                label = "short" if state["condition"] == "signed" else "3"
                r = c.post(f"{base}/throws/{throw['id']}/rating",
                           json={"label": label, "response_time_ms": 500.0})
                assert r.status_code == 200, r.text
                acknowledged.append((throw["id"], label))
                state = r.json()
        finally:
            _stop(bridge)
        assert "throws executed and reported" in (data_dir / "bridge.log").read_text()

    assert len(acknowledged) == 6  # 3 throws in each of the two conditions
    engine = make_engine(database_url)
    try:
        with make_sessionmaker(engine)() as s:
            robots = {r.throw_id: r for r in s.scalars(select(RobotThrow))}
            for throw_id, label in acknowledged:
                t = s.get(Throw, throw_id)
                assert t is not None and t.label == label
                rated = s.scalars(select(Event).where(Event.throw_id == throw_id,
                                                      Event.kind == "rated")).all()
                assert len(rated) == 1
                robot = robots[throw_id]
                assert robot.status == "executed" and t.shown_at == robot.executed_at
                # the reference bridge measured (simulated) the landing: near the prediction
                assert robot.measured_landing_x is not None and t.landing_x is not None
                assert abs(robot.measured_landing_x - t.landing_x) < 0.05
            assert robots[killed_throw].handed_out == 2  # the replacement got it again
            assert all(r.handed_out == 1 for tid, r in robots.items() if tid != killed_throw)
            assert len(robots) == 6
            assert s.scalar(select(Run.status).where(Run.id == robots[killed_throw].run_id)) \
                == "finished"
            throw_ids = [tid for tid, _ in acknowledged]
            run_ids = sorted({r.run_id for r in robots.values()})
    finally:
        engine.dispose()

    # throwlab trajectory: each logged throw and the mean policies, within the limits
    config = parse_config(_study_toml(database_url))
    limits = config.robot.limits()
    cli_env = {**env, "THROWLAB_DATABASE_URL": database_url, "THROWLAB_DATA_DIR": str(data_dir)}
    for args in (["--throw", str(throw_ids[0])],
                 ["--throw", str(throw_ids[-1]), "--rate", "1000"],
                 ["--run", str(run_ids[-1]), "--mean", "--rate", "500"]):
        out = subprocess.run([str(THROWLAB), "trajectory", *args], env=cli_env,
                             capture_output=True, text=True, check=True).stdout
        doc = json.loads(out)
        t = np.array([p["time_from_start"] for p in doc["points"]])
        assert np.all(np.diff(t) > 0)
        for key, lim in (("positions", limits.position), ("velocities", limits.velocity),
                         ("accelerations", limits.acceleration)):
            assert np.all(np.abs([p[key] for p in doc["points"]]) <= lim)
        assert 0 < doc["release_time"] < t[-1]
        if "--rate" in args:
            rate = float(args[args.index("--rate") + 1])
            assert np.allclose(np.diff(t), 1.0 / rate)
    csv = subprocess.run([str(THROWLAB), "trajectory", "--throw", str(throw_ids[0]), "--format",
                          "csv", "--rate", "500"], env=cli_env, capture_output=True, text=True,
                         check=True).stdout
    header, *lines = csv.strip().splitlines()
    columns = header.split(",")
    assert columns[0] == "time_from_start" and columns[-2:] == ["released", "release_time"]
    table = np.array([[float(v) for v in line.split(",")] for line in lines])
    assert table.shape[1] == 1 + 21 + 2 and np.all(np.diff(table[:, 0]) > 0)
    # the same numbers as the planner's
    planned = TrajectoryPlanner(config).safe(_theta(database_url, throw_ids[0]), 500)
    assert np.allclose(table[:, 1:8], planned.q) and np.allclose(table[:, 15:22], planned.qdd)
    # errors: unknown ids, bad options (an unsafe θ: test_robot_api.py)
    for args in (["--throw", "999999"], ["--run", "1"], [], ["--run", "999999", "--mean"]):
        done = subprocess.run([str(THROWLAB), "trajectory", *args], env=cli_env,
                              capture_output=True, text=True)
        assert done.returncode == 2, (args, done.stderr)
        assert done.stdout == "" and "error:" in done.stderr


def _study_toml(database_url: str) -> str:
    from server.core.models import Study, StudyConfigVersion

    engine = make_engine(database_url)
    try:
        with make_sessionmaker(engine)() as s:
            study_id = s.scalar(select(Study.id).where(Study.slug == SLUG))
            text: str = s.scalars(select(StudyConfigVersion.toml)
                                  .where(StudyConfigVersion.study_id == study_id)).one()
            return text
    finally:
        engine.dispose()


def _theta(database_url: str, throw_id: int) -> list[float]:
    engine = make_engine(database_url)
    try:
        with make_sessionmaker(engine)() as s:
            t = s.get(Throw, throw_id)
            assert t is not None
            return list(t.theta)
    finally:
        engine.dispose()
