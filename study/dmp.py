r"""Discrete Dynamic Movement Primitives for joint trajectories (paper eqs. 1–4).

One degree of freedom :math:`y` follows a critically damped spring pulled to the goal :math:`g`
and shaped by a forcing term (paper eq. 1, Ijspeert et al. 2013 eq. 2.1):

.. math::

    \tau^2 \ddot y = \alpha_z\bigl(\beta_z (g - y) - \tau \dot y\bigr) + f(x),
    \qquad \beta_z = \alpha_z / 4,

    f(x) = \frac{\sum_i \psi_i(x)\, w_i}{\sum_i \psi_i(x)}\, x,
    \qquad \psi_i(x) = \exp\bigl(-h_i (x - c_i)^2\bigr),
    \qquad x = \exp(-\alpha_x t / \tau)                       \quad\text{(eqs. 2–4)}

All joints share the one canonical system :math:`x(t)`, which keeps them synchronised. The
policy parameters are :math:`\theta = [w, g, y_0]` per joint (paper eq. 6), packed into one vector
whose parts :class:`ParameterLayout` names.

Choices and their sources
-------------------------
- :math:`\alpha_z = 48`, :math:`\beta_z = \alpha_z/4 = 12`, :math:`\alpha_x = 2`: the constants the
  authors' group (Ude, Gams et al., Jožef Stefan Institute) commonly uses, e.g. Ude et al.,
  "Task-specific generalization of discrete and periodic dynamic movement primitives",
  IEEE T-RO 26(5), 2010.
- Kernel centres evenly spaced in time over the demonstration,
  :math:`c_i = \exp(-\alpha_x t_i/\tau)` with :math:`t_i = \tau\, i/(N-1)`, and widths from
  the spacing to the next centre, :math:`h_i = 1/(c_{i+1} - c_i)^2`, :math:`h_N = h_{N-1}`
  (Ude et al. 2010), so neighbouring kernels overlap at :math:`e^{-1}` of their peak.
- The forcing term is the paper's eq. 2 *without* Ijspeert's :math:`(g - y_0)` amplitude factor.
  The factor makes the shape depend on :math:`g - y_0` (and flip sign when the goal crosses the
  start); without it :math:`w`, :math:`g` and :math:`y_0` act independently, which is what PoWER
  needs when it explores the three with separate variances, and the trajectory is linear in θ.
- The start velocity is zero, as in the paper; the demonstration must start at rest.

Integration
-----------
Eq. 1 is linear in the state :math:`s = (y, \dot y)`:

.. math::

    \dot s = A s + b\, u(t),\quad
    A = \begin{pmatrix} 0 & 1 \\ -\alpha_z\beta_z/\tau^2 & -\alpha_z/\tau \end{pmatrix},\quad
    b = \begin{pmatrix} 0 \\ 1 \end{pmatrix},\quad
    u = \frac{\alpha_z \beta_z g + f(x(t))}{\tau^2}.

A rollout holds :math:`u` linear between samples (first-order hold) and steps the state with the
exact solution over one step :math:`\Delta t`,
:math:`s_{k+1} = e^{A\Delta t} s_k + \Gamma_0 u_k + \Gamma_1 u_{k+1}` (the input gains come from one
matrix exponential, Van Loan 1978, "Computing integrals involving the matrix exponential"). The
only approximation is the piecewise-linear forcing term: unlike explicit Euler the accuracy does
not suffer from the stiff :math:`\alpha_z = 48` spring, and each step costs the same two
multiply-adds per state element. Everything that does not depend on θ (phase, normalised kernel
activations, step matrices) is computed once per time grid and cached.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

FloatArray = NDArray[np.float64]

ALPHA_Z = 48.0
"""Default spring constant :math:`\\alpha_z` (Ude et al. 2010); :math:`\\beta_z = \\alpha_z/4`."""
ALPHA_X = 2.0
"""Default canonical-system decay :math:`\\alpha_x` (Ude et al. 2010)."""
N_KERNELS = 25
"""Default kernels per joint (the paper: "we use 25 per joint")."""


class DMPParameters(NamedTuple):
    """The parts of θ: weights ``w`` (..., J, K), goals ``g`` (..., J), starts ``y0`` (..., J)."""

    w: FloatArray
    g: FloatArray
    y0: FloatArray


@dataclass(frozen=True)
class ParameterLayout:
    """Where the parts of :math:`\\theta = [w, g, y_0]` (paper eq. 6) sit in the packed vector.

    The vector holds all weights joint by joint (J·K values), then the J goals, then the J starts.
    """

    n_joints: int
    n_kernels: int

    @property
    def size(self) -> int:
        """Length of θ: J·K + 2J."""
        return self.n_joints * (self.n_kernels + 2)

    @property
    def w(self) -> slice:
        """Slice of the kernel weights, joint-major (joint j's weights are ``w[j*K:(j+1)*K]``)."""
        return slice(0, self.n_joints * self.n_kernels)

    @property
    def g(self) -> slice:
        """Slice of the goals, one per joint."""
        start = self.n_joints * self.n_kernels
        return slice(start, start + self.n_joints)

    @property
    def y0(self) -> slice:
        """Slice of the start positions, one per joint."""
        start = self.n_joints * (self.n_kernels + 1)
        return slice(start, start + self.n_joints)

    def pack(self, w: ArrayLike, g: ArrayLike, y0: ArrayLike) -> FloatArray:
        """Pack ``w`` (..., J, K), ``g`` (..., J) and ``y0`` (..., J) into θ (..., J·K + 2J)."""
        w_, g_, y0_ = (np.asarray(part, dtype=float) for part in (w, g, y0))
        joints, kernels = self.n_joints, self.n_kernels
        if w_.shape[-2:] != (joints, kernels) or g_.shape[-1:] != (joints,) \
                or y0_.shape[-1:] != (joints,):
            raise ValueError(
                f"expected w (..., {joints}, {kernels}), g and y0 (..., {joints}); "
                f"got {w_.shape}, {g_.shape}, {y0_.shape}")
        return np.concatenate([w_.reshape(*w_.shape[:-2], -1), g_, y0_], axis=-1)

    def unpack(self, theta: ArrayLike) -> DMPParameters:
        """Split θ (..., J·K + 2J) into ``w`` (..., J, K), ``g`` (..., J) and ``y0`` (..., J)."""
        theta_ = np.asarray(theta, dtype=float)
        if theta_.shape[-1:] != (self.size,):
            raise ValueError(
                f"θ must have {self.size} values in its last axis "
                f"({self.n_joints} joints × ({self.n_kernels} kernels + g + y0)); "
                f"got shape {theta_.shape}")
        batch = theta_.shape[:-1]
        return DMPParameters(
            w=theta_[..., self.w].reshape(*batch, self.n_joints, self.n_kernels),
            g=theta_[..., self.g],
            y0=theta_[..., self.y0],
        )

    def broadcast(self, w: ArrayLike, g: ArrayLike, y0: ArrayLike) -> FloatArray:
        """A θ-shaped vector holding one value per part, each a scalar or one value per joint.

        Used for per-part settings such as PoWER's exploration standard deviations: a per-joint
        ``w`` value applies to all of that joint's kernel weights.
        """
        joints = self.n_joints
        try:
            per_joint = [np.broadcast_to(np.asarray(v, dtype=float), (joints,)) for v in (w, g, y0)]
        except ValueError:
            raise ValueError(
                f"each part takes a scalar or {joints} values (one per joint)") from None
        w_, g_, y0_ = per_joint
        return self.pack(np.repeat(w_[:, None], self.n_kernels, axis=1), g_, y0_)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Joint positions, velocities and accelerations sampled at times ``t``.

    ``q``, ``qd`` and ``qdd`` have shape (T, J) for one rollout and (B, T, J) for a batch (a
    view of time-major memory). ``t`` is shared by all rollouts on the same grid: read-only.
    """

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray


def kernel_centres(n_kernels: int, alpha_x: float) -> FloatArray:
    """Kernel centres :math:`c_i = \\exp(-\\alpha_x\\, i/(N-1))`, evenly spaced in time."""
    return np.exp(-alpha_x * np.linspace(0.0, 1.0, n_kernels))


def kernel_widths(centres: FloatArray) -> FloatArray:
    """Widths :math:`h_i = 1/(c_{i+1} - c_i)^2`, the last repeating its neighbour's (eq. 3)."""
    widths = 1.0 / np.diff(centres) ** 2
    return np.append(widths, widths[-1])


def phase(t: ArrayLike, tau: float, alpha_x: float) -> FloatArray:
    """Canonical system :math:`x = \\exp(-\\alpha_x t / \\tau)` (eq. 4)."""
    return np.exp(-alpha_x * np.asarray(t, dtype=float) / tau)


def forcing_basis(x: FloatArray, n_kernels: int, alpha_x: float) -> FloatArray:
    """Normalised, phase-scaled kernel activations :math:`\\psi_i(x)\\,x / \\sum_j \\psi_j(x)`.

    Returns (len(x), K), so that :math:`f(x) =` ``forcing_basis(x) @ w`` (eq. 2).
    """
    centres = kernel_centres(n_kernels, alpha_x)
    psi = np.exp(-kernel_widths(centres) * (x[:, None] - centres) ** 2)
    return psi * (x / psi.sum(axis=1))[:, None]


@dataclass(frozen=True)
class _Grid:
    """What a rollout on one time grid needs apart from θ (read-only arrays)."""

    t: FloatArray  # (T,)
    input_basis: FloatArray  # (T, K) forcing_basis at the samples / τ², so that u = Φw/τ² + …
    transition: FloatArray  # (2, 2) e^{AΔt}
    input_gains: FloatArray  # (2, 2) columns Γ0, Γ1: s_{k+1} = e^{AΔt} s_k + Γ0 u_k + Γ1 u_{k+1}


@functools.lru_cache(maxsize=16)
def _grid(n_kernels: int, alpha_x: float, alpha_z: float, tau: float, dt: float,
          n_steps: int) -> _Grid:
    t = np.arange(n_steps + 1, dtype=np.float64) * dt
    input_basis = forcing_basis(phase(t, tau, alpha_x), n_kernels, alpha_x) / tau**2
    beta_z = alpha_z / 4.0
    # Van Loan: expm of [[A, b, 0], [0, 0, 1/Δt], [0, 0, 0]]·Δt holds e^{AΔt} and the gains of
    # u_k and of its increment u_{k+1} - u_k over a step with u linear in between.
    augmented = np.zeros((4, 4))
    augmented[:2, :2] = [[0.0, 1.0], [-alpha_z * beta_z / tau**2, -alpha_z / tau]]
    augmented[1, 2] = 1.0
    augmented[2, 3] = 1.0 / dt
    step = expm(augmented * dt)
    gain_u, gain_increment = step[:2, 2], step[:2, 3]
    input_gains = np.stack([gain_u - gain_increment, gain_increment], axis=1)
    grid = _Grid(t=t, input_basis=input_basis, transition=step[:2, :2].copy(),
                 input_gains=input_gains)
    for array in (grid.t, grid.input_basis, grid.transition, grid.input_gains):
        array.flags.writeable = False
    return grid


@dataclass(frozen=True, eq=False)
class RolloutOperator:
    """A DMP rollout on one time grid as the linear map of θ it is (:meth:`DMP.operator`).

    Eq. 1 with the first-order-hold steps of :meth:`DMP.rollout` is linear in
    :math:`(w_j, g_j, y_{0,j})`, and every joint has the same dynamics, so the whole rollout is
    one matrix: ``q[:, j] = [w_j, g_j, y0_j] @ matrix[:, :T]`` (velocities and accelerations
    likewise), the matrix made of the rollout's own responses to each unit parameter. It agrees with
    :meth:`DMP.rollout` to rounding (about 1e-15 rad) and costs one small matrix product per
    rollout instead of a step loop, which is what a batch runner wants for many small batches.
    Each rollout of a batch is the same fixed-shape product, so it equals, bit for bit, the
    same θ through the operator alone, whatever the batch.
    """

    t: FloatArray
    """Sample times (T,), read-only."""
    layout: ParameterLayout
    """The layout of θ."""
    matrix: FloatArray
    """(K + 2, 3T): a row per parameter of a joint (its K weights, its goal, its start), the
    response at each sample in positions, then velocities, then accelerations. Read-only."""

    def __call__(self, theta: ArrayLike, *, accelerations: bool = True) -> Trajectory:
        """Roll out θ (n_params,) or a batch (B, n_params); like :meth:`DMP.rollout`.

        Args:
            theta: the parameters.
            accelerations: also compute ``qdd``; without, ``qdd`` is a read-only array of NaN
                (a thrower that needs no accelerations saves a third of the work).

        The arrays are (B, T, J) views of joint-major memory (B, J, T), so reductions over time
        (limit checks) read contiguous memory.
        """
        theta_ = np.asarray(theta, dtype=float)
        single = theta_.ndim == 1
        w, g, y0 = self.layout.unpack(np.atleast_2d(theta_))
        params = np.concatenate([w, g[..., None], y0[..., None]], axis=2)  # (B, J, K + 2)
        n = len(self.t)
        # (B, J, 2T): positions and velocities are this one fixed-shape product with or without
        # accelerations, so both give the same bits (one product over all 3T columns did not with
        # NumPy 2.5.5 on Python 3.13: some columns of a 2T and a 3T product rounded differently)
        out = np.matmul(params, self.matrix[:, : 2 * n])
        q, qd = (out[:, :, i * n: (i + 1) * n].transpose(0, 2, 1) for i in range(2))
        if accelerations:
            qdd = np.matmul(params, self.matrix[:, 2 * n:]).transpose(0, 2, 1)
        else:
            qdd = np.broadcast_to(np.array(np.nan), q.shape)
        if single:
            return Trajectory(self.t, q[0], qd[0], qdd[0])
        return Trajectory(self.t, q, qd, qdd)


@dataclass(frozen=True, eq=False)
class DMP:
    """A multi-joint discrete DMP: one canonical system, K kernels per joint (eqs. 1–4).

    Build one from a demonstration with :meth:`fit`; :attr:`theta` packs its parameters and
    :meth:`rollout` integrates it for this or any other θ.
    """

    weights: FloatArray
    """Kernel weights :math:`w` (J, K)."""
    goal: FloatArray
    """Goals :math:`g` (J,)."""
    start: FloatArray
    """Start positions :math:`y_0` (J,)."""
    tau: float
    """Time constant τ: the demonstration's duration in seconds."""
    alpha_z: float = ALPHA_Z
    """Spring constant :math:`\\alpha_z`."""
    alpha_x: float = ALPHA_X
    """Canonical-system decay :math:`\\alpha_x`."""

    @property
    def beta_z(self) -> float:
        """:math:`\\beta_z = \\alpha_z/4`: critical damping (paper, after eq. 1)."""
        return self.alpha_z / 4.0

    @property
    def n_joints(self) -> int:
        """Number of joints J."""
        return int(self.weights.shape[0])

    @property
    def n_kernels(self) -> int:
        """Kernels per joint K."""
        return int(self.weights.shape[1])

    @property
    def slices(self) -> ParameterLayout:
        """The layout of :attr:`theta`: ``slices.w``, ``slices.g``, ``slices.y0``, pack/unpack."""
        return ParameterLayout(self.n_joints, self.n_kernels)

    @property
    def theta(self) -> FloatArray:
        """The policy parameters :math:`\\theta = [w, g, y_0]` packed into one vector (eq. 6)."""
        return self.slices.pack(self.weights, self.goal, self.start)

    def with_theta(self, theta: ArrayLike) -> DMP:
        """The same DMP with its parameters replaced by ``theta``."""
        w, g, y0 = self.slices.unpack(theta)
        return DMP(w.copy(), g.copy(), y0.copy(), self.tau, self.alpha_z, self.alpha_x)

    @classmethod
    def fit(cls, t: ArrayLike, Y: ArrayLike, n_kernels: int = N_KERNELS, *,
            Yd: ArrayLike | None = None, Ydd: ArrayLike | None = None,
            alpha_z: float = ALPHA_Z, alpha_x: float = ALPHA_X) -> DMP:
        """Fit a DMP to one demonstration by batch least squares.

        With :math:`y_0 = Y(t_0)`, :math:`g = Y(t_{end})` and τ the demonstration's duration,
        eq. 1 solved for the forcing term gives the target
        :math:`f_{target} = \\tau^2\\ddot Y - \\alpha_z(\\beta_z(g - Y) - \\tau\\dot Y)` at every
        sample; the weights minimise :math:`\\lVert \\Phi w - f_{target} \\rVert^2` with
        :math:`\\Phi` = :func:`forcing_basis` at the samples' phases (all joints in one solve).

        Args:
            t: sample times (T,), strictly increasing; the movement starts at ``t[0]``.
            Y: joint positions (T, J); the demonstration starts at rest.
            n_kernels: kernels per joint K.
            Yd: joint velocities (T, J); by second-order finite differences of ``Y`` if omitted.
            Ydd: joint accelerations (T, J); by finite differences of ``Yd`` if omitted.
            alpha_z: spring constant :math:`\\alpha_z` (:math:`\\beta_z = \\alpha_z/4`).
            alpha_x: canonical-system decay :math:`\\alpha_x`.
        """
        t_ = np.asarray(t, dtype=float)
        Y_ = np.asarray(Y, dtype=float)
        if t_.ndim != 1 or Y_.ndim != 2 or Y_.shape[0] != t_.shape[0]:
            raise ValueError(f"expected t (T,) and Y (T, J); got {t_.shape} and {Y_.shape}")
        if t_.shape[0] < n_kernels or np.any(np.diff(t_) <= 0):
            raise ValueError(f"t must be strictly increasing with at least {n_kernels} samples")
        time = t_ - t_[0]
        Yd_ = np.gradient(Y_, time, axis=0, edge_order=2) if Yd is None else np.asarray(Yd, float)
        Ydd_ = np.gradient(Yd_, time, axis=0, edge_order=2) if Ydd is None \
            else np.asarray(Ydd, float)
        tau = float(time[-1])
        start, goal = Y_[0].copy(), Y_[-1].copy()
        beta_z = alpha_z / 4.0
        f_target = tau**2 * Ydd_ - alpha_z * (beta_z * (goal - Y_) - tau * Yd_)
        basis = forcing_basis(phase(time, tau, alpha_x), n_kernels, alpha_x)
        weights, *_ = np.linalg.lstsq(basis, f_target, rcond=None)
        return cls(np.ascontiguousarray(weights.T), goal, start, tau, alpha_z, alpha_x)

    def operator(self, dt: float = 1 / 240, *, tau: float | None = None,
                 duration: float | None = None) -> RolloutOperator:
        """The rollout on this time grid as a linear map of θ (see :class:`RolloutOperator`).

        Args:
            dt, tau, duration: as for :meth:`rollout`.
        """
        layout = self.slices
        n_kernels = layout.n_kernels
        # joint 0's response to each of its parameters (all joints share the dynamics)
        units = np.zeros((n_kernels + 2, layout.size))
        units[np.arange(n_kernels), np.arange(n_kernels)] = 1.0
        units[n_kernels, layout.g.start] = 1.0
        units[n_kernels + 1, layout.y0.start] = 1.0
        response = self.rollout(dt, theta=units, tau=tau, duration=duration)
        matrix = np.concatenate([response.q[:, :, 0], response.qd[:, :, 0],
                                 response.qdd[:, :, 0]], axis=1)
        t = response.t.copy()
        for array in (t, matrix):
            array.flags.writeable = False
        return RolloutOperator(t, layout, matrix)

    def rollout(self, dt: float = 1 / 240, *, theta: ArrayLike | None = None,
                tau: float | None = None, duration: float | None = None) -> Trajectory:
        """Integrate the DMP from rest at :math:`y_0` (eq. 1, first-order-hold exact steps).

        Args:
            dt: sample interval in seconds.
            theta: parameters (n_params,) for one rollout or (B, n_params) for a batch;
                :attr:`theta` if omitted. Each rollout of a batch equals, bit for bit, the same
                θ rolled out alone.
            tau: time constant; :attr:`tau` if omitted. Doubling it plays the same path in twice
                the time.
            duration: how long to roll out in seconds, rounded to a whole number of steps;
                ``tau`` if omitted (longer shows the motion settle at the goal).

        Returns:
            :class:`Trajectory` sampled at ``t = 0, dt, 2dt, …``: ``q``/``qd``/``qdd`` are (T, J)
            for one θ and (B, T, J) for a batch.
        """
        tau_ = self.tau if tau is None else float(tau)
        duration_ = tau_ if duration is None else float(duration)
        if dt <= 0 or tau_ <= 0 or duration_ < 0:
            raise ValueError("dt and tau must be positive and duration not negative")
        theta_ = self.theta if theta is None else np.asarray(theta, dtype=float)
        single = theta_.ndim == 1
        w, g, y0 = self.slices.unpack(np.atleast_2d(theta_))
        grid = _grid(self.n_kernels, self.alpha_x, self.alpha_z, tau_, float(dt),
                     round(duration_ / dt))

        # u = (α_z β_z g + Φ w)/τ² with Φ w as one (T×K)(K×J) product per rollout: numpy's stacked
        # matmul runs the same fixed-shape GEMM for every rollout, so the result cannot depend on
        # the batch size (one flattened (B·J×K)(K×T) product would: BLAS blocking depends on B).
        # The rest is elementwise, time-major (T, B, J) so that each step reads contiguous memory.
        stiffness, damping = self.alpha_z * self.beta_z / tau_**2, self.alpha_z / tau_
        u = np.empty((len(grid.t), *g.shape))
        np.matmul(grid.input_basis, w.transpose(0, 2, 1), out=u.transpose(1, 0, 2))
        u += stiffness * g
        (gain_y0, gain_y1), (gain_v0, gain_v1) = grid.input_gains
        drive_y = gain_y0 * u[:-1] + gain_y1 * u[1:]
        drive_v = gain_v0 * u[:-1] + gain_v1 * u[1:]
        (p_yy, p_yv), (p_vy, p_vv) = grid.transition

        q = np.empty_like(u)
        qd = np.empty_like(u)
        y, v = y0.copy(), np.zeros_like(y0)
        q[0], qd[0] = y, v
        for k in range(len(grid.t) - 1):
            y, v = p_yy * y + p_yv * v + drive_y[k], p_vy * y + p_vv * v + drive_v[k]
            q[k + 1], qd[k + 1] = y, v
        qdd = u - stiffness * q - damping * qd  # eq. 1 divided by τ²

        q, qd, qdd = (a.transpose(1, 0, 2) for a in (q, qd, qdd))  # (B, T, J) views
        if single:
            return Trajectory(grid.t, q[0], qd[0], qdd[0])
        return Trajectory(grid.t, q, qd, qdd)
