"""The pixel rule for "the throw view is complete", for the browser tests of the 3D view.

A picture of the view is complete when it shows the robot (its blue joint housings) and the floor
(light neutral grey over a good part of the view). A blank view (white, or the loading notice)
has neither; a half-built one (viser has placed the ball and the marks but not yet the robot and
the floor slab) lacks both. The same rule, on the same thresholds, is in
``web/static/participant.viewer.js`` (``viewComplete``: when the next throw may come to the
front) and in the benchmark's probe (``server/loadtest/view_probe.js``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

BLUE_MIN_FRACTION = 0.0002
FLOOR_MIN_FRACTION = 0.08
SAMPLE_WIDTH = 240


@dataclass(frozen=True)
class Census:
    """Pixel counts of one picture of the view (after shrinking it to SAMPLE_WIDTH)."""

    pixels: int
    blue: int
    floor: int

    @property
    def complete(self) -> bool:
        """Robot and floor drawn."""
        return (self.blue >= max(3, self.pixels * BLUE_MIN_FRACTION)
                and self.floor >= self.pixels * FLOOR_MIN_FRACTION)


def census(rgb: npt.NDArray[np.integer]) -> Census:
    """Count robot-blue and floor-grey pixels of an (H, W, 3) picture of the view."""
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
    return Census(pixels=int(r.size), blue=int(blue.sum()), floor=int(floor.sum()))
