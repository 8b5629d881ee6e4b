"""What the 3D view frames, checked on screenshots of the real participant page in headless
Chromium (issue 15): the target's width and the empty background at 1366 × 768 at the nearest and
the farthest target, the whole arm through the wind-up at 375 × 812 upright, and the top-down
inset of the landing (``[view] landing_inset``): shown once the ball has landed, where the landing
is relative to the target, absent when the study does not ask for it.

Time in the page runs on Playwright's clock (paused, advanced 50 ms at a time), so the viewer's
playback is sampled at fixed steps however slowly software WebGL draws. With
``THROWLAB_UPDATE_SCREENSHOT=1`` the screenshots are written to ``docs/view/`` (the README's).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from server.core.studyconfig import default_config_toml
from server.participants import camera
from server.participants.recording import LEAD_IN_SECONDS
from study.config import parse_config
from tests.utils.browser import ROOT, LiveServer, study_server

pytestmark = [pytest.mark.browser, pytest.mark.slow]

STEP_MS = 50
MAX_STEPS = 1200  # 60 s of page time: a throw plays in about 3 s
FRAMED = "framed"  # the nearest, the farthest and a middle target; the inset on
PLAIN = "plain"  # the default [view]: no inset
FIXED = "fixed"  # [view] camera = "fixed"
FRAMED_DISTANCES = (2.4, 4.0, 3.1)
SHOTS = ROOT / "docs" / "view" if os.environ.get("THROWLAB_UPDATE_SCREENSHOT") else None


def _toml(distances: tuple[float, ...], inset: bool, view_camera: str = "follow") -> str:
    toml = default_config_toml()
    replacements = [
        (r"(?m)^conditions\s*=.*$", 'conditions = ["unsigned"]'),
        (r"(?m)^max_iterations\s*=.*$", "max_iterations = 3"),
        (r"(?m)^distances\s*=.*$", f"distances = {list(distances)}"),
        (r"(?m)^landing_inset\s*=.*$", f"landing_inset = {'true' if inset else 'false'}"),
        (r"(?m)^camera\s*=.*$", f'camera = "{view_camera}"'),
        # a base learner seed: the same first throws every time, one of them beyond the inset
        (r"(?m)^\[power\]$", "[power]\nseed = 3"),
    ]
    for pattern, text in replacements:
        toml, n = re.subn(pattern, text, toml)
        assert n == 1, pattern
    return toml


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with study_server(tmp_path_factory.mktemp("data"), {
        FRAMED: ("Framing", _toml(FRAMED_DISTANCES, inset=True)),
        PLAIN: ("Framing", _toml((2.4,), inset=False)),
        FIXED: ("Framing", _toml((2.4, 4.0), inset=False, view_camera="fixed")),
    }) as live:
        yield live


class Session:
    """One participant's page on a paused clock, at the rating phase."""

    def __init__(self, browser: Any, server: LiveServer, slug: str, viewport: dict[str, int],
                 *, phone: bool = False) -> None:
        token = httpx.post(f"{server.url}/api/studies/{slug}/participants", json={}).json()["token"]
        httpx.post(f"{server.url}/api/participants/{token}/consent").raise_for_status()
        self.context = browser.new_context(viewport=viewport, is_mobile=phone, has_touch=phone)
        self.context.set_default_timeout(120_000)  # software WebGL on a loaded machine
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda exc: self.errors.append(str(exc)))
        self.page.clock.install(time=1_000_000)
        self.page.clock.pause_at(1_000_100)
        self.page.goto(f"{server.url}/p/{token}")
        self.until(lambda: self.page.locator("#instructions-button").is_visible())
        self.page.locator("#instructions-button").click()
        self.until(lambda: self.playback_time() is not None)
        self.state = self.page.evaluate("() => window.throwlab.state")
        self.throw = self.state["throw"]
        self.landing_time = None  # playback time of the landing, once the view is playing

    def until(self, done: Any) -> None:
        for _ in range(MAX_STEPS):
            if done():
                return
            self.page.clock.run_for(STEP_MS)
        raise AssertionError("the page did not get there in time")

    def wait_rateable(self) -> None:
        """Advance until the throw has played and the rating buttons are on."""
        buttons = self.page.locator("#label-buttons button:not([disabled])")
        self.until(lambda: buttons.count() > 0)

    def step(self) -> None:
        self.page.clock.run_for(STEP_MS)

    def playback_time(self) -> float | None:
        """The viewer's playback time (its player's clock), None before the recording plays."""
        frame = self.page.locator("iframe.viewer-frame.front")
        if frame.count() == 0:
            return None
        clock = frame.first.evaluate(
            "(f) => f.contentWindow.throwlabPlayer ? f.contentWindow.throwlabPlayer.clock() : null")
        if not clock or clock["max"] <= 0:
            return None
        self.landing_time = float(clock["max"]) - 60.0
        return float(clock["now"])

    def view(self, name: str | None = None) -> np.ndarray:
        """A screenshot of the 3D view (RGB, ints), the inset masked out (as background)."""
        box = self.page.locator("iframe.viewer-frame.front").bounding_box()
        assert box is not None
        png = self.page.screenshot(clip=box)
        if SHOTS is not None and name:
            SHOTS.mkdir(parents=True, exist_ok=True)
            self.page.screenshot(path=str(SHOTS / f"{name}.png"))
        from io import BytesIO

        from PIL import Image

        img = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)
        inset = self.page.locator("#landing-inset")
        if inset.count() and inset.is_visible():
            ib = inset.bounding_box()
            assert ib is not None
            x0, y0 = int(ib["x"] - box["x"]), int(ib["y"] - box["y"])
            img[max(0, y0):y0 + int(ib["height"]) + 1, max(0, x0):x0 + int(ib["width"]) + 1] = 255
        return img

    def close(self) -> None:
        assert not self.errors, self.errors
        self.context.close()


