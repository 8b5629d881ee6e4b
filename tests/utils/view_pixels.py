"""The pixel rule for "the throw view is complete", for the browser tests of the 3D view.

The camera opens every throw on an overview of the robot and moves to a landing shot of the target
during the flight (server/participants/camera.py; the robot is out of that shot). A picture of the
view is complete when it shows the robot (its blue joint housings), or the floor (light neutral
grey over a good part of the view) with the yellow ball or the red target disc. A blank view
(white, or the loading notice) has none of them; a half-built one (viser has placed the ball and
the marks but not yet the robot and the floor slab) has neither robot nor floor. The benchmark's
probe (``server/loadtest/view_probe.js``) applies the same rule.
``web/static/participant.viewer.js`` (``viewComplete``) brings the next throw to the front only
when its opening picture, the overview, shows both the robot and the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

BLUE_MIN_FRACTION = 0.0002
FLOOR_MIN_FRACTION = 0.08
TARGET_MIN_PIXELS = 8
"""Red pixels of the target disc in the landing shot (about 20 at SAMPLE_WIDTH, 0 in the
overview)."""
BALL_MIN_PIXELS = 2
"""Yellow pixels of the ball (a few at SAMPLE_WIDTH)."""
SAMPLE_WIDTH = 240


@dataclass(frozen=True)
class Census:
    """Pixel counts of one picture of the view (after shrinking it to SAMPLE_WIDTH)."""

    pixels: int
    blue: int
    floor: int
    red: int
    yellow: int

    @property
    def complete(self) -> bool:
        """The robot drawn, or the floor with the ball or the target."""
        robot = self.blue >= max(3, self.pixels * BLUE_MIN_FRACTION)
        landing_shot = (self.floor >= self.pixels * FLOOR_MIN_FRACTION
                        and (self.yellow >= BALL_MIN_PIXELS or self.red >= TARGET_MIN_PIXELS))
        return robot or landing_shot


def census(rgb: npt.NDArray[np.integer]) -> Census:
    """Count robot-blue, floor-grey, target-red and ball-yellow pixels of an (H, W, 3) picture
    of the view."""
    from PIL import Image

    h, w = rgb.shape[:2]
    if w > SAMPLE_WIDTH:
        small = Image.fromarray(rgb.astype(np.uint8)).resize(
            (SAMPLE_WIDTH, max(1, round(h * SAMPLE_WIDTH / w))), Image.BILINEAR)
        rgb = np.asarray(small)
    px = rgb.astype(int)
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    blue = (b > r + 40) & (b > g + 15)
    spread = px.max(axis=-1) - px.min(axis=-1)
    floor = ~blue & (r >= 190) & (r <= 245) & (spread <= 14)
    red = (r > 150) & (g < 110) & (b < 110)
    yellow = (r > 170) & (g > 150) & (b < 110)
    return Census(pixels=int(r.size), blue=int(blue.sum()), floor=int(floor.sum()),
                  red=int(red.sum()), yellow=int(yellow.sum()))
