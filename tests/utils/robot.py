"""Helpers of the robot bridge tests: an external-executor study, an engine whose throws are
real DMP parameters, and an app with robot and experimenter tokens."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from pydantic import SecretStr

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.settings import Settings
from server.core.studyconfig import default_config_toml
from server.experimenter.studies import create_study
from server.participants.engine import Iteration
from study.config import parse_config
from study.trajectory import TrajectoryPlanner
from tests.utils.server import ScriptedEngine

ROBOT_TOKEN = "robot-bridge-test-token-5d1e8b"
ADMIN_TOKEN = "robot-test-experimenter-token-91c2"
ROBOT = {"Authorization": f"Bearer {ROBOT_TOKEN}"}
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
SLUG = "robot"


def robot_config(max_iterations: int = 4, lease_seconds: float = 30.0) -> str:
    """The default configuration with ``executor = "external"``, a few iterations, a lease."""
    text = default_config_toml()
    text = re.sub(r'(?m)^executor = "pybullet"', 'executor = "external"', text)
    text = re.sub(r"(?m)^max_iterations = \d+", f"max_iterations = {max_iterations}", text)
    text = re.sub(r"(?m)^lease_seconds = [0-9.]+", f"lease_seconds = {lease_seconds}", text)
    text = re.sub(r'(?m)^slug = "[^"]*"', f'slug = "{SLUG}"', text)
    config = parse_config(text)
    assert config.throw.executor == "external" and config.robot.lease_seconds == lease_seconds
    return text


def add_robot_study(settings: Settings, **kw: Any) -> None:
    """Create the external-executor study (slug :data:`SLUG`) in the settings' database."""
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            create_study(session, SLUG, "Robot study", robot_config(**kw))
    finally:
        engine.dispose()


class DemoThetaEngine(ScriptedEngine):
    """The scripted engine, but every shown throw's θ is the demonstration's (a real throw within
    the robot's limits), or ``unsafe_theta`` from iteration ``unsafe_at`` on (a throw that the
    thrower would have rejected: it tests the server's own check before a hand-out)."""

    def __init__(self, unsafe_at: int | None = None) -> None:
        super().__init__()
        planner = TrajectoryPlanner(parse_config(robot_config()))
        self.theta = [float(v) for v in planner.dmp.theta]
        unsafe = np.array(planner.dmp.theta)
        layout = planner.dmp.slices
        unsafe[layout.g] *= 3.0  # goals three times as far: far beyond the speed limits
        self.unsafe_theta = [float(v) for v in unsafe]
        self.unsafe_at = unsafe_at

    def _iteration(self, target: tuple[float, float], state: dict[str, Any]) -> Iteration:
        it = super()._iteration(target, state)
        n = state["n"]
        theta = self.unsafe_theta if self.unsafe_at is not None and n + 1 >= self.unsafe_at \
            else self.theta
        for a in it.attempts:
            a.theta = list(theta)
        return Iteration(learner_state=json.dumps(state, sort_keys=True), attempts=it.attempts)


def robot_settings(settings: Settings, robot_token: str | None = ROBOT_TOKEN) -> Settings:
    """``settings`` with the test experimenter and robot tokens."""
    return settings.model_copy(update={
        "admin_token": SecretStr(ADMIN_TOKEN),
        "robot_token": None if robot_token is None else SecretStr(robot_token)})


@contextmanager
def robot_client(settings: Settings, *, unsafe_at: int | None = None,
                 robot_token: str | None = ROBOT_TOKEN) -> Iterator[TestClient]:
    """A test client of an app with :class:`DemoThetaEngine` and both tokens."""
    app = create_app(robot_settings(settings, robot_token),
                     engine_factory=lambda: DemoThetaEngine(unsafe_at))
    with TestClient(app) as c:
        yield c


def start(client: TestClient) -> tuple[str, dict[str, Any]]:
    """A new participant of the robot study, at their first throw."""
    r = client.post(f"/api/studies/{SLUG}/participants")
    assert r.status_code == 201, r.text
    token = str(r.json()["token"])
    assert client.post(f"/api/participants/{token}/consent").status_code == 200
    r = client.post(f"/api/participants/{token}/next", json={"from_phase": "instructions"})
    assert r.status_code == 200, r.text
    return token, r.json()
