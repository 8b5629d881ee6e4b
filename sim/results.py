"""Result types of a throw (small frozen dataclasses of numpy arrays and floats)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.modes import PhysicsMode


@dataclass(frozen=True)
class Violation:
    """The first place where a trajectory leaves the robot's limits.

    Attributes:
        joint: joint name, ``"S1"`` ... ``"W2"``.
        joint_index: its index 0..6 in the (T, 7) trajectory.
        kind: ``"position"`` (joint range), ``"velocity"`` (joint speed limit) or
            ``"acceleration"`` (the robot limits of :mod:`sim.limits` only).
        time: trajectory time (s) of the first offending sample.
        value: the offending joint angle (rad) or velocity (rad/s).
        limit: the limit it exceeds in magnitude (rad, rad/s or rad/s²).
    """

    joint: str
    joint_index: int
    kind: str
    time: float
    value: float
    limit: float

    def __str__(self) -> str:
        unit = {"position": "rad", "velocity": "rad/s"}.get(self.kind, "rad/s²")
        return (f"joint {self.joint} {self.kind} {self.value:+.4f} {unit} beyond ±{self.limit:.4f}"
                f" {unit} at t = {self.time:.4f} s")


@dataclass(frozen=True)
class Frames:
    """What the 3D view animates, sampled at the display rate.

    Attributes:
        times: frame times (s), shape (F,), on the trajectory's clock; the last frame is the
            landing instant.
        joint_angles: joint angles (rad), shape (F, 7). Until the release these are the simulated
            (``dynamic``) or commanded (``kinematic``) angles; after it the arm no longer matters
            to the ball and the frames show the commanded follow-through, holding the last pose
            once the trajectory ends.
        ball_positions: ball centre in the world frame (m), shape (F, 3).
        ball_held: shape (F,), True while the ball is still in the hand.
        fps: the display rate (frames per second).
    """

    times: np.ndarray
    joint_angles: np.ndarray
    ball_positions: np.ndarray
    ball_held: np.ndarray
    fps: float

    def __len__(self) -> int:
        return int(self.times.shape[0])


@dataclass(frozen=True)
class ThrowResult:
    """The outcome of one throw.

    Attributes:
        mode: ``"dynamic"`` or ``"kinematic"``.
        feasible: False when the trajectory leaves the joint position or velocity limits; such a
            throw is not executed (no release, no landing) and ``violation`` says where.
        violation: None, or the first limit left.
        target: target centre (x, y) in m.
        release_time: the release time (s) on the trajectory's clock.
        release_position: ball centre at the release, world frame (m), shape (3,); None if
            infeasible.
        release_velocity: ball velocity at the release, world frame (m/s), shape (3,); None if
            infeasible.
        landing: (x, y) where the ball's centre crosses the target plane on its way down (m);
            None if infeasible or if the ball never comes down through the plane.
        signed_error: landing error along the unit vector base→target (m), positive = long.
        lateral_error: landing error across it (m), positive = left seen from the robot.
        flight_time: time (s) from the release to the landing.
        frames: the animation of the throw.
        tracking_error: largest |q − q_commanded| (rad) over the joints until the release
            (``dynamic``; 0 for ``kinematic``).
        max_torque_ratio: largest |τ| / τ_limit the controller asked for until the release
            (``dynamic``; None for ``kinematic``). Above 1 a motor saturated: it delivered only
            its peak torque, the arm fell behind the trajectory (see ``tracking_error``) and the
            throw differs from the kinematic one.
        steps: number of ``stepSimulation`` calls the throw took (0 for ``kinematic``).
    """

    mode: PhysicsMode
    feasible: bool
    violation: Violation | None
    target: np.ndarray
    release_time: float
    release_position: np.ndarray | None
    release_velocity: np.ndarray | None
    landing: np.ndarray | None
    signed_error: float | None
    lateral_error: float | None
    flight_time: float | None
    frames: Frames
    tracking_error: float = 0.0
    max_torque_ratio: float | None = None
    steps: int = 0

    @property
    def distance(self) -> float | None:
        """Distance (m) from the landing point to the target centre, or None."""
        if self.landing is None:
            return None
        return float(np.hypot(*(self.landing - self.target)))


@dataclass(frozen=True)
class BatchResult:
    """The outcomes of B throws as arrays (:meth:`sim.ThrowScene.throw_batch`).

    Infeasible throws (and throws that never come down through the target plane) have NaN in
    every float field except ``violation_time``, which is NaN for the feasible ones.

    Attributes:
        mode: ``"kinematic"`` or ``"dynamic"``.
        feasible: (B,) bool.
        violation_joint: (B,) int, index of the joint of the first violation, −1 if none.
        violation_kind: (B,) str, ``"position"``, ``"velocity"`` or ``""``.
        violation_time: (B,) float, time (s) of the first violation.
        targets: (B, 2) target centres (m).
        release_position: (B, 3) ball centre at release (m).
        release_velocity: (B, 3) ball velocity at release (m/s).
        landing: (B, 2) landing points (m).
        signed_error: (B,) along base→target (m), positive = long.
        lateral_error: (B,) across it (m).
        flight_time: (B,) s.
    """

    mode: PhysicsMode
    feasible: np.ndarray
    violation_joint: np.ndarray
    violation_kind: np.ndarray
    violation_time: np.ndarray
    targets: np.ndarray
    release_position: np.ndarray
    release_velocity: np.ndarray
    landing: np.ndarray
    signed_error: np.ndarray
    lateral_error: np.ndarray
    flight_time: np.ndarray

    def __len__(self) -> int:
        return int(self.feasible.shape[0])
