"""Exploration a robot can execute: perturbations of θ that leave the start of the throw at rest.

A DMP rollout starts at rest at y₀ with the acceleration
:math:`\\ddot y(0) = (\\alpha_z\\beta_z (g - y_0) + f(1)) / \\tau^2` (:mod:`study.dmp`, eq. 1 at
:math:`x = 1`): a Gaussian perturbation of the first kernels' weights changes it at once, so the
commanded acceleration jumps at t = 0, which the ``[robot]`` acceleration limits reject (PoWER
needed 18 proposals per iteration under them, almost all rejected at t = 0). :func:`rest_directions`
gives, per joint, the direction in a learner's exploration units along which a perturbation moves
:math:`\\ddot y(0)`; :func:`keep_rest` removes that component from each joint's exploration (an
orthogonal projection in those units), so every proposal starts with the demonstration's own
acceleration. The removed direction weighs mostly on the first two kernels, which hardly move the
landing (the release is decided by the kernels around it), so what the exploration can reach is
almost unchanged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from study.dmp import ParameterLayout, forcing_basis

FloatArray = NDArray[np.float64]


def rest_directions(layout: ParameterLayout, scale: ArrayLike, alpha_z: float,
                    alpha_x: float) -> FloatArray:
    """(J, K + 2): per joint, how a unit step of each of its parameters (weights, goal, start),
    in units of ``scale`` (n_params,), changes the acceleration at t = 0 (times τ²)."""
    n_kernels = layout.n_kernels
    basis = forcing_basis(np.ones(1), n_kernels, alpha_x)[0]  # f(1) = basis · w
    spring = alpha_z * alpha_z / 4.0
    response = np.concatenate([basis, [spring, -spring]])
    return response * np.asarray(scale, dtype=float)[_index(layout)]


def keep_rest(noise: FloatArray, directions: FloatArray, layout: ParameterLayout) -> FloatArray:
    """``noise`` (..., n_params) without its component along each joint's direction (a copy);
    a joint that does not explore (a zero direction) is left as it is. Row by row the same bits
    whatever the batch."""
    index = _index(layout)
    parts = noise[..., index]  # (..., J, K + 2)
    # sums term by term in a fixed order: the same bits for a row whatever the batch around it
    norm = np.zeros(directions.shape[0])
    dot = np.zeros(parts.shape[:-1])
    for k in range(directions.shape[1]):
        norm = norm + directions[:, k] * directions[:, k]
        dot = dot + parts[..., k] * directions[:, k]
    coefficient = np.divide(dot, norm, out=np.zeros_like(dot), where=norm > 0)
    out = np.array(noise, dtype=float, copy=True)
    out[..., index] = parts - coefficient[..., None] * directions
    return out


def check_rest(rest: ArrayLike | None, layout: ParameterLayout) -> FloatArray | None:
    """The directions removed from the exploration (``None``: none), checked: (J, K + 2)."""
    if rest is None:
        return None
    directions = np.array(rest, dtype=float)
    if directions.shape != (layout.n_joints, layout.n_kernels + 2) \
            or not np.all(np.isfinite(directions)):
        raise ValueError(f"rest must be ({layout.n_joints}, {layout.n_kernels + 2}) finite "
                         f"values, got {directions.shape}")
    return directions


def _index(layout: ParameterLayout) -> NDArray[np.intp]:
    """(J, K + 2) the positions in θ of each joint's weights, goal and start."""
    w, g, y0 = layout.unpack(np.arange(layout.size, dtype=float))
    return np.concatenate([w, g[:, None], y0[:, None]], axis=1).astype(np.intp)
