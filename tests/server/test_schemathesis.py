"""Schemathesis against our OpenAPI document: no 5xx, every response documented and conforming.

The app is the real one (``create_app`` with the real learning engine: PyBullet + viser
recording) on a migrated database in a temporary data directory, on SQLite and on PostgreSQL.
Schemathesis loads ``/openapi.json`` from it and, for every operation, generates requests from
the document (valid ones and, in its negative mode and coverage phase, invalid ones) and sends
them through ASGI. Every response is checked:

- ``not_a_server_error``: no 5xx, whatever the input;
- ``status_code_conformance``: the status is one the operation documents (so 404/409/422 must be
  declared in the route's ``responses=``);
- ``content_type_conformance``, ``response_schema_conformance``, ``response_headers_conformance``:
  the body and headers are what the document says for that status;
- ``negative_data_rejection``: a request that violates the document is refused with a 4xx.

Random tokens and ids only reach the "unknown" branches. So that the generated requests also
reach real participants in every phase, real throws (their own and other participants') and
the experimenter API behind its token, the valid cases are, at random, given a real token
(participants in consent, instructions, rating, done and declined), a real throw id, a real
participant id or study slug, the experimenter's bearer token, and a rating label from the real
label set.
Those calls change real state (consent, phases, ratings through the real engine), so the run
walks the protocol too.

The simulated-rater baseline of the results endpoint is switched off here (it starts a batch
run in a child process; it is tested in ``test_results.py``): the endpoint answers with
``"baseline": {"status": "off"}``.
"""

from __future__ import annotations

import contextlib
import re
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from pydantic import SecretStr
from schemathesis.generation import GenerationMode
from schemathesis.specs.openapi import checks as oas_checks
from sqlalchemy import select

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Participant, RobotThrow, Throw
from server.core.studyconfig import default_config_toml
from server.experimenter.studies import create_study
from server.loadtest.pgtemp import temporary_database
from tests.utils.databases import BACKENDS
from tests.utils.server import prepare

pytestmark = pytest.mark.slow

ADMIN_TOKEN = "schemathesis-experimenter-token-42abc"
BEARER = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
ROBOT_TOKEN = "schemathesis-robot-token-77e1"
ROBOT_BEARER = {"Authorization": f"Bearer {ROBOT_TOKEN}"}
ROBOT_WAIT = 0.2
"""The longest long-poll of ``GET /api/robot/next`` here (its default is 20 s)."""
MAX_EXAMPLES = 100
"""Generated requests per operation in the fuzzing phase (besides the coverage phase's)."""

CHECKS = [
    schemathesis.checks.not_a_server_error,
    oas_checks.status_code_conformance,
    oas_checks.content_type_conformance,
    oas_checks.response_schema_conformance,
    oas_checks.response_headers_conformance,
    oas_checks.negative_data_rejection,
]


