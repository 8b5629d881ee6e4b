"""The 3D view of a throw: a viser scene recording (a ``.viser`` file) of one simulated throw.

A :class:`ThrowRecorder` is built once per process. It starts one viser server bound to an
ephemeral loopback port (viser makes its scene messages through a live server; nobody connects
to it: participants' browsers play recordings through the viser client that *our* FastAPI app
serves at ``/viser/``), loads the PA-10 URDF once with :class:`viser.extras.ViserUrdf` (the same
file PyBullet simulates; it carries the floor slab and the 1 m stand) and adds the ball with a
blob shadow, the target disc and the landing mark. Those static parts stay in the server's
scene; every recording starts from a snapshot of them (``get_scene_serializer()``), so a
recording is self-contained and replays anywhere, and moves the camera itself (the overview until
the release, then to the landing shot: :mod:`server.participants.camera`; with the study's
``[view] camera = "fixed"`` the overview throughout).

Colour is never the only cue: the target is a round red disc, the landing mark a dark cross
(a "+" along and across the throw) drawn on top of it, centred where the ball came down.

Timeline of a recording (real time, seconds)::

    0 ............ LEAD_IN_SECONDS ......... + throw (sim frames) ...... landing + HOLD_SECONDS
    start pose, still        robot moves, ball released and flies    ball at rest, mark shown
    overview camera          overview until the release, then the    landing shot
                             camera moves to the landing shot

The viser client loops a recording when it reaches its end, so the hold is long
(:data:`HOLD_SECONDS`): the view stays on the landing while the participant rates. The page knows
the landing moment as ``durationSeconds - HOLD_SECONDS`` (``web/static/participant.js`` mirrors
the constant; a test keeps the two equal).

Hot path
--------
``record()`` runs after every rating, so it sends per frame only what moves: the orientation of
each revolute joint frame whose angle changed, the ball and its shadow, the camera during the
flight, never meshes. Joint-frame
orientations for all frames and joints are computed at once in numpy (closed form for revolute
joints, the same transform ``ViserUrdf.update_cfg`` computes through yourdfpy, far slower per
frame), and the pose messages go straight into the recording (not through the idle live server)
as the dicts viser's encoder would make (:class:`.recording_format.PoseWriter`).
The scene snapshot reuses the message dicts of the static scene from one recording to the next
(:meth:`ThrowRecorder._snapshot`), and the file is written by
:class:`.recording_format.Recording`: viser's ``.viser`` format, compressed at zstd level
:data:`ZSTD_LEVEL` in one thread instead of viser's level 12 on a thread per core: several
times faster than viser's own ``get_scene_serializer()`` and ``serialize()``, for a slightly
larger file (the figures are in ``docs/server-measurements.md``).
This relies on viser 1.1 internals (``viser._messages``, the broadcast buffer's
``message_from_id`` and ``buffer_lock``, ``viser.infra._infra``'s aligned-buffer and placeholder
helpers, the ``StateSerializer`` attributes ``_messages`` and ``_time``), all reached through
:mod:`server.core.viser_seam`, which names any a release has changed;
``tests/server/test_recording.py`` checks the result against ``ViserUrdf.update_cfg`` and the
decoded file against viser's own ``serialize()`` byte for byte
(:attr:`ThrowRecorder.use_viser_serializer`), so an upgrade that changes them fails loudly.
"""

from __future__ import annotations

import contextlib
import io
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Final, Protocol

import numpy as np
import numpy.typing as npt
import trimesh
import viser
import yourdfpy
import zstandard
from viser.extras import ViserUrdf

from server.core import viser_seam
from server.participants import camera
from server.participants.recording_format import PoseWriter, Recording

LEAD_IN_SECONDS: Final = 0.4
"""Still start pose before the robot moves, so the eye can find the scene."""

HOLD_SECONDS: Final = 60.0
"""How long the view holds on the landing (the client loops a recording only after this)."""

