"""Where the 3D view's camera looks: the whole scene while the robot winds up, the landing zone
from the release on.

One static camera cannot do both at a laptop's view size (1138 × 518 px at 1366 × 768): the
robot with its wind-up is 2.85 m tall and reaches back to x = -0.95 m, the targets lie from 2.4 to
4.0 m, and a 10 cm target must be at least 30 px wide, 300 px per metre there. The best fixed
camera that keeps the arm, the flight and the landing zone in view gives the target about 20 px
(a search over camera position, look-at and field of view). So a recording moves the camera:

- **overview** (:data:`START_POSITION`, :data:`START_LOOK_AT`) from the start until the release:
  the robot, its wind-up, the target, across the throw from the robot's right;
- **landing shot** (:func:`landing_shot`) at the landing and through the hold while the
  participant rates: :data:`LANDING_OFFSET` from the target, looking down on it at about 35°,
  :data:`LANDING_REACH` m of floor either side of it in view (a 10 cm target is about 37 px wide
  at 1138 × 518 px, and empty background about a seventh to a quarter of the view);
- in between, during the flight, an eased move from one to the other that turns towards the ball
  on the way (the landing shot alone would lose it above the view: it comes down from 2.8 m),
  then tilted just enough that the ball stays :data:`BALL_MARGIN` below the top of the view and
  the floor :data:`FLOOR_MARGIN` above its bottom (the move alone tilts up to a rising ball until
  only the ball and the sky are seen, and looks down to the landing while the ball is still
  high). Over 120 ballistic throws at the nearest and the farthest target the ball stays at least
  45 px inside the edge and floor covers at least 12 % of the view at every frame (before the
  tilt: the ball down to 4 px outside the view, and no floor at all for a while in every throw).

A study can ask for the paper's kind of view instead (``[view] camera = "fixed"``,
:data:`CAMERA_MODES`): the overview for the whole throw, one camera that keeps the robot, the
flight and the landing zone of every target from 2.4 to 4.0 m in view, at the price of a small
target (a 10 cm target about 12 px wide at 1138 × 518 px; the best fixed camera found by the search
above gets about 20 px).

The field of view stays :data:`FOV_DEGREES` (vertical, as three.js and the viser client take it)
throughout; the page widens it on a view narrower than :data:`DESIGN_ASPECT` (a phone held upright)
so the same width of the scene stays in view (``web/static/view_camera.js``, :func:`fov_for_aspect`
is the same rule).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final, get_args

import numpy as np
import numpy.typing as npt

from sim.robot import FLOOR_SLAB
from study.config import CameraMode

CAMERA_MODES: Final[tuple[CameraMode, ...]] = get_args(CameraMode)
"""The camera modes a study can choose (``[view] camera``), the default first."""

START_POSITION: Final = (1.8, -4.6, 2.8)
"""Overview camera position (m): to the robot's right, looking across the throw."""

START_LOOK_AT: Final = (2.15, 0.0, 1.2)
"""Overview camera target (m): between the robot and the far targets, at about hand height."""

FOV_DEGREES: Final = 42.0
"""Vertical field of view (narrower than three.js' 75° default, so distances along the throw are
less distorted)."""

DESIGN_ASPECT: Final = 2.2
"""Width / height of the view the shots are framed for (the participant page at 1366 × 768)."""

LANDING_OFFSET: Final = (0.0, -1.5, 1.05)
"""Landing-shot camera position relative to the point it looks at on the floor (m)."""

LANDING_REACH: Final = 1.3
"""Floor (m) along the throw that the landing shot keeps in view either side of its centre (with
a margin at the edge of the view)."""


FAR_FLOOR_Y: Final = FLOOR_SLAB[1] / 2 - 0.3
"""A line across the floor slab (m; :data:`sim.robot.FLOOR_SLAB` spans y from -1.5 to 1.5), 0.3 m
in from its far edge: the floor the moving camera keeps in view (:data:`FLOOR_MARGIN`)."""

FLOOR_MARGIN: Final = 0.2
"""How far (fraction of the view's height) above the bottom edge the moving camera keeps
:data:`FAR_FLOOR_Y` in view at every frame, so that a strip of floor is always drawn under the
ball (without it, the view tilts up to a rising ball until only the ball and the sky are left)."""

BALL_MARGIN: Final = 0.1
"""How far (fraction of the view's height) below the top edge the moving camera keeps the ball
(52 px of the 518 px high view at 1366 × 768)."""

LANDING_FADE: Final = 0.05
"""Over the last this much of the move (of its eased progress, 0 to 1) the bounds of
:data:`BALL_MARGIN` and :data:`FLOOR_MARGIN` fade out, so the move ends on the landing shot."""


