r"""``ordinal``: a learner that models the rating given θ (beyond the paper).

PoWER (:mod:`study.learners.power`) only ranks rewards; a rating says more. The signed buttons say
on which side of the target the ball fell and roughly how far (within or beyond the short / long
border), the stars how far, the exact sensor the distance. This learner keeps a model of the
throw's signed error :math:`e` (m, positive = long) as a function of the policy parameters and
throws where the model says a hit is most probable.

Model
-----
θ is seen in the explored space: :math:`x = (\theta - \theta_0)/s` on the entries whose scale
:math:`s` (per part ``w``, ``g``, ``y0``, like PoWER's σ) is not zero. The signed error is linear
there, :math:`e = a + b^\top x + \nu`, :math:`\nu \sim \mathcal N(0, \tau^2)` (the rater's border
noise and what the linear model misses), with the priors :math:`a \sim \mathcal N(0, s_a^2)`
(``prior_offset``) and :math:`b \sim \mathcal N(0, s_b^2 I)` (``prior_slope``: how far, in metres,
a step of one scale in one entry is expected to move the landing).

A rating is an interval-censored observation of :math:`e`: the study's rating borders (the hit
radius, the signed short / long borders, the star borders; :class:`RatingModel`) turn each label
into the set of signed errors it stands for, one interval for a signed label, two mirrored ones
for stars (``4★``: :math:`r < |e| \le b_1`) and for an exact distance :math:`d` (:math:`|e| = d`
within ``exact_width``). A lapse rate ``lapse`` lets any label be a slip (it then says nothing).
The posterior mode of :math:`(a, b)` given the kept ratings is found by expectation–maximisation
(the censored errors are the latent variables; exact for this model): the E-step replaces each
rating by the mean of its truncated normal, the M-step is the ridge regression of those means,
solved in the dual (one n × n system for the n kept ratings, whatever the dimension of θ). The
stars and the exact distance do not tell the side; their two intervals make the E-step a mixture,
and the model's sign is a convention (a model and its negation fit alike; the root is the same).

Steps
-----
After each rating the learner's mean (the policy it has learnt, :attr:`OrdinalLearner.mean`)
moves to the nearest point where the model predicts :math:`e = 0`, at most ``trust_radius``
scales from where it was (a trust region: the linear model is local), and the next throws are
drawn around it, :math:`x = c + \rho\,\eta`, :math:`\eta \sim \mathcal N(0, I)`. The exploration
size :math:`\rho` follows how sure the model is: ``explore`` times the predictive standard
deviation of :math:`e` at the mean over ``explore_reference`` metres, between ``explore_min``
and ``explore``.

When every kept rating falls on one side beyond the last border (``too_short`` only, ``too_long``
only, or ``1★`` only) nothing tells the direction: the model's slope is its prior's. The learner
then keeps moving: its exploration grows by ``grow`` per such rating (up to ``explore_max``)
until a rating falls elsewhere.

Limits: the learner does not know the robot's limits; the thrower re-proposes (:meth:`peek` /
:meth:`skip`, the thrower's one re-proposal policy) and throws the mean when every proposal is
rejected. After every ``backoff_after`` proposals drawn without a throw the mean backs off
``backoff`` of the way to the last thrown θ (which kept the limits), so a mean that stepped
beyond the limits comes back within the same iteration instead of wasting it.

State: :meth:`to_json` / :meth:`from_json` round-trip settings, kept ratings, mean, warm start and
the generator exactly, so a restored learner continues bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import log_ndtr, ndtr

from study.dmp import ParameterLayout
from study.learners.base import Rating
from study.learners.exploration import check_rest, keep_rest

FloatArray = NDArray[np.float64]

KIND = "ordinal"
"""The learner's name in the registry (``[learner] kind = "ordinal"``)."""
SHIPPED_SCALE_W = (0.0, 39.794, 0.0, 79.587, 0.0, 251.327, 0.0)
"""Default scale of the kernel weights: the shipped PoWER σ_w (the joints the demonstration
moves, S2, E1 and W1, 40 s times each one's speed limit)."""

FORMAT = "throwlab.ordinal/1"
"""The ``format`` of the learner's JSON state."""
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

