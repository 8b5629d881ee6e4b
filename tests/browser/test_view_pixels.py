"""The pixel rule of the view tests tells a complete picture from a blank or half-built one
(on the before/after screenshots in docs/view/ and on made-up pictures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.utils.view_pixels import census

DOCS = Path(__file__).resolve().parents[2] / "docs" / "view"
VIEW_1366 = (slice(66, 582), slice(115, 1251))  # the view box of the throw page at 1366×768


def _view(name: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(DOCS / name).convert("RGB"))[VIEW_1366]


def test_a_drawn_throw_is_complete_and_the_loading_notice_is_not() -> None:
    drawn = census(_view("after-desktop-rating.png"))
    assert drawn.complete and drawn.blue > 10 and drawn.floor > 0.2 * drawn.pixels
    loading = census(_view("before-desktop-after-click.png"))  # "Loading the throw…" on white
    assert not loading.complete and loading.blue == 0 and loading.floor < 0.01 * loading.pixels


def test_half_built_pictures_are_not_complete() -> None:
    view = _view("after-desktop-rating.png").copy()
    no_robot = view.copy()
    robot = (no_robot[..., 2].astype(int) > no_robot[..., 0].astype(int) + 40)
    grey = (np.ptp(view.astype(int), axis=-1) <= 14) & (view[..., 0] >= 190) & (view[..., 0] <= 245)
    no_robot[robot | grey] = 255  # the robot's joints and the floor slab gone: ball and marks only
    assert not census(no_robot).complete
    assert not census(np.full((300, 500, 3), 255, np.uint8)).complete  # white


def test_the_landing_shot_is_complete_by_its_target_ball_and_floor() -> None:
    landing = census(_view("after-1366x768-target-2.4.png"))  # the robot is out of this shot
    assert landing.blue == 0 and landing.red >= 12 and landing.complete
    no_target = _view("after-1366x768-target-2.4.png").copy()
    px = no_target.astype(int)
    no_target[(px[..., 0] > 150) & (px[..., 1] < 110) & (px[..., 2] < 110)] = 255  # the target
    no_target[(px[..., 0] > 170) & (px[..., 1] > 150) & (px[..., 2] < 110)] = 255  # the ball
    assert not census(no_target).complete  # floor alone: no robot, ball or target drawn
