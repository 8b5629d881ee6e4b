"""Kinematic throws of many θ at once, bit for bit the operator's rollouts thrown by the scene.

A kinematic throw of θ is its DMP rollout (:class:`study.dmp.RolloutOperator`: positions and
velocities at every sample), the scene's limit check of the whole rollout, the joint state
interpolated at the release and the closed-form flight (:meth:`sim.ThrowScene.throw_batch`).
The landing depends on the rollout's bits at four samples only (q and q̇ at the two samples
around the release); of the rest only the limit check's yes or no. :class:`KinematicThrows`
computes the same landings with much less work:

- **The limit check is decided from a cheaper product.** A joint keeps its limits when the
  peak of |q| and of |q̇| over time is within them. Any product of the same parameters and
  responses is within a rigorous bound of the operator's (a floating-point sum of K + 2 terms,
  in whatever order, is within γ Σ|p_k M_kt| of the exact sum, γ = (K + 2)u/(1 − (K + 2)u)
  with u the unit round-off, Higham, *Accuracy and Stability of Numerical Algorithms*, §3.1),
  so a peak farther than the two products' bounds from its limit decides the check as the
  operator's rollout would; a peak within them (never seen in practice) is checked on the
  operator's own product. The cheap product is in single precision (u = 2⁻²⁴, still a bound
  of about 10⁻⁶ of the peak, where the limits are percent away; twice the speed), on a
  C-ordered copy of the response matrix (the operator's is Fortran ordered, which this BLAS
  multiplies at about half the speed), in stacks of a few rows (one product of many rows would
  run on several BLAS threads, which costs more CPU than it saves).
- **Positions are checked on every** :data:`POSITION_STRIDE` **th sample.** Their peaks stay far
  below the limits (under half of them for the shipped demonstration and σ, where the speeds
  come within percent of theirs). Between two checked samples a position moves by at most
  Σ_k |p_k| D_k, D_k the most a unit parameter's response moves from its nearest checked
  sample, so the checked peak plus that bound (and the products' bounds) keeps the limit or
  the joint goes to the operator's product. The speeds are checked on every sample.
- **Joints that do not vary are not checked again.** PoWER explores only the joints with a
  non-zero σ (the shipped σ_w explores three of seven), so every proposal θ_m + σε carries its
  mean's parameters on the others, bit for bit, and a chunk's trials start from one
  demonstration. A joint whose parameters are one value in every row of a batch has its check
  remembered for that value (a joint's check depends on its own parameters only).
- **The four release samples come from the operator's own response matrix**, multiplied on
  windows of its columns around the release samples. That gives the full product's bits when
  the BLAS computes each element of a product the same way wherever it sits; it is checked
  once per object against the full product on random parameters
  (:func:`_exact_windows`, widened to whole blocks where the BLAS's narrow products differ),
  and without it every θ takes the operator's full product.
- The release state is interpolated as ``throw_batch`` interpolates it and the landing comes
  from the scene's own :meth:`~sim.ThrowScene.release_landing`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sim.robot import POSITION_LIMITS, VELOCITY_LIMITS

if TYPE_CHECKING:
    from sim import ThrowScene
    from study.dmp import RolloutOperator

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IndexArray = NDArray[np.intp]

_POSITION_LIMIT = np.asarray(POSITION_LIMITS)
_VELOCITY_LIMIT = np.asarray(VELOCITY_LIMITS)
_UNIT_ROUNDOFF = 2.0**-53
_SINGLE_ROUNDOFF = 2.0**-24
_STACK_ROWS = 8
"""Rows per product of the single-precision check (small enough for one BLAS thread)."""

POSITION_STRIDE = 8
"""Positions are first checked on every this many samples (and the last): module doc."""


class KinematicThrows:
    """Kinematic throws of B θ at once, bit for bit ``scene.throw_batch`` of ``operator(θ)``.

    Args:
        operator: the DMP's rollout on the throw's time grid.
        scene: the scene whose limits, release state and flight are used.
        release_time: when the hand lets go (s); checked by the scene.
    """

    def __init__(self, operator: RolloutOperator, scene: ThrowScene,
                 release_time: float) -> None:
        t = operator.t
        n = len(t)
        n_joints = operator.layout.n_joints
        # the scene's own check of the release time (a clear error when it is outside the grid)
        rest = np.zeros((1, n, n_joints))
        scene.throw_batch(t, rest, release_time=release_time, mode="kinematic", qd=rest)
        self.layout = operator.layout
        self.scene = scene
        self._n = n
        self._columns = operator.matrix[:, : 2 * n]  # exactly what the operator multiplies by
        positions, velocities = self._columns[:, :n], self._columns[:, n:]
        checked = np.unique(np.append(np.arange(0, n, POSITION_STRIDE), n - 1))
        cheap = np.concatenate([positions[:, checked], velocities], axis=1).astype(np.float32)
        # the responses' far tails are subnormal numbers, on which this CPU multiplies at a
        # tenth of its speed: flushed to zero (an error of at most 2⁻¹²⁶ |p_k| per term)
        cheap[np.abs(cheap) < np.finfo(np.float32).tiny] = 0.0
        self._cheap = np.ascontiguousarray(cheap)
        self._parts = np.array([0, checked.size])  # where the cheap product's velocities start
        terms = self._columns.shape[0]
        # |error| of each product ≤ γ Σ_k |p_k| max_t |M_kt| (the single-precision one also
        # rounds p and M: two more terms), the sum doubled for the rounding of the bound itself;
        # per parameter, for the positions and for the velocities
        gamma = (terms * _UNIT_ROUNDOFF / (1.0 - terms * _UNIT_ROUNDOFF)
                 + (terms + 2) * _SINGLE_ROUNDOFF / (1.0 - (terms + 2) * _SINGLE_ROUNDOFF))
        response = np.abs(self._columns)
        error = 2.0 * gamma * np.stack([response[:, :n].max(axis=1), response[:, n:].max(axis=1)],
                                       axis=1)
        # how far a position moves from its nearest checked sample, per unit parameter (the
        # factor covers the rounding of this and of the bound's product)
        nearest = checked[np.abs(np.arange(n)[:, None] - checked[None, :]).argmin(axis=1)]
        drift = (1.0 + 2.0**-30) * np.abs(positions - positions[:, nearest]).max(axis=1)
        # below 2⁻¹²⁶ (the flushed responses, single-precision parameters and products) the
        # errors are absolute: at most 2⁻¹²⁶ (1 + max |M|) per term and per |p_k|, doubled
        self._floor = 2.0 * float(np.finfo(np.float32).tiny) * (1.0 + response.max()) * terms
        # Σ_k |p_k| × these: how far above the cheap peaks (positions, speeds) the rollout's
        # peaks can be, and how far below
        self._margins = np.concatenate([error + np.stack([drift, 0.0 * drift], axis=1), error],
                                       axis=1) + self._floor / terms
        self._limits = np.stack([_POSITION_LIMIT, _VELOCITY_LIMIT], axis=1)
        # each joint's weights, goal and start in θ, as the operator stacks them
        w, g, y0 = self.layout.unpack(np.arange(self.layout.size, dtype=float))
        self._index = np.concatenate([w, g[:, None], y0[:, None]], axis=1).astype(np.intp)
        # the two samples around the release and the weight, as throw_batch interpolates
        tr = np.asarray(release_time, dtype=float)
        i = int(np.clip(np.searchsorted(t, tr, side="right") - 1, 0, n - 2))
        self._weight = (tr - t[i]) / (t[i + 1] - t[i])
        self._release_columns = np.array([i, i + 1, n + i, n + i + 1])
        windows = _exact_windows(self._columns, self._release_columns, n_joints)
        self._windows_exact = windows is not None
        self._windows: tuple[FloatArray, ...] = windows[0] if windows else ()
        self._window_offsets: tuple[int, ...] = windows[1] if windows else ()
        # per joint, the one remembered value (bit patterns) and whether it keeps the limits
        self._known = np.zeros(n_joints, dtype=bool)
        self._bits = np.zeros(self._index.shape, dtype=np.int64)
        self._within = np.zeros(n_joints, dtype=bool)

    def within_limits(self, thetas: FloatArray) -> BoolArray:
        """(B,) which of B θ (B, n_params) keep every joint's position and speed limits, as the
        scene's check of the operator's rollout decides."""
        thetas = np.asarray(thetas, dtype=float)
        bits = thetas.view(np.int64)
        one = (bits == bits[0]).all(axis=0)[self._index].all(axis=1)  # (J,) one value in all rows
        first = bits[0][self._index]
        same = one & self._known & (first == self._bits).all(axis=1)
        varying = np.flatnonzero(~same)
        within = np.full(thetas.shape[0], bool(self._within[same].all()))
        if not varying.size:
            return within
        ok = self._bounded_check(thetas, varying) if self._windows_exact \
            else self._exact_check(np.matmul(self._params(thetas), self._columns)[:, varying],
                                   varying)
        within &= ok.all(axis=1)
        if thetas.shape[0] > 1:  # remember the joints whose value is one in every row
            learnt = varying[one[varying]]
            self._bits[learnt] = first[learnt]
            self._within[learnt] = ok[0, one[varying]]
            self._known[learnt] = True
        return within

    def land(self, thetas: FloatArray) -> FloatArray:
        """Where B θ (B, n_params) that keep the limits land (B, 2), NaN where the ball does not
        come down through the target plane (the limits are not checked here)."""
        params = self._params(thetas)
        if self._windows_exact:
            (q0, q1), (qd0, qd1) = (
                np.matmul(params, window)[:, :, offset: offset + 2].transpose(2, 0, 1)
                for window, offset in zip(self._windows, self._window_offsets, strict=True))
        else:
            full = np.matmul(params, self._columns)  # the operator's own product: (B, J, 2T)
            q0, q1, qd0, qd1 = full[:, :, self._release_columns].transpose(2, 0, 1)
        w_ = self._weight  # the release state as throw_batch interpolates it, then the flight
        return np.asarray(self.scene.release_landing((1.0 - w_) * q0 + w_ * q1,
                                                     (1.0 - w_) * qd0 + w_ * qd1)[2])

    def landings(self, thetas: FloatArray) -> FloatArray:
        """Where B θ (B, n_params) land (B, 2), NaN where outside the limits or not coming down."""
        within = self.within_limits(thetas)
        landing = np.full((thetas.shape[0], 2), np.nan)
        if within.any():
            landing[within] = self.land(thetas[within])
        return landing

    def _params(self, thetas: FloatArray) -> FloatArray:
        """(B, J, K + 2) each joint's weights, goal and start, as the operator stacks them."""
        return np.asarray(thetas, dtype=float)[:, self._index]

    def _bounded_check(self, thetas: FloatArray, joints: IndexArray) -> BoolArray:
        """(B, E) whether each of these joints keeps its limits, decided from the cheap product
        where its peaks are farther from the limits than the product's error bound (positions:
        and their moves between checked samples), from the operator's product elsewhere."""
        rows = thetas[:, self._index[joints]].reshape(-1, self._index.shape[1])  # (B·E, K + 2)
        n_rows, terms = rows.shape
        stacked = np.zeros((-(-n_rows // _STACK_ROWS) * _STACK_ROWS, terms), dtype=np.float32)
        stacked[:n_rows] = rows
        cheap = np.matmul(stacked.reshape(-1, _STACK_ROWS, terms), self._cheap)
        cheap = cheap.reshape(-1, self._cheap.shape[1])[:n_rows]
        peaks = np.maximum(np.maximum.reduceat(cheap, self._parts, axis=1),
                           -np.minimum.reduceat(cheap, self._parts, axis=1)).astype(float)
        margins = np.matmul(np.abs(rows), self._margins) + self._floor  # (B·E, 4)
        limits = np.tile(self._limits[joints], (thetas.shape[0], 1))  # (B·E, 2): q, q̇
        ok = (peaks + margins[:, :2] <= limits).all(axis=1)
        bad = ((peaks - margins[:, 2:] > limits) & np.isfinite(peaks)).any(axis=1)
        ok, decided = ok.reshape(-1, joints.size), (ok | bad).reshape(-1, joints.size)
        unsure = np.flatnonzero(~decided.all(axis=1))  # also where a peak is not finite
        if unsure.size:  # the operator's product, of all the joints as the operator multiplies
            full = np.matmul(self._params(thetas[unsure]), self._columns)
            ok[unsure] = self._exact_check(full[:, joints], joints)
        return ok

    def _exact_check(self, rows: FloatArray, joints: IndexArray) -> BoolArray:
        """(B, E) the scene's check on the operator's product of these joints (B, E, 2T)."""
        n = self._n
        peak_q = np.maximum(rows[:, :, :n].max(axis=2), -rows[:, :, :n].min(axis=2))
        peak_qd = np.maximum(rows[:, :, n:].max(axis=2), -rows[:, :, n:].min(axis=2))
        if not (np.all(np.isfinite(peak_q)) and np.all(np.isfinite(peak_qd))):
            raise ValueError("q must be finite")  # as throw_batch: the rollout overflowed
        return ~((peak_q > _POSITION_LIMIT[joints]) | (peak_qd > _VELOCITY_LIMIT[joints]))


WINDOW_WIDTHS = (2, 4, 8, 16)
"""Widths tried for the release windows, smallest first. A BLAS computes the columns of a narrow
product with the kernel it uses for a product's edge, whose sums may be ordered otherwise than
in the full product's blocks (OpenBLAS's Haswell kernel on AMD EPYC: 2 columns differ, 4 aligned
ones agree), so a window is widened to whole blocks of its width until its bits agree."""


def _exact_windows(columns: FloatArray, release_columns: IndexArray, n_joints: int
                   ) -> tuple[tuple[FloatArray, FloatArray], tuple[int, int]] | None:
    """The narrowest windows of ``columns`` (one around the two release positions, one around
    the two release velocities, each widened to whole blocks of a width in
    :data:`WINDOW_WIDTHS`) whose products give, bit for bit, the full product's
    ``release_columns``, with where those sit in each window; ``None`` if no width does."""
    for width in WINDOW_WIDTHS:
        spans = [(first // width * width, min(-(-(first + 2) // width) * width, columns.shape[1]))
                 for first in (int(release_columns[0]), int(release_columns[2]))]
        windows = (np.ascontiguousarray(columns[:, spans[0][0]: spans[0][1]]),
                   np.ascontiguousarray(columns[:, spans[1][0]: spans[1][1]]))
        offsets = (int(release_columns[0]) - spans[0][0], int(release_columns[2]) - spans[1][0])
        if _windows_exact(columns, windows, offsets, release_columns, n_joints):
            return windows, offsets
    return None


def _windows_exact(columns: FloatArray, windows: tuple[FloatArray, FloatArray],
                   offsets: tuple[int, int], release_columns: IndexArray, n_joints: int) -> bool:
    """Whether products on the ``windows`` of ``columns`` give, at ``offsets``, bit for bit the
    full product's columns ``release_columns``: checked on random parameters of very different
    sizes, in stacks whose matrices sit at every alignment the stacked product meets."""
    rng = np.random.default_rng(20261218)
    for _ in range(3):
        params = rng.standard_normal((16, n_joints, columns.shape[0])) \
            * 10.0 ** rng.integers(-3, 4, (16, n_joints, 1))
        full = np.matmul(params, columns)[:, :, release_columns].view(np.int64)
        for start in (0, 1, 3):  # the same matrices at other alignments
            part = np.concatenate([np.matmul(params[start:], window)[:, :, offset: offset + 2]
                                   for window, offset in zip(windows, offsets, strict=True)],
                                  axis=2)
            if not np.array_equal(part.view(np.int64), full[start:]):
                return False
    return True
