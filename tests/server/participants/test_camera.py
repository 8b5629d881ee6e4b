"""The camera of the 3D view (server/participants/camera.py): where the landing shot looks, the
move between the shots, and the field of view on narrow screens."""

from __future__ import annotations

import itertools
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
    # Mid-flight the look-at is drawn towards the ball (along the floor; its height is bounded
    # to keep floor in view, see below); the move is smooth (no jumps).
    mid = (40 + 90) // 2
    straight = np.add(camera.START_LOOK_AT, 0.5 * np.subtract(end[1], camera.START_LOOK_AT))
    assert (np.linalg.norm(look_ats[mid, :2] - ball[mid, :2])
            < 0.25 * np.linalg.norm(straight[:2] - ball[mid, :2]))
    assert np.abs(np.diff(positions, axis=0)).max() < 0.15


def _view_coordinates(position: tuple[float, ...], look_at: tuple[float, ...],
                      points: list[tuple[float, float, float]]) -> np.ndarray:
    """Where ``points`` appear in a view of :data:`camera.DESIGN_ASPECT` filmed from ``position``
    looking at ``look_at`` (z up, vertical field of view :data:`camera.FOV_DEGREES`): x and y from
    -1 to 1 at the view's edges."""
    eye = np.asarray(position)
    forward = np.subtract(look_at, eye) / np.linalg.norm(np.subtract(look_at, eye))
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = math.tan(math.radians(camera.FOV_DEGREES) / 2)
    d = np.asarray(points) - eye
    depth = d @ forward
    assert (depth > 0).all()
    return np.column_stack([d @ right / depth / (half * camera.DESIGN_ASPECT),
                            d @ up / depth / half])


def test_fixed_camera_is_the_overview_at_every_frame() -> None:
    t = np.linspace(0.0, 1.5, 91)
    ball = np.column_stack([np.linspace(0, 3.2, 91), np.zeros(91), 1.0 + np.sin(t * 2)])
    positions, look_ats = camera.camera_path(t, ball, 40, (3.0, 0.0), (3.2, 0.0), "fixed")
    assert positions.shape == look_ats.shape == (91, 3)
    assert np.array_equal(positions, np.tile(camera.START_POSITION, (91, 1)))
    assert np.array_equal(look_ats, np.tile(camera.START_LOOK_AT, (91, 1)))
    with pytest.raises(ValueError, match="camera mode"):
        camera.camera_path(t, ball, 40, (3.0, 0.0), (3.2, 0.0), "orbit")  # type: ignore[arg-type]


def test_fixed_camera_keeps_the_robot_the_flight_and_every_landing_zone_in_view() -> None:
    """The robot (its stand's foot, its top at 2.85 m, its hand at the back of the wind-up), the
    ball's highest point over the targets and the floor 0.5 m around the nearest and the farthest
    target (2.4 and 4.0 m) all lie inside the view, 5 % in from its edges."""
    robot = [(0.0, 0.0, 0.0), (0.0, 0.0, 2.85), (-0.95, 0.0, 1.8)]
    flight = [(x, 0.0, 2.8) for x in (1.0, 2.0, 3.0)]
    zone = [(x + dx, dy, 0.0) for x in (2.4, 4.0) for dx in (-0.5, 0.5) for dy in (-0.5, 0.5)]
    xy = _view_coordinates(camera.START_POSITION, camera.START_LOOK_AT, robot + flight + zone)
    assert np.abs(xy).max() < 0.95, xy
    # ... and the price: a 10 cm target is small (pixels across it in the 1138 px wide view).
    for x in (2.4, 4.0):
        edges = _view_coordinates(camera.START_POSITION, camera.START_LOOK_AT,
                                  [(x - 0.05, 0.0, 0.0), (x + 0.05, 0.0, 0.0)])
        assert 11 < (edges[1, 0] - edges[0, 0]) / 2 * 1138 < 14


def test_fov_widens_only_on_views_narrower_than_designed() -> None:
    assert camera.fov_for_aspect(camera.DESIGN_ASPECT) == pytest.approx(camera.FOV_DEGREES)
    assert camera.fov_for_aspect(3.0) == pytest.approx(camera.FOV_DEGREES)
    # A view half as wide keeps the same width of the scene: tan(fov/2) doubles.
    narrow = camera.fov_for_aspect(camera.DESIGN_ASPECT / 2)
    assert math.tan(math.radians(narrow) / 2) == pytest.approx(
        2 * math.tan(math.radians(camera.FOV_DEGREES) / 2))
    with pytest.raises(ValueError, match="aspect"):
        camera.fov_for_aspect(0.0)


