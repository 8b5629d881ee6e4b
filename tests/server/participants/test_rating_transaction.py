"""The rating transaction, :func:`server.participants.throws.rate`, called directly on SQLite:
every outcome with the exact rows it writes and the answer it gives.

What each rating must leave on disk (module docstring of ``throws``): the throw rated (label,
reward, the participant's and the server's response times), the run's new learner state and
version, the next throw and its recording, the participant touched or moved on, the events; or,
when the rating is refused or loses a race, nothing of it at all (and no recording left behind).
The answer is made without a re-read, so each test also checks it equals a fresh read.

Fast on purpose (a few hundred ms for the file): the participants are made once through the API
into a template database; each test rates on its own copy. Mutation testing runs the rating
path's mutants against this file (``docs/mutation.md``).
"""

from __future__ import annotations

import datetime as dt
import json
import re
import shutil
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, func, select, update

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.faults import RATING_AFTER_COMMIT, RATING_BEFORE_COMMIT
from server.core.models import Base
from server.core.schemas import ParticipantState, RatingRequest, RobotStatus
from server.core.settings import Settings
from server.participants import throws
from server.participants.context import Context, load_study_params
from server.participants.engine import Attempt, Iteration
from server.participants.errors import ProtocolError
from server.participants.state import participant_state
from tests.utils.robot import SLUG as ROBOT_SLUG
from tests.utils.robot import add_robot_study
from tests.utils.server import ScriptedEngine, ending, join, prepare, rate, show, to_rating

P, R, T, E = (Base.metadata.tables[n] for n in ("participants", "runs", "throws", "events"))
RT = Base.metadata.tables["robot_throws"]

# a rating that does not end the run, and its PoWER reward (study/rewards.py: 3 stars = 3/5,
# "short" = -2/3), and the run-ending one (5 stars / hit = 1)
NON_ENDING = {"unsigned": ("3", 0.6), "signed": ("short", -2 / 3)}
ENDING = {"unsigned": "5", "signed": "hit"}
OTHER = {"unsigned": "4", "signed": "long"}
RESPONSE_MS = 812.5


class SpyEngine(ScriptedEngine):
    """The scripted engine, recording what each step is given; ``during_step`` runs inside the
    step (outside any transaction: where a concurrent request can write), ``infeasible`` makes
    every proposal break a limit, ``timings`` is returned as the engine's own."""

    def __init__(self) -> None:
        super().__init__()
        self.steps: list[dict[str, Any]] = []
        self.during_step: Callable[[], None] | None = None
        self.infeasible = False
        self.timings: dict[str, float] = {}

    def step(self, config: Any, target: tuple[float, float], learner_state: str,
             theta: list[float], reward: float, *, propose: bool = True) -> Iteration:
        self.steps.append({"config": config, "target": target, "learner_state": learner_state,
                           "theta": theta, "reward": reward, "propose": propose})
        if self.during_step is not None:
            self.during_step()
        it = super().step(config, target, learner_state, theta, reward, propose=propose)
        if self.infeasible and propose:
            it = Iteration(learner_state=it.learner_state, attempts=[
                Attempt(kind="infeasible", theta=[7.0, -7.0], feasible=False,
                        violation="joint E1 velocity beyond limit")])
        return Iteration(learner_state=it.learner_state, attempts=it.attempts,
                         timings=dict(self.timings))


@dataclass
class Who:
    """A participant of the template: their token and the throw waiting for their rating."""

    token: str
    throw_id: int
    condition: str


def _rating_state(client: TestClient, token: str) -> dict[str, Any]:
    return show(client, token, to_rating(client, token))


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Who]]:
    """A data directory whose database holds participants ready to rate: ``first`` (iteration
    1 of their first condition, shown), ``unshown`` (not reported shown), ``second`` (their
    second condition, after a run ended by a hit / 5 stars) and ``robot`` (a study of the
    external executor; the throw marked shown in the database, as the bridge's report would)."""
    data_dir = tmp_path_factory.mktemp("rating") / "data"
    data_dir.mkdir()
    settings = prepare(f"sqlite:///{data_dir / 'throwlab.sqlite3'}", data_dir)
    add_robot_study(settings)
    who: dict[str, Who] = {}
    with TestClient(create_app(settings, engine_factory=ScriptedEngine)) as client:
        for name in ("first", "second"):
            token = join(client)
            state = _rating_state(client, token)
            if name == "second":
                assert rate(client, token, state, ending(state))["phase"] == "break"
                r = client.post(f"/api/participants/{token}/next", json={"from_phase": "break"})
                assert r.status_code == 200, r.text
                state = show(client, token, r.json())
            who[name] = Who(token, state["throw"]["id"], state["condition"])
        token = join(client)
        state = to_rating(client, token)
        who["unshown"] = Who(token, state["throw"]["id"], state["condition"])
        r = client.post(f"/api/studies/{ROBOT_SLUG}/participants")
        token = r.json()["token"]
        state = to_rating(client, token)
        who["robot"] = Who(token, state["throw"]["id"], state["condition"])
    engine = make_engine(settings.database_url)
    with engine.begin() as conn:
        conn.execute(update(T).where(T.c.id == who["robot"].throw_id)
                     .values(shown_at=dt.datetime.now(dt.UTC)))
    engine.dispose()
    return data_dir, who


