"""The viser recording of a throw (server/participants/recording.py)."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import zstandard

import sim
from server.participants import camera
from server.participants.recording import (
    HOLD_SECONDS,
    LEAD_IN_SECONDS,
    ThrowRecorder,
)
from server.participants.recording_format import read_recording

ROOT = Path(__file__).resolve().parents[3]
URDF = sim.PA10_URDF_PATH


@pytest.fixture(scope="module")
def recorder() -> Iterator[ThrowRecorder]:
    rec = ThrowRecorder(URDF)
    yield rec
    rec.close()


def fake_throw(n: int = 61, duration: float = 1.0, landing: tuple[float, float] = (3.0, 0.05)
               ) -> SimpleNamespace:
    """A made-up throw: the pitch joints swing, the ball flies along +x."""
    t = np.linspace(0.0, duration, n)
    q = np.zeros((n, 7))
    q[:, 1] = np.linspace(-0.8, 0.9, n)
    q[:, 3] = np.linspace(-1.2, 0.8, n)
    q[:, 5] = np.linspace(-0.5, 0.9, n)
    ball = np.zeros((n, 3))
    ball[:, 0] = np.linspace(0.2, landing[0], n)
    ball[:, 1] = np.linspace(0.0, landing[1], n)
    ball[:, 2] = np.linspace(2.2, 0.0, n)
    frames = SimpleNamespace(times=t, joint_angles=q, ball_positions=ball)
    return SimpleNamespace(frames=frames, landing=np.array(landing))


def messages_of(data: bytes) -> list[tuple[float, dict]]:
    return [(float(t), m) for t, m in read_recording(data)["messages"]]


def inner_payload(data: bytes) -> bytes:
    """The uncompressed payload of a ``.viser`` file, read as the viser client reads it: an
    8-byte little-endian size, then one zstd frame of exactly that size and nothing after it."""
    inner_size = int.from_bytes(data[:8], "little")
    assert zstandard.get_frame_parameters(data[8:]).content_size == inner_size
    reader = zstandard.ZstdDecompressor().decompressobj()
    inner = reader.decompress(data[8:])
    assert reader.eof and reader.unused_data == b""
    assert len(inner) == inner_size
    return inner


def record_ours_and_viser(recorder: ThrowRecorder, throw: Any, target: tuple[float, float],
                          target_radius: float, ball_radius: float) -> tuple[bytes, bytes]:
    """The same throw through our encoder and through viser's own serializer."""
    ours = recorder.record(throw, target, target_radius, ball_radius)
    recorder.use_viser_serializer = True
    try:
        theirs = recorder.record(throw, target, target_radius, ball_radius)
    finally:
        recorder.use_viser_serializer = False
    return ours, theirs


def test_recording_timeline_and_contents(recorder: ThrowRecorder) -> None:
    throw = fake_throw()
    data = recorder.record(throw, (3.1, 0.0), 0.05, 0.0335)
    rec = read_recording(data)
    assert rec["durationSeconds"] == pytest.approx(LEAD_IN_SECONDS + 1.0 + HOLD_SECONDS)
    msgs = messages_of(data)
    types = {m["type"] for _, m in msgs}
    assert {"GlbMessage", "IcosphereMessage", "CylinderMessage"} <= types
    # The robot's meshes are in the snapshot at t = 0, never re-sent while it moves.
    assert all(t == 0.0 for t, m in msgs if m["type"] in ("GlbMessage", "IcosphereMessage"))
    robot_meshes = [m for _, m in msgs if m["type"] == "GlbMessage"]
    assert len(robot_meshes) >= 10
    # Per frame: only orientations of moving joints, the ball position and the camera.
    moving = [(t, m) for t, m in msgs if t > 0]
    assert {m["type"] for _, m in moving} == {"SetOrientationMessage", "SetPositionMessage",
                                              "SetCameraPositionMessage",
                                              "SetCameraLookAtMessage"}
    joint_nodes = {m["name"] for _, m in moving if m["type"] == "SetOrientationMessage"}
    assert len(joint_nodes) == 3  # S2, E1, W1 move in the fake throw; the roll joints don't
    ball = [(t, m["position"]) for t, m in moving if m.get("name") == "/ball"]
    assert len(ball) == 60 + 1  # every frame after the first, and the rest pose at the landing
    times = [t for t, _ in msgs]
    assert times == sorted(times)
    # The landing: ball at rest on the floor, marker shown, then the long hold.
    t_land = LEAD_IN_SECONDS + 1.0
    assert ball[-1][0] == pytest.approx(t_land)
    assert ball[-1][1] == pytest.approx([3.0, 0.05, 0.0335])
    marker = [(t, m["position"]) for t, m in moving if m.get("name") == "/landing"]
    assert len(marker) == 1 and marker[0][0] == pytest.approx(t_land)
    assert marker[0][1][:2] == pytest.approx([3.0, 0.05])
    shadow = [m["position"] for _, m in moving if m.get("name") == "/ball_shadow"]
    assert len(shadow) == len(ball) and shadow[-1][:2] == pytest.approx([3.0, 0.05])
    assert all(0.0 < p[2] < 0.01 for p in shadow)  # on the floor
    # Target where asked; the marker waits out of sight (under the floor) until the landing.
    snapshot = {(m["type"], m.get("name")): m for t, m in msgs if t == 0.0}
    assert snapshot[("SetPositionMessage", "/target")]["position"][:2] == [3.1, 0.0]
    assert snapshot[("SetPositionMessage", "/landing")]["position"][2] < -0.1
    stats = recorder.last_stats
    assert stats is not None and stats.nbytes == len(data) and stats.frames == 61