FLOOR_SLAB = ((-1.0, 5.0), (-1.5, 1.5))
"""The floor slab's extent (m) in x and y (sim/robot.py: 6 × 3 m centred on x = 2, top at z = 0)."""


def _floor_fraction(position: np.ndarray, look_at: np.ndarray, aspect: float) -> float:
    """The fraction of a view of ``aspect`` (its field of view as the page sets it,
    :func:`camera.fov_for_aspect`) in which the floor slab is seen: rays through a 60 × 40 grid."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = math.tan(math.radians(camera.fov_for_aspect(aspect)) / 2)
    x, y = np.meshgrid((np.arange(60) + 0.5) / 30 - 1, (np.arange(40) + 0.5) / 20 - 1)
    rays = forward + (x * half * aspect)[..., None] * right + (y * half)[..., None] * up
    down = rays[..., 2] < 0
    reach = -position[2] / np.where(down, rays[..., 2], -1.0)
    fx, fy = position[0] + reach * rays[..., 0], position[1] + reach * rays[..., 1]
    (x0, x1), (y0, y1) = FLOOR_SLAB
    return float((down & (fx >= x0) & (fx <= x1) & (fy >= y0) & (fy <= y1)).mean())


def _ballistic_throws() -> list[tuple[tuple[float, float], np.ndarray, np.ndarray, int,
                                      tuple[float, float]]]:
    """Throws at the nearest and the farthest target (2.4 and 4.0 m): the ball held for 0.5 s at
    a release point by the robot's hand (2.6 or 2.8 m up), then a ballistic flight at 60 frames
    a second to landings 0.6 m short to 0.6 m long and 0.25 m either side, rising 0.3 to 1.1 m/s
    at the release (the highest about 2.86 m, as the simulated throws). ``(target, times, ball,
    flight_start, landing)`` each."""
    throws = []
    for target_x in (2.4, 4.0):
        for land_x, land_y, z0, vz in itertools.product(
                np.linspace(target_x - 0.6, target_x + 0.6, 5), (-0.25, 0.25), (2.6, 2.8),
                (0.3, 0.7, 1.1)):
            flight = (vz + math.sqrt(vz * vz + 2 * 9.81 * z0)) / 9.81
            hold = np.arange(30) / 60
            s = np.linspace(0.0, flight, round(flight * 60) + 1)
            ball = np.vstack([np.tile((-0.1, 0.0, z0), (30, 1)),
                              np.column_stack([-0.1 + (land_x + 0.1) * s / flight,
                                               land_y * s / flight,
                                               z0 + vz * s - 9.81 * s * s / 2])])
            throws.append(((target_x, 0.0), np.concatenate([hold, 0.5 + s]), ball, 30,
                           (float(land_x), land_y)))
    return throws


def test_the_moving_camera_keeps_the_ball_in_view_at_every_frame_of_the_flight() -> None:
    """At least 44 px inside the 1138 × 518 px view (1366 × 768), over 120 throws at both
    targets, from the release to the landing; the look-at moves less than 25 cm a frame (the
    bounds below make no jumps: the blend alone moves it up to 21 cm)."""
    worst = []
    for target, times, ball, flight_start, landing in _ballistic_throws():
        positions, look_ats = camera.camera_path(times, ball, flight_start, target, landing)
        assert np.linalg.norm(np.diff(look_ats, axis=0), axis=1).max() < 0.25
        for i in range(flight_start, len(times)):
            (x, y), = _view_coordinates(tuple(positions[i]), tuple(look_ats[i]), [tuple(ball[i])])
            worst.append(min((1 - abs(x)) * 1138 / 2, (1 - abs(y)) * 518 / 2))
    assert len(worst) > 5000 and min(worst) >= 44, sorted(worst)[:5]


def test_the_moving_camera_keeps_floor_in_view_at_every_frame_of_the_flight() -> None:
    """The browser tests call a picture of the view complete when it shows the robot or the floor
    with the ball (tests/utils/view_pixels.py: floor on at least 8 % of it). The landing shot
    has no robot, so at every frame of the flight at least 12 % of the view is floor at the
    designed aspect, and 8.5 % on a phone held upright (a 375 × 560 px view: the taller view
    also shows the background in front of the slab), over 120 throws at both targets."""
    for aspect, least in ((camera.DESIGN_ASPECT, 0.12), (375 / 560, 0.085)):
        worst = []
        for target, times, ball, flight_start, landing in _ballistic_throws():
            positions, look_ats = camera.camera_path(times, ball, flight_start, target, landing)
            worst.append(min(_floor_fraction(positions[i], look_ats[i], aspect)
                             for i in range(flight_start, len(times))))
        assert len(worst) == 120 and min(worst) >= least, (aspect, sorted(worst)[:5])