@dataclass
class World:
    """A copy of the template: its database, a context with the spy engine, the participants."""

    db: Engine
    ctx: Context
    engine: SpyEngine
    who: dict[str, Who]
    recordings: Path

    def rate(self, name: str, label: str, *, throw_id: int | None = None,
             timings: dict[str, float] | None = None) -> ParticipantState:
        w = self.who[name]
        with make_sessionmaker(self.db)() as session:
            return throws.rate(session, self.ctx, w.token,
                               w.throw_id if throw_id is None else throw_id,
                               RatingRequest(label=label, response_time_ms=RESPONSE_MS), timings)

    def fresh(self, name: str) -> ParticipantState:
        with make_sessionmaker(self.db)() as session:
            return participant_state(session, self.who[name].token)

    def one(self, table: Any, *where: Any) -> dict[str, Any]:
        with self.db.connect() as conn:
            rows = conn.execute(select(table).where(*where)).mappings().all()
        assert len(rows) == 1, rows
        return dict(rows[0])

    def all(self, table: Any, *where: Any) -> list[dict[str, Any]]:
        with self.db.connect() as conn:
            return [dict(r) for r in
                    conn.execute(select(table).where(*where).order_by(table.c.id)).mappings()]

    def count(self, table: Any) -> int:
        with self.db.connect() as conn:
            return int(conn.scalar(select(func.count()).select_from(table)) or 0)

    def execute(self, statement: Any) -> None:
        """A write by someone else (its own connection and transaction)."""
        with self.db.begin() as conn:
            conn.execute(statement)

    def files(self) -> set[Path]:
        return {p for p in self.recordings.rglob("*") if p.is_file()}


@pytest.fixture
def world(template: tuple[Path, dict[str, Who]], tmp_path: Path) -> Iterator[World]:
    data_dir, who = template
    copy = tmp_path / "data"
    shutil.copytree(data_dir, copy)
    settings = Settings(data_dir=copy, database_url=f"sqlite:///{copy / 'throwlab.sqlite3'}")
    db = make_engine(settings.database_url)
    spy = SpyEngine()
    try:
        yield World(db, Context(engine=spy, recordings_dir=settings.recordings_dir), spy, who,
                    settings.recordings_dir)
    finally:
        db.dispose()


def _before(world: World, name: str) -> dict[str, Any]:
    """The participant's rows before the rating: participant, run, throw, the last event id,
    and the recordings on disk."""
    w = world.who[name]
    throw = world.one(T, T.c.id == w.throw_id)
    run = world.one(R, R.c.id == throw["run_id"])
    participant = world.one(P, P.c.id == run["participant_id"])
    with world.db.connect() as conn:
        last_event = conn.scalar(select(func.max(E.c.id)))
    return {"participant": participant, "run": run, "throw": throw, "last_event": last_event,
            "files": world.files()}


def _events_after(world: World, before: dict[str, Any]) -> list[tuple[Any, ...]]:
    return [(e["participant_id"], e["run_id"], e["throw_id"], e["kind"], e["server_time"],
             e["data"]) for e in world.all(E, E.c.id > before["last_event"])]


def _check_engine_was_given(world: World, before: dict[str, Any], reward: float,
                            propose: bool) -> None:
    with make_sessionmaker(world.db)() as session:
        config = load_study_params(session, before["participant"]["config_id"]).config
    run, throw = before["run"], before["throw"]
    assert world.engine.steps == [{
        "config": config, "target": (run["target_x"], run["target_y"]),
        "learner_state": run["learner_state"], "theta": throw["theta"], "reward": reward,
        "propose": propose}]


