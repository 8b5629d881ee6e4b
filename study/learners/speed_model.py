r"""The ``speed`` learner's pieces as pure functions: the speed axis, the rating likelihood and
the grid posterior (:mod:`study.learners.speed` puts them together).

The speed axis. A DMP rollout is linear in θ = [w, g, y₀] and, with every weight zero and
g = y₀ = q_r, it stays at rest at q_r. So the scaled parameters

.. math::  \theta(s) = \theta_r + s\,(\theta_0 - \theta_r),\qquad
           \theta_r = [0,\; q_r,\; q_r]

roll out to :math:`q_s(t) = q_r + s\,(q_0(t) - q_r)`, with :math:`\dot q_s = s\,\dot q_0` and
:math:`\ddot q_s = s\,\ddot q_0`. With :math:`q_r` the demonstration's joint state at the release
(interpolated as the scene interpolates it), every scaled throw releases the ball at the same
place in the same direction with :math:`s` times the speed: the landing moves monotonically
along one line as :math:`s` grows, and :math:`s = 1` is the demonstration. The limits are linear
in :math:`s` too, so the feasible scales form one interval :math:`[0, s_{max}]`
(:func:`feasible_scale`); proposals inside it are inside the limits by construction.

The posterior. Near the scale :math:`s^*` that lands on the target the signed error is about
linear, :math:`e(s) = k\,(s - s^*)` with slope :math:`k > 0` (m per unit of scale). A grid over
:math:`(k, s^*)` (log-spaced slopes, evenly spaced roots, flat prior) is updated with each
rating's likelihood (:func:`log_likelihood`). The likelihood is the learner's model of the
person: the study's rating borders (a prior the study sets, which may be wrong), each with a
wide (logistic) spread, the target's rim as the hit border, a model noise that grows with the
predicted error (the line is only an approximation far from the root), and a lapse rate (a
share of ratings that say nothing, e.g. a confused side). An exact distance enters as a Gaussian
likelihood of the measured distance. :func:`hit_probability` gives, for each feasible scale, the
posterior probability that a throw there hits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
GridArray = NDArray[Any]
"""An array of the posterior grid (:data:`GRID_DTYPE`)."""
IntArray = NDArray[np.int64]

GRID_DTYPE = np.float32
"""The posterior grid's precision: single (the likelihoods are models of a person, good to far
fewer digits; single precision halves the memory traffic and exp costs a third)."""

SIGNED_LABELS = ("too_short", "short", "hit", "long", "too_long")
STAR_LABELS = ("1", "2", "3", "4", "5")


# ---------------------------------------------------------------------------- the speed axis
def release_pose(t: FloatArray, q: FloatArray, release_time: float) -> FloatArray:
    """The joint state (J,) at ``release_time`` of one rollout ``q`` (T, J) sampled at ``t``,
    interpolated linearly between the two samples around it (as the scene interpolates it)."""
    i = int(np.clip(np.searchsorted(t, release_time, side="right") - 1, 0, len(t) - 2))
    w = (release_time - t[i]) / (t[i + 1] - t[i])
    return np.asarray((1.0 - w) * q[i] + w * q[i + 1], dtype=float)


def rest_theta(theta0: FloatArray, w_slice: slice, g_slice: slice, y0_slice: slice,
               pose: FloatArray) -> FloatArray:
    """θ_r: every weight zero, goal and start at ``pose`` (the rollout that stays at rest)."""
    rest = np.zeros_like(np.asarray(theta0, dtype=float))
    rest[g_slice] = pose
    rest[y0_slice] = pose
    return rest


def scaled_thetas(theta0: FloatArray, rest: FloatArray, scales: FloatArray) -> FloatArray:
    """θ(s) = θ_r + s (θ₀ − θ_r) for each scale (B,): (B, n_params)."""
    return rest + np.asarray(scales, dtype=float)[:, None] * (theta0 - rest)


@dataclass(frozen=True)
class Limits:
    """Symmetric per-joint limits (rad, rad/s, rad/s²); ``None`` where a kind is not limited."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray | None = None


def feasible_scale(q: FloatArray, qd: FloatArray, qdd: FloatArray, pose: FloatArray,
                   limits: Limits) -> float:
    """The largest scale :math:`s` whose rollout :math:`q_r + s(q - q_r)` keeps every limit.

    Positions: :math:`|q_r + s\\,d(t)| \\le P` with :math:`d = q - q_r`; speeds :math:`s|\\dot q|
    \\le V`; accelerations :math:`s|\\ddot q| \\le A` where limited. Each bound is linear in s,
    so the feasible scales are :math:`[0, s_{max}]` (the rest pose itself must be within the
    position limits).

    Args:
        q, qd, qdd: the demonstration's rollout (T, J).
        pose: q_r (J,).
        limits: what the throw must keep.
    """
    pose = np.asarray(pose, dtype=float)
    if np.any(np.abs(pose) > limits.position):
        raise ValueError("the release pose itself is outside the joint position limits")
    d = np.asarray(q, dtype=float) - pose
    bounds = [np.inf]
    with np.errstate(divide="ignore", invalid="ignore"):
        room_up = (limits.position - pose) / d  # d > 0: s ≤ (P − q_r)/d
        room_down = (-limits.position - pose) / d  # d < 0: s ≤ (−P − q_r)/d
        bounds.append(float(np.min(np.where(d > 0, room_up, np.inf))))
        bounds.append(float(np.min(np.where(d < 0, room_down, np.inf))))
        bounds.append(float(np.min(limits.velocity / np.abs(qd))))
        if limits.acceleration is not None:
            bounds.append(float(np.min(limits.acceleration / np.abs(qdd))))
    return float(min(bounds))