def landing_shot(target: Sequence[float], landing: Sequence[float] | npt.ArrayLike | None
                 ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Camera position and look-at (m) of the landing shot of one throw.

    Centred on the target when the landing is within :data:`LANDING_REACH` of it, so every throw
    at a target is seen from the same place at the same scale; a landing farther away moves the
    centre towards it just enough, and beyond twice the reach the camera backs off to keep both.

    Args:
        target: target centre (x, y) on the floor.
        landing: where the ball came down (x, y), or None.
    """
    t = np.array([float(target[0]), float(target[1])])
    d = np.zeros(2) if landing is None else np.asarray(landing, dtype=np.float64).reshape(2) - t
    dist = float(np.hypot(*d))
    scale = max(1.0, dist / (2 * LANDING_REACH))
    shift = max(0.0, dist - LANDING_REACH * scale)
    centre = t + (d / dist * shift if dist > 0 else 0.0)
    ox, oy, oz = LANDING_OFFSET
    position = (float(centre[0] + scale * ox), float(centre[1] + scale * oy), float(scale * oz))
    return position, (float(centre[0]), float(centre[1]), 0.0)


def camera_path(times: npt.ArrayLike, ball: npt.ArrayLike, flight_start: int,
                target: Sequence[float], landing: Sequence[float] | npt.ArrayLike | None,
                mode: CameraMode = "follow",
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Camera position and look-at at every frame of a throw. ``follow``: the overview until
    frame ``flight_start`` (the release), then a smoothstep move that reaches the landing shot at
    the last frame (the landing), its look-at drawn towards the ball most at mid-flight.
    ``fixed``: the overview at every frame.

    Args:
        times: frame times (F,).
        ball: ball centres (F, 3).
        flight_start: first frame of the flight.
        target, landing: as for :func:`landing_shot`.
        mode: one of :data:`CAMERA_MODES`.

    Returns:
        ``(positions, look_ats)``, each (F, 3).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if mode == "fixed":
        return (np.tile(np.asarray(START_POSITION, dtype=np.float64), (len(t), 1)),
                np.tile(np.asarray(START_LOOK_AT, dtype=np.float64), (len(t), 1)))
    if mode != "follow":
        raise ValueError(f"camera mode must be one of {CAMERA_MODES}, got {mode!r}")
    start = max(0, min(int(flight_start), len(t) - 1))
    span = t[-1] - t[start]
    s = np.clip((t - t[start]) / span, 0.0, 1.0) if span > 0 else (t >= t[start]).astype(float)
    s = s * s * (3.0 - 2.0 * s)  # smoothstep: no jerk when the move starts or ends
    end_position, end_look_at = landing_shot(target, landing)
    positions = _lerp(START_POSITION, end_position, s)
    look_ats = _lerp(START_LOOK_AT, end_look_at, s)
    follow = np.sin(np.pi * s)[:, None]  # 0 at the release and at the landing
    ball_xyz = np.asarray(ball, dtype=np.float64).reshape(-1, 3)
    return positions, _tilt_into_view(positions, look_ats + follow * (ball_xyz - look_ats),
                                      ball_xyz, start, s)


def _tilt_into_view(positions: npt.NDArray[np.float64], look_ats: npt.NDArray[np.float64],
                    ball: npt.NDArray[np.float64], flight_start: int,
                    progress: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``look_ats`` from ``flight_start`` until the landing, raised or lowered (the heading kept)
    just enough that the ball stays :data:`BALL_MARGIN` below the top of the view and the floor at
    :data:`FAR_FLOOR_Y` straight ahead :data:`FLOOR_MARGIN` above its bottom, at
    :data:`FOV_DEGREES` (the narrowest field of view the page uses); the ball wins if both
    cannot be had. The blend alone loses one or the other: it tilts up to a rising ball until
    no floor is left, and looks down to the landing while the ball is still high."""
    ahead = look_ats[:, :2] - positions[:, :2]
    reach = np.hypot(ahead[:, 0], ahead[:, 1])
    heading = ahead / np.maximum(reach, 1e-9)[:, None]
    half = math.tan(math.radians(FOV_DEGREES) / 2)
    # A point at elevation e (seen from the camera, in the vertical plane of the heading) is
    # at tan(e - pitch) / half of the view's half-height above its centre, wherever it is across.
    # Horizontal distance to where the heading crosses the floor line (every shot looks along
    # +y, across the throw, from in front of the slab).
    floor_distance = reach * (FAR_FLOOR_Y - positions[:, 1]) / np.maximum(ahead[:, 1], 1e-9)
    floor_elevation = -np.arctan2(positions[:, 2], floor_distance)
    ball_ahead = np.einsum("ij,ij->i", ball[:, :2] - positions[:, :2], heading)
    ball_elevation = np.arctan2(ball[:, 2] - positions[:, 2], ball_ahead)
    lowest = ball_elevation - np.arctan((1.0 - 2.0 * BALL_MARGIN) * half)
    highest = floor_elevation + np.arctan((1.0 - 2.0 * FLOOR_MARGIN) * half)
    pitch = np.arctan2(look_ats[:, 2] - positions[:, 2], reach)
    bounded = np.maximum(np.minimum(pitch, highest), lowest)
    # From the release on, faded out over the last LANDING_FADE of the move: the landing frame
    # is the landing shot wherever the ball is drawn, with no jump into it.
    weight = np.clip((1.0 - progress) / LANDING_FADE, 0.0, 1.0)
    weight[:flight_start] = 0.0
    tilted = look_ats.copy()
    tilted[:, 2] = positions[:, 2] + reach * np.tan(pitch + weight * (bounded - pitch))
    return np.where((weight > 0)[:, None], tilted, look_ats)


def fov_for_aspect(aspect: float) -> float:
    """Vertical field of view (degrees) for a view of ``aspect`` (width / height): the designed
    one, widened on a narrower view so the designed width of the scene stays in view."""
    if not aspect > 0:
        raise ValueError(f"aspect must be positive, got {aspect}")
    half = math.tan(math.radians(FOV_DEGREES) / 2) * max(1.0, DESIGN_ASPECT / aspect)
    return math.degrees(2 * math.atan(half))


def _lerp(a: Sequence[float], b: Sequence[float], s: npt.NDArray[np.float64]
          ) -> npt.NDArray[np.float64]:
    a_, b_ = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a_[None, :] + s[:, None] * (b_ - a_)[None, :]
