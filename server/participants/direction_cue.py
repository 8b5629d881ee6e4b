"""The 3D view's direction cue: a faint line on the floor from the robot's base to the target's
edge (issue 25 item 4).

The landing shot shows the target and the ball but not the robot, so "long" (away from the
robot) had to be remembered. The line comes in from the robot's side and stops at the target's
near edge: a ball on the line's side is short, on the side without it long. It tells no border
(nothing is drawn beyond the target, and the line is the same all along its length, so it marks
no distance but the target's own), and it costs each recording two messages (its length and its
pose, in the start state; the line itself is a static part of the scene).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np

NODE: Final = "/throw_line"

LINE_COLOR: Final = (90, 110, 150)
LINE_OPACITY: Final = 0.5
LINE_WIDTH: Final = 0.015
"""Width (m): about 5 px in the landing shot at 1366 × 768 (a 10 cm target is about 37 px)."""
LINE_HEIGHT: Final = 0.001
"""Thickness (m): under the target disc and the landing cross, over the floor."""


def throw_line(target: Sequence[float], target_radius: float
               ) -> tuple[float, tuple[float, float, float], tuple[float, float, float, float]]:
    """Length (m), centre (x, y, z) and orientation (w, x, y, z) of the line from the base
    (the origin, below the robot) to the near edge of the target at ``target`` (x, y)."""
    tx, ty = float(target[0]), float(target[1])
    distance = math.hypot(tx, ty)
    length = max(distance - float(target_radius), 1e-3)
    yaw = math.atan2(ty, tx)
    centre = (math.cos(yaw) * length / 2, math.sin(yaw) * length / 2, LINE_HEIGHT / 2)
    return length, centre, (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def add_line(scene: Any) -> Any:
    """The line as a static part of a viser scene (a box, one metre long until placed)."""
    return scene.add_box(NODE, color=LINE_COLOR, opacity=LINE_OPACITY,
                         dimensions=(1.0, LINE_WIDTH, LINE_HEIGHT), cast_shadow=False,
                         receive_shadow=False, position=(0.5, 0.0, LINE_HEIGHT / 2))


def place_line(handle: Any, target: Sequence[float], target_radius: float) -> None:
    """Stretch and turn the line of :func:`add_line` to the target of a throw (nothing is sent
    for what is already so)."""
    length, centre, wxyz = throw_line(target, target_radius)
    if tuple(np.broadcast_to(handle.scale, 3).tolist()) != (length, 1.0, 1.0):
        handle.scale = (length, 1.0, 1.0)
    if handle.position.tolist() != list(centre):
        handle.position = centre
    if handle.wxyz.tolist() != list(wxyz):
        handle.wxyz = wxyz


__all__ = ["LINE_COLOR", "LINE_HEIGHT", "LINE_OPACITY", "LINE_WIDTH", "NODE", "add_line",
           "place_line", "throw_line"]