# ----------------------------------------------------------------------- the rating model
@dataclass(frozen=True)
class RatingModel:
    """The learner's model of how a throw with signed error e is rated (one condition).

    Attributes:
        kind: ``"exact"`` (a measured distance), ``"unsigned"`` (stars) or ``"signed"``.
        target_radius: the hit border (m): the target's rim, seen without doubt.
        borders: unsigned: the outer distances of 4★, 3★, 2★; signed: the short and long
            borders (m); exact: none. The study's values: a prior that may be wrong.
        border_spread: standard deviation of each border as a share of it (wide: a person's
            borders are not the study's).
        model_noise: standard deviation (m) of the signed error the line predicts, at the root.
        model_noise_slope: its growth per metre of predicted error (the line is approximate).
        lapse: share of ratings drawn uniformly from all labels (or, exact, over
            :data:`EXACT_SPAN` metres).
        sensor_noise: exact: the sensor's standard deviation per landing coordinate (m).
    """

    kind: str
    target_radius: float
    borders: tuple[float, ...]
    border_spread: float
    model_noise: float
    model_noise_slope: float
    lapse: float
    sensor_noise: float = 0.0

    @property
    def labels(self) -> tuple[str, ...]:
        """The labels of this condition, in :func:`label_codes`' order (none for exact)."""
        return {"signed": SIGNED_LABELS, "unsigned": STAR_LABELS}.get(self.kind, ())


_SQRT_2PI = float(np.sqrt(2.0 * np.pi))
EXACT_SPAN = 5.0
"""Metres over which a lapsed exact measurement is taken to be spread uniformly."""


def label_codes(model: RatingModel, labels: list[str]) -> GridArray:
    """Labels as their index in :attr:`RatingModel.labels` (as floats, for one array of
    observations with exact distances)."""
    order = model.labels
    try:
        return np.array([order.index(label) for label in labels], dtype=float)
    except ValueError:
        raise ValueError(f"unknown {model.kind} label among {labels!r}; "
                         f"allowed: {', '.join(order)}") from None


_LOGISTIC = float(np.pi / np.sqrt(3.0))
"""A logistic distribution of standard deviation σ has scale σ √3 / π."""


def _below(border: float | GridArray, x: GridArray, sd: float | GridArray) -> GridArray:
    """P(x < border) when the border is noisy with standard deviation ``sd`` about its value.

    The noise is logistic rather than Gaussian (the same standard deviation): a quarter of the
    cost of Φ on the whole grid, and heavier tails, which a prior that may be wrong wants.
    """
    return np.asarray(1.0 / (1.0 + np.exp(_LOGISTIC * (x - border) / sd)))


def label_probability(model: RatingModel, error: GridArray, obs: float | GridArray
                      ) -> GridArray:
    """P(observation | signed error) for an array of predicted signed errors (m).

    ``obs`` is a label code (:func:`label_codes`) or, exact, the measured distance (m, an
    array broadcasting against ``error`` for several throws); for exact the value is a
    density (per metre). The lapse mixes in a uniform share.
    """
    e = np.asarray(error)
    a = np.abs(e)
    sd_e = model.model_noise + model.model_noise_slope * a
    r, eps = model.target_radius, model.lapse
    if model.kind == "exact":
        sd = np.sqrt(sd_e**2 + 2.0 * model.sensor_noise**2)
        density = np.exp(-0.5 * ((obs - a) / sd) ** 2) / (_SQRT_2PI * sd)
        return np.asarray(eps / EXACT_SPAN + (1.0 - eps) * density)
    code = int(obs)
    spread = model.border_spread
    if model.kind == "unsigned":
        # P(distance < border) for the hit border and the 4★, 3★, 2★ borders
        if code == 4:
            p = _below(r, a, sd_e)
        else:
            outer = [r, *model.borders]
            k = 4 - code  # 5★ → border 0 … 1★ → beyond border 3
            inner = outer[k - 1]
            sd_in = np.sqrt(sd_e**2 + (spread * inner) ** 2) if k > 1 else sd_e
            p_in = _below(inner, a, sd_in)
            if k == 4:
                p = 1.0 - p_in
            else:
                b = outer[k]
                p = _below(b, a, np.sqrt(sd_e**2 + (spread * b) ** 2)) - p_in
    elif model.kind == "signed":
        short, long = model.borders
        hit = _below(r, e, sd_e) - _below(-r, e, sd_e)
        if code == 2:
            p = hit
        elif code < 2:
            beyond = _below(-short, e, np.sqrt(sd_e**2 + (spread * short) ** 2))
            p = beyond if code == 0 else _below(-r, e, sd_e) - beyond
        else:
            beyond = 1.0 - _below(long, e, np.sqrt(sd_e**2 + (spread * long) ** 2))
            p = beyond if code == 4 else (1.0 - _below(r, e, sd_e)) - beyond
    else:
        raise ValueError(f"unknown rating model kind {model.kind!r}")
    p = np.clip(p, 0.0, 1.0)
    return np.asarray(eps / 5.0 + (1.0 - eps) * p)