def test_a_real_simulated_throw(recorder: ThrowRecorder) -> None:
    """The demonstration throw through the PyBullet scene (dynamic mode), recorded."""
    scene = sim.ThrowScene()
    demo = sim.load_demonstration()
    result = scene.throw(demo.t, demo.q, release_time=demo.release_time, target=(3.2, 0.0),
                         mode="dynamic")
    assert result.feasible and result.landing is not None
    p = scene.preset
    data = recorder.record(result, (3.2, 0.0), p.target_radius, p.ball_radius)
    rec = read_recording(data)
    span = float(result.frames.times[-1] - result.frames.times[0])
    assert rec["durationSeconds"] == pytest.approx(LEAD_IN_SECONDS + span + HOLD_SECONDS)
    ball = [m["position"] for _, m in rec["messages"] if m.get("name") == "/ball"
            and m["type"] == "SetPositionMessage"]
    assert ball[-1][:2] == pytest.approx(list(result.landing))
    assert len(data) < 64_000  # small: static meshes once, then poses only
    # What viser's own serializer writes, decoded byte for byte; the cheaper zstd level costs
    # only a few per cent of size.
    ours, theirs = record_ours_and_viser(recorder, result, (3.2, 0.0), p.target_radius,
                                         p.ball_radius)
    assert ours == data
    assert inner_payload(ours) == inner_payload(theirs)
    assert len(ours) < 1.15 * len(theirs)


def test_ball_never_drawn_below_the_floor(recorder: ThrowRecorder) -> None:
    data = recorder.record(fake_throw(), (3.1, 0.0), 0.05, 0.04)
    zs = [m["position"][2] for _, m in messages_of(data) if m.get("name") == "/ball"
          and m["type"] == "SetPositionMessage"]
    assert min(zs) == pytest.approx(0.04)


def test_consecutive_recordings_do_not_leak_state(recorder: ThrowRecorder) -> None:
    recorder.record(fake_throw(landing=(2.0, 0.3)), (2.4, 0.0), 0.05, 0.0335)
    second = recorder.record(fake_throw(landing=(3.6, -0.1)), (3.8, 0.0), 0.10, 0.065)
    snapshot = {(m["type"], m.get("name")): m for t, m in messages_of(second) if t == 0.0}
    assert snapshot[("SetPositionMessage", "/landing")]["position"][2] < -0.1
    assert snapshot[("SetPositionMessage", "/target")]["position"][:2] == [3.8, 0.0]
    ball_start = snapshot[("SetPositionMessage", "/ball")]["position"]
    assert ball_start == pytest.approx([0.2, 0.0, 2.2])
    updates = [m for t, m in messages_of(second) if m["type"] == "SceneNodeUpdateMessage"]
    scales = {m["name"]: m["updates"]["scale"] for m in updates if "scale" in m["updates"]}
    assert scales["/ball"] == pytest.approx(0.065)
    assert scales["/target"] == pytest.approx([0.10, 0.10, 1.0])


