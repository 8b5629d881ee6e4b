"""The scene's limit check of trajectories, one or a batch at a time: the joint velocities every
physics mode sees (:func:`derivative`), and the first position or speed limit of the PA-10's data
sheet each trajectory leaves (:func:`first_violation`). :class:`sim.ThrowScene` reports a throw
that leaves them as infeasible instead of executing it; a real robot's stricter limits (margins,
acceleration) are :mod:`sim.limits`."""

from __future__ import annotations

from typing import Final

import numpy as np

from sim.results import Violation
from sim.robot import JOINT_NAMES, POSITION_LIMITS, VELOCITY_LIMITS

_POS_LIM: Final = np.asarray(POSITION_LIMITS)
_VEL_LIM: Final = np.asarray(VELOCITY_LIMITS)


def derivative(y: np.ndarray, t: np.ndarray, axis: int = 0) -> np.ndarray:
    """Finite-difference time derivative of samples y along ``axis`` (times t).

    Central differences inside, one-sided at the two ends (like ``np.gradient``); a fast path
    for uniform grids. Every mode uses this, so they see the same velocities.
    """
    y = np.asarray(y, dtype=float)
    dt = np.diff(t)
    if not np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        return np.gradient(y, t, axis=axis)
    h = float(t[-1] - t[0]) / (len(t) - 1)
    y = np.moveaxis(y, axis, 0)
    out = np.empty_like(y)
    np.subtract(y[2:], y[:-2], out=out[1:-1])
    out[1:-1] *= 0.5 / h
    out[0] = (y[1] - y[0]) / h
    out[-1] = (y[-1] - y[-2]) / h
    return np.moveaxis(out, 0, axis)


def first_violation(t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The first limit each trajectory of a batch leaves.

    Args:
        t: (T,) times.
        q: (B, T, 7) joint angles (rad).
        qd: (B, T, 7) joint velocities (rad/s).

    Returns:
        ``(joint, kind, time, value, limit)``, each (B,): joint index (−1 when within limits),
        kind ``"position"``/``"velocity"``/``""``, time (NaN when none), offending value, limit.
        Earliest in time first; at the same sample a position violation comes before a velocity
        one, then the lower joint index.
    """
    b, n, _ = q.shape
    joint = np.full(b, -1)
    kind = np.full(b, "", dtype=object)
    time = np.full(b, np.nan)
    value = np.full(b, np.nan)
    limit = np.full(b, np.nan)
    rows = np.flatnonzero(~within(q, qd))
    if rows.size == 0:
        return joint, kind, time, value, limit
    qb, qdb = q[rows], qd[rows]
    pos_bad = np.abs(qb) > _POS_LIM  # (R, T, 7)
    vel_bad = np.abs(qdb) > _VEL_LIM
    pos_at = pos_bad.any(axis=2)  # (R, T): some position limit left at this sample
    vel_at = vel_bad.any(axis=2)
    r = np.arange(rows.size)
    ti = np.argmax(pos_at | vel_at, axis=1)  # the first offending sample
    is_pos = pos_at[r, ti]  # a position violation comes first at the same sample
    j = np.where(is_pos, np.argmax(pos_bad[r, ti], axis=1), np.argmax(vel_bad[r, ti], axis=1))
    joint[rows] = j
    kind[rows] = np.where(is_pos, "position", "velocity")
    time[rows] = t[ti]
    value[rows] = np.where(is_pos, qb[r, ti, j], qdb[r, ti, j])
    limit[rows] = np.where(is_pos, _POS_LIM[j], _VEL_LIM[j])
    return joint, kind, time, value, limit


def within(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """(B,) whether each trajectory stays within the position and speed limits.

    The peak of |x| over time as max(max x, −min x): the same number as ``abs(x).max()`` (abs is
    exact) without a temporary of the whole batch.
    """
    peak_q = np.maximum(q.max(axis=1), -q.min(axis=1))
    peak_qd = np.maximum(qd.max(axis=1), -qd.min(axis=1))
    return np.asarray(~((peak_q > _POS_LIM) | (peak_qd > _VEL_LIM)).any(axis=1))


def violations(t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> list[Violation | None]:
    """:func:`first_violation` as one :class:`Violation` (or ``None``) per trajectory."""
    joint, kind, time, value, limit = first_violation(t, q, qd)
    return [None if j < 0 else Violation(joint=JOINT_NAMES[j], joint_index=int(j), kind=str(k),
                                         time=float(ti), value=float(v), limit=float(lim))
            for j, k, ti, v, lim in zip(joint.tolist(), kind, time, value, limit, strict=True)]


def candidates(t: np.ndarray, q: np.ndarray, qd: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, q, qd)`` of a batch to limit-check, shapes checked; ``qd`` from ``q`` if omitted."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim != 3 or q.shape[1:] != (t.shape[0], 7):
        raise ValueError(f"q must have shape (B, {t.shape[0]}, 7), got {q.shape}")
    if qd is None:
        return t, q, derivative(q, t, axis=1)
    if np.shape(qd) != q.shape:
        raise ValueError(f"qd must have shape {q.shape}, got {np.shape(qd)}")
    return t, q, np.asarray(qd, dtype=float)


__all__ = ["candidates", "derivative", "first_violation", "violations", "within"]
