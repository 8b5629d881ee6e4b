"""A throw as a real robot's controller takes it: the joint trajectory of θ at a chosen rate,
its release time, held to the robot's limits, as a ROS 2 ``JointTrajectory``-shaped document or
CSV.

The robot bridge (``GET /api/robot/next``) and ``throwlab trajectory`` both go through
:class:`TrajectoryPlanner`: the DMP of the study's demonstration (fitted exactly as
:class:`study.thrower.Thrower` fits it, so at the configuration's ``dt`` the samples are the very
ones the thrower checked) rolled out at ``1 / rate`` and checked against ``[robot]``'s limits
(:class:`sim.limits.JointLimits`: positions, speeds and accelerations times the margin).

The document (:meth:`RobotTrajectory.to_message`)::

    {"joint_names": ["S1", ..., "W2"],
     "points": [{"positions": [7 rad], "velocities": [7 rad/s], "accelerations": [7 rad/s²],
                 "time_from_start": seconds}, ...],
     "release_time": seconds}

``joint_names`` and ``points`` are ``trajectory_msgs/msg/JointTrajectory``'s fields (its
``time_from_start`` a ``builtin_interfaces/Duration``: here seconds as a number); ``release_time``
is ThrowLab's: when the hand lets the ball go, seconds from the start.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.robot import JOINT_NAMES

if TYPE_CHECKING:
    from sim.limits import JointLimits
    from sim.results import Violation
    from study.config import StudyConfig
    from study.dmp import DMP


class UnsafeTrajectoryError(ValueError):
    """A trajectory that leaves the robot's limits: it is never handed out or written."""

    def __init__(self, violation: Violation) -> None:
        self.violation = violation
        super().__init__(f"outside the robot's limits: {violation}")


@dataclass(frozen=True, eq=False)
class RobotTrajectory:
    """Samples of one throw: times (T,) and (T, 7) positions, velocities, accelerations."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    release_time: float
    """When the hand lets go (s from the start)."""

    def to_message(self) -> dict[str, Any]:
        """The ``JointTrajectory``-shaped document (module doc), plain JSON types."""
        q, qd, qdd = (np.asarray(a).tolist() for a in (self.q, self.qd, self.qdd))
        return {
            "joint_names": list(JOINT_NAMES),
            "points": [{"positions": q[k], "velocities": qd[k], "accelerations": qdd[k],
                        "time_from_start": float(t)}
                       for k, t in enumerate(self.t.tolist())],
            "release_time": self.release_time,
        }

    def to_csv(self) -> str:
        """One row per sample: ``time_from_start``, the positions ``q_S1`` … ``q_W2`` (rad),
        velocities ``qd_*`` (rad/s), accelerations ``qdd_*`` (rad/s²), then ``released`` (1 from
        the first sample at or after the release) and ``release_time`` (s, on every row)."""
        header = ["time_from_start", *(f"{p}_{j}" for p in ("q", "qd", "qdd") for j in JOINT_NAMES),
                  "released", "release_time"]
        released = (self.t >= self.release_time).astype(float)
        table = np.column_stack([self.t, self.q, self.qd, self.qdd, released,
                                 np.full(self.t.shape, self.release_time)])
        out = io.StringIO()
        out.write(",".join(header) + "\n")
        np.savetxt(out, table, delimiter=",", fmt="%.17g")
        return out.getvalue()


class TrajectoryPlanner:
    """θ → the robot's trajectory for one study configuration (module doc)."""

    def __init__(self, config: StudyConfig) -> None:
        from study.dmp import DMP

        demo = config.demonstration()
        self.dmp: DMP = DMP.fit(demo.t, demo.q, n_kernels=config.dmp.n_kernels,
                                alpha_z=config.dmp.alpha_z, alpha_x=config.dmp.alpha_x)
        self.dt = float(config.throw.dt)
        """The controller's sample interval (``[throw] dt``)."""
        self.release_time = float(demo.release_time if config.throw.release_time is None
                                  else config.throw.release_time)
        self.limits: JointLimits = config.robot.limits()
        """The limits every trajectory must keep (``[robot]``)."""

    def plan(self, theta: ArrayLike, rate: float | None = None) -> RobotTrajectory:
        """The rollout of θ sampled at ``rate`` Hz (``[throw] dt`` if omitted), unchecked."""
        dt = self.dt if rate is None else 1.0 / float(rate)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"the rate must be a positive number of Hz, got {rate}")
        theta_ = np.asarray(theta, dtype=float)
        if theta_.shape != self.dmp.theta.shape:
            raise ValueError(f"θ must have {self.dmp.theta.size} values, got {theta_.size}")
        traj = self.dmp.operator(dt)(theta_)
        return RobotTrajectory(t=np.array(traj.t), q=np.array(traj.q), qd=np.array(traj.qd),
                               qdd=np.array(traj.qdd), release_time=self.release_time)

    def violation(self, trajectory: RobotTrajectory) -> Violation | None:
        """The first limit ``trajectory`` leaves, or ``None``."""
        return self.limits.first_violation(trajectory.t, trajectory.q, trajectory.qd,
                                           trajectory.qdd)

    def safe(self, theta: ArrayLike, rate: float | None = None) -> RobotTrajectory:
        """:meth:`plan`, refused unless within the limits, with strictly increasing time and
        the release inside it.

        Raises:
            UnsafeTrajectoryError: the trajectory leaves a limit (named in the message).
        """
        trajectory = self.plan(theta, rate)
        violation = self.violation(trajectory)
        if violation is not None:
            raise UnsafeTrajectoryError(violation)
        if not np.all(np.diff(trajectory.t) > 0):  # pragma: no cover - an arange grid
            raise ValueError("the trajectory's time does not increase strictly")
        if not trajectory.t[0] <= self.release_time <= trajectory.t[-1]:
            raise ValueError(f"the release time {self.release_time} s lies outside the "
                             f"trajectory (0 … {trajectory.t[-1]:.3f} s)")
        return trajectory


__all__ = ["RobotTrajectory", "TrajectoryPlanner", "UnsafeTrajectoryError"]