@dataclass
class World:
    """Real values to put into generated requests."""

    tokens: list[str] = field(default_factory=list)
    throw_ids: list[int] = field(default_factory=list)
    participant_ids: list[int] = field(default_factory=list)
    # participants of their own for the withdrawal (erasure) endpoint, so that the others and
    # their throws stay for every other operation
    withdrawable_ids: list[int] = field(default_factory=list)
    run_ids: list[int] = field(default_factory=list)  # robot study runs, some paused
    slugs: list[str] = field(default_factory=lambda: ["demo", "short", "closed", "robot"])
    seen: dict[str, Counter[int]] = field(default_factory=dict)  # operation -> status counts

    def inject(self, case: Any, data: st.DataObject, client: TestClient) -> None:
        """Give a case the experimenter token, and a valid case real tokens, ids and labels."""
        if case.path.startswith("/api/admin") and data.draw(
                st.sampled_from([True, True, True, False]), label="admin"):
            case.headers = {**(case.headers or {}), **BEARER}  # not a declared parameter
        if case.path.startswith("/api/robot") and data.draw(
                st.sampled_from([True, True, True, False]), label="robot"):
            case.headers = {**(case.headers or {}), **ROBOT_BEARER}
        if case.path == "/api/robot/next":  # keep the long-poll short (valid values only)
            query = case.query if isinstance(case.query, dict) else {}
            wait = query.get("wait")
            number = isinstance(wait, int | float) and not isinstance(wait, bool)
            if wait is None or (number and wait > ROBOT_WAIT):
                case.query = {**query, "wait": ROBOT_WAIT}
        if case.meta is not None and case.meta.generation.mode != GenerationMode.POSITIVE:
            return
        path = case.path_parameters or {}
        if case.path in ("/api/admin/studies", "/api/admin/studies/{slug}/configs") \
                and isinstance(case.body, dict) \
                and len(str(case.body.get("config_toml", ""))) % 2 == 0:
            # half the generated texts (chosen without a draw, which would change the cases
            # hypothesis generates) become a valid configuration, the others stay random text
            case.body = {**case.body, "config_toml": _short_config(2)}
        if case.path == "/api/robot/throws/{throw_id}/executed" and isinstance(case.body, dict) \
                and data.draw(st.booleans(), label="handed-out throw"):
            # a throw really handed out (leases expire in 0.5 s: unreported ones come back)
            r = client.get("/api/robot/next", params={"wait": 0.6}, headers=ROBOT_BEARER)
            if r.status_code == 200:
                path["throw_id"] = r.json()["throw_id"]
                case.body = {**case.body, "lease": r.json()["lease"]}
                return
        if "run_id" in path and self.run_ids and data.draw(st.booleans(), label="real run"):
            path["run_id"] = data.draw(st.sampled_from(self.run_ids), label="run_id")
            return
        if case.path == "/api/participants/{token}/next" and isinstance(case.body, dict) \
                and data.draw(st.booleans(), label="real phase"):
            # a participant who can move on, from the phase they are in
            states = {t: client.get(f"/api/participants/{t}").json() for t in self.tokens}
            movable = [t for t, st_ in states.items()
                       if st_.get("phase") in ("instructions", "break")]
            if movable:
                token = data.draw(st.sampled_from(movable), label="token")
                path["token"] = token
                case.body = {**case.body, "from_phase": states[token]["phase"]}
                return
        if "token" in path and "throw_id" in path and data.draw(st.booleans(), label="current"):
            # a participant's current throw (and one of its labels for a rating)
            states = {t: client.get(f"/api/participants/{t}").json() for t in self.tokens}
            # not the robot study's: its throws are shown by the robot bridge (shown: 409)
            rating = [t for t, st_ in states.items()
                      if st_.get("throw") and not st_["throw"].get("robot")]
            if rating:
                token = data.draw(st.sampled_from(rating), label="token")
                state = states[token]
                path["token"], path["throw_id"] = token, state["throw"]["id"]
                if case.path.endswith("/rating") and isinstance(case.body, dict):
                    labels = [lab["value"] for lab in state["labels"]]
                    case.body = {**case.body,
                                 "label": data.draw(st.sampled_from(labels), label="label")}
                return
        withdrawal = (case.method, case.path) == ("DELETE",
                                                  "/api/admin/participants/{participant_id}")
        real = {"token": self.tokens, "throw_id": self.throw_ids,
                "participant_id": self.withdrawable_ids if withdrawal else self.participant_ids,
                "slug": self.slugs}
        for name, values in real.items():
            if name in path and values and data.draw(st.booleans(), label=f"real {name}"):
                path[name] = data.draw(st.sampled_from(values), label=name)


def _short_config(max_iterations: int) -> str:
    text = re.sub(r"(?m)^max_iterations = \d+", f"max_iterations = {max_iterations}",
                  default_config_toml())
    assert f"max_iterations = {max_iterations}" in text
    return text


def _robot_config() -> str:
    text = re.sub(r'(?m)^executor = "pybullet"', 'executor = "external"', _short_config(2))
    text = re.sub(r"(?m)^lease_seconds = [0-9.]+", "lease_seconds = 0.5", text)
    assert 'executor = "external"' in text and "lease_seconds = 0.5" in text
    return text


def _walk(c: TestClient, slug: str, ratings: int | None) -> str:
    """A participant of ``slug`` taken through the protocol (``ratings`` ratings, or to the end)."""
    token = str(c.post(f"/api/studies/{slug}/participants", json={}).json()["token"])
    base = f"/api/participants/{token}"
    state = c.post(f"{base}/consent").json()
    done = 0
    while state["phase"] != "done":
        if state["phase"] == "rating":
            tid = state["throw"]["id"]
            c.post(f"{base}/throws/{tid}/shown")
            if ratings is not None and done >= ratings:
                break
            label = "short" if state["condition"] == "signed" else "3"
            state = c.post(f"{base}/throws/{tid}/rating", json={"label": label}).json()
            done += 1
        elif state["phase"] == "questionnaire":
            state = c.post(f"{base}/next", json={"from_phase": "questionnaire",
                                                 "answers": {}}).json()
        else:
            state = c.post(f"{base}/next", json={"from_phase": state["phase"]}).json()
    return token


@dataclass
class Live:
    """The app under test, a client of it, and the real values to inject."""

    app: Any
    client: TestClient
    world: World