def _check_rated(world: World, before: dict[str, Any], label: str, reward: float) -> dt.datetime:
    """The throw's rating as stored; returns when it was stored (the transaction's "now")."""
    rated = world.one(T, T.c.id == before["throw"]["id"])
    now = rated["rated_at"]
    assert now is not None and now > before["throw"]["shown_at"]
    assert (rated["label"], rated["reward"], rated["response_time_ms"]) == (
        label, pytest.approx(reward, abs=1e-15), RESPONSE_MS)
    assert rated["server_response_ms"] == pytest.approx(
        (now - before["throw"]["shown_at"]).total_seconds() * 1000.0, rel=1e-9)
    return now


def test_a_rating_stores_the_throw_the_learner_step_and_the_next_throw(world: World) -> None:
    before = _before(world, "first")
    condition = world.who["first"].condition
    label, reward = NON_ENDING[condition]
    out = world.rate("first", label)

    _check_engine_was_given(world, before, reward, propose=True)
    now = _check_rated(world, before, label, reward)
    run, pid = before["run"], before["participant"]["id"]
    (new,) = world.all(T, T.c.run_id == run["id"], T.c.id != before["throw"]["id"])
    seed = json.loads(run["learner_state"])["seed"]
    assert (new["iteration"], new["attempt"], new["kind"], new["created_at"], new["rated_at"]) \
        == (2, 0, "explore", now, None)
    # the scripted engine's second throw lands 0.4 m long and 0.01 m to the side
    assert (new["landing_x"], new["landing_y"]) == (pytest.approx(run["target_x"] + 0.4),
                                                    pytest.approx(run["target_y"] + 0.01))
    # in the participant's folder (a withdrawal erases it whole), named by run and iteration
    assert re.fullmatch(rf"p{pid}/r{run['condition_index']}-i002-[0-9a-f]{{12}}\.viser",
                        new["recording_path"]), new["recording_path"]
    assert (world.recordings / new["recording_path"]).read_bytes() == \
        f"recording {seed} 1".encode()
    assert world.one(R, R.c.id == run["id"]) == {
        **run, "version": run["version"] + 1, "iterations": 1, "current_throw_id": new["id"],
        "learner_state": json.dumps({"n": 1, "rewards": [reward], "seed": seed},
                                    sort_keys=True)}
    assert world.one(P, P.c.id == pid) == {**before["participant"], "last_activity_at": now}
    assert _events_after(world, before) == [
        (pid, run["id"], before["throw"]["id"], "rated", now,
         {"label": label, "reward": pytest.approx(reward), "iteration": 1,
          "response_time_ms": RESPONSE_MS}),
        (pid, run["id"], new["id"], "throw_created", now,
         {"iteration": 2, "throw_kind": "explore"}),
    ]
    assert out == world.fresh("first")
    assert out.throw is not None and (out.throw.id, out.throw.iteration, out.throw.shown,
                                      out.throw.robot) == (new["id"], 2, False, None)
    assert out.runs[-1].model_dump() == {"condition": condition, "iterations": 1,
                                         "status": "active", "end_reason": None}


def test_a_run_ending_rating_finishes_the_run_and_moves_to_the_break(world: World) -> None:
    before = _before(world, "first")
    label = ENDING[world.who["first"].condition]
    n_throws = world.count(T)
    out = world.rate("first", label)

    _check_engine_was_given(world, before, 1.0, propose=False)
    now = _check_rated(world, before, label, 1.0)
    run, pid = before["run"], before["participant"]["id"]
    assert world.count(T) == n_throws  # no next throw
    stored = world.one(R, R.c.id == run["id"])
    assert stored == {
        **run, "version": run["version"] + 1, "iterations": 1, "current_throw_id": None,
        "status": "finished", "end_reason": "success", "finished_at": now,
        "first_success_iteration": 1, "learner_state": stored["learner_state"]}
    assert json.loads(stored["learner_state"])["rewards"] == [1.0]
    assert world.one(P, P.c.id == pid) == {**before["participant"], "phase": "break",
                                           "current_run": None, "last_activity_at": now}
    assert _events_after(world, before) == [
        (pid, run["id"], before["throw"]["id"], "rated", now,
         {"label": label, "reward": 1.0, "iteration": 1, "response_time_ms": RESPONSE_MS}),
        (pid, run["id"], None, "run_finished", now, {"end_reason": "success", "iterations": 1}),
        (pid, None, None, "phase", now, {"previous": "rating", "phase": "break"}),
    ]
    assert out == world.fresh("first")
    assert (out.phase.value, out.throw) == ("break", None)
    assert out.runs[-1].model_dump() == {"condition": world.who["first"].condition,
                                         "iterations": 1, "status": "finished",
                                         "end_reason": "success"}