RESTARTS = 3
"""Restarts of the EM fit for ratings that do not tell the side (stars, exact distances)."""
RESTART_SWEEPS = 8
"""EM sweeps of each restart."""
LAPSE_SCALE = 0.3
"""Spread (m) of the model with which a label's chance of being a slip is judged."""
SIGNED_LABELS = ("too_short", "short", "hit", "long", "too_long")
STAR_LABELS = ("1", "2", "3", "4", "5")


@dataclass(frozen=True)
class RatingModel:
    """The borders the learner assumes the raters use (m): the study's configuration, a prior
    that may be wrong (the stress suite makes it so)."""

    hit_radius: float
    """A hit: the landing within this of the target centre (the target's rim)."""
    short_border: float = 0.4
    """Signed: ``short`` up to this far short, ``too_short`` beyond."""
    long_border: float = 0.4
    """Signed: ``long`` up to this far long, ``too_long`` beyond."""
    star_borders: tuple[float, float, float] = (0.25, 0.5, 1.0)
    """Stars: outer distances of 4★, 3★ and 2★; 1★ beyond."""

    def __post_init__(self) -> None:
        values = (self.hit_radius, self.short_border, self.long_border, *self.star_borders)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"rating borders must be positive metres, got {values}")
        b = self.star_borders
        if len(b) != 3 or not self.hit_radius < b[0] < b[1] < b[2]:
            raise ValueError("star borders must be three increasing distances beyond the hit "
                             f"radius {self.hit_radius}, got {b}")
        if not (self.short_border > self.hit_radius and self.long_border > self.hit_radius):
            raise ValueError("the short and long borders must lie beyond the hit radius")

    def intervals(self, kind: str, rating: str | float, exact_width: float, far: float
                  ) -> tuple[tuple[float, float], ...]:
        """The signed errors (m) a rating stands for: one or two intervals ``(lo, hi)``; the
        last grade on a side stands for at most ``far`` beyond its border."""
        r = self.hit_radius
        if kind == "signed":
            table = {"too_short": (-self.short_border - far, -self.short_border),
                     "short": (-self.short_border, -r), "hit": (-r, r),
                     "long": (r, self.long_border),
                     "too_long": (self.long_border, self.long_border + far)}
            if rating not in table:
                raise ValueError(f"unknown signed label {rating!r}; allowed: "
                                 f"{', '.join(SIGNED_LABELS)}")
            return (table[str(rating)],)
        if kind == "unsigned":
            edges = (r, *self.star_borders, self.star_borders[2] + far)
            if rating not in STAR_LABELS:
                raise ValueError(f"unknown star label {rating!r}; allowed: "
                                 f"{', '.join(STAR_LABELS)}")
            stars = int(rating)
            if stars == 5:
                return ((-r, r),)
            lo, hi = edges[4 - stars], edges[5 - stars]
            return ((lo, hi), (-hi, -lo))
        if kind == "exact":
            d = float(rating)
            if not (math.isfinite(d) and d >= 0):
                raise ValueError(f"an exact rating is a distance ≥ 0 (m), got {rating!r}")
            if d <= exact_width:
                return ((-d - exact_width, d + exact_width),)
            return ((d - exact_width, d + exact_width), (-d - exact_width, -d + exact_width))
        raise ValueError(f"unknown rating kind {kind!r}; expected exact, unsigned or signed")

    def side_and_miss(self, kind: str, rating: str | float, far: float) -> tuple[int, float]:
        """The side a rating tells (−1 short, +1 long, 0 none) and about how far (m) the throw
        missed: the middle of the distances its label stands for (0 for a hit)."""
        if kind == "exact":
            return 0, float(rating)
        ints = self.intervals(kind, rating, 0.0, far)
        lo, hi = ints[0]
        if lo < 0 < hi:
            return 0, 0.0
        miss = 0.5 * (abs(lo) + abs(hi))
        side = (-1 if hi <= 0 else 1) if kind == "signed" else 0
        return side, miss

    def one_sided(self, kind: str, rating: str | float) -> int:
        """−1 / +1 when a rating lies beyond the last border on one side (``too_short`` /
        ``too_long``; 1★ counts as −1: a side is not known, only that it is far), else 0."""
        if kind == "signed":
            return -1 if rating == "too_short" else 1 if rating == "too_long" else 0
        if kind == "unsigned":
            return -1 if rating == "1" else 0
        return 0


