"""The camera of the 3D view (server/participants/camera.py): where the landing shot looks, the
move between the shots, and the field of view on narrow screens."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.participants import camera


def test_landing_shot_is_centred_on_the_target_while_the_landing_is_within_reach() -> None:
    for landing in [(3.0, 0.0), (3.0 + camera.LANDING_REACH, 0.0), (1.7, 0.0), None]:
        position, look_at = camera.landing_shot((3.0, 0.0), landing)
        assert look_at == pytest.approx((3.0, 0.0, 0.0))
        assert position == pytest.approx(tuple(np.add((3.0, 0.0, 0.0), camera.LANDING_OFFSET)))


def test_a_far_landing_moves_the_shot_just_enough_then_backs_it_off() -> None:
    reach = camera.LANDING_REACH
    # 0.5 m beyond the reach, long: the centre moves 0.5 m towards it, same distance.
    position, look_at = camera.landing_shot((3.0, 0.0), (3.0 + reach + 0.5, 0.0))
    assert look_at == pytest.approx((3.5, 0.0, 0.0))
    assert position[2] == pytest.approx(camera.LANDING_OFFSET[2])
    # Three reaches short: centred between, backed off 1.5 times.
    position, look_at = camera.landing_shot((3.0, 0.0), (3.0 - 3 * reach, 0.0))
    assert look_at == pytest.approx((3.0 - 1.5 * reach, 0.0, 0.0))
    assert position[2] == pytest.approx(1.5 * camera.LANDING_OFFSET[2])
    # Both points stay within the (scaled) reach of the centre.
    for d in np.linspace(-4, 4, 33):
        _, (cx, _, _) = camera.landing_shot((3.0, 0.0), (3.0 + d, 0.0))
        half = reach * max(1.0, abs(d) / (2 * reach))
        assert abs(cx - 3.0) <= half + 1e-9 and abs(cx - 3.0 - d) <= half + 1e-9


def test_camera_path_holds_until_the_release_and_ends_on_the_landing_shot() -> None:
    t = np.linspace(0.0, 1.5, 91)
    ball = np.column_stack([np.linspace(0, 3.2, 91), np.zeros(91), 1.0 + np.sin(t * 2)])
    positions, look_ats = camera.camera_path(t, ball, 40, (3.0, 0.0), (3.2, 0.0))
    assert np.allclose(positions[:41], camera.START_POSITION)
    assert np.allclose(look_ats[:41], camera.START_LOOK_AT)
    end = camera.landing_shot((3.0, 0.0), (3.2, 0.0))
    assert positions[-1] == pytest.approx(end[0]) and look_ats[-1] == pytest.approx(end[1])
    # Mid-flight the look-at is drawn towards the ball; the move is smooth (no jumps).
    mid = (40 + 90) // 2
    straight = np.add(camera.START_LOOK_AT, 0.5 * np.subtract(end[1], camera.START_LOOK_AT))
    assert np.linalg.norm(look_ats[mid] - ball[mid]) < 0.25 * np.linalg.norm(straight - ball[mid])
    assert np.abs(np.diff(positions, axis=0)).max() < 0.15


def test_fov_widens_only_on_views_narrower_than_designed() -> None:
    assert camera.fov_for_aspect(camera.DESIGN_ASPECT) == pytest.approx(camera.FOV_DEGREES)
    assert camera.fov_for_aspect(3.0) == pytest.approx(camera.FOV_DEGREES)
    # A view half as wide keeps the same width of the scene: tan(fov/2) doubles.
    narrow = camera.fov_for_aspect(camera.DESIGN_ASPECT / 2)
    assert math.tan(math.radians(narrow) / 2) == pytest.approx(
        2 * math.tan(math.radians(camera.FOV_DEGREES) / 2))
    with pytest.raises(ValueError, match="aspect"):
        camera.fov_for_aspect(0.0)