BALL_COLOR: Final = (230, 215, 40)
TARGET_COLOR: Final = (205, 45, 45)
MARKER_COLOR: Final = (25, 30, 45)
MARKER_ARM: Final = 0.16
"""Length (m) of each bar of the landing cross: about 2.4 ball diameters, so it shows around the
ball that rests on it."""
MARKER_BAR_WIDTH: Final = 0.022

_ROBOT_ROOT: Final = "/robot"
_BALL: Final = "/ball"
_TARGET: Final = "/target"
_MARKER: Final = "/landing"
_SHADOW: Final = "/ball_shadow"
_DISC_HEIGHT: Final = 0.004
# Until the landing the marker waits under the floor slab, out of sight but drawn: a node that
# first becomes visible mid-playback makes a software-WebGL browser compile its shaders then,
# which froze headless Chromium for seconds right at the landing.
_PARKED: Final = (0.0, 0.0, -0.5)
# Flat shapes on the floor, stacked: the ball's shadow (top at 1 mm) under the target disc (4 mm)
# under the landing cross (4 to 6 mm), so the cross shows exactly where the ball came down even
# on the target, and the red disc shows between its bars.
_SHADOW_HEIGHT: Final = _DISC_HEIGHT / 4
_SHADOW_Z: Final = _SHADOW_HEIGHT / 2
_MARKER_HEIGHT: Final = _DISC_HEIGHT / 2
_MARKER_Z: Final = _DISC_HEIGHT + _MARKER_HEIGHT / 2
_ANGLE_EPS: Final = 1e-5  # rad: joint changes below this are not re-sent

ZSTD_LEVEL: Final = 3
"""zstd level of our recordings. viser's own ``serialize()`` uses 12 with a thread per core, far
slower for a slightly smaller file; level 4 is as small as 3 here but slower on a throw that moves
every joint (``docs/server-measurements.md``)."""


class FrameData(Protocol):
    """What a recording needs from ``sim.ThrowResult.frames``."""

    @property
    def times(self) -> npt.ArrayLike: ...

    @property
    def joint_angles(self) -> npt.ArrayLike: ...

    @property
    def ball_positions(self) -> npt.ArrayLike: ...


class ThrowLike(Protocol):
    """What a recording needs from a ``sim.ThrowResult``."""

    @property
    def frames(self) -> FrameData: ...

    @property
    def landing(self) -> Sequence[float] | npt.NDArray[np.float64] | None: ...


@dataclass(frozen=True)
class RecordingStats:
    """Size of the last recording (for benchmarks and logs)."""

    frames: int
    messages: int
    duration_s: float
    nbytes: int