def _red(img: np.ndarray) -> np.ndarray:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 150) & (g < 110) & (b < 110)


def _background(img: np.ndarray) -> np.ndarray:
    return (img > 246).all(axis=-1)


def test_the_rating_view_shows_the_target_large_and_little_empty_sky(server: LiveServer,
                                                                      browser: Any) -> None:
    """At 1366 × 768, while the participant rates: the target at least 30 px wide at the nearest
    and the farthest target, empty background at most a third of the view."""
    seen = {}
    for _ in FRAMED_DISTANCES:
        s = Session(browser, server, FRAMED, {"width": 1366, "height": 768})
        target = s.throw["target"][0]
        s.wait_rateable()
        img = s.view(f"after-1366x768-target-{target:.1f}" if target != 3.1 else None)
        red = _red(img)
        cols = np.nonzero(red.any(axis=0))[0]
        width = int(cols.max() - cols.min() + 1) if cols.size else 0
        sky = float(_background(img).mean())
        seen[target] = (width, round(sky, 3))
        if target in (2.4, 4.0):
            assert width >= 30, f"target {target} m is {width} px wide"
            assert sky <= 1 / 3, f"target {target} m: {sky:.0%} of the view is empty"
        s.close()
    assert sorted(seen) == sorted(FRAMED_DISTANCES), seen
    print("target width (px), empty share at 1366x768:", seen)