# ---------------------------------------------------------------------------- the grid
@dataclass(frozen=True)
class Grid:
    """The posterior's grid: slopes (K,) m per unit scale, log-spaced; roots (R,) scales."""

    slopes: GridArray
    roots: GridArray

    @classmethod
    def build(cls, s_max: float, *, root_step: float, beyond: float, slope_min: float,
              slope_max: float, n_slopes: int) -> Grid:
        """Roots from 0 to ``s_max (1 + beyond)`` every ``root_step``; slopes log-spaced."""
        n_roots = int(np.ceil(s_max * (1.0 + beyond) / root_step)) + 1
        roots = np.arange(n_roots, dtype=float) * root_step
        slopes = np.geomspace(slope_min, slope_max, n_slopes)
        for array in (roots, slopes):
            array.flags.writeable = False
        return cls(slopes, roots)

    def errors(self, scales: GridArray) -> GridArray:
        """(B, K, R) the signed error throws at ``scales`` (B,) have under each hypothesis
        (:data:`GRID_DTYPE`)."""
        slopes, roots = self.slopes.astype(GRID_DTYPE), self.roots.astype(GRID_DTYPE)
        s = np.asarray(scales, dtype=GRID_DTYPE)
        return np.asarray(slopes[None, :, None] * (s[:, None, None] - roots[None, None, :]))


def log_likelihood(model: RatingModel, grid: Grid, scale: float, obs: float) -> GridArray:
    """(K, R) log P(observation of a throw at ``scale`` | slope, root)."""
    measured = np.asarray(obs, dtype=GRID_DTYPE)
    return np.log(label_probability(model, grid.errors(np.array([scale]))[0], measured))


def posterior(log_post: GridArray) -> GridArray:
    """The normalised posterior (…, K, R) of unnormalised log posteriors (…, K, R)."""
    top = log_post.max(axis=(-2, -1), keepdims=True)
    p = np.exp(log_post - top)
    return p / p.sum(axis=(-2, -1), keepdims=True)


def hit_probability(post: GridArray, grid: Grid, radius: float, candidates: IntArray
                    ) -> GridArray:
    """(…, C) posterior probability that a throw at the roots ``candidates`` (consecutive
    indices into :attr:`Grid.roots`) hits: the mass of roots within ``radius / k`` of it, for
    every slope k (the window's ends interpolated between grid points).

    Root r's mass covers [r − ½, r + ½) in grid steps; the cumulative mass is linear in
    between. The
    window of slope k is ``±h_k`` steps about the candidate, the same for every candidate, so
    its ends are one shift and one fraction per slope: four slices of the padded cumulative
    sums per slope.
    """
    step = grid.roots[1] - grid.roots[0]
    half = radius / grid.slopes / step  # (K,) the window's half width in grid steps
    pad = int(np.ceil(half.max())) + 2
    cum = np.cumsum(post, axis=-1)
    padded = np.concatenate([np.zeros((*post.shape[:-1], pad + 1), dtype=cum.dtype), cum,
                             np.repeat(cum[..., -1:], pad, axis=-1)], axis=-1)
    first, count = int(candidates[0]), int(candidates.size)
    total = np.zeros((*post.shape[:-2], count), dtype=cum.dtype)
    for k in range(grid.slopes.size):
        row = padded[..., k, :]
        for sign in (1.0, -1.0):
            edge = sign * half[k] - 0.5  # the window's end in cumsum indices from the candidate
            whole = int(np.floor(edge))
            frac = float(edge - whole)
            # cum[i] (the mass of roots 0…i, i.e. below i + 1/2) is padded[pad + 1 + i]
            at = pad + 1 + first + whole
            value = ((1.0 - frac) * row[..., at: at + count]
                     + frac * row[..., at + 1: at + 1 + count])
            total = total + sign * value
    return total


def root_marginal(post: GridArray) -> GridArray:
    """(…, R) the roots' marginal posterior."""
    return np.asarray(post.sum(axis=-2))


def root_quantile(marginal: GridArray, q: float) -> IntArray:
    """(…,) index of the root grid point at the ``q`` quantile of the roots' marginal."""
    cdf = np.cumsum(marginal, axis=-1)
    return np.asarray((cdf < q).sum(axis=-1), dtype=np.int64)


def mass_above(marginal: GridArray, grid: Grid, scale: float) -> GridArray:
    """(…,) posterior probability that the root lies beyond ``scale``."""
    return np.asarray(marginal[..., grid.roots > scale].sum(axis=-1))
