"""The pixel rule for "the throw view is complete", for the browser tests of the 3D view: the
rule of ``web/static/view_pixels.js`` (the one copy, which the participant page's viewer and the
benchmark's probe load), run under Node on pictures the tests took.

A picture is shrunk to the rule's sample width here (Pillow, bilinear: the browser's canvas
shrinks its own way) and its RGBA bytes go to the module's ``count`` and ``complete``; many
pictures go to one Node process (:func:`censuses`).
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

PIXELS_JS = Path(__file__).resolve().parents[2] / "web" / "static" / "view_pixels.js"
SAMPLE_WIDTH = 240
"""The module's ``SAMPLE_WIDTH`` (a test checks that the two agree)."""

_JUDGE = r"""
const rule = require(process.argv[1]);
const chunks = [];
process.stdin.on("data", (c) => chunks.push(c));
process.stdin.on("end", () => {
  const buf = Buffer.concat(chunks);
  const out = [];
  for (let off = 0; off < buf.length;) {
    const n = buf.readUInt32LE(off);
    const c = rule.count(buf.subarray(off + 4, off + 4 + 4 * n));
    out.push([c.n, c.blue, c.floor, c.red, c.yellow, rule.complete(c)]);
    off += 4 + 4 * n;
  }
  process.stdout.write(JSON.stringify({ sampleWidth: rule.SAMPLE_WIDTH, pictures: out }));
});
"""


@dataclass(frozen=True)
class Census:
    """Pixel counts of one picture of the view (after shrinking it to SAMPLE_WIDTH), and the
    rule's verdict: the robot drawn, or the floor with the ball or the target."""

    pixels: int
    blue: int
    floor: int
    red: int
    yellow: int
    complete: bool


def _rgba(rgb: npt.NDArray[np.integer]) -> bytes:
    from PIL import Image

    h, w = rgb.shape[:2]
    picture = Image.fromarray(rgb.astype(np.uint8))
    if w > SAMPLE_WIDTH:
        picture = picture.resize((SAMPLE_WIDTH, max(1, round(h * SAMPLE_WIDTH / w))),
                                 Image.BILINEAR)
    data = picture.convert("RGBA").tobytes()
    return struct.pack("<I", len(data) // 4) + data


def run_rule(payload: bytes) -> dict[str, object]:
    """The module's answer for ``payload`` (pictures as length-prefixed RGBA)."""
    node = shutil.which("node")
    assert node, "Node runs the view's pixel rule (tests/run.sh installs npm, and with it node)"
    done = subprocess.run([node, "-e", _JUDGE, str(PIXELS_JS)], input=payload,
                          capture_output=True, check=True, timeout=60)
    answer: dict[str, object] = json.loads(done.stdout)
    return answer


def censuses(pictures: Sequence[npt.NDArray[np.integer]]) -> list[Census]:
    """Count robot-blue, floor-grey, target-red and ball-yellow pixels of (H, W, 3) pictures of
    the view and judge each, by ``web/static/view_pixels.js``."""
    if not pictures:
        return []
    answer = run_rule(b"".join(_rgba(p) for p in pictures))
    assert answer["sampleWidth"] == SAMPLE_WIDTH, "view_pixels.js changed its sample width"
    rows = answer["pictures"]
    assert isinstance(rows, list)
    return [Census(int(n), int(b), int(f), int(r), int(y), bool(ok))
            for n, b, f, r, y, ok in rows]


def census(rgb: npt.NDArray[np.integer]) -> Census:
    """:func:`censuses` of one picture."""
    return censuses([rgb])[0]
