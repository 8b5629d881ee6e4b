"""The limits a trajectory must keep before it goes to a real robot: joint position, speed and
acceleration, each with a safety margin.

The scene's own check (:meth:`sim.ThrowScene.violations`) holds a simulated throw to the PA-10's
data-sheet position and speed limits. A trajectory handed to a real controller is held to more:
the same limits times a margin (``[robot] speed_margin``, 0.9 by default: 90 % of every limit)
and an acceleration limit as well (:data:`sim.robot.ACCELERATION_LIMITS` unless the lab gives its
own). :class:`JointLimits` checks one trajectory or a batch and names the first limit it leaves,
as the scene's check does (earliest sample first; at one sample position before velocity before
acceleration, then the lower joint).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.results import Violation
from sim.robot import ACCELERATION_LIMITS, JOINT_NAMES, POSITION_LIMITS, VELOCITY_LIMITS

_KINDS = ("position", "velocity", "acceleration")


@dataclass(frozen=True)
class JointLimits:
    """Symmetric per-joint limits ±position (rad), ±velocity (rad/s), ±acceleration (rad/s²)."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]

    @classmethod
    def pa10(cls, margin: float = 1.0,
             acceleration: tuple[float, ...] | None = None) -> JointLimits:
        """The PA-10-7C's limits (:mod:`sim.robot`) times ``margin`` (0 < margin ≤ 1); the
        acceleration limits :data:`~sim.robot.ACCELERATION_LIMITS` unless ``acceleration`` (7
        values, before the margin) is given."""
        if not 0.0 < margin <= 1.0:
            raise ValueError(f"the margin must lie in (0, 1], got {margin}")
        acc = ACCELERATION_LIMITS if acceleration is None else tuple(acceleration)
        if len(acc) != len(JOINT_NAMES):
            raise ValueError(f"{len(JOINT_NAMES)} acceleration limits needed, got {len(acc)}")
        return cls(position=tuple(margin * v for v in POSITION_LIMITS),
                   velocity=tuple(margin * v for v in VELOCITY_LIMITS),
                   acceleration=tuple(margin * float(v) for v in acc))

    def _stack(self) -> np.ndarray:
        return np.array([self.position, self.velocity, self.acceleration])  # (3, 7)

    def violations(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                   ) -> list[Violation | None]:
        """The first limit each of B trajectories leaves (``None``: within all of them).

        Args:
            t: (T,) times (s).
            q, qd, qdd: (B, T, 7) positions, velocities and accelerations.
        """
        x = np.stack([np.asarray(q), np.asarray(qd), np.asarray(qdd)], axis=2)  # (B, T, 3, 7)
        if x.ndim != 4 or x.shape[-1] != len(JOINT_NAMES) or x.shape[1] != len(t):
            raise ValueError(f"q, qd and qdd must have shape (B, {len(t)}, 7)")
        limits = self._stack()
        # NaN is outside every limit (a NaN never passes a comparison)
        bad = ~(np.abs(x) <= limits)
        out: list[Violation | None] = []
        for b in range(x.shape[0]):
            hits = np.argwhere(bad[b])  # rows (sample, kind, joint), in C order: the rule above
            if hits.size == 0:
                out.append(None)
                continue
            ti, k, j = (int(v) for v in hits[0])
            out.append(Violation(joint=JOINT_NAMES[j], joint_index=j, kind=_KINDS[k],
                                 time=float(t[ti]), value=float(x[b, ti, k, j]),
                                 limit=float(limits[k, j])))
        return out

    def first_violation(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray,
                        qdd: np.ndarray) -> Violation | None:
        """The first limit one trajectory ((T, 7) arrays) leaves, or ``None``."""
        return self.violations(t, np.asarray(q)[None], np.asarray(qd)[None],
                               np.asarray(qdd)[None])[0]


__all__ = ["JointLimits"]