def _quat_mul(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Hamilton product of wxyz quaternions, broadcast over leading axes."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _quat_from_matrix(r: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """wxyz quaternion of a 3x3 rotation matrix (w >= 0)."""
    return np.asarray(viser.transforms.SO3.from_matrix(r).wxyz, dtype=np.float64)


@dataclass(frozen=True)
class _MovingJoint:
    node: str  # viser scene node of the joint's child frame
    column: int  # index into the configuration vector
    origin_wxyz: npt.NDArray[np.float64]
    axis: npt.NDArray[np.float64]


class ThrowRecorder:
    """Records throws as viser scene recordings; build one per process and reuse it.

    Args:
        urdf_path: the robot URDF, the same file PyBullet simulates (``sim.PA10_URDF_PATH``).
        target_height: height (m) of the target plane; the target disc and the landing marker
            lie on it.

    ``record()`` is thread-safe (one recording at a time, about a millisecond each).
    """

    def __init__(self, urdf_path: str | Path, *, target_height: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._target_height = float(target_height)
        # viser prints a banner with its URLs; it is an internal server, keep the log clean.
        with contextlib.redirect_stdout(io.StringIO()):
            self._server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            self._build_scene(Path(urdf_path))
        except BaseException:
            self.close()
            raise
        self.last_stats: RecordingStats | None = None
        """Frame count, message count, duration and size of the last recording."""
        self.fast_messages = True
        """Write per-frame pose messages as ready dicts (see
        :class:`.recording_format.PoseWriter`); False goes through viser's generic message
        encoding (same bytes, about twice the time)."""
        self.use_viser_serializer = False
        """True records through viser's own ``get_scene_serializer()`` and ``serialize()`` (the
        reference: the same decoded recording, zstd level 12, several times the CPU); False
        through :class:`.recording_format.Recording` (the snapshot's message dicts reused,
        :data:`ZSTD_LEVEL`)."""
        self._compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)  # used under self._lock
        # Scene-snapshot message dicts of the last recording, by id() of the buffered message
        # (kept alive here, so an id is never reused while cached); see _snapshot().
        self._snapshot_dicts: dict[int, tuple[Any, dict[str, Any]]] = {}

    # -- static scene, built once ---------------------------------------------------------

    def _build_scene(self, urdf_path: Path) -> None:
        server = self._server
        scene = server.scene
        scene.set_up_direction("+z")
        # Lighting. No image-based lighting: the client's default environment map is decoded
        # and prefiltered a few seconds after the page opens, which froze software WebGL
        # (headless Chromium, machines without a GPU) for several seconds in mid-throw. No
        # shadow maps either (they speckle the floor without the environment map). The client's
        # default top lights, an ambient fill and a key light from the camera's side instead;
        # the ball gets a blob shadow (below) as its height cue.
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_light_ambient("/fill", intensity=0.6)
        scene.add_light_directional("/key", intensity=1.5, position=(1.0, -4.0, 3.0))
        server.initial_camera.position = camera.START_POSITION
        server.initial_camera.look_at = camera.START_LOOK_AT
        server.initial_camera.up = (0.0, 0.0, 1.0)
        server.initial_camera.fov = float(np.deg2rad(camera.FOV_DEGREES))

        urdf = yourdfpy.URDF.load(
            str(urdf_path),
            build_scene_graph=True,
            load_meshes=True,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
            filename_handler=partial(yourdfpy.filename_handler_magic, dir=urdf_path.parent),
        )
        self._urdf = urdf
        if urdf.scene is not None:
            _matte_materials(urdf.scene.geometry.values())
        self._robot = ViserUrdf(server, urdf, root_node_name=_ROBOT_ROOT)
        # Place every joint frame once (fixed joints keep this pose for good).
        self._robot.update_cfg(np.zeros(len(urdf.actuated_joint_names)))
        self.joint_names: tuple[str, ...] = tuple(urdf.actuated_joint_names)
        """Actuated joints in configuration order (the columns of ``frames.q``)."""

        self._moving: list[_MovingJoint] = []
        self._generic_joints = False
        # ViserUrdf makes one frame per joint, in joint_map order (viser.extras._urdf).
        frames = self._robot._joint_frames
        joints = list(urdf.joint_map.values())
        assert len(frames) == len(joints)
        for joint, handle in zip(joints, frames, strict=True):
            if joint.type == "fixed":
                continue
            if joint.type in ("revolute", "continuous") and joint.mimic is None:
                origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin)
                axis = np.asarray(joint.axis, dtype=np.float64)
                self._moving.append(
                    _MovingJoint(
                        node=handle.name,
                        column=self.joint_names.index(joint.name),
                        origin_wxyz=_quat_from_matrix(origin[:3, :3]),
                        axis=axis / np.linalg.norm(axis),
                    )
                )
            else:  # prismatic, mimic, ...: fall back to yourdfpy's forward kinematics
                self._generic_joints = True
        self._frame_handles = {h.name: h for h in frames}
        self._joint_list = joints
        # The revolute joints stacked, for computing all their frames at once.
        self._moving_columns = np.array([j.column for j in self._moving], dtype=np.intp)
        self._moving_origins = np.array([j.origin_wxyz for j in self._moving]).reshape(-1, 4)
        self._moving_axes = np.array([j.axis for j in self._moving]).reshape(-1, 3)

        self._ball = scene.add_icosphere(
            _BALL, radius=1.0, color=BALL_COLOR, subdivisions=3, scale=0.0335
        )
        self._ball_radius = 0.0335
        self._shadow = scene.add_cylinder(
            _SHADOW,
            radius=1.0,
            height=_SHADOW_HEIGHT,
            color=(40, 40, 45),
            opacity=0.28,
            radial_segments=24,
            cast_shadow=False,
            receive_shadow=False,
            scale=(1.15 * 0.0335, 1.15 * 0.0335, 1.0),
            position=(0.0, 0.0, _SHADOW_Z),
        )
        self._target = scene.add_cylinder(
            _TARGET,
            radius=1.0,
            height=_DISC_HEIGHT,
            color=TARGET_COLOR,
            radial_segments=48,
            cast_shadow=False,
            scale=(0.05, 0.05, 1.0),
            position=(3.0, 0.0, self._target_height + _DISC_HEIGHT / 2),
        )
        self._target_radius = 0.05
        # The cross: a frame that moves, two bars that never do (so no per-bar pose to send).
        self._marker = scene.add_frame(_MARKER, show_axes=False, position=_PARKED)
        for bar, dims in (("along", (MARKER_ARM, MARKER_BAR_WIDTH, _MARKER_HEIGHT)),
                          ("across", (MARKER_BAR_WIDTH, MARKER_ARM, _MARKER_HEIGHT))):
            scene.add_box(f"{_MARKER}/{bar}", color=MARKER_COLOR, dimensions=dims,
                          cast_shadow=False, receive_shadow=False)

    # -- per throw --------------------------------------------------------------------------

    def joint_frame_poses(
        self, q: npt.ArrayLike
    ) -> dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64] | None]]:
        """Orientation (F, 4) wxyz and, for non-revolute joints, position (F, 3) of every
        moving joint frame (parent-relative, as ``ViserUrdf.update_cfg`` sets them).

        Args:
            q: joint angles, shape (F, n_actuated) in :attr:`joint_names` order.
        """
        qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
        if qa.shape[1] != len(self.joint_names):
            raise ValueError(f"expected {len(self.joint_names)} joint columns, got {qa.shape[1]}")
        out: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64] | None]] = {}
        if not self._generic_joints:
            # All joints at once, (F, J, 4): per element the same arithmetic as joint by joint.
            half = 0.5 * qa[:, self._moving_columns]
            rot = np.concatenate(
                [np.cos(half)[..., None], np.sin(half)[..., None] * self._moving_axes[None]],
                axis=-1,
            )
            wxyz_all = _quat_mul(self._moving_origins[None], rot)
            for k, j in enumerate(self._moving):
                out[j.node] = (wxyz_all[:, k], None)
            return out
        # Generic path (not used by the PA-10): yourdfpy forward kinematics frame by frame.
        wxyz: dict[str, list[npt.NDArray[np.float64]]] = {}
        pos: dict[str, list[npt.NDArray[np.float64]]] = {}
        names = [h for h in self._frame_handles]
        for row in qa:
            self._urdf.update_cfg(row)
            for joint, name in zip(self._joint_list, names, strict=True):
                if joint.type == "fixed":
                    continue
                t_pc = self._urdf.get_transform(joint.child, joint.parent)
                wxyz.setdefault(name, []).append(_quat_from_matrix(t_pc[:3, :3]))
                pos.setdefault(name, []).append(np.asarray(t_pc[:3, 3], dtype=np.float64))
        return {n: (np.stack(wxyz[n]), np.stack(pos[n])) for n in wxyz}

    def record(
        self,
        result: ThrowLike,
        target: tuple[float, float] | Sequence[float],
        target_radius: float,
        ball_radius: float,
        camera_mode: camera.CameraMode = "follow",
    ) -> bytes:
        """Record one throw.

        Args:
            result: a ``sim.ThrowResult``; uses ``.frames`` (``times`` (F,), ``joint_angles``
                (F, 7), ``ball_positions`` (F, 3), ``ball_held`` (F,) if it has them) and
                ``.landing`` ((x, y) or None).
            target: target centre (x, y) on the target plane.
            target_radius: radius (m) of the target disc.
            ball_radius: radius (m) of the ball.
            camera_mode: the study's ``[view] camera`` (:func:`camera.camera_path`).

        Returns:
            The ``.viser`` recording: lead-in, the throw in real time, the landing marked and
            held for :data:`HOLD_SECONDS`.
        """
        f = result.frames
        return self.record_arrays(
            f.times, f.joint_angles, f.ball_positions, result.landing, target, target_radius,
            ball_radius, held=getattr(f, "ball_held", None), camera_mode=camera_mode,
        )

    def record_arrays(
        self,
        t: npt.ArrayLike,
        q: npt.ArrayLike,
        ball: npt.ArrayLike,
        landing: Sequence[float] | npt.NDArray[np.float64] | None,
        target: tuple[float, float] | Sequence[float],
        target_radius: float,
        ball_radius: float,
        held: npt.ArrayLike | None = None,
        camera_mode: camera.CameraMode = "follow",
    ) -> bytes:
        """:meth:`record` from plain arrays: times (F,), joint angles (F, n) in
        :attr:`joint_names` order, ball centres (F, 3); ``held`` (F,) True while the ball is in
        the hand (the camera moves from the first frame where it is not; None: from frame 0)."""
        times = np.asarray(t, dtype=np.float64).reshape(-1)
        ball_xyz = np.asarray(ball, dtype=np.float64).reshape(-1, 3)
        qa = np.asarray(q, dtype=np.float64).reshape(len(times), -1)
        if not (len(times) == len(ball_xyz) == len(qa)) or len(times) == 0:
            raise ValueError("frames need matching, non-empty times, joint angles and ball rows")
        if np.any(np.diff(times) < 0):
            raise ValueError("frame times must not decrease")
        poses = self.joint_frame_poses(qa)
        # Draw the ball resting on, never sunk into, the target plane.
        floor = self._target_height + ball_radius
        ball_xyz = ball_xyz.copy()
        ball_xyz[:, 2] = np.maximum(ball_xyz[:, 2], floor)
        in_hand = np.zeros(len(times), dtype=bool) if held is None \
            else np.asarray(held, dtype=bool).reshape(-1)
        if len(in_hand) != len(times):
            raise ValueError("held needs one value per frame")
        flight_start = int(np.argmin(in_hand)) if not in_hand.all() else len(times) - 1
        cam_path = camera.camera_path(times, ball_xyz, flight_start, target, landing,
                                      camera_mode)
        with self._lock:
            return self._record_locked(
                times, poses, ball_xyz, landing, target, target_radius, ball_radius, cam_path
            )

    def _record_locked(
        self,
        times: npt.NDArray[np.float64],
        poses: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64] | None]],
        ball_xyz: npt.NDArray[np.float64],
        landing: Sequence[float] | npt.NDArray[np.float64] | None,
        target: tuple[float, float] | Sequence[float],
        target_radius: float,
        ball_radius: float,
        cam_path: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]],
    ) -> bytes:
        # 1. The throw's start state through the public handles (few messages), so the
        #    snapshot below holds it and the live scene stays consistent with the handles.
        if ball_radius != self._ball_radius:
            self._ball.scale = float(ball_radius)
            self._shadow.scale = (1.15 * ball_radius, 1.15 * ball_radius, 1.0)
            self._ball_radius = ball_radius
        if target_radius != self._target_radius:
            self._target.scale = (float(target_radius), float(target_radius), 1.0)
            self._target_radius = target_radius
        _set_position(self._target, (float(target[0]), float(target[1]),
                                     self._target_height + _DISC_HEIGHT / 2))
        _set_position(self._marker, _PARKED)
        _set_position(self._ball, _tuple3(ball_xyz[0]))
        _set_position(self._shadow, (float(ball_xyz[0, 0]), float(ball_xyz[0, 1]), _SHADOW_Z))
        for node, (wxyz, pos) in poses.items():
            handle = self._frame_handles[node]
            _set_wxyz(handle, _tuple4(wxyz[0]))
            if pos is not None:
                _set_position(handle, _tuple3(pos[0]))

        # 2. Snapshot (static meshes + start state), then only what moves, frame by frame.
        serializer: Recording | Any
        if self.use_viser_serializer:
            serializer = self._server.get_scene_serializer()
        else:
            serializer = Recording(self._compressor)
            self._snapshot(serializer)
        out = PoseWriter(serializer, fast=self.fast_messages)
        # The camera of the first frame, not only as the initial camera (which a viewer applies
        # once): a seek back to the start, or a loop, brings the overview back too.
        cam_positions, cam_look_ats = (rows.tolist() for rows in cam_path)
        cam_send = _changed_rows(np.concatenate(cam_path, axis=1), 1e-6).tolist()
        out.camera(tuple(cam_positions[0]), tuple(cam_look_ats[0]))
        serializer.insert_sleep(LEAD_IN_SECONDS)
        # Which rows change (decided in numpy for all joints at once, not per frame in Python):
        # a joint frame is re-sent when its orientation moved more than _ANGLE_EPS since it was
        # last sent.
        n_frames = len(times)
        nodes = list(poses)
        wxyz_all = (np.stack([w for w, _ in poses.values()], axis=1) if nodes
                    else np.zeros((n_frames, 0, 4)))
        # The orientations to send, frame by frame and in node order within a frame (only
        # those rows go to Python: converting all of them would cost more than the messages).
        frame_of, node_of = np.nonzero(_changed_rows(wxyz_all, _ANGLE_EPS))
        joint_sends = [(nodes[k], tuple(w)) for k, w in
                       zip(node_of.tolist(), wxyz_all[frame_of, node_of].tolist(), strict=True)]
        bounds = np.searchsorted(frame_of, np.arange(n_frames + 1)).tolist()
        p_rows = [(node, pos.tolist()) for node, (_, pos) in poses.items() if pos is not None]
        ball_rows = ball_xyz.tolist()
        ball_send = _changed_rows(ball_xyz, 1e-6).tolist()
        dts = np.diff(times).tolist()
        orientation, position, sleep = out.orientation, out.position, serializer.insert_sleep
        n_messages = len(joint_sends) + 2
        for i in range(1, n_frames):
            sleep(dts[i - 1])
            for node, w in joint_sends[bounds[i]:bounds[i + 1]]:
                orientation(node, w)
            for node, rows in p_rows:  # generic joints (not the PA-10): every frame's position
                position(node, tuple(rows[i]))
            n_messages += len(p_rows)
            if ball_send[i]:
                bx, by, bz = ball_rows[i]
                position(_BALL, (bx, by, bz))
                position(_SHADOW, (bx, by, _SHADOW_Z))
                n_messages += 2
            if cam_send[i]:
                out.camera(tuple(cam_positions[i]), tuple(cam_look_ats[i]))
                n_messages += 2

        # 3. The landing: ball at rest on the plane, the cross under it, then hold.
        if landing is not None:
            lx, ly = float(landing[0]), float(landing[1])
            position(_BALL, (lx, ly, self._target_height + ball_radius))
            position(_SHADOW, (lx, ly, _SHADOW_Z))
            position(_MARKER, (lx, ly, self._target_height + _MARKER_Z))
            n_messages += 3
        serializer.insert_sleep(HOLD_SECONDS)
        data = serializer.serialize()
        self.last_stats = RecordingStats(
            frames=n_frames,
            messages=n_messages,
            duration_s=LEAD_IN_SECONDS + float(times[-1] - times[0]) + HOLD_SECONDS,
            nbytes=len(data),
        )
        return data

    def _snapshot(self, recording: Recording) -> None:
        """Insert the live scene's state into ``recording`` at its current time, as
        ``ViserServer.get_scene_serializer()`` does: every buffered message that belongs in a
        scene recording, in buffer order.

        The static scene (URDF meshes, lights, camera, discs: ~95 of ~105 messages) is the same
        for every recording, so the dict of a buffered message is made once and reused while
        that message object stays in the buffer (viser never changes a queued message: a handle
        keeps a copy of its props and sends a new message per change). Messages with binary
        arrays (none in this scene) are converted each time, since their placeholders index
        this recording's buffers.
        """
        messages = viser_seam.buffered_messages(self._server)
        cached = self._snapshot_dicts
        kept: dict[int, tuple[Any, dict[str, Any]]] = {}
        time, out, binary = recording._time, recording._messages, recording._binary_buffers
        for message in messages:
            if not message.include_in_scene_serialization:
                continue
            hit = cached.get(id(message))
            if hit is None or hit[0] is not message:
                n_binary = len(binary)
                hit = (message, message.as_serializable_dict(binary))
                if len(binary) != n_binary:
                    out.append((time, hit[1]))
                    continue
            kept[id(message)] = hit
            out.append((time, hit[1]))
        self._snapshot_dicts = kept  # drops messages that left the buffer

    # -- lifetime ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """Loopback port of the internal viser server (nothing needs to connect to it)."""
        return int(self._server.get_port())

    def close(self) -> None:
        """Stop the internal viser server (closes its loopback port)."""
        server = getattr(self, "_server", None)
        if server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()
            self._server = None  # type: ignore[assignment]

    def __enter__(self) -> ThrowRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _set_position(handle: viser.SceneNodeHandle, xyz: tuple[float, float, float]) -> None:
    """``handle.position = xyz``, skipped when it is exactly that already (the setter takes its
    time even when it finds nothing to send)."""
    if handle.position.tolist() != list(xyz):
        handle.position = xyz


def _set_wxyz(handle: viser.SceneNodeHandle, wxyz: tuple[float, float, float, float]) -> None:
    """``handle.wxyz = wxyz``, skipped when it is exactly that already."""
    if handle.wxyz.tolist() != list(wxyz):
        handle.wxyz = wxyz


def _matte_materials(meshes: Iterable[Any]) -> None:
    """Give URDF primitives a matte PBR material of their URDF colour.

    yourdfpy colours primitive shapes with per-face colours and no material; in glTF that means
    the default material, which is fully metallic, and a metal with no environment map to reflect
    renders black. ``roughness`` keeps the look soft under the default lights.
    """
    for mesh in meshes:
        if not isinstance(mesh, trimesh.Trimesh):
            continue
        visual = mesh.visual
        if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind is not None:
            rgba = np.asarray(visual.face_colors[0], dtype=np.uint8)
        elif isinstance(visual, trimesh.visual.ColorVisuals):
            rgba = np.array([200, 200, 200, 255], dtype=np.uint8)
        else:
            continue  # a textured mesh keeps its own material
        mesh.visual = trimesh.visual.TextureVisuals(
            material=trimesh.visual.material.PBRMaterial(
                baseColorFactor=rgba, metallicFactor=0.0, roughnessFactor=0.75
            )
        )


def _changed_rows(rows: npt.NDArray[np.float64], eps: float) -> npt.NDArray[np.bool_]:
    """Mask of the rows to send: those that moved more than ``eps`` (max-abs) since the row
    before, and the last row whenever it differs from the last one sent (so the final pose is
    exact; creeping below ``eps`` per frame drifts by at most a few mrad in between). Row 0 is
    in the snapshot and never re-sent.

    Args:
        rows: (F, D) values of one node per frame, or (F, K, D) of K nodes.

    Returns:
        (F,) or (F, K) booleans.
    """
    stacked = rows[:, None, :] if rows.ndim == 2 else rows  # (F, K, D)
    n, k = stacked.shape[:2]
    changed = np.zeros((n, k), dtype=bool)
    if n >= 2 and k:
        changed[1:] = np.max(np.abs(np.diff(stacked, axis=0)), axis=2) > eps
        # Last sent row of each node: the last True in its column, or row 0.
        last = np.where(changed.any(axis=0), n - 1 - np.argmax(changed[::-1], axis=0), 0)
        last_sent = stacked[last, np.arange(k)]
        changed[-1] |= np.max(np.abs(stacked[-1] - last_sent), axis=1) > 0
    return changed.reshape(rows.shape[:-1])


def _tuple3(v: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _tuple4(v: npt.NDArray[np.float64]) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