@dataclass(frozen=True)
class OrdinalSettings:
    """The learner's settings (validated on construction). Lengths in metres."""

    scale_w: float | tuple[float, ...] = SHIPPED_SCALE_W
    """Scale of the kernel weights (the unit of x): a number or one per joint; 0 = not explored."""
    scale_g: float | tuple[float, ...] = 0.0
    """Scale of the goals (rad): a number or one per joint."""
    scale_y0: float | tuple[float, ...] = 0.0
    """Scale of the starts (rad): a number or one per joint."""
    prior_offset: float = 1.0
    """s_a: prior standard deviation of the signed error at the start (m)."""
    prior_slope: float = 0.04
    """s_b: prior standard deviation of the landing's change per unit step in one entry (m)."""
    noise: float = 0.06
    """τ: standard deviation of the signed error about the linear model (m)."""
    lapse: float = 0.03
    """Probability that a label is a slip and says nothing."""
    exact_width: float = 0.01
    """Half-width (m) of the interval an exact distance stands for."""
    far: float = 1.0
    """How far (m) beyond the last border a rating of the last grade is taken to lie at most."""
    trust_radius: float = 3.0
    """Largest step of the mean per rating at the start (in scales, Euclidean in x); it grows
    by ``expand`` while ratings stay on one side (or improve) and shrinks by ``shrink`` when they
    change side (or worsen), within ``radius_min`` … ``radius_max``."""
    expand: float = 1.5
    shrink: float = 0.5
    radius_min: float = 0.25
    radius_max: float = 30.0
    explore: float = 1.0
    """Exploration size ρ (in scales) while the model is unsure."""
    explore_min: float = 0.1
    """Smallest exploration size."""
    explore_max: float = 2.5
    """Largest exploration size (while every rating falls beyond the last border on one side)."""
    explore_reference: float = 0.6
    """How far (m) the last throw missed for the exploration to be ``explore``: ρ is
    ``explore`` × miss / reference, between ``explore_min`` and ``explore``."""
    grow: float = 1.25
    """Factor on the exploration per one-sided rating in a row."""
    backoff_after: int = 20
    """Rejected proposals in a row after which the mean backs off towards the last throw."""
    backoff: float = 0.5
    """How far it backs off (a share of the way to the last throw)."""
    start_at_rest: bool = False
    """``True``: explore without the direction that changes each joint's acceleration at t = 0
    (:mod:`study.learners.exploration`; when the learner is built with its DMP): every proposal
    starts as the demonstration does, as the ``[robot]`` acceleration limits need."""
    window: int = 30
    """Ratings kept (the newest): the linear model is local."""
    em_iterations: int = 40
    """Most EM sweeps per rating (it stops earlier when the fit settles)."""

    def __post_init__(self) -> None:
        positive = ("prior_offset", "prior_slope", "noise", "exact_width", "far", "trust_radius",
                    "explore", "explore_min", "explore_max", "explore_reference")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not 0 <= self.lapse < 1:
            raise ValueError(f"lapse must lie in [0, 1), got {self.lapse!r}")
        if not self.explore_min <= self.explore <= self.explore_max:
            raise ValueError("need explore_min ≤ explore ≤ explore_max, got "
                             f"{self.explore_min}, {self.explore}, {self.explore_max}")
        if not (math.isfinite(self.grow) and self.grow >= 1):
            raise ValueError(f"grow must be at least 1, got {self.grow!r}")
        if self.backoff_after < 1 or not 0 < self.backoff <= 1:
            raise ValueError("backoff_after must be at least 1 and backoff in (0, 1], got "
                             f"{self.backoff_after}, {self.backoff}")
        if self.window < 2:
            raise ValueError(f"window must be at least 2, got {self.window!r}")
        if self.em_iterations < 1:
            raise ValueError(f"em_iterations must be at least 1, got {self.em_iterations!r}")
        for name in ("scale_w", "scale_g", "scale_y0"):
            values = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if not np.all(np.isfinite(values)) or np.any(values < 0):
                raise ValueError(f"{name} must be scales ≥ 0, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for name in ("scale_w", "scale_g", "scale_y0"):
            if isinstance(data[name], tuple):
                data[name] = list(data[name])
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OrdinalSettings:
        data = dict(data)
        for name in ("scale_w", "scale_g", "scale_y0"):
            if isinstance(data.get(name), list):
                data[name] = tuple(float(v) for v in data[name])
        return cls(**data)


@dataclass
class _Fit:
    """The model's posterior mode over the kept ratings."""

    offset: float = 0.0
    slope: FloatArray = field(default_factory=lambda: np.zeros(0))
    alpha: FloatArray = field(default_factory=lambda: np.zeros(0))
    inverse: NDArray[np.floating[Any]] = field(default_factory=lambda: np.zeros((0, 0)))


class OrdinalLearner:
    """The ``ordinal`` learner over a packed DMP parameter vector θ.

    Args:
        theta: the start θ₀ (the demonstration's DMP).
        layout: where w, g and y0 sit in θ.
        settings: :class:`OrdinalSettings`.
        rating_model: the borders the raters are assumed to use.
        seed: seed of the exploration generator (PCG64).

    The ratings tell their kind: a label of the signed buttons, a number of stars, or an exact
    distance (:class:`study.learners.Rating`); a run is rated in one kind.
    """

    kind: ClassVar[str] = KIND

    def __init__(self, theta: ArrayLike, layout: ParameterLayout, settings: OrdinalSettings,
                 rating_model: RatingModel, seed: int | None = None,
                 rest: ArrayLike | None = None) -> None:
        origin = np.array(theta, dtype=float)
        if origin.shape != (layout.size,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"θ must be {layout.size} finite values, got {origin.shape}")
        self.layout = layout
        self.settings = settings
        self.rating_model = rating_model
        self.rating_kind = "signed"
        """The kind of the ratings seen (``exact``, ``unsigned`` or ``signed``)."""
        self.origin = origin
        scale = layout.broadcast(settings.scale_w, settings.scale_g, settings.scale_y0)
        self._dims = np.flatnonzero(scale > 0)
        if self._dims.size == 0:
            raise ValueError("no entry of θ is explored: every scale is 0")
        self._scale = scale[self._dims]
        self.rest = check_rest(rest, layout)
        """The directions removed from the exploration (:mod:`study.learners.exploration`)."""
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._center = np.zeros(self._dims.size)
        self._anchor = np.zeros(self._dims.size)  # the last thrown x
        self._rho = settings.explore
        self._radius = settings.trust_radius
        self._last: tuple[int, float] = (0, -1.0)  # the last rating's side and miss
        self._streak = 0  # one-sided ratings in a row
        self._drawn = 0  # proposals drawn since the last rating
        self._n = 0
        self._x: list[FloatArray] = []
        self._intervals: list[tuple[tuple[float, float], ...]] = []
        self._warm: list[float] = []
        self._fit = _Fit(slope=np.zeros(self._dims.size))

    # -- policy ------------------------------------------------------------------------------

    @property
    def mean(self) -> FloatArray:
        """The policy learnt so far: θ at the model's predicted hit (a copy)."""
        return self._theta(self._center)

    @property
    def n_rollouts(self) -> int:
        return self._n

    def _theta(self, x: FloatArray) -> FloatArray:
        theta = self.origin.copy()
        theta[self._dims] += self._scale * x
        return theta

    def _x_of(self, theta: FloatArray) -> FloatArray:
        return (theta[self._dims] - self.origin[self._dims]) / self._scale

    def propose(self, n: int | None = None) -> FloatArray:
        """The next proposal around the mean (or ``n`` of them, (n, n_params))."""
        if n is None:
            return self._draw()
        return np.stack([self._draw() for _ in range(n)]) if n > 0 \
            else np.zeros((0, self.layout.size))

    def _draw(self) -> FloatArray:
        s = self.settings
        if self._drawn and self._drawn % s.backoff_after == 0:
            # that many proposals were rejected (beyond the limits): the mean backs off halfway
            # towards the last thrown θ, which kept them
            self._center = self._center + s.backoff * (self._anchor - self._center)
        self._drawn += 1
        eta = self._rng.standard_normal(self._dims.size)
        if self.rest is not None:
            full = np.zeros(self.layout.size)
            full[self._dims] = eta
            eta = keep_rest(full, self.rest, self.layout)[self._dims]
        return self._theta(self._center + self._rho * eta)

    def peek(self, n: int) -> FloatArray:
        """The next ``n`` proposals, not drawn (the state is left as it was)."""
        state = self._rng.bit_generator.state
        saved = (self._center.copy(), self._drawn)
        try:
            return self.propose(n)
        finally:
            self._rng.bit_generator.state = state
            self._center, self._drawn = saved

    def skip(self, n: int) -> None:
        """Move past ``n`` proposals, as if drawn."""
        for _ in range(max(int(n), 0)):
            self._draw()

    # -- learning ----------------------------------------------------------------------------

    def update(self, rating: Rating) -> None:
        """Learn from a rated throw: its label (signed or stars) or, for the exact condition,
        its measured distance; refit and move the mean."""
        if rating.label is not None:
            kind = "signed" if rating.label in SIGNED_LABELS else "unsigned"
            self.observe(rating.theta, kind, rating.label)
        elif rating.distance is not None:
            self.observe(rating.theta, "exact", rating.distance)
        else:
            raise ValueError("an ordinal learner needs the rating's label or exact distance")

    def observe(self, theta: ArrayLike, kind: str, rating: str | float) -> None:
        """Record a thrown θ and its rating of ``kind`` (``exact``: the distance in m;
        ``unsigned``: ``"1"``…``"5"``; ``signed``: a button), refit and move the mean."""
        theta_ = np.array(theta, dtype=float)
        if theta_.shape != (self.layout.size,) or not np.all(np.isfinite(theta_)):
            raise ValueError(f"θ must be {self.layout.size} finite values, got {theta_.shape}")
        s = self.settings
        intervals = self.rating_model.intervals(kind, rating, s.exact_width, s.far)
        self.rating_kind = kind
        x = self._x_of(theta_)
        warm = self._predict(x)[0]
        if warm == 0.0:  # a fresh model is symmetric: the first unsided rating is taken as short
            warm = -self.rating_model.side_and_miss(kind, rating, s.far)[1]
        self._x.append(x)
        self._intervals.append(intervals)
        self._warm.append(warm)
        if len(self._x) > s.window:
            del self._x[0], self._intervals[0], self._warm[0]
        # the fit's inverse belongs to the ratings before; predictions below use the new fit
        self._n += 1
        self._drawn = 0
        self._anchor = x
        far = self.rating_model.one_sided(kind, rating)
        self._streak = self._streak + 1 if far else 0
        self._refit()
        side, miss = self.rating_model.side_and_miss(kind, rating, s.far)
        self._step(side, miss)

    def _predict(self, x: FloatArray) -> tuple[float, float]:
        """Mean and standard deviation of the model's e at x."""
        s, fit = self.settings, self._fit
        mean = fit.offset + float(fit.slope @ x)
        prior = s.prior_offset**2 + s.prior_slope**2 * float(x @ x)
        if not self._x:
            return mean, math.sqrt(prior)
        k = s.prior_offset**2 + s.prior_slope**2 * (np.stack(self._x) @ x)
        var = prior - float(k @ fit.inverse @ k)
        return mean, math.sqrt(max(var, 0.0))

    def _refit(self) -> None:
        s = self.settings
        X = np.stack(self._x)
        n = X.shape[0]
        gram = s.prior_offset**2 + s.prior_slope**2 * (X @ X.T)
        inverse = np.linalg.inv(gram + s.noise**2 * np.eye(n))
        smoother = gram @ inverse
        lo, hi, member = _interval_table(self._intervals)
        starts = [np.array(self._warm)]
        if self.rating_kind != "signed" and n >= 3:
            # unsided ratings: EM may settle on a wrong side for some throws; restart from the
            # sides a root along the fitted slope would give them, keep the most probable fit
            along = X @ self._fit.slope if self._fit.slope.size else X[:, 0]
            miss = np.abs(np.array(self._warm))
            order = np.sort(along)
            for cut in order[np.linspace(0, n - 1, min(n, RESTARTS), dtype=int)]:
                starts.append(np.where(along <= cut, -miss, miss))
        best: tuple[float, FloatArray] | None = None
        for start, mu in enumerate(starts):
            # the restarts only need to show which sides fit best: a few sweeps each
            sweeps = s.em_iterations if start == 0 else min(s.em_iterations, RESTART_SWEEPS)
            for _ in range(sweeps):
                target = _e_step(mu, s.noise, lo, hi, member, s.lapse, self.rating_kind)
                new = smoother @ target
                done = float(np.max(np.abs(new - mu))) < 1e-6
                mu = new
                if done:
                    break
            if len(starts) > 1:
                score = _log_posterior(mu, inverse @ _e_step(mu, s.noise, lo, hi, member,
                                                             s.lapse, self.rating_kind),
                                       gram, s.noise, lo, hi, member)
            else:
                score = 0.0
            if best is None or score > best[0]:
                best = (score, mu)
        assert best is not None
        mu = best[1]
        target = _e_step(mu, s.noise, lo, hi, member, s.lapse, self.rating_kind)
        alpha = inverse @ target
        self._warm = list(mu)
        self._fit = _Fit(offset=s.prior_offset**2 * float(alpha.sum()),
                         slope=s.prior_slope**2 * (X.T @ alpha), alpha=alpha, inverse=inverse)

    def _step(self, side: int, miss: float) -> None:
        """Move the mean towards the model's root (in the trust region) and size the
        exploration; ``side`` −1 / +1 / 0 and ``miss`` (m, about how far the throw missed) are
        what the rating said."""
        s, fit = self.settings, self._fit
        if self._streak >= len(self._x):  # every kept rating beyond the last border
            self._rho = min(s.explore_max, max(self._rho, s.explore) * s.grow)
            self._last = (side, miss)
            return
        last_side, last_miss = self._last
        if side and last_side:
            self._radius *= s.expand if side == last_side else s.shrink
        elif not side and not last_side and last_miss > 0:
            self._radius *= s.expand if miss < last_miss else s.shrink
        self._radius = min(s.radius_max, max(s.radius_min, self._radius))
        self._last = (side, miss)
        slope2 = float(fit.slope @ fit.slope)
        if slope2 > 0:
            # towards the model's root nearest to the demonstration (x = 0): the least change
            # of the demonstration the model expects to hit
            root = -fit.offset * fit.slope / slope2
            step = root - self._center
            norm = float(np.linalg.norm(step))
            if norm > self._radius:
                step *= self._radius / norm
            self._center = self._center + step
        self._rho = min(s.explore, max(s.explore_min, s.explore * miss / s.explore_reference))

    # -- state -------------------------------------------------------------------------------

    def to_json(self) -> str:
        state = {
            "format": FORMAT,
            "layout": {"n_joints": self.layout.n_joints, "n_kernels": self.layout.n_kernels},
            "settings": self.settings.to_dict(),
            "rating_model": asdict(self.rating_model),
            "rating_kind": self.rating_kind,
            "origin": self.origin.tolist(),
            "center": self._center.tolist(),
            "anchor": self._anchor.tolist(),
            "rho": self._rho,
            "radius": self._radius,
            "last": list(self._last),
            "streak": self._streak,
            "drawn": self._drawn,
            "n_rollouts": self._n,
            "x": [x.tolist() for x in self._x],
            "intervals": [[list(i) for i in ints] for ints in self._intervals],
            "warm": list(self._warm),
            "generator": self._rng.bit_generator.state,
            "rest": None if self.rest is None else self.rest.tolist(),
        }
        return json.dumps(_finite(state), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> OrdinalLearner:
        state = _unfinite(json.loads(text))
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError(f"not an ordinal learner state (expected format {FORMAT!r})")
        model = state["rating_model"]
        model["star_borders"] = tuple(model["star_borders"])
        learner = cls(state["origin"], ParameterLayout(**state["layout"]),
                      OrdinalSettings.from_dict(state["settings"]), RatingModel(**model),
                      rest=state["rest"])
        learner.rating_kind = str(state["rating_kind"])
        learner._center = np.array(state["center"], dtype=float)
        learner._anchor = np.array(state["anchor"], dtype=float)
        learner._rho = float(state["rho"])
        learner._radius = float(state["radius"])
        learner._last = (int(state["last"][0]), float(state["last"][1]))
        learner._streak = int(state["streak"])
        learner._drawn = int(state["drawn"])
        learner._n = int(state["n_rollouts"])
        learner._x = [np.array(x, dtype=float) for x in state["x"]]
        learner._intervals = [tuple((float(a), float(b)) for a, b in ints)
                              for ints in state["intervals"]]
        learner._warm = [float(v) for v in state["warm"]]
        learner._rng.bit_generator.state = state["generator"]
        if learner._x:
            learner._refit_from_warm()
        return learner

    def _refit_from_warm(self) -> None:
        """Rebuild the fit of the stored warm start (exactly what the last refit produced)."""
        s = self.settings
        X = np.stack(self._x)
        gram = s.prior_offset**2 + s.prior_slope**2 * (X @ X.T)
        inverse = np.linalg.inv(gram + s.noise**2 * np.eye(X.shape[0]))
        lo, hi, member = _interval_table(self._intervals)
        target = _e_step(np.array(self._warm), s.noise, lo, hi, member, s.lapse, self.rating_kind)
        alpha = inverse @ target
        self._fit = _Fit(offset=s.prior_offset**2 * float(alpha.sum()),
                         slope=s.prior_slope**2 * (X.T @ alpha), alpha=alpha, inverse=inverse)


def _interval_table(intervals: list[tuple[tuple[float, float], ...]]
                    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """(n, 2) lower and upper edges and which of the two slots each rating uses."""
    n = len(intervals)
    lo = np.zeros((n, 2))
    hi = np.zeros((n, 2))
    member = np.zeros((n, 2), dtype=bool)
    for i, ints in enumerate(intervals):
        for j, (a, b) in enumerate(ints):
            lo[i, j], hi[i, j], member[i, j] = a, b, True
    return lo, hi, member


def _log_posterior(mu: FloatArray, alpha: FloatArray, gram: FloatArray, tau: float,
                   lo: FloatArray, hi: FloatArray, member: NDArray[np.bool_]) -> float:
    """The log posterior (up to a constant) of a fit: each rating's log probability under the
    model's prediction ``mu`` with noise τ, plus the prior's −½ αᵀKα."""
    m = mu[:, None]
    with np.errstate(divide="ignore"):
        p = np.where(member, ndtr((hi - m) / tau) - ndtr((lo - m) / tau), 0.0).sum(axis=1)
        log_likelihood = float(np.log(np.maximum(p, 1e-300)).sum())
    return log_likelihood - 0.5 * float(alpha @ gram @ alpha)


def _log_phi(z: FloatArray) -> FloatArray:
    return -0.5 * z * z - _LOG_SQRT_2PI


def _e_step(mu: FloatArray, tau: float, lo: FloatArray, hi: FloatArray,
            member: NDArray[np.bool_], lapse: float, kind: str) -> FloatArray:
    """Each rating's expected signed error given the model's prediction ``mu``: the mean of the
    normal N(mu, τ²) truncated to its intervals, mixed with ``mu`` itself by the lapse
    responsibility."""
    m = mu[:, None]
    a = np.where(member, (lo - m) / tau, -np.inf)
    b = np.where(member, (hi - m) / tau, np.inf)
    # mirror intervals that lie mostly above the mean, for accurate tails
    flip = member & (np.nan_to_num(a, neginf=-1e300) + np.nan_to_num(b, posinf=1e300) > 0)
    a2 = np.where(flip, -b, a)
    b2 = np.where(flip, -a, b)
    log_b, log_a = log_ndtr(b2), log_ndtr(a2)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_p = log_b + np.log1p(-np.exp(np.minimum(log_a - log_b, 0.0)))
        log_p = np.where(member, log_p, -np.inf)
        ratio = (np.exp(_log_phi(np.where(np.isfinite(a2), a2, 0.0)) - log_p)
                 * np.isfinite(a2)
                 - np.exp(_log_phi(np.where(np.isfinite(b2), b2, 0.0)) - log_p)
                 * np.isfinite(b2))
    ratio = np.where(member, np.where(flip, -ratio, ratio), 0.0)
    top = np.max(log_p, axis=1, keepdims=True)
    weight = np.where(member, np.exp(log_p - top), 0.0)
    total = weight.sum(axis=1)
    mean = mu + tau * (weight * ratio).sum(axis=1) / total
    if lapse > 0:
        # a slip explains a label only where even a wide model (LAPSE_SCALE) finds it unlikely:
        # judged with τ alone, a model far off at the start would call every label a slip
        wide = np.where(member, ndtr((hi - m) / LAPSE_SCALE) - ndtr((lo - m) / LAPSE_SCALE), 0.0)
        chance = 0.2 if kind != "exact" else 0.005
        likelihood = wide.sum(axis=1)
        slip = lapse * chance / (lapse * chance + (1 - lapse) * likelihood)
        mean = (1 - slip) * mean + slip * mu
    return mean


def _finite(value: Any) -> Any:
    """JSON has no infinity: ±inf become the strings "inf" / "-inf"."""
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


def _unfinite(value: Any) -> Any:
    if value == "inf":
        return math.inf
    if value == "-inf":
        return -math.inf
    if isinstance(value, list):
        return [_unfinite(v) for v in value]
    if isinstance(value, dict):
        return {k: _unfinite(v) for k, v in value.items()}
    return value