def test_the_last_iterations_rating_ends_the_run_at_max_iterations(world: World) -> None:
    before = _before(world, "first")
    world.execute(update(R).where(R.c.id == before["run"]["id"]).values(max_iterations=1))
    before = _before(world, "first")
    label, reward = NON_ENDING[world.who["first"].condition]
    out = world.rate("first", label)

    _check_engine_was_given(world, before, reward, propose=False)
    now = _check_rated(world, before, label, reward)
    stored = world.one(R, R.c.id == before["run"]["id"])
    assert (stored["status"], stored["end_reason"], stored["finished_at"],
            stored["first_success_iteration"], stored["current_throw_id"]) == (
        "finished", "max_iterations", now, None, None)
    kinds = [(e[3], e[5]) for e in _events_after(world, before)]
    assert kinds[1:] == [("run_finished", {"end_reason": "max_iterations", "iterations": 1}),
                         ("phase", {"previous": "rating", "phase": "break"})]
    assert out == world.fresh("first")
    assert out.runs[-1].end_reason == "max_iterations"


def test_a_run_whose_proposals_all_break_a_limit_ends_infeasible(world: World) -> None:
    world.engine.infeasible = True
    before = _before(world, "first")
    label, reward = NON_ENDING[world.who["first"].condition]
    out = world.rate("first", label)

    now = _check_rated(world, before, label, reward)
    run, pid = before["run"], before["participant"]["id"]
    (rejected,) = world.all(T, T.c.run_id == run["id"], T.c.id != before["throw"]["id"])
    assert (rejected["kind"], rejected["iteration"], rejected["recording_path"],
            rejected["violation"]) == ("infeasible", 2, None, "joint E1 velocity beyond limit")
    stored = world.one(R, R.c.id == run["id"])
    assert (stored["status"], stored["end_reason"], stored["current_throw_id"],
            stored["first_success_iteration"]) == ("finished", "infeasible", None, None)
    assert [(e[2], e[3], e[5]) for e in _events_after(world, before)][1:] == [
        (rejected["id"], "throw_rejected", {"iteration": 2, "throw_kind": "infeasible",
                                            "violation": "joint E1 velocity beyond limit"}),
        (None, "run_finished", {"end_reason": "infeasible", "iterations": 1}),
        (None, "phase", {"previous": "rating", "phase": "break"}),
    ]
    assert world.files() == before["files"]  # no recording of the infeasible proposal
    assert out == world.fresh("first")
    assert out.phase.value == "break" and out.runs[-1].end_reason == "infeasible"
    assert world.one(P, P.c.id == pid)["last_activity_at"] == now


def test_the_last_conditions_end_leads_to_the_questionnaire_with_both_runs(world: World) -> None:
    second = world.who["second"]
    before = _before(world, "second")
    out = world.rate("second", ENDING[second.condition])

    now = _check_rated(world, before, ENDING[second.condition], 1.0)
    assert world.one(P, P.c.id == before["participant"]["id"]) == {
        **before["participant"], "phase": "questionnaire", "current_run": None,
        "last_activity_at": now}
    assert out == world.fresh("second")
    first_condition = "signed" if second.condition == "unsigned" else "unsigned"
    assert [r.model_dump() for r in out.runs] == [
        {"condition": first_condition, "iterations": 1, "status": "finished",
         "end_reason": "success"},
        {"condition": second.condition, "iterations": 1, "status": "finished",
         "end_reason": "success"},
    ]
    assert (out.phase.value, out.condition_index, out.throw) == ("questionnaire", None, None)


def test_a_rating_in_the_second_condition_answers_with_the_first_run(world: World) -> None:
    second = world.who["second"]
    out = world.rate("second", NON_ENDING[second.condition][0])
    assert out == world.fresh("second")
    assert (out.condition_index, [r.status for r in out.runs]) == (1, ["finished", "active"])


