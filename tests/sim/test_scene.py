"""The throwing scene: landing, dynamic vs kinematic, limits, determinism, frames, batch."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from sim import Demonstration, ThrowScene
from sim import kinematics as kin
from sim.trajectory_checks import derivative


def _throw(scene: ThrowScene, d: Demonstration, mode: str, **kw: object):  # noqa: ANN202
    return scene.throw(d.t, d.q, release_time=d.release_time, mode=mode, **kw)  # type: ignore[arg-type]


def test_dynamic_landing_is_closed_form_ballistics_of_the_release_state(
        scene: ThrowScene, demo: Demonstration, explored: list[Demonstration]) -> None:
    for d in [demo, *explored[:5]]:
        r = _throw(scene, d, "dynamic")
        assert r.feasible and r.landing is not None
        assert r.release_position is not None and r.release_velocity is not None
        xy, ft = kin.ballistic_landing(r.release_position, r.release_velocity, 0.0, 9.81)
        assert np.linalg.norm(xy - r.landing) < 0.005
        assert ft == pytest.approx(r.flight_time, abs=1e-3)
        # the flight really is PyBullet's: ball rows after the release are not the hand's
        assert r.steps > 300


def test_dynamic_and_kinematic_agree_within_0_1_mm(
        scene: ThrowScene, demo: Demonstration, explored: list[Demonstration]) -> None:
    gaps = []
    for d in [demo, *explored]:
        rd, rk = _throw(scene, d, "dynamic"), _throw(scene, d, "kinematic")
        assert rd.feasible and rk.feasible
        assert rd.landing is not None and rk.landing is not None
        gaps.append(float(np.linalg.norm(rd.landing - rk.landing)))
        assert rd.tracking_error < 1e-3
        assert rd.max_torque_ratio is not None and rd.max_torque_ratio < 1.0
    assert len(gaps) == 21
    assert max(gaps) < 1e-4, gaps  # measured: 35 µm at most, median 12 µm (PyBullet at 1 kHz)
    # the explored throws really are different throws (spread in distance and sideways)
    lands = np.array([_throw(scene, d, "kinematic").landing for d in explored])
    assert np.ptp(lands[:, 0]) > 0.1 and np.ptp(lands[:, 1]) > 0.02


def test_position_limit_violation_names_the_joint_and_is_not_executed(
        scene: ThrowScene, demo: Demonstration) -> None:
    q = demo.q.copy()
    q[:, 3] += 2.3 + np.linspace(0.0, 0.4, len(demo.t))  # E1 creeps past its 137° (2.39 rad)
    for mode in ("dynamic", "kinematic"):
        r = scene.throw(demo.t, q, release_time=demo.release_time, mode=mode)
        assert not r.feasible and r.violation is not None
        assert (r.violation.joint, r.violation.kind) == ("E1", "position")
        assert abs(r.violation.value) > r.violation.limit == pytest.approx(np.radians(137))
        assert 0 < r.violation.time < demo.t[-1]
        assert r.landing is None and r.release_velocity is None and r.signed_error is None
        assert r.frames.times[-1] == pytest.approx(r.violation.time)  # stopped there
        assert "E1" in str(r.violation)


def test_velocity_limit_violation_names_the_joint(scene: ThrowScene, demo: Demonstration) -> None:
    fast = demo.scaled(2.3)  # every joint 2.3× faster: S2/E1/W1 pass their limits
    r = _throw(scene, fast, "dynamic")
    assert not r.feasible and r.violation is not None
    assert r.violation.kind == "velocity"
    assert r.violation.joint in {"S2", "E1", "W1"}
    j = r.violation.joint_index
    assert abs(r.violation.value) > r.violation.limit
    # it is the first offending sample
    qd = np.gradient(fast.q, fast.t, axis=0)
    from sim.robot import VELOCITY_LIMITS
    first = np.argmax((np.abs(qd) > np.asarray(VELOCITY_LIMITS)).any(axis=1))
    assert r.violation.time == pytest.approx(fast.t[first])
    assert abs(qd[first, j]) > VELOCITY_LIMITS[j]


def test_same_input_gives_bit_identical_results(scene: ThrowScene, demo: Demonstration,
                                                explored: list[Demonstration]) -> None:
    a = _throw(scene, demo, "dynamic")
    _throw(scene, explored[0], "dynamic")  # something else in between
    b = _throw(scene, demo, "dynamic")
    with ThrowScene() as fresh:
        c = _throw(fresh, demo, "dynamic")
    for other in (b, c):
        assert np.array_equal(a.landing, other.landing)
        assert np.array_equal(a.release_position, other.release_position)
        assert np.array_equal(a.release_velocity, other.release_velocity)
        assert a.flight_time == other.flight_time
        assert np.array_equal(a.frames.ball_positions, other.frames.ball_positions)
        assert np.array_equal(a.frames.joint_angles, other.frames.joint_angles)


def test_scene_is_built_once_and_reset(scene: ThrowScene, demo: Demonstration) -> None:
    bodies = pb.getNumBodies(physicsClientId=scene._client)
    for _ in range(3):
        _throw(scene, demo, "dynamic")
    assert pb.getNumBodies(physicsClientId=scene._client) == bodies == 2


def test_frames_at_display_rate_until_landing(scene: ThrowScene, demo: Demonstration) -> None:
    for mode in ("dynamic", "kinematic"):
        r = _throw(scene, demo, mode)
        f = r.frames
        assert f.fps == pytest.approx(60.0)
        assert f.joint_angles.shape == (len(f), 7) and f.ball_positions.shape == (len(f), 3)
        assert np.all(np.diff(f.times) > 0)
        assert np.allclose(np.diff(f.times)[:-1], 1 / 60)
        assert f.times[0] == 0.0
        assert f.times[-1] == pytest.approx(demo.release_time + r.flight_time)
        assert r.landing is not None
        np.testing.assert_allclose(f.ball_positions[-1], [*r.landing, 0.0], atol=1e-12)
        assert f.ball_held[0] and not f.ball_held[-1]
        assert np.array_equal(f.ball_held, f.times <= demo.release_time)
        # while held the ball is in the cup
        held = f.ball_held
        seat, _ = kin.seat_state(f.joint_angles[held], np.zeros((held.sum(), 7)), 1.0)
        np.testing.assert_allclose(f.ball_positions[held], seat, atol=1e-12)
        # joint angles follow the commanded throw (to the tracking error)
        cmd = np.array([np.interp(f.times, demo.t, demo.q[:, j]) for j in range(7)]).T
        assert np.abs(f.joint_angles - cmd).max() < 1e-3
        # the ball flies in a parabola in between
        assert f.ball_positions[:, 2].max() > f.ball_positions[0, 2]


def test_signed_and_lateral_errors(scene: ThrowScene, demo: Demonstration) -> None:
    r = _throw(scene, demo, "kinematic", target=(2.4, 0.0))
    assert r.landing is not None and r.signed_error is not None
    assert r.signed_error == pytest.approx(r.landing[0] - 2.4)
    assert r.signed_error < 0  # the demonstration is short
    assert r.lateral_error == pytest.approx(r.landing[1])
    # a target off the axis: errors along / across base→target
    tgt = np.array([1.0, 1.0])
    r2 = _throw(scene, demo, "kinematic", target=tgt)
    assert r2.landing is not None
    u = tgt / np.linalg.norm(tgt)
    d = r2.landing - tgt
    assert r2.signed_error == pytest.approx(d @ u)
    assert r2.lateral_error == pytest.approx(-d[0] * u[1] + d[1] * u[0])
    assert r2.distance == pytest.approx(np.linalg.norm(d))


def test_batch_matches_single_throws(scene: ThrowScene, demo: Demonstration,
                                     explored: list[Demonstration]) -> None:
    throws = [demo, *explored[:6], demo.scaled(2.3)]
    q = np.stack([d.q for d in throws])
    targets = np.array([[2.4 + 0.2 * i, 0.0] for i in range(len(throws))])
    b = scene.throw_batch(demo.t, q, release_time=demo.release_time, targets=targets)
    assert len(b) == len(throws)
    for i, d in enumerate(throws):
        r = scene.throw(d.t, d.q, release_time=d.release_time, target=targets[i], mode="kinematic")
        assert b.feasible[i] == r.feasible
        if not r.feasible:
            assert r.violation is not None
            assert b.violation_joint[i] == r.violation.joint_index
            assert b.violation_kind[i] == r.violation.kind
            assert b.violation_time[i] == r.violation.time
            assert np.isnan(b.landing[i]).all() and np.isnan(b.signed_error[i])
            continue
        assert b.violation_joint[i] == -1 and b.violation_kind[i] == ""
        np.testing.assert_allclose(b.landing[i], r.landing, atol=1e-12)
        np.testing.assert_allclose(b.release_velocity[i], r.release_velocity, atol=1e-12)
        assert b.signed_error[i] == pytest.approx(r.signed_error, abs=1e-12)
        assert b.flight_time[i] == pytest.approx(r.flight_time, abs=1e-12)
    one_target = scene.throw_batch(demo.t, q[:3], release_time=demo.release_time,
                                   targets=(2.4, 0.0))
    assert np.allclose(one_target.targets, [2.4, 0.0])
    dyn = scene.throw_batch(demo.t, q[:2], release_time=demo.release_time, mode="dynamic")
    assert np.abs(dyn.landing - b.landing[:2]).max() < 1e-4  # measured: 11 µm


def test_drag_model_is_off_by_default_and_shortens_the_throw(demo: Demonstration) -> None:
    with ThrowScene(drag_coefficient=0.5) as draggy, ThrowScene() as plain:
        free = _throw(plain, demo, "kinematic")
        rk = _throw(draggy, demo, "kinematic")
        rd = _throw(draggy, demo, "dynamic")
        assert free.landing is not None and rk.landing is not None and rd.landing is not None
        assert rk.landing[0] < free.landing[0] - 0.01
        assert np.linalg.norm(rk.landing - rd.landing) < 0.005


def test_presets_and_parameters() -> None:
    with ThrowScene("real") as real:
        assert real.preset.ball_radius == pytest.approx(0.065)
        assert real.preset.target_radius == pytest.approx(0.10)
        assert real.urdf_path.name == "pa10_real.urdf"
    with ThrowScene() as sim_scene:
        np.testing.assert_allclose(sim_scene.targets[:, 0], np.linspace(2.4, 4.0, 10))
        assert np.all(sim_scene.targets[:, 1] == 0)
        assert sim_scene.preset.target_radius == pytest.approx(0.05)
    with ThrowScene(stand_height=1.2, target_height=0.1) as tall:
        assert tall.urdf_path.name == "pa10.urdf" and tall.urdf_path.parent.name != "assets"
        assert "0 0 1.2" in tall.urdf_path.read_text()
    with pytest.raises(ValueError, match="unknown preset"):
        ThrowScene("moon")


def test_bad_input_is_rejected(scene: ThrowScene, demo: Demonstration) -> None:
    with pytest.raises(ValueError, match="shape"):
        scene.throw(demo.t, demo.q[:, :6], release_time=demo.release_time)
    with pytest.raises(ValueError, match="release_time"):
        scene.throw(demo.t, demo.q, release_time=2.0)
    with pytest.raises(ValueError, match="mode"):
        scene.throw(demo.t, demo.q, release_time=demo.release_time, mode="magic")
    with pytest.raises(ValueError, match="increasing"):
        scene.throw(demo.t[::-1], demo.q, release_time=demo.release_time)


def test_resampled_input_grid(scene: ThrowScene, demo: Demonstration) -> None:
    """A trajectory on another grid (here 500 Hz) is resampled; both modes still agree."""
    t = np.linspace(0.0, 1.5, 751)
    q = np.array([np.interp(t, demo.t, demo.q[:, j]) for j in range(7)]).T
    rd = scene.throw(t, q, release_time=0.9753, mode="dynamic")
    rk = scene.throw(t, q, release_time=0.9753, mode="kinematic")
    assert rd.landing is not None and rk.landing is not None
    assert np.linalg.norm(rd.landing - rk.landing) < 0.005


def test_torque_limits_are_enforced(demo: Demonstration) -> None:
    """With a 2 kg ball the wrist needs more than its 17 N·m: the motors saturate, the arm lags
    and the throw falls short of the kinematic prediction (which knows nothing of torques)."""
    with ThrowScene(ball_mass=2.0) as heavy:
        rd, rk = _throw(heavy, demo, "dynamic"), _throw(heavy, demo, "kinematic")
        assert rd.max_torque_ratio is not None and rd.max_torque_ratio > 1.0
        assert rd.tracking_error > 0.1
        assert rd.landing is not None and rk.landing is not None
        assert rd.landing[0] < rk.landing[0] - 0.05


def test_first_violation_is_the_earliest_sample_position_before_velocity_then_joint() -> None:
    """Against a brute-force scan of every sample (positions first, then velocities, joint
    order), on random trajectories of which most leave some limit, in both memory layouts."""
    from sim.robot import POSITION_LIMITS, VELOCITY_LIMITS
    from sim.trajectory_checks import first_violation

    rng = np.random.default_rng(2)
    n_t = 50
    t = np.arange(n_t) / 240
    scale = 0.35 * np.array(POSITION_LIMITS), 0.35 * np.array(VELOCITY_LIMITS)
    joint_major = rng.standard_normal((60, 7, 2 * n_t))  # (B, J, T) memory, as the DMP operator
    q = (joint_major[:, :, :n_t] * scale[0][:, None]).transpose(0, 2, 1)
    qd = (joint_major[:, :, n_t:] * scale[1][:, None]).transpose(0, 2, 1)
    for qq, qqd in ((q, qd), (np.ascontiguousarray(q), np.ascontiguousarray(qd))):
        joint, kind, time, value, limit = first_violation(t, qq, qqd)
        assert 0 < (joint >= 0).sum() < len(q)
        for b in range(len(q)):
            found = next(((k, "position", j) for k in range(n_t) for j in range(7)
                          if abs(qq[b, k, j]) > POSITION_LIMITS[j]), None)
            found_v = next(((k, "velocity", j) for k in range(n_t) for j in range(7)
                            if abs(qqd[b, k, j]) > VELOCITY_LIMITS[j]), None)
            first = min((f for f in (found, found_v) if f is not None),
                        key=lambda f: (f[0], f[1] == "velocity"), default=None)
            if first is None:
                assert joint[b] == -1 and kind[b] == "" and np.isnan(time[b])
                continue
            k, what, j = first
            assert (joint[b], kind[b], time[b]) == (j, what, t[k])
            source = qq if what == "position" else qqd
            assert value[b] == source[b, k, j]
            assert limit[b] == (POSITION_LIMITS if what == "position" else VELOCITY_LIMITS)[j]


def test_dynamic_batch_equals_single_dynamic_throws(scene: ThrowScene, demo: Demonstration,
                                                    explored: list[Demonstration]) -> None:
    """A batch skips the display frames; the throws themselves are the same, bit for bit."""
    throws = [demo, *explored[:3]]
    b = scene.throw_batch(demo.t, np.stack([d.q for d in throws]),
                          release_time=demo.release_time, targets=(3.0, 0.0), mode="dynamic")
    for i, d in enumerate(throws):
        r = _throw(scene, d, "dynamic", target=(3.0, 0.0))
        assert r.landing is not None and len(r.frames) > 10
        assert np.array_equal(b.landing[i], r.landing)
        assert np.array_equal(b.release_velocity[i], r.release_velocity)
        assert b.flight_time[i] == r.flight_time and b.signed_error[i] == r.signed_error


def test_within_limits_is_the_check_a_throw_makes(scene: ThrowScene, demo: Demonstration,
                                                  explored: list[Demonstration]) -> None:
    throws = [demo, *explored[:3], demo.scaled(2.3)]
    q = np.stack([d.q for d in throws])
    ok = scene.within_limits(demo.t, q)
    b = scene.throw_batch(demo.t, q, release_time=demo.release_time)
    assert ok.tolist() == b.feasible.tolist() and not ok.all() and ok.any()
    with pytest.raises(ValueError, match="shape"):
        scene.within_limits(demo.t, q[:, :-1])


def test_violations_of_a_batch_are_what_each_throw_reports(
        scene: ThrowScene, demo: Demonstration, explored: list[Demonstration]) -> None:
    throws = [demo, *explored[:3], demo.scaled(2.3), demo.scaled(2.6)]
    q = np.stack([d.q for d in throws])
    qd = derivative(q, demo.t, axis=1)
    found = scene.violations(demo.t, q, qd)
    alone = [scene.throw(demo.t, d.q, qd=qd[i], release_time=demo.release_time).violation
             for i, d in enumerate(throws)]
    assert found == alone
    assert any(v is None for v in found) and sum(v is not None for v in found) >= 2
    with pytest.raises(ValueError, match="shape"):
        scene.violations(demo.t, q, qd[:, :-1])
