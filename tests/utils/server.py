"""Helpers of the server tests: the scripted engine (a test double) and API shortcuts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.migrations import upgrade_to_head
from server.core.settings import Settings
from server.experimenter.studies import ensure_demo_study
from server.participants.engine import Attempt, Iteration


class ScriptedEngine:
    """Test double of :class:`server.participants.engine.LearningEngine` for API unit tests.

    Deterministic and instant: the "learner state" counts the ratings and sums the rewards; the
    n-th throw of a run lands ``OFFSETS[n % len]`` m from the target along the throw direction.
    The real engine is tested end to end in ``test_engine.py`` and ``test_bots.py``.
    """

    OFFSETS = (-0.6, 0.4, -0.2, 0.15, -0.08, 0.3)

    def __init__(self) -> None:
        self.calls = 0

    @staticmethod
    def mean_offset(n: int) -> float:
        """Where the n-th throw's scripted mean policy lands: nearer the target each time."""
        return -0.5 / (n + 1)

    def _iteration(self, target: tuple[float, float], state: dict[str, Any]) -> Iteration:
        n = state["n"]
        off = self.OFFSETS[n % len(self.OFFSETS)]
        landing = (target[0] + off, target[1] + 0.01)
        attempts = []
        if n % 4 == 3:  # now and then a proposal is infeasible and retried
            attempts.append(Attempt(kind="infeasible", theta=[float(n), -1.0], feasible=False,
                                    violation="joint E1 velocity beyond limit"))
        attempts.append(
            Attempt(
                kind="explore",
                theta=[float(n), float(state["seed"] % 1000)],
                feasible=True,
                landing=landing,
                signed_error=off,
                lateral_error=0.01,
                distance=float(np.hypot(off, 0.01)),
                flight_time=1.0,
                recording=f"recording {state['seed']} {n}".encode(),
                timings={"sim": 0.0, "record": 0.0},
                # the mean policy lands MEAN_OFFSET[n] m from the target along the throw direction
                mean_landing=(target[0] + self.mean_offset(n), target[1]),
                mean_distance=abs(self.mean_offset(n)),
            )
        )
        return Iteration(learner_state=json.dumps(state, sort_keys=True), attempts=attempts)

    def start(self, config: Any, target: tuple[float, float], seed: int) -> Iteration:
        self.calls += 1
        return self._iteration(target, {"n": 0, "seed": seed, "rewards": []})

    def step(self, config: Any, target: tuple[float, float], learner_state: str,
             theta: list[float], reward: float, *, propose: bool = True) -> Iteration:
        self.calls += 1
        state = json.loads(learner_state)
        state["n"] += 1
        state["rewards"].append(reward)
        if not propose:
            return Iteration(learner_state=json.dumps(state, sort_keys=True), attempts=[])
        return self._iteration(target, state)


def prepare(database_url: str, data_dir: Path) -> Settings:
    """Settings for a migrated database holding the demo study."""
    settings = Settings(data_dir=data_dir, database_url=database_url)
    settings.ensure_dirs()
    engine = make_engine(database_url)
    try:
        upgrade_to_head(engine)
        with make_sessionmaker(engine)() as session:
            ensure_demo_study(session)
    finally:
        engine.dispose()
    return settings



SIGNED = ["too_short", "short", "hit", "long", "too_long"]
UNSIGNED = ["1", "2", "3", "4", "5"]


def join(client: TestClient, **body: Any) -> str:
    r = client.post("/api/studies/demo/participants", json=body or None)
    assert r.status_code == 201, r.text
    return str(r.json()["token"])


def to_rating(client: TestClient, token: str) -> dict[str, Any]:
    assert client.post(f"/api/participants/{token}/consent").status_code == 200
    r = client.post(f"/api/participants/{token}/next", json={"from_phase": "instructions"})
    assert r.status_code == 200, r.text
    state: dict[str, Any] = r.json()
    assert state["phase"] == "rating"
    return state


def show(client: TestClient, token: str, state: dict[str, Any]) -> dict[str, Any]:
    r = client.post(f"/api/participants/{token}/throws/{state['throw']['id']}/shown")
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    assert out["throw"]["shown"] is True
    return out


def rate(client: TestClient, token: str, state: dict[str, Any], label: str) -> dict[str, Any]:
    show(client, token, state)
    r = client.post(
        f"/api/participants/{token}/throws/{state['throw']['id']}/rating",
        json={"label": label, "response_time_ms": 1234.5},
    )
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def non_ending(state: dict[str, Any]) -> str:
    return "short" if state["condition"] == "signed" else "3"


def ending(state: dict[str, Any]) -> str:
    return "hit" if state["condition"] == "signed" else "5"


def rows(settings: Settings, model: Any) -> int:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return int(s.scalar(select(func.count()).select_from(model)) or 0)
    finally:
        engine.dispose()


def routes(app: Any) -> list[tuple[str, str]]:
    """(method, path template) of every HTTP route of the app (HEAD/OPTIONS left out)."""
    try:
        from fastapi.routing import iter_route_contexts
        pairs = [(rc.path, set(rc.methods)) for rc in iter_route_contexts(app.routes)
                 if rc.path is not None and rc.methods]
    except ImportError:  # pragma: no cover - older FastAPI keeps a flat list
        pairs = [(r.path, set(r.methods)) for r in app.routes if hasattr(r, "methods")]
    return sorted((m, p) for p, methods in pairs for m in methods - {"HEAD", "OPTIONS"})