def test_an_external_executors_next_throw_is_queued_for_the_robot(world: World) -> None:
    before = _before(world, "robot")
    label, _ = NON_ENDING[world.who["robot"].condition]
    out = world.rate("robot", label)

    now = world.one(T, T.c.id == before["throw"]["id"])["rated_at"]
    run, pid = before["run"], before["participant"]["id"]
    (new,) = world.all(T, T.c.run_id == run["id"], T.c.id != before["throw"]["id"])
    queued = world.one(RT, RT.c.throw_id == new["id"])
    assert (queued["run_id"], queued["status"], queued["handed_out"], queued["created_at"]) == (
        run["id"], "queued", 0, now)
    assert [(e[1], e[2], e[3]) for e in _events_after(world, before)][1:] == [
        (run["id"], new["id"], "throw_created"), (run["id"], new["id"], "robot_queued")]
    assert out == world.fresh("robot")
    assert out.throw is not None and out.throw.robot is RobotStatus.waiting
    assert pid == world.one(R, R.c.id == run["id"])["participant_id"]


def test_a_repeated_rating_answers_the_state_and_another_label_is_refused(world: World) -> None:
    first = world.who["first"]
    label, _ = NON_ENDING[first.condition]
    world.rate("first", label)
    n_events, n_throws = world.count(E), world.count(T)
    again = world.rate("first", label)  # a retry of the same request
    assert again == world.fresh("first")
    assert again.throw is not None and again.throw.iteration == 2
    with pytest.raises(ProtocolError) as refused:
        world.rate("first", OTHER[first.condition])
    assert (refused.value.status, refused.value.detail) == (
        409, f"throw {first.throw_id} was already rated '{label}'; a throw is rated once")
    assert (world.count(E), world.count(T)) == (n_events, n_throws)
    assert world.one(T, T.c.id == first.throw_id)["label"] == label


def test_a_label_of_the_other_condition_is_refused_with_the_allowed_ones(world: World) -> None:
    first = world.who["first"]
    wrong, allowed = (("hit", "1, 2, 3, 4, 5") if first.condition == "unsigned"
                      else ("5", "too_short, short, hit, long, too_long"))
    n_events = world.count(E)
    with pytest.raises(ProtocolError) as refused:
        world.rate("first", wrong)
    assert (refused.value.status, refused.value.detail) == (
        422, f"label '{wrong}' is not allowed in the {first.condition} condition; "
             f"allowed labels: {allowed}")
    assert world.one(T, T.c.id == first.throw_id)["rated_at"] is None
    assert world.count(E) == n_events and world.engine.steps == []


def test_a_throw_not_reported_shown_cannot_be_rated(world: World) -> None:
    unshown = world.who["unshown"]
    with pytest.raises(ProtocolError) as refused:
        world.rate("unshown", NON_ENDING[unshown.condition][0])
    assert (refused.value.status, refused.value.detail) == (
        409, f"throw {unshown.throw_id} has not been shown yet: report it shown when it has "
             "played")
    assert world.one(T, T.c.id == unshown.throw_id)["rated_at"] is None
    assert world.engine.steps == []


def _rated_meanwhile(world: World, label: str) -> Callable[[], None]:
    """Another request rating the throw while this one's learner step runs."""
    throw_id = world.who["first"].throw_id
    return lambda: world.execute(update(T).where(T.c.id == throw_id).values(
        rated_at=dt.datetime.now(dt.UTC), label=label, response_time_ms=1.0))


def _nothing_of_the_rating_written(world: World, before: dict[str, Any], n_throws: int) -> None:
    assert world.count(T) == n_throws
    assert world.one(R, R.c.id == before["run"]["id"])["iterations"] == 0
    assert _events_after(world, before) == []
    assert world.files() == before["files"]  # the next throw's was written, then removed


@pytest.mark.parametrize("same_label", [True, False])
def test_a_rating_that_loses_the_race_writes_nothing(world: World, same_label: bool) -> None:
    first = world.who["first"]
    label, _ = NON_ENDING[first.condition]
    theirs = label if same_label else OTHER[first.condition]
    world.engine.during_step = _rated_meanwhile(world, theirs)
    before, n_throws = _before(world, "first"), world.count(T)
    if same_label:
        assert world.rate("first", label) == world.fresh("first")
    else:
        with pytest.raises(ProtocolError) as refused:
            world.rate("first", label)
        assert (refused.value.status, refused.value.detail) == (
            409, f"throw {first.throw_id} was already rated '{theirs}'; a throw is rated once")
    assert world.one(T, T.c.id == first.throw_id)["response_time_ms"] == 1.0  # theirs
    _nothing_of_the_rating_written(world, before, n_throws)


