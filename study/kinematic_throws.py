"""Kinematic throws of many θ at once, bit for bit the operator's rollouts thrown by the scene.

A kinematic throw of θ is its DMP rollout (:class:`study.dmp.RolloutOperator`: positions and
velocities at every sample), the scene's limit check of the whole rollout, the joint state
interpolated at the release and the closed-form flight (:meth:`sim.ThrowScene.throw_batch`).
The landing depends on the rollout's bits at four samples only (q and q̇ at the two samples
around the release); of the rest only the limit check's yes or no. :class:`KinematicThrows`
computes the same landings with much less work:

- **The limit check is decided from a cheaper product.** A joint keeps its limits when the
  peak of |q| and of |q̇| over time is within them. Any product of the same parameters and
  responses is within a rigorous bound of the operator's (two floating-point sums of the same
  K + 2 terms, in whatever order, differ by at most 2γ Σ|p_k M_kt|, γ = (K + 2)u/(1 − (K + 2)u)
  with u the unit round-off, Higham, *Accuracy and Stability of Numerical Algorithms*, §3.1),
  so a peak farther than that bound from its limit decides the check as the operator's rollout
  would; a peak within it (never seen in practice) is checked on the operator's own product.
  The cheap product is a C-ordered copy of the response matrix (the operator's is Fortran
  ordered, which this BLAS multiplies at about half the speed).
- **Joints that do not vary are not checked again.** PoWER explores only the joints with a
  non-zero σ (the shipped σ_w explores three of seven), so every proposal θ_m + σε carries its
  mean's parameters on the others, bit for bit, and a chunk's trials start from one
  demonstration. A joint whose parameters are one value in every row of a batch has its check
  remembered for that value (a joint's check depends on its own parameters only).
- **The four release samples come from the operator's own response matrix**, multiplied on
  two-sample windows of its columns. That gives the full product's bits when the BLAS computes
  each element of a product the same way wherever it sits (true of the kernels seen here); it
  is checked once per object against the full product on random parameters
  (:func:`_windows_exact`), and without it every θ takes the operator's full product.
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
        self._cheap = np.ascontiguousarray(self._columns)
        terms = self._columns.shape[0]
        gamma = terms * _UNIT_ROUNDOFF / (1.0 - terms * _UNIT_ROUNDOFF)
        # |error| of a product ≤ 2γ Σ_k |p_k| max_t |M_kt|, doubled for the rounding of the
        # bound itself; per parameter, for the positions and for the velocities
        response = np.abs(self._columns)
        self._bound = 4.0 * gamma * np.stack([response[:, :n].max(axis=1),
                                              response[:, n:].max(axis=1)], axis=1)
        # the two samples around the release and the weight, as throw_batch interpolates
        tr = np.asarray(release_time, dtype=float)
        i = int(np.clip(np.searchsorted(t, tr, side="right") - 1, 0, n - 2))
        self._weight = (tr - t[i]) / (t[i + 1] - t[i])
        self._windows = (self._columns[:, i: i + 2], self._columns[:, n + i: n + i + 2])
        self._release_columns = np.array([i, i + 1, n + i, n + i + 1])
        self._windows_exact = _windows_exact(self._columns, self._windows,
                                             self._release_columns, n_joints)
        # per joint, the one remembered value (bit patterns) and whether it keeps the limits
        self._known = np.zeros(n_joints, dtype=bool)
        self._bits = np.zeros(n_joints * self._columns.shape[0], dtype=np.int64)
        self._within = np.zeros(n_joints, dtype=bool)

    def within_limits(self, thetas: FloatArray) -> BoolArray:
        """(B,) which of B θ (B, n_params) keep every joint's position and speed limits, as the
        scene's check of the operator's rollout decides."""
        params = self._params(thetas)
        n_joints = params.shape[1]
        bits = params.view(np.int64).reshape(params.shape[0], -1)
        same = (bits == self._bits).reshape(-1, n_joints, params.shape[2]).all(axis=(0, 2))
        varying = np.flatnonzero(~(same & self._known))
        within = np.full(params.shape[0], bool(self._within[~np.isin(np.arange(n_joints),
                                                                   varying)].all()))
        if not varying.size:
            return within
        ok = self._bounded_check(params, varying) if self._windows_exact \
            else self._exact_check(np.matmul(params, self._columns)[:, varying], varying)
        within &= ok.all(axis=1)
        if params.shape[0] > 1:  # remember the joints whose value is one in every row
            one = (bits == bits[0]).reshape(-1, n_joints, params.shape[2]).all(axis=(0, 2))
            learnt = varying[one[varying]]
            self._bits.reshape(n_joints, -1)[learnt] = bits[0].reshape(n_joints, -1)[learnt]
            self._within[learnt] = ok[0, one[varying]]
            self._known[learnt] = True
        return within

    def land(self, thetas: FloatArray) -> FloatArray:
        """Where B θ (B, n_params) that keep the limits land (B, 2), NaN where the ball does not
        come down through the target plane (the limits are not checked here)."""
        params = self._params(thetas)
        if self._windows_exact:
            (q0, q1), (qd0, qd1) = (np.matmul(params, window).transpose(2, 0, 1)
                                    for window in self._windows)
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
        w, g, y0 = self.layout.unpack(thetas)
        return np.concatenate([w, g[..., None], y0[..., None]], axis=2)

    def _bounded_check(self, params: FloatArray, joints: IndexArray) -> BoolArray:
        """(B, E) whether each of these joints keeps its limits, decided from the cheap product
        where its peaks are farther from the limits than the product's error bound, from the
        operator's product elsewhere."""
        n = self._n
        rows = np.ascontiguousarray(params[:, joints])
        cheap = np.matmul(rows, self._cheap)  # (B, E, 2T)
        peaks = np.stack([np.maximum(cheap[:, :, :n].max(axis=2), -cheap[:, :, :n].min(axis=2)),
                          np.maximum(cheap[:, :, n:].max(axis=2), -cheap[:, :, n:].min(axis=2))],
                         axis=2)  # (B, E, 2): |q| and |q̇|
        bound = np.matmul(np.abs(rows), self._bound) + np.finfo(float).tiny  # (B, E, 2)
        limits = np.stack([_POSITION_LIMIT[joints], _VELOCITY_LIMIT[joints]], axis=1)
        ok = (peaks + bound <= limits).all(axis=2)
        bad = ((peaks - bound > limits) & np.isfinite(peaks)).any(axis=2)
        unsure = np.flatnonzero(~(ok | bad).all(axis=1))  # also where a peak is not finite
        if unsure.size:  # the operator's product, of all the joints as the operator multiplies
            full = np.matmul(params[unsure], self._columns)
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


def _windows_exact(columns: FloatArray, windows: tuple[FloatArray, FloatArray],
                   release_columns: IndexArray, n_joints: int) -> bool:
    """Whether products on the two-column ``windows`` of ``columns`` give, bit for bit, the full
    product's columns ``release_columns``: checked on random parameters of very different
    sizes, in stacks whose matrices sit at every alignment the stacked product meets."""
    rng = np.random.default_rng(20261218)
    for _ in range(3):
        params = rng.standard_normal((16, n_joints, columns.shape[0])) \
            * 10.0 ** rng.integers(-3, 4, (16, n_joints, 1))
        full = np.matmul(params, columns)[:, :, release_columns].view(np.int64)
        for start in (0, 1, 3):  # the same matrices at other alignments
            part = np.concatenate([np.matmul(params[start:], window) for window in windows],
                                  axis=2)
            if not np.array_equal(part.view(np.int64), full[start:]):
                return False
    return True
