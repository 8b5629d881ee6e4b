// ThrowLab: the pixel rule for "the throw view is complete", the one copy. The participant page's
// viewer (participant.viewer.js) brings the next throw to the front only when its opening picture,
// the overview, is complete; the benchmark's probe (server/loadtest/view_probe.js) and the browser
// tests (tests/utils/view_pixels.py, which runs this file under Node on screenshots) judge every
// painted picture by it.
//
// The camera opens every throw on an overview of the robot and moves to a landing shot of the
// target during the flight (server/participants/camera.py; the robot is out of that shot). A
// picture is complete when it shows the robot (its blue joint housings), or the floor (light
// neutral grey over a good part of the view) with the yellow ball or the red target disc. A blank
// view (white, or the loading notice) has none of them; a half-built one (viser has placed the ball
// and the marks but not yet the robot and the floor slab) has neither robot nor floor.
"use strict";

(function (root) {
  const SAMPLE_WIDTH = 240; // a picture is judged on a copy this wide (px)
  const ROBOT_MIN_FRACTION = 0.0002; // blue pixels of the robot (at least 3)
  const FLOOR_MIN_FRACTION = 0.08; // floor-grey pixels
  const TARGET_MIN_PIXELS = 8; // red pixels of the target disc (about 20 in the landing shot)
  const BALL_MIN_PIXELS = 2; // yellow pixels of the ball (a few)

  // Robot-blue, floor-grey, target-red and ball-yellow pixels of RGBA data (4 bytes a pixel);
  // the four colours exclude one another.
  function count(px) {
    let blue = 0;
    let floor = 0;
    let red = 0;
    let yellow = 0;
    for (let i = 0; i < px.length; i += 4) {
      const r = px[i], g = px[i + 1], b = px[i + 2];
      if (b > r + 40 && b > g + 15) blue += 1;
      else if (r >= 190 && r <= 245 && Math.max(r, g, b) - Math.min(r, g, b) <= 14) floor += 1;
      else if (r > 150 && g < 110 && b < 110) red += 1;
      else if (r > 170 && g > 150 && b < 110) yellow += 1;
    }
    return { n: px.length / 4, blue, floor, red, yellow };
  }

  const robot = (c) => c.blue >= Math.max(3, c.n * ROBOT_MIN_FRACTION);
  const floor = (c) => c.floor >= c.n * FLOOR_MIN_FRACTION;

  // Complete: the robot drawn, or the floor with the ball or the target (any moment of a throw).
  function complete(c) {
    return robot(c) || (floor(c) && (c.yellow >= BALL_MIN_PIXELS || c.red >= TARGET_MIN_PIXELS));
  }

  // The overview complete: the robot and the floor drawn (the opening picture of a throw).
  function overviewComplete(c) {
    return robot(c) && floor(c);
  }

  // The counts of a document's 3D canvas (the largest: viser also has an empty 2D canvas for
  // labels), shrunk to SAMPLE_WIDTH; null before it has a size. Browser only.
  let sampler = null;
  function census(doc) {
    let canvas = null;
    for (const c of doc.querySelectorAll("canvas")) {
      if (!canvas || c.width * c.height > canvas.width * canvas.height) canvas = c;
    }
    if (!canvas || !canvas.width || !canvas.height) return null;
    const w = Math.min(SAMPLE_WIDTH, canvas.width);
    const h = Math.max(1, Math.round((canvas.height * w) / canvas.width));
    sampler = sampler || document.createElement("canvas");
    sampler.width = w;
    sampler.height = h;
    const ctx = sampler.getContext("2d", { willReadFrequently: true });
    ctx.clearRect(0, 0, w, h);
    ctx.drawImage(canvas, 0, 0, w, h);
    return count(ctx.getImageData(0, 0, w, h).data);
  }

  const api = { SAMPLE_WIDTH, count, complete, overviewComplete, census };
  if (typeof module === "object" && module.exports) module.exports = api;
  else root.throwlabViewPixels = api;
})(typeof globalThis === "object" ? globalThis : this);
