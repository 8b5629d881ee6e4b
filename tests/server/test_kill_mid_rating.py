"""A server killed with SIGKILL exactly inside a rating's write, on SQLite and on PostgreSQL.

The live server (``throwlab serve``, the real engine) runs with the test-only pause points of
:mod:`server.core.faults` (``THROWLAB_TEST_PAUSE_DIR``). For each kill the test arms one point,
sends a rating, waits until the request announces it has reached the point, and SIGKILLs the
whole server there; then it starts the server again on the same database and checks:

- **killed before COMMIT** (every statement of the transaction executed): the rating is absent
  (no label, no rated event, the run's version and counters unchanged, no next throw) and the
  participant resumes at the same throw, which can then be rated;
- **killed after COMMIT, before the answer**: the rating is present once (its label, one rated
  event, the run one version on, the next throw made) and the participant resumes at the next
  throw, though the client never got an answer;
- **always**: no half-written row (a rated throw has every rating column, an unrated one none),
  no throw without its creation event, no throw whose recording file is missing, no recording
  file that no throw owns except the ones the cut-off uncommitted rating had just written (those
  are written before the transaction, so the kill leaves them behind, unreferenced and never
  served).

The last kill of each kind is of a run-ending rating (a hit or five stars): absent, the
participant is still rating that throw; committed, they are at the break.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.faults import RATING_AFTER_COMMIT, RATING_BEFORE_COMMIT
from server.core.models import Event, Run, Throw
from tests.utils.durability import RATING_COLUMNS, check_consistent, recording_files
from tests.utils.live import LiveServer
from tests.utils.server import prepare

pytestmark = pytest.mark.slow

KILLS_PER_POINT = 3  # the last of them with a run-ending rating
PLAIN_LABEL = {"signed": "short", "unsigned": "3"}
ENDING_LABEL = {"signed": "hit", "unsigned": "5"}


def rate_in_background(url: str, label: str, response_time_ms: float) -> threading.Thread:
    """POST the rating from a thread; the server is killed before it answers."""
    outcome: dict[str, Any] = {}

    def post() -> None:
        try:
            r = httpx.post(url, json={"label": label, "response_time_ms": response_time_ms},
                           timeout=120)
            outcome["status"] = r.status_code
            outcome["body"] = r.text[:2000]
        except httpx.HTTPError as exc:
            outcome["error"] = f"{type(exc).__name__}: {exc}"

    thread = threading.Thread(target=post, daemon=True)
    thread.outcome = outcome  # type: ignore[attr-defined]
    thread.start()
    return thread


def wait_reached(pause_dir: Path, point: str, rater: threading.Thread,
                 timeout: float = 120.0) -> int:
    """The throw id the rating announced at ``point`` once it is waiting there. The rating's
    own failure (an answer, or an error, before the pause point: the thread ended) is reported
    at once, with what it got, not as a timeout."""
    reached = pause_dir / f"{point}.reached"
    deadline = time.monotonic() + timeout
    while not reached.exists():
        outcome = rater.outcome  # type: ignore[attr-defined]
        assert rater.is_alive() or reached.exists(), (
            f"the rating ended before it reached {point}: {outcome}")
        assert time.monotonic() < deadline, f"no rating reached {point} within {timeout} s"
        rater.join(timeout=0.01)
    return int(reached.read_text())


def test_a_kill_inside_a_ratings_write_loses_or_keeps_it_whole(
    database_url: str, data_dir: Path
) -> None:
    prepare(database_url, data_dir)
    pause_dir = data_dir / "pause"
    pause_dir.mkdir()
    db = make_engine(database_url)
    sessions = make_sessionmaker(db)
    orphans: set[str] = set()
    outcomes: list[tuple[str, str, str]] = []
    server = LiveServer(data_dir, database_url, env={"THROWLAB_TEST_PAUSE_DIR": str(pause_dir)})
    try:
        server.start()
        token = httpx.post(f"{server.url}/api/studies/demo/participants", json={}).json()["token"]
        base = f"{server.url}/api/participants/{token}"
        httpx.post(f"{base}/consent").raise_for_status()
        state = httpx.post(f"{base}/next", json={"from_phase": "instructions"}).json()
        kills = [(point, n) for n in range(KILLS_PER_POINT)
                 for point in (RATING_BEFORE_COMMIT, RATING_AFTER_COMMIT)]
        for k, (point, n) in enumerate(kills):
            if state["phase"] == "break":  # a committed run-ending rating: on to condition 2
                state = httpx.post(f"{base}/next", json={"from_phase": "break"}).json()
            assert state["phase"] == "rating", state
            condition, throw, iteration = state["condition"], state["throw"], state["iteration"]
            httpx.post(f"{base}/throws/{throw['id']}/shown").raise_for_status()
            ending = n == KILLS_PER_POINT - 1
            label = (ENDING_LABEL if ending else PLAIN_LABEL)[condition]
            with sessions() as s:
                run_before = s.scalars(select(Run).where(Run.current_throw_id == throw["id"])
                                       ).one()
                version, iterations = run_before.version, run_before.iterations
                run_id = run_before.id
            files_before = recording_files(data_dir)

            (pause_dir / point).touch()  # arm
            rater = rate_in_background(f"{base}/throws/{throw['id']}/rating", label, 800.0 + k)
            assert wait_reached(pause_dir, point, rater) == throw["id"]
            server.kill()
            rater.join(timeout=30)
            assert "error" in rater.outcome, rater.outcome  # type: ignore[attr-defined]
            (pause_dir / point).unlink()  # disarm before the restart
            (pause_dir / f"{point}.reached").unlink()
            server.start()

            state = httpx.get(base).json()
            with sessions() as s:
                row = s.get(Throw, throw["id"])
                run = s.get(Run, run_id)
                assert row is not None and run is not None
                rated_events = s.scalar(select(func.count()).select_from(Event).where(
                    Event.throw_id == throw["id"], Event.kind == "rated"))
                if point == RATING_BEFORE_COMMIT:
                    # absent: nothing of it, and the participant is still at that throw
                    assert all(getattr(row, c) is None for c in RATING_COLUMNS), row.label
                    assert rated_events == 0
                    assert (run.version, run.iterations) == (version, iterations)
                    assert run.current_throw_id == throw["id"] and run.status == "active"
                    assert s.scalar(select(func.count()).select_from(Throw).where(
                        Throw.run_id == run_id, Throw.iteration > row.iteration)) == 0
                    assert state["phase"] == "rating"
                    assert state["throw"]["id"] == throw["id"]
                    assert state["iteration"] == iteration
                    # the files it wrote for the next throw before the transaction: left over
                    orphans |= recording_files(data_dir) - files_before
                else:
                    # present once: the label, one event, the run moved on by exactly one
                    assert row.label == label and row.rated_at is not None
                    assert row.response_time_ms == 800.0 + k
                    assert rated_events == 1
                    assert (run.version, run.iterations) == (version + 1, row.iteration)
                    if ending:
                        assert run.status == "finished" and run.current_throw_id is None
                        assert run.end_reason == "success"
                        assert state["phase"] == "break", state
                    else:
                        assert run.status == "active"
                        nxt = s.get(Throw, run.current_throw_id)
                        assert nxt is not None and nxt.iteration == row.iteration + 1
                        assert state["phase"] == "rating"
                        assert state["throw"]["id"] == nxt.id != throw["id"]
                        assert state["iteration"] == iteration + 1
                    assert recording_files(data_dir) - files_before <= {
                        t.recording_path for t in s.scalars(
                            select(Throw).where(Throw.run_id == run_id)).all()}
                check_consistent(s, data_dir, orphans)
            outcomes.append((point, condition, label))

        # after the committed run-ending rating: the break, then the second condition's run
        assert state["phase"] == "break"
        state = httpx.post(f"{base}/next", json={"from_phase": "break"}).json()
        assert state["phase"] == "rating" and state["condition_index"] == 1
        tid = state["throw"]["id"]
        httpx.post(f"{base}/throws/{tid}/shown").raise_for_status()
        r = httpx.post(f"{base}/throws/{tid}/rating",
                       json={"label": PLAIN_LABEL[state["condition"]], "response_time_ms": 700.0})
        assert r.status_code == 200, r.text
        assert r.json()["throw"]["id"] != tid
        log = server.log()
    finally:
        server.stop()
        db.dispose()
    assert "Traceback" not in log, log[-3000:]
    assert [o[0] for o in outcomes] == [p for p, _ in kills]  # every kill landed at its point
