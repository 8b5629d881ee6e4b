"""The reference robot bridge (``throwlab robot``): fetch the next throw, execute it, report.

It runs beside the robot's controller and talks to ThrowLab over the robot bridge API only
(``GET /api/robot/next``, ``POST /api/robot/throws/{id}/executed``, with
``THROWLAB_ROBOT_TOKEN``). The reference executes each throw in the headless PyBullet scene and
reports where the ball landed. **A lab replaces one function**, :func:`execute_in_pybullet`, with
one that sends the trajectory to its controller (e.g. as a ROS 2
``trajectory_msgs/msg/JointTrajectory``, see the README's "Running with a real robot"), opens the
gripper at ``release_time`` and returns the measured landing, or ``None`` without a camera:

    from server.participants.bridge import Bridge
    Bridge(url, token, execute=my_controller_call).run()

An executor that raises :class:`AbortThrow` (or any exception: a controller error) makes the
bridge report the throw aborted with the reason; the run then pauses until the experimenter
resumes it from the dashboard. A bridge that dies mid-throw reports nothing; its lease expires
(``[robot] lease_seconds``) and the next bridge gets the same throw.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np

log = logging.getLogger(__name__)

Landing = tuple[float, float]
Executor = Callable[[dict[str, Any]], Landing | None]
"""Executes one handed-out throw (the JSON of ``GET /api/robot/next``); returns the measured
landing (x, y) in m, or ``None`` if there is no measurement."""


class AbortThrow(Exception):
    """Raised by an executor that did not throw (e-stop, controller fault): the reason is
    reported and the run pauses."""


_SCENES: dict[str, Any] = {}


def execute_in_pybullet(job: dict[str, Any]) -> Landing | None:
    """The reference executor: the trajectory in the headless PyBullet scene (dynamic mode,
    motors tracking positions with the velocities as feed-forward), released at
    ``release_time``; returns where the ball came down.

    **Replace this function** to drive a real robot: ``job["trajectory"]`` holds ``joint_names``
    and ``points`` (``positions``, ``velocities``, ``accelerations``, ``time_from_start`` in
    seconds), already within the robot's limits with the study's margin, and ``release_time``.
    """
    from sim import ThrowScene

    traj = job["trajectory"]
    points = traj["points"]
    t = np.array([p["time_from_start"] for p in points], dtype=float)
    q = np.array([p["positions"] for p in points], dtype=float)
    qd = np.array([p["velocities"] for p in points], dtype=float)
    scene = _SCENES.get(job["scene"])
    if scene is None:
        scene = _SCENES[job["scene"]] = ThrowScene(job["scene"])
    result = scene.throw(t, q, qd=qd, release_time=float(traj["release_time"]),
                         target=tuple(job["target"]), mode="dynamic")
    if not result.feasible:
        raise AbortThrow(f"the scene refused the trajectory: {result.violation}")
    if result.landing is None:
        return None
    return float(result.landing[0]), float(result.landing[1])


class Bridge:
    """Fetch, execute, report, forever (or ``max_throws`` times).

    Args:
        url: the ThrowLab server, e.g. ``http://127.0.0.1:8000``.
        token: ``THROWLAB_ROBOT_TOKEN``.
        execute: runs one throw on the robot (:data:`Executor`); the reference simulates it.
        wait: seconds one long-poll waits for a throw.
    """

    def __init__(self, url: str, token: str, *, execute: Executor = execute_in_pybullet,
                 wait: float = 20.0) -> None:
        self.execute = execute
        self.wait = wait
        self.reported = 0
        """Throws reported so far (executed or aborted)."""
        self.http = httpx.Client(base_url=url.rstrip("/"),
                                 headers={"Authorization": f"Bearer {token}"},
                                 timeout=httpx.Timeout(10.0, read=wait + 15.0))

    def next_throw(self) -> dict[str, Any] | None:
        """The next throw handed to this bridge, or ``None`` when none came within ``wait``."""
        r = self.http.get("/api/robot/next", params={"wait": self.wait})
        if r.status_code == 204:
            return None
        if r.status_code != 200:
            raise RuntimeError(f"GET /api/robot/next: {r.status_code} {r.text}")
        job: dict[str, Any] = r.json()
        return job

    def run_one(self, job: dict[str, Any]) -> dict[str, Any]:
        """Execute one handed-out throw and report it; the server's answer."""
        body: dict[str, Any] = {"lease": job["lease"]}
        try:
            landing = self.execute(job)
        except Exception as exc:  # a controller's failure is an abort, never a silent retry
            log.warning("throw %s aborted: %s", job["throw_id"], exc)
            body["aborted"] = str(exc)[:500] or type(exc).__name__
        else:
            if landing is not None:
                body["landing"] = [float(landing[0]), float(landing[1])]
        r = self.http.post(f"/api/robot/throws/{job['throw_id']}/executed", json=body)
        if r.status_code != 200:
            raise RuntimeError(f"report of throw {job['throw_id']}: {r.status_code} {r.text}")
        out: dict[str, Any] = r.json()
        log.info("throw %s (iteration %s): %s %s", job["throw_id"], job["iteration"],
                 out["status"], body.get("landing", ""))
        return out

    def run(self, max_throws: int | None = None, retry_seconds: float = 1.0) -> int:
        """Serve throws until ``max_throws`` were reported (forever if ``None``); a network
        failure or an error answer is logged and retried after ``retry_seconds``. Returns the
        number of throws reported (also in :attr:`reported`, should the loop be interrupted)."""
        start = self.reported
        while max_throws is None or self.reported - start < max_throws:
            try:
                job = self.next_throw()
                if job is None:
                    continue
                self.run_one(job)
                self.reported += 1
            except (httpx.HTTPError, RuntimeError) as exc:
                log.warning("%s; retrying in %.1f s", exc, retry_seconds)
                time.sleep(retry_seconds)
        return self.reported - start

    def close(self) -> None:
        """Close the HTTP connection."""
        self.http.close()


__all__ = ["AbortThrow", "Bridge", "Executor", "execute_in_pybullet"]