def test_a_run_changed_meanwhile_refuses_the_rating_and_writes_nothing(world: World) -> None:
    before, n_throws = _before(world, "first"), world.count(T)
    world.engine.during_step = lambda: world.execute(
        update(R).where(R.c.id == before["run"]["id"]).values(version=R.c.version + 1))
    with pytest.raises(ProtocolError) as refused:
        world.rate("first", NON_ENDING[world.who["first"].condition][0])
    assert (refused.value.status, refused.value.detail) == (
        409, "the run changed concurrently; fetch the state again")
    assert world.one(T, T.c.id == world.who["first"].throw_id)["rated_at"] is None
    _nothing_of_the_rating_written(world, before, n_throws)


def test_a_participant_moved_on_meanwhile_refuses_the_run_ending_rating(world: World) -> None:
    before, n_throws = _before(world, "first"), world.count(T)
    pid = before["participant"]["id"]
    world.engine.during_step = lambda: world.execute(
        update(P).where(P.c.id == pid).values(phase="questionnaire"))
    with pytest.raises(ProtocolError) as refused:
        world.rate("first", ENDING[world.who["first"].condition])
    assert (refused.value.status, refused.value.detail) == (
        409, "participant moved on concurrently")
    assert world.one(R, R.c.id == before["run"]["id"])["status"] == "active"
    assert world.one(T, T.c.id == world.who["first"].throw_id)["rated_at"] is None
    _nothing_of_the_rating_written(world, before, n_throws)


def test_the_timings_name_where_the_time_went(world: World) -> None:
    world.engine.timings = {"learner": 1.25, "rollout": 0.5}
    timings: dict[str, float] = {}
    t0 = dt.datetime.now(dt.UTC)
    world.rate("first", NON_ENDING[world.who["first"].condition][0], timings=timings)
    wall_ms = (dt.datetime.now(dt.UTC) - t0).total_seconds() * 1000.0
    assert set(timings) == {"db_read", "learner", "rollout", "files", "db_write", "state"}
    assert (timings["learner"], timings["rollout"]) == (1.25, 0.5)  # the engine's, as given
    measured = [timings[k] for k in ("db_read", "files", "db_write", "state")]
    assert all(isinstance(v, float) and v > 0.0 for v in measured)
    assert sum(measured) <= wall_ms


def _wait_for(path: Path, timeout_s: float = 10.0) -> str:
    deadline = threading.Event()
    for _ in range(int(timeout_s / 0.01)):
        if path.exists():
            return path.read_text()
        deadline.wait(0.01)
    raise AssertionError(f"{path.name} never appeared")


@pytest.mark.parametrize("point", [RATING_BEFORE_COMMIT, RATING_AFTER_COMMIT])
def test_the_pause_points_hold_the_rating_before_and_after_its_commit(
    world: World, tmp_path: Path, point: str,
) -> None:
    pause_dir = tmp_path / "pause"
    pause_dir.mkdir()
    (pause_dir / point).touch()  # armed
    world.ctx = Context(engine=world.engine, recordings_dir=world.recordings,
                        test_pause_dir=pause_dir)
    first = world.who["first"]
    answers: list[ParticipantState] = []
    rating = threading.Thread(
        target=lambda: answers.append(world.rate("first", NON_ENDING[first.condition][0])))
    rating.start()
    try:
        assert _wait_for(pause_dir / f"{point}.reached") == str(first.throw_id)
        assert rating.is_alive() and answers == []
        # before the commit nothing is visible to others; after it, the rating is
        committed = world.one(T, T.c.id == first.throw_id)["rated_at"] is not None
        assert committed is (point == RATING_AFTER_COMMIT)
    finally:
        (pause_dir / point).unlink()  # disarmed: the request goes on
        rating.join(timeout=10)
    assert not rating.is_alive() and len(answers) == 1
    assert answers[0] == world.fresh("first")
    other = RATING_AFTER_COMMIT if point == RATING_BEFORE_COMMIT else RATING_BEFORE_COMMIT
    assert not (pause_dir / f"{other}.reached").exists()  # never armed, never announced


def test_a_rating_by_another_token_is_not_found(world: World) -> None:
    first = world.who["first"]
    with pytest.raises(ProtocolError) as refused:
        world.rate("second", NON_ENDING[first.condition][0], throw_id=first.throw_id)
    assert refused.value.status == 404
    assert re.fullmatch(rf"no throw {first.throw_id} for this participant",
                        refused.value.detail)
    assert world.one(T, T.c.id == first.throw_id)["rated_at"] is None