def _openapi_document() -> dict[str, Any]:
    """The app's OpenAPI document (from an app made only for it: no database is touched)."""
    import tempfile

    from server.core.settings import Settings

    with tempfile.TemporaryDirectory(prefix="throwlab-openapi-") as tmp:
        doc: dict[str, Any] = create_app(Settings(
            data_dir=Path(tmp), database_url="sqlite://",
            admin_token=SecretStr(ADMIN_TOKEN))).openapi()
    return doc


@pytest.fixture(scope="module", params=BACKENDS)
def live(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[Live]:
    """The real app (real engine) on a database with participants in every phase."""
    data_dir = tmp_path_factory.mktemp("schemathesis")
    if request.param == "sqlite":
        urls: Any = contextlib.nullcontext(f"sqlite:///{data_dir / 'throwlab.sqlite3'}")
    else:
        urls = temporary_database(request.getfixturevalue("postgres_server_url"))
    with urls as database_url:
        settings_ = prepare(database_url, data_dir).model_copy(
            update={"admin_token": SecretStr(ADMIN_TOKEN),
                    "robot_token": SecretStr(ROBOT_TOKEN)})
        engine = make_engine(database_url)
        with make_sessionmaker(engine)() as s:
            create_study(s, "short", "Short runs", _short_config(2))
            create_study(s, "robot", "A real robot", _robot_config())
            closed = create_study(s, "closed", "Closed", _short_config(2))
            closed.is_open = False
            s.add(closed)
            s.commit()
        app = create_app(settings_)
        app.state.baseline_cache = None
        world = World()
        c = TestClient(app)  # no lifespan here: schemathesis starts the app's lifespan
        c.post("/api/studies/demo/participants", json={})  # in consent
        joined = c.post("/api/studies/demo/participants", json={}).json()["token"]
        c.post(f"/api/participants/{joined}/consent")  # in instructions
        _walk(c, "demo", ratings=2)  # rating: a shown throw, two rated ones
        _walk(c, "short", ratings=None)  # done
        declined = c.post("/api/studies/demo/participants", json={}).json()["token"]
        c.post(f"/api/participants/{declined}/decline")  # declined
        for n in range(7):  # robot throws queued, three of them paused by an abort
            robot_token = c.post("/api/studies/robot/participants", json={}).json()["token"]
            c.post(f"/api/participants/{robot_token}/consent")
            c.post(f"/api/participants/{robot_token}/next", json={"from_phase": "instructions"})
            if n < 3:
                job = c.get("/api/robot/next", params={"wait": 1}, headers=ROBOT_BEARER).json()
                c.post(f"/api/robot/throws/{job['throw_id']}/executed", headers=ROBOT_BEARER,
                       json={"lease": job["lease"], "aborted": "e-stop"})
        with make_sessionmaker(engine)() as s:
            world.tokens = list(s.scalars(select(Participant.token)))
            world.participant_ids = list(s.scalars(select(Participant.id)))
            world.run_ids = list(s.scalars(select(RobotThrow.run_id)))
            # the robot study's throws are reached through the robot API (many of them are
            # proposals rejected by the robot's limits, without recordings)
            world.throw_ids = list(s.scalars(select(Throw.id)
                                             .where(Throw.run_id.not_in(world.run_ids))))
        assert len(world.tokens) == 12 and len(world.throw_ids) >= 5
        assert len(world.run_ids) == 7
        for _ in range(3):
            _walk(c, "short", ratings=1)
        with make_sessionmaker(engine)() as s:
            world.withdrawable_ids = [i for i in s.scalars(select(Participant.id))
                                      if i not in world.participant_ids]
        assert len(world.withdrawable_ids) == 3
        try:
            yield Live(app=app, client=c, world=world)
            for op, counts in sorted(world.seen.items()):
                print(f"{op}: {dict(sorted(counts.items()))}")
            # the generated requests reached real data: every operation succeeded at least once
            assert len(world.seen) == len(list(schema.get_all_operations()))
            never = [op for op, counts in world.seen.items() if not any(200 <= c < 300
                                                                         for c in counts)]
            assert not never, f"never answered 2xx: {never}"
        finally:
            from schemathesis.python import asgi

            asgi.shutdown_lifespans()  # closes the engine and the app's database pool
            engine.dispose()


schema = schemathesis.openapi.from_dict(_openapi_document())


@schema.parametrize()
@schema.given(data=st.data())
@settings(max_examples=MAX_EXAMPLES, deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_openapi_document(case: Any, data: st.DataObject, live: Live
                                              ) -> None:
    live.world.inject(case, data, live.client)
    response = case.call_and_validate(app=live.app, checks=CHECKS)
    live.world.seen.setdefault(f"{case.method} {case.operation.path}", Counter())[
        response.status_code] += 1
