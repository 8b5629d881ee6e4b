"""The real learning engine end to end through the API: PyBullet, recording, resume."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Run, Throw
from server.participants.engine import LearningEngine
from server.participants.recording import HOLD_SECONDS, LEAD_IN_SECONDS
from server.participants.recording_format import read_recording
from study.config import default_config
from study.thrower import Thrower, ThrowerSettings
from tests.utils.server import join, non_ending, prepare, rate, to_rating


def _rate_n(client: TestClient, token: str, state: dict[str, Any], n: int) -> dict[str, Any]:
    for _ in range(n):
        state = rate(client, token, state, non_ending(state))
    return state


def test_real_engine_throws_records_and_resumes_bit_for_bit(
    database_url: str, data_dir: Path
) -> None:
    settings = prepare(database_url, data_dir)
    with TestClient(create_app(settings)) as client:
        token = join(client)
        state = to_rating(client, token)
        throw = state["throw"]
        assert throw["landing"] is not None and throw["target"][0] >= 2.4
        rec = client.get(throw["recording_url"])
        assert rec.status_code == 200
        recording = read_recording(rec.content)  # a real .viser recording of this throw:
        assert sorted(recording) == ["binaryBufferLengths", "durationSeconds", "messages",
                                     "viserVersion"]
        duration = recording["durationSeconds"]
        first_throw_id = throw["id"]
        state = _rate_n(client, token, state, 3)
        before = state
    # a restarted server (new app, new engine: nothing in memory) resumes at the same throw
    with TestClient(create_app(settings)) as client:
        state = client.get(f"/api/participants/{token}").json()
        assert state["throw"] == before["throw"]
        _rate_n(client, token, state, 3)

    db = make_engine(settings.database_url)
    with make_sessionmaker(db)() as s:
        run = s.scalars(select(Run)).one()
        throws = s.scalars(select(Throw).where(Throw.run_id == run.id).order_by(Throw.id)).all()
        stored = [(t.iteration, t.attempt, t.kind, list(t.theta), t.landing_x, t.reward)
                  for t in throws]
        stored_means = [(t.mean_landing_x, t.mean_landing_y, t.mean_distance) for t in throws]
        seed, target, final_state = run.seed, (run.target_x, run.target_y), run.learner_state
        first = s.get(Throw, first_throw_id)
        assert first is not None and first.flight_time is not None
        # its timeline: lead-in, the arm to the release, the ball's flight, the hold (to 1e-12 s;
        # measured 4e-15)
        thrower = Thrower(ThrowerSettings.from_config(default_config()))
        release_time = thrower.release_time
        thrower.close()
        assert duration == pytest.approx(
            LEAD_IN_SECONDS + release_time + first.flight_time + HOLD_SECONDS, abs=1e-12)
    db.dispose()
    assert [t[0] for t in stored if t[2] != "infeasible"] == list(range(1, 8))

    # replaying the stored seed and rewards in one uninterrupted engine gives the same throws,
    # bit for bit, and the same learner state
    engine = LearningEngine()
    config = default_config()
    try:
        it = engine.start(config, target, seed)
        replay = []
        replay_means: list[tuple[float | None, float | None, float | None]] = []
        for iteration in range(1, 8):
            replay += [(iteration, n, a.kind, a.theta, a.landing[0] if a.landing else None)
                       for n, a in enumerate(it.attempts)]
            replay_means += [(a.mean_landing[0] if a.mean_landing else None,
                              a.mean_landing[1] if a.mean_landing else None, a.mean_distance)
                             for a in it.attempts]
            if iteration == 7:
                break
            shown = it.shown
            assert shown is not None
            reward = next(t[5] for t in stored if t[0] == iteration and t[5] is not None)
            it = engine.step(config, target, it.learner_state, shown.theta, reward)
    finally:
        engine.close()
    assert [t[:5] for t in stored] == replay
    assert it.learner_state == final_state  # the state after proposing the 7th throw
    assert stored_means == replay_means


def _expected_mean_landing(thrower: Thrower, mean: Any, target: tuple[float, float]
                           ) -> tuple[float, float, float]:
    xy = thrower.mean_landings(np.asarray(mean, dtype=float)[None, :])[0]
    return float(xy[0]), float(xy[1]), float(np.hypot(*(xy - np.asarray(target))))


def test_the_shown_throw_carries_where_the_mean_it_was_drawn_around_lands() -> None:
    """start: the demonstration's DMP; step: the previous learner state updated with the rated
    throw (Thrower.mean_landings of that mean, noise-free and kinematic); rejected: nothing."""
    from study.power import PoWER

    config = default_config()
    target = (config.targets.distances[0], 0.0)
    engine = LearningEngine()
    thrower = Thrower(ThrowerSettings.from_config(config))
    try:
        it = engine.start(config, target, 5)
        mean = config.power.learner(thrower.dmp.theta, thrower.dmp.slices, 5).mean
        means: list[tuple[float, float] | None] = []
        for iteration in range(6):
            shown = it.shown
            assert shown is not None and shown.mean_landing is not None
            x, y, d = _expected_mean_landing(thrower, mean, target)
            assert shown.mean_landing == pytest.approx((x, y), abs=1e-12)
            assert shown.mean_distance == pytest.approx(d, abs=1e-12)
            assert all(a.mean_landing is None and a.mean_distance is None
                       for a in it.attempts[:-1])
            means.append(shown.mean_landing)
            reward = 0.3 + 0.1 * iteration
            reference = PoWER.from_json(it.learner_state)  # the state handed to step
            reference.update(np.asarray(shown.theta, dtype=float), reward)
            mean = reference.mean
            it = engine.step(config, target, it.learner_state, shown.theta, reward)
    finally:
        engine.close()
        thrower.close()
    assert len(set(means)) > 1  # the mean moved with the updates, and the landing with it


def test_the_studys_camera_setting_reaches_the_recording() -> None:
    """``[view] camera = "fixed"``: the shown throw's recording sets the camera once (the
    overview at t = 0); the default moves it every frame of the flight."""
    from server.participants import camera
    from study.config import parse_config

    def camera_moves(config_text: str) -> list[tuple[float, list[float]]]:
        config = parse_config(config_text)
        engine = LearningEngine()
        try:
            shown = engine.start(config, (config.targets.distances[0], 0.0), 5).shown
        finally:
            engine.close()
        assert shown is not None and shown.recording is not None
        return [(t, m["position"]) for t, m in read_recording(shown.recording)["messages"]
                if m["type"] == "SetCameraPositionMessage" and not m["initial"]]

    assert camera_moves('[view]\ncamera = "fixed"\n') == [
        (0.0, pytest.approx(list(camera.START_POSITION)))]
    assert len(camera_moves("")) > 20


def test_engine_tries_exactly_the_proposals_a_learner_draws_one_by_one() -> None:
    """Proposals are rolled out and limit-checked a few at a time; the attempts must be the
    learner's proposals in order, each infeasible one named with the violation the scene
    reports for that θ alone, and the learner must end where proposing one by one leaves it."""
    from sim import ThrowScene
    from study.dmp import DMP

    config = default_config()
    target = (config.targets.distances[-1], 0.0)
    demo = config.demonstration()
    dmp = DMP.fit(demo.t, demo.q, n_kernels=config.dmp.n_kernels)
    reference = config.power.learner(dmp.theta, dmp.slices, 3)
    engine = LearningEngine()
    scene = ThrowScene()
    infeasible = 0
    try:
        it = engine.start(config, target, 3)
        for iteration in range(8):
            for attempt in it.attempts:
                theta = reference.propose()
                assert attempt.theta == theta.tolist()
                traj = dmp.rollout(config.throw.dt, theta=theta)
                alone = scene.throw(traj.t, traj.q, qd=traj.qd, release_time=demo.release_time,
                                    target=target)
                assert attempt.feasible == alone.feasible
                if not alone.feasible:
                    infeasible += 1
                    assert attempt.kind == "infeasible"
                    assert attempt.violation == str(alone.violation)
            shown = it.shown
            assert shown is not None and shown.kind == "explore"
            reference.update(shown.theta, 0.4 + 0.05 * iteration)
            it = engine.step(config, target, it.learner_state, shown.theta,
                             0.4 + 0.05 * iteration)
    finally:
        engine.close()
        scene.close()
    assert infeasible >= 3  # the check above saw re-proposals, not only first tries


def _wild_exploration(config: Any, factor: float) -> Any:
    """``config`` with σ_w and σ_g ``factor`` times larger: every proposal breaks a limit."""
    def scaled(sigma: float | tuple[float, ...]) -> float | list[float]:
        return [factor * s for s in sigma] if isinstance(sigma, tuple) else factor * sigma

    power = config.power.model_copy(update={"sigma_w": scaled(config.power.sigma_w),
                                            "sigma_g": scaled(config.power.sigma_g)})
    return config.model_copy(update={"power": power})


def test_real_engine_throws_the_mean_after_max_proposals_rejected() -> None:
    """σ ×1000 (σ_w 40 000 on S2's weights): the 20 proposals of an iteration all break a limit, and
    the engine throws the learner's mean θ_m (kind "mean"), recorded and landing; the learner's
    generator is past exactly those 20 proposals."""
    from study.thrower import MAX_PROPOSALS

    config = _wild_exploration(default_config(), 1000.0)
    target = (config.targets.distances[0], 0.0)
    engine = LearningEngine()
    thrower = Thrower(ThrowerSettings.from_config(config))
    try:
        reference = config.power.learner(thrower.dmp.theta, thrower.dmp.slices, 9)
        it = engine.start(config, target, 9)
        for _ in range(2):
            rejected, shown = it.attempts[:-1], it.shown
            assert len(rejected) == MAX_PROPOSALS
            for attempt in rejected:
                assert attempt.theta == reference.propose().tolist()
                assert attempt.kind in ("infeasible", "no_landing") and attempt.violation
                assert attempt.recording is None and attempt.landing is None
            assert shown is not None and shown.kind == "mean"
            assert shown.theta == reference.mean.tolist()
            assert shown.recording and shown.landing is not None
            # θ_m itself: its kinematic landing (mean_landing) vs the dynamic throw: 0.35 mm apart
            assert shown.mean_landing == pytest.approx(shown.landing, abs=1e-3)
            reference.update(np.asarray(shown.theta), 0.6)
            it = engine.step(config, target, it.learner_state, shown.theta, 0.6)
    finally:
        engine.close()
        thrower.close()


def _unreachable_mean_state(config: Any, seed: int) -> tuple[str, list[float]]:
    """A learner whose mean θ_m breaks the limits too (the demonstration's weights ×50): its
    JSON and that mean."""
    thrower = Thrower(ThrowerSettings.from_config(config))
    try:
        theta = thrower.dmp.theta * 50.0
        learner = config.power.learner(theta, thrower.dmp.slices, seed)
    finally:
        thrower.close()
    return learner.to_json(), theta.tolist()


def test_real_engine_finds_nothing_to_throw_when_the_mean_breaks_a_limit_too() -> None:
    from study.power import PoWER
    from study.thrower import MAX_PROPOSALS

    config = default_config()
    target = (config.targets.distances[0], 0.0)
    state, theta = _unreachable_mean_state(config, 4)
    engine = LearningEngine()
    try:
        it = engine.step(config, target, state, theta, 0.0)  # reward 0: the mean stays
    finally:
        engine.close()
    assert it.shown is None
    assert len(it.attempts) == MAX_PROPOSALS + 1
    assert all(a.kind in ("infeasible", "no_landing") and a.violation for a in it.attempts)
    assert [a.kind == "no_landing" for a in it.attempts] == [a.feasible for a in it.attempts]
    assert it.attempts[-1].theta == theta  # the last attempt was the mean
    assert PoWER.from_json(it.learner_state).mean.tolist() == theta


def test_a_rating_after_which_nothing_can_be_thrown_ends_the_run_infeasible(
    database_url: str, data_dir: Path
) -> None:
    """Through the API with the real engine: the run's learner is set to one whose mean breaks
    the limits (and the shown throw to that mean, so the update keeps it); rating the throw
    stores the 21 rejected attempts, ends the run "infeasible" and moves the participant on."""
    from study.thrower import MAX_PROPOSALS

    settings = prepare(database_url, data_dir)
    config = default_config()
    state_json, theta = _unreachable_mean_state(config, 4)
    with TestClient(create_app(settings)) as client:
        token = join(client)
        state = to_rating(client, token)
        tid = state["throw"]["id"]
        db = make_engine(settings.database_url)
        with make_sessionmaker(db)() as s:
            run = s.scalars(select(Run)).one()
            run.learner_state = state_json
            thrown = s.get(Throw, tid)
            assert thrown is not None
            thrown.theta = theta
            s.commit()
        after = rate(client, token, state, non_ending(state))
        assert after["phase"] == "break" and after["throw"] is None
        assert after["runs"][0]["end_reason"] == "infeasible"
        with make_sessionmaker(db)() as s:
            run = s.scalars(select(Run)).one()
            assert (run.status, run.end_reason, run.iterations) == ("finished", "infeasible", 1)
            assert run.current_throw_id is None
            rejected = s.scalars(select(Throw).where(Throw.iteration == 2)).all()
            assert len(rejected) == MAX_PROPOSALS + 1
            assert {t.kind for t in rejected} <= {"infeasible", "no_landing"}
            assert all(t.recording_path is None and t.rated_at is None for t in rejected)
        db.dispose()