def _arm_pixels(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The PA-10's blue joint housings, and its tip: the orange cup and the yellow ball."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (b > r + 40) & (b > g + 15)
    tip = (r > 170) & (g > 60) & (b < 110) & (r > b + 90)
    return blue, tip


def test_the_whole_arm_stays_in_view_through_the_wind_up_on_a_phone(server: LiveServer,
                                                                     browser: Any) -> None:
    """At 375 × 812 upright, every 50 ms from the start to the release: the joints and the tip
    of the arm are drawn and none of them touches the edge of the view."""
    release = parse_config(_toml((2.4,), inset=False)).demonstration().release_time
    s = Session(browser, server, PLAIN, {"width": 375, "height": 812}, phone=True)
    front = s.page.locator("iframe.viewer-frame.front")
    box = front.bounding_box()
    assert box is not None and box["width"] < box["height"] * camera.DESIGN_ASPECT
    assert "initialCameraFov=" in (front.get_attribute("src") or "")
    samples, blank, blues, shot = 0, 0, [], False
    while (now := s.playback_time()) is not None and now <= LEAD_IN_SECONDS + release:
        img = s.view(None if shot or now < 1.0 else "after-375x812-wind-up")
        shot = shot or now >= 1.0
        blue, tip = _arm_pixels(img)
        if not samples and (blue.sum() <= 20 or tip.sum() <= 3):
            # The scene is not drawn yet (the viewer draws the floor before the robot's meshes
            # are decoded): the checks start at the first picture with the robot. An arm out of
            # view from the start leaves no samples, and fails below.
            blank += 1
        else:
            assert blue.sum() > 20 and tip.sum() > 3, f"t = {now:.2f} s: arm not drawn"
            h, w = blue.shape
            for name, mask in (("joints", blue), ("tip", tip)):
                ys, xs = np.nonzero(mask)
                margin = min(xs.min(), w - 1 - xs.max(), ys.min(), h - 1 - ys.max())
                assert margin >= 3, f"t = {now:.2f} s: the arm's {name} at the edge of the view"
            blues.append(int(blue.sum()))
            samples += 1
        s.step()
    # A joint wholly out of view would drop its blue from the count.
    window = (LEAD_IN_SECONDS + release) / (STEP_MS / 1000)
    assert samples >= 0.7 * window, (samples, blank)  # most of the wind-up was checked
    assert min(blues) >= 0.6 * max(blues), blues
    # No inset where the study does not ask for one, not even after the landing.
    assert s.page.locator("#landing-inset").count() == 0
    assert "landing_inset.js" not in s.page.content()
    s.wait_rateable()
    s.view("after-375x812-landing")
    assert s.page.locator("#landing-inset").count() == 0
    # The page's rule for the field of view is the server's (camera.fov_for_aspect).
    for aspect in (0.5, 1.0, camera.DESIGN_ASPECT, 3.0):
        fov = s.page.evaluate("(a) => window.throwlabViewCamera.fovRadians(a)", aspect)
        assert fov == pytest.approx(math.radians(camera.fov_for_aspect(aspect)), rel=1e-9)
    s.close()


def test_the_fixed_camera_shows_the_robot_and_the_target_together_all_through(
        server: LiveServer, browser: Any) -> None:
    """``[view] camera = "fixed"`` at 1366 × 768, the nearest or the farthest target: in the
    wind-up and while the participant rates, the arm's joints and the red target are in the same
    picture, away from its edges (the default camera's landing shot leaves the robot out), and
    the target is small: about 12 px wide."""
    s = Session(browser, server, FIXED, {"width": 1366, "height": 768})
    target = s.throw["target"][0]
    assert target in (2.4, 4.0)
    s.until(lambda: (s.playback_time() or 0.0) >= 1.0)
    widths = []
    for name in ("fixed-1366x768-wind-up", f"fixed-1366x768-target-{target:.1f}"):
        if "target" in name:
            s.wait_rateable()
        img = s.view(name)
        blue, _ = _arm_pixels(img)
        red = _red(img)
        assert blue.sum() > 20 and red.sum() > 10, (name, int(blue.sum()), int(red.sum()))
        h, w = red.shape
        for mask in (blue, red):
            ys, xs = np.nonzero(mask)
            assert min(xs.min(), w - 1 - xs.max(), ys.min(), h - 1 - ys.max()) >= 3, name
        # The target's width: the red on the floor, the lower part of the picture (the arm's
        # orange cup, up in the air, passes the red test too).
        cols = np.nonzero(red[int(0.6 * h):].any(axis=0))[0]
        widths.append(int(cols.max() - cols.min() + 1))
    assert all(8 <= width < 30 for width in widths), widths
    print(f"fixed camera, target {target} m: target width (px) in the wind-up, at the rating:",
          widths)
    s.close()


def test_the_inset_shows_the_landing_relative_to_the_target_once_the_ball_has_landed(
        server: LiveServer, browser: Any) -> None:
    """Hidden until the playback reaches the landing, then the cross sits where the landing is
    relative to the target (to the centimetre), or, beyond the picture, an arrowhead at its edge
    points the way the ball went."""
    checked = set()
    for _ in FRAMED_DISTANCES:
        s = Session(browser, server, FRAMED, {"width": 1366, "height": 768})
        inset = s.page.locator("#landing-inset")
        assert inset.count() == 1
        while (now := s.playback_time()) is not None and s.landing_time is not None \
                and now < s.landing_time - 0.05:
            assert inset.is_hidden(), f"inset shown at t = {now:.2f} s, before the landing"
            s.step()
        s.wait_rateable()
        assert inset.is_visible()
        state = s.page.evaluate("() => window.throwlab.state")
        landing, target = state["throw"]["landing"], state["throw"]["target"]
        svg = inset.locator("svg")
        view_box = [float(v) for v in (svg.get_attribute("viewBox") or "").split()]
        sb = svg.bounding_box()
        assert sb is not None
        px_per_m = sb["width"] / view_box[2]
        assert sb["height"] / view_box[3] == pytest.approx(px_per_m, rel=0.02)  # not stretched

        def centre(locator: Any) -> tuple[float, float]:
            b = locator.bounding_box()
            return b["x"] + b["width"] / 2, b["y"] + b["height"] / 2

        tx, ty = centre(inset.locator(".inset-target"))
        disc = inset.locator(".inset-target").bounding_box()
        assert disc["width"] == pytest.approx(2 * state["throw"]["target_radius"] * px_per_m,
                                              abs=1.5)  # with its thin white outline
        mark = inset.locator(".inset-landing")
        mx, my = centre(mark)
        dx, dy = landing[0] - target[0], landing[1] - target[1]
        half_along = view_box[2] / 2
        beyond = "inset-beyond" in (mark.get_attribute("class") or "")
        if abs(dx) < half_along - 0.1:
            assert not beyond, (landing, target)
        if abs(dx) > half_along:
            assert beyond, (landing, target)
        if not beyond:
            assert (mx - tx) / px_per_m == pytest.approx(dx, abs=0.01)
            assert (ty - my) / px_per_m == pytest.approx(dy, abs=0.01)  # up = +y
        else:
            assert np.sign(mx - tx) == np.sign(dx) and abs(mx - tx) > 0.5 * half_along * px_per_m
        checked.add("beyond" if beyond else "inside")
        if target[0] == 3.1 and SHOTS is not None:
            s.page.screenshot(path=str(SHOTS / "after-1366x768-inset.png"))
        s.close()
    assert checked == {"inside", "beyond"}, checked
