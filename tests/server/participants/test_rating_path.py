"""The rating transaction's edges the API tests do not reach (found by mutation testing,
docs/mutation.md): where its time went, a call without timings, a configuration not cached."""

from __future__ import annotations

from fastapi.testclient import TestClient

from server.app import create_app
from server.core.schemas import RatingRequest
from server.core.settings import Settings
from server.participants import throws
from server.participants.context import Context
from tests.utils.server import ScriptedEngine, join, non_ending, show, to_rating


def _rating_url(token: str, state: dict[str, object]) -> str:
    throw = state["throw"]
    assert isinstance(throw, dict)
    return f"/api/participants/{token}/throws/{throw['id']}/rating"


def test_a_ratings_answer_says_where_its_time_went(client: TestClient) -> None:
    token = join(client)
    state = show(client, token, to_rating(client, token))
    r = client.post(_rating_url(token, state),
                    json={"label": non_ending(state), "response_time_ms": 900.0})
    assert r.status_code == 200, r.text
    timings = {}
    for part in r.headers["server-timing"].split(", "):
        name, dur = part.split(";dur=")
        timings[name] = float(dur)
    names = list(timings)
    assert names[0] == "db_read" and names[-3:] == ["db_write", "state", "total"]
    assert all(v >= 0 for v in timings.values())
    assert timings["total"] >= timings["db_read"] + timings["db_write"] + timings["state"]


def test_rate_called_without_timings_and_with_no_configuration_cached(
    settings: Settings,
) -> None:
    """What a restarted process does: the configuration is read again (the throw was shown
    before the restart, so nothing has cached it); the benchmarks call rate() without timings."""
    app = create_app(settings, engine_factory=ScriptedEngine)
    with TestClient(app) as client:
        token = join(client)
        state = show(client, token, to_rating(client, token))
        throws._PARAMS.clear()
        ctx = Context(engine=app.state.get_learning_engine(),
                      recordings_dir=settings.recordings_dir)
        with app.state.sessionmaker() as session:
            out = throws.rate(session, ctx, token, state["throw"]["id"],
                              RatingRequest(label=non_ending(state), response_time_ms=800.0))
        assert out.phase.value == "rating" and out.iteration == 2
        assert out.throw is not None and out.throw.id != state["throw"]["id"]
        # cached under the configuration's id and the hash of its text, nothing else
        keys = list(throws._PARAMS)
        assert len(keys) == 1 and keys[0][1] is not None and len(keys[0][1]) == 64
        assert client.get(f"/api/participants/{token}").json()["throw"]["id"] == out.throw.id