def test_no_landing_means_no_marker(recorder: ThrowRecorder) -> None:
    throw = fake_throw()
    throw.landing = None
    msgs = messages_of(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    assert not [m for t, m in msgs if t > 0 and m.get("name") == "/landing"]


def test_fast_forward_kinematics_matches_viser_urdf_update_cfg(
    recorder: ThrowRecorder,
) -> None:
    """The closed-form joint-frame orientations equal what ViserUrdf.update_cfg sets."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-2.5, 2.5, size=(5, 7))
    poses = recorder.joint_frame_poses(q)
    assert len(poses) == 7
    handles = recorder._frame_handles
    try:
        for i, row in enumerate(q):
            recorder._robot.update_cfg(row)
            for node, (wxyz, pos) in poses.items():
                assert pos is None
                expect = np.asarray(handles[node].wxyz)
                got = wxyz[i]
                assert min(np.abs(got - expect).max(), np.abs(got + expect).max()) < 1e-9
    finally:
        recorder._robot.update_cfg(np.zeros(7))


def test_recordings_from_threads_are_all_valid(recorder: ThrowRecorder) -> None:
    out: list[bytes] = []
    errors: list[BaseException] = []

    def work(k: int) -> None:
        try:
            out.append(recorder.record(fake_throw(landing=(2.5 + 0.2 * k, 0.0)),
                                       (2.4 + 0.2 * k, 0.0), 0.05, 0.0335))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors and len(out) == 6
    targets = set()
    for data in out:
        msgs = messages_of(data)
        snap = {(m["type"], m.get("name")): m for t, m in msgs if t == 0.0}
        targets.add(round(snap[("SetPositionMessage", "/target")]["position"][0], 6))
        assert len([m for _, m in msgs if m.get("name") == "/ball"]) >= 61
    assert len(targets) == 6


def test_bad_frames_are_refused(recorder: ThrowRecorder) -> None:
    throw = fake_throw()
    with pytest.raises(ValueError, match="joint columns"):
        recorder.record_arrays(throw.frames.times, throw.frames.joint_angles[:, :6],
                               throw.frames.ball_positions, None, (3, 0), 0.05, 0.03)
    with pytest.raises(ValueError, match="decrease"):
        recorder.record_arrays(throw.frames.times[::-1], throw.frames.joint_angles,
                               throw.frames.ball_positions, None, (3, 0), 0.05, 0.03)


def test_page_knows_the_hold() -> None:
    """participant.js and the dashboard's replay (admin.replay.js) find the landing moment as
    duration - HOLD: the constants must agree."""
    for name, constant in (("participant.js", "VIEW_HOLD_SECONDS"),
                           ("admin.replay.js", "REPLAY_HOLD_SECONDS")):
        js = (ROOT / "web" / "static" / name).read_text()
        m = re.search(rf"const {constant} = ([0-9.]+);", js)
        assert m is not None and float(m.group(1)) == HOLD_SECONDS, name


def test_close_releases_the_port() -> None:
    import socket

    rec = ThrowRecorder(URDF)
    port = rec.port
    assert port > 0
    rec.close()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # free again


def test_fast_pose_messages_equal_viser_encoding(recorder: ThrowRecorder) -> None:
    """The ready-made per-frame dicts are exactly what viser's own encoder writes."""
    throw = fake_throw()
    recorder.fast_messages = True
    fast = read_recording(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    recorder.fast_messages = False
    try:
        slow = read_recording(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    finally:
        recorder.fast_messages = True
    assert fast == slow


def test_a_creeping_joint_ends_at_its_exact_pose(recorder: ThrowRecorder) -> None:
    throw = fake_throw()
    q = throw.frames.joint_angles
    q[:, 0] = np.linspace(0.0, 60 * 0.5e-5, len(q))  # S1 creeps below the resend threshold
    msgs = messages_of(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    s1 = next(iter(recorder.joint_frame_poses(q[-1:]).keys()))
    sent = [m["wxyz"] for t, m in msgs if t > 0 and m.get("name") == s1]
    expect = recorder.joint_frame_poses(q[-1:])[s1][0][0]
    assert len(sent) == 1 and sent[0] == pytest.approx(list(expect), abs=1e-12)


def test_recording_equals_viser_serializer(recorder: ThrowRecorder) -> None:
    """Our encoder (reused snapshot dicts, cheap zstd) writes the payload that viser's
    get_scene_serializer() + serialize() write, byte for byte, also after the start state
    (target, radii, poses) changed since the last recording."""
    recorder.record(fake_throw(landing=(2.2, 0.1)), (2.4, 0.2), 0.08, 0.05)
    throw = fake_throw()
    ours, theirs = record_ours_and_viser(recorder, throw, (3.1, 0.0), 0.05, 0.0335)
    assert inner_payload(ours) == inner_payload(theirs)
    assert read_recording(ours) == read_recording(theirs)
    # Encoding a recording leaves the reused dicts as they were: the same throw again.
    assert recorder.record(throw, (3.1, 0.0), 0.05, 0.0335) == ours
    stats = recorder.last_stats
    assert stats is not None and stats.nbytes == len(ours)


def test_binary_buffers_are_written_as_viser_writes_them() -> None:
    """Scene nodes with arrays (the throw scene has none yet): their buffers are deduplicated,
    aligned and indexed as viser's serializer does it, in every recording."""
    rec = ThrowRecorder(URDF)
    try:
        vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
        faces = np.array([[0, 1, 2]], dtype=np.uint32)
        scene = rec._server.scene
        scene.add_mesh_simple("/extra/a", vertices, faces)
        scene.add_mesh_simple("/extra/b", vertices, faces)  # the same arrays: stored once
        scene.add_mesh_simple("/extra/c", 2 * vertices, faces)
        throw = fake_throw()
        first = rec.record(throw, (3.1, 0.0), 0.05, 0.0335)
        ours, theirs = record_ours_and_viser(rec, throw, (3.1, 0.0), 0.05, 0.0335)
        assert ours == first
        assert inner_payload(ours) == inner_payload(theirs)
        assert sorted(read_recording(ours)["binaryBufferLengths"]) == [12, 36, 36]
    finally:
        rec.close()


def test_changed_rows_of_stacked_nodes_equal_each_node_alone() -> None:
    from server.participants.recording import _changed_rows

    rng = np.random.default_rng(3)
    for _ in range(50):
        n, k = int(rng.integers(1, 25)), int(rng.integers(1, 5))
        steps = rng.normal(scale=rng.choice([1e-7, 1e-5, 1e-3]), size=(n, k, 4))
        rows = np.cumsum(steps * (rng.random((n, k, 1)) < 0.5), axis=0)
        stacked = _changed_rows(rows, 1e-5)
        assert stacked.shape == (n, k)
        for j in range(k):
            assert np.array_equal(stacked[:, j], _changed_rows(rows[:, j], 1e-5))


def test_generic_joint_path_sends_positions_every_frame(recorder: ThrowRecorder) -> None:
    """The yourdfpy fallback (robots with non-revolute joints; not the PA-10) sends each moving
    frame's position every frame, and ends on the same orientations as the closed form."""
    throw = fake_throw(n=11)
    fast = messages_of(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    recorder._generic_joints = True
    try:
        generic = messages_of(recorder.record(throw, (3.1, 0.0), 0.05, 0.0335))
    finally:
        recorder._generic_joints = False
        recorder._robot.update_cfg(np.zeros(7))
    nodes = set(recorder.joint_frame_poses(throw.frames.joint_angles[:1]))
    positions = [m["name"] for t, m in generic if t > 0 and m["type"] == "SetPositionMessage"
                 and m["name"] in nodes]
    assert sorted(positions) == sorted(list(nodes) * 10)

    def last_wxyz(msgs: list[tuple[float, dict]]) -> dict[str, list[float]]:
        return {m["name"]: m["wxyz"] for _, m in msgs if m["type"] == "SetOrientationMessage"}

    expect, got = last_wxyz(fast), last_wxyz(generic)
    for node in nodes:
        e, g = np.array(expect[node]), np.array(got[node])
        assert min(np.abs(e - g).max(), np.abs(e + g).max()) < 1e-9


def _camera_messages(data: bytes) -> list[tuple[float, str, list[float]]]:
    return [(t, m["type"], m.get("position", m.get("look_at"))) for t, m in messages_of(data)
            if m["type"] in ("SetCameraPositionMessage", "SetCameraLookAtMessage")
            and not m["initial"]]


def test_camera_holds_the_overview_until_the_release_then_ends_on_the_landing_shot(
        recorder: ThrowRecorder) -> None:
    throw = fake_throw(landing=(3.3, 0.0))
    held = np.arange(61) < 30  # released at frame 30 (t = 0.5 s of the throw)
    throw.frames.ball_held = held
    data = recorder.record(throw, (3.1, 0.0), 0.05, 0.0335)
    cams = _camera_messages(data)
    positions = [(t, p) for t, kind, p in cams if kind == "SetCameraPositionMessage"]
    look_ats = [(t, p) for t, kind, p in cams if kind == "SetCameraLookAtMessage"]
    # At t = 0 the overview (so a seek to the start shows it again), nothing more until the
    # release, then a move every frame to the landing shot, which holds.
    assert positions[0] == (0.0, pytest.approx(list(camera.START_POSITION)))
    assert look_ats[0] == (0.0, pytest.approx(list(camera.START_LOOK_AT)))
    t_release = LEAD_IN_SECONDS + 0.5
    assert all(t >= t_release - 1e-9 for t, _ in positions[1:])
    assert len(positions) == 1 + 30
    end_position, end_look_at = camera.landing_shot((3.1, 0.0), (3.3, 0.0))
    t_land = LEAD_IN_SECONDS + 1.0
    assert positions[-1] == (pytest.approx(t_land), pytest.approx(list(end_position)))
    assert look_ats[-1] == (pytest.approx(t_land), pytest.approx(list(end_look_at)))
    assert end_look_at == pytest.approx((3.1, 0.0, 0.0))  # within reach: centred on the target


def test_fixed_camera_films_the_whole_throw_from_the_overview(recorder: ThrowRecorder) -> None:
    """``[view] camera = "fixed"``: one camera position and look-at, at t = 0, and no move after
    it; everything else in the recording is what the default camera's recording holds."""
    throw = fake_throw(landing=(3.3, 0.0))
    throw.frames.ball_held = np.arange(61) < 30
    fixed = recorder.record(throw, (3.1, 0.0), 0.05, 0.0335, camera_mode="fixed")
    cams = _camera_messages(fixed)
    assert cams == [(0.0, "SetCameraPositionMessage", pytest.approx(list(camera.START_POSITION))),
                    (0.0, "SetCameraLookAtMessage", pytest.approx(list(camera.START_LOOK_AT)))]
    follow = recorder.record(throw, (3.1, 0.0), 0.05, 0.0335)
    assert len(_camera_messages(follow)) == 2 * (1 + 30)
    assert recorder.record(throw, (3.1, 0.0), 0.05, 0.0335, camera_mode="follow") == follow

    def without_camera(data: bytes) -> list[tuple[float, dict]]:
        return [(t, m) for t, m in messages_of(data) if not m["type"].startswith("SetCamera")]

    assert without_camera(fixed) == without_camera(follow)
    assert read_recording(fixed)["durationSeconds"] == read_recording(follow)["durationSeconds"]


def test_landing_mark_is_a_cross_not_a_disc(recorder: ThrowRecorder) -> None:
    """Colour is not the only cue: the target is a disc, the landing mark two crossed bars."""
    msgs = messages_of(recorder.record(fake_throw(), (3.1, 0.0), 0.05, 0.0335))
    created = {m["name"]: m for t, m in msgs if t == 0.0 and "props" in m and "name" in m}
    assert created["/target"]["type"] == "CylinderMessage"
    bars = [created[n]["props"]["dimensions"] for n in ("/landing/along", "/landing/across")]
    assert all(created[n]["type"] == "BoxMessage" for n in ("/landing/along", "/landing/across"))
    (l0, w0, _), (w1, l1, _) = bars
    assert l0 == l1 > 4 * w0 and w0 == w1  # long thin bars, one along and one across the throw
