r"""The ``speed`` learner: a Bayesian search along the demonstration's speed axis.

Scaling the DMP's weights, goal and start about the release pose scales the release velocity
(:mod:`study.learners.speed_model`): the landing is monotone in one scale factor s, s = 1 is
the demonstration, and the limits allow one interval of scales. A grid posterior over the root
s* (where the signed error crosses zero) and the slope, fed by the rating likelihood of the
study's condition, gives each feasible scale's probability to hit. The learner throws

1. the demonstration (s = 1, or the nearest feasible scale) first;
2. then the scale most likely to hit when that probability is at least
   :attr:`SpeedSettings.hit_threshold`; while it is lower, the posterior median of the root
   (bisection: with signed labels every rating halves the root's range);
3. **beyond reach**: when the root lies beyond the feasible scales with posterior probability
   :attr:`SpeedSettings.beyond_confidence`, the target cannot be reached along this axis: the
   learner says so (:attr:`BatchSpeed.stage` ``"beyond_reach"``, the record's reason) and throws
   the nearest reachable scale from then on instead of searching;
4. **refinement** (what one axis cannot reach): after :attr:`SpeedSettings.refine_after`
   confident misses (throws it expected to hit with probability ≥ 1/2), or
   :attr:`SpeedSettings.refine_budget` searching throws without a hit, the miss is taken to be
   sideways, which the speed axis cannot change. The scale is held and a second grid posterior,
   over the lateral offset of the landing, chooses a rotation of the base joint (a rotation
   about the vertical axis through the base moves the landing across the throw direction by
   the target distance times the angle). Only ratings that carry a distance inform it (stars,
   exact; signed buttons only by hit or not).

Every proposal is θ(s) plus, when refining, the base joint's offset: inside the limits by
construction. The learner draws no random numbers: its proposals are a pure function of its
ratings. Its state (settings, axis, every rating) round-trips through JSON, and a restored
learner rebuilds the posteriors by replaying the ratings in order: bit for bit the same.

:class:`BatchSpeed` runs B trials at once (the lockstep runner); each of its rows is bit for
bit :class:`SpeedLearner` of the same ratings (the grids are reduced row by row).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from study.learners import speed_model as sm
from study.learners.base import LearnerSetup, Rating, Ratings

if TYPE_CHECKING:
    from study.dmp import DMP, RolloutOperator

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_FORMAT = "throwlab.speed/1"
STAGES = ("search", "beyond_reach", "refine")
"""What the learner is doing: searching the speed axis, throwing the nearest reachable scale
because the target is beyond reach, or refining sideways."""


@dataclass(frozen=True)
class SpeedSettings:
    """The ``speed`` learner's settings (``[speed]`` of a study configuration).

    Validated values measured with ``throwlab reproduce --learners speed`` (see
    ``docs/learners.md``); lengths in metres, scales in units of the demonstration's speed.
    """

    first_scale: float = 1.0
    """The first throw's scale (1 = the demonstration)."""
    hit_threshold: float = 0.1
    """Throw where a hit is most probable once that probability is at least this; bisect below."""
    lapse: float = 0.05
    """Share of ratings the model takes to say nothing (uniform over the labels)."""
    border_spread: float = 0.5
    """Standard deviation of each rating border in the model, as a share of the border."""
    model_noise: float = 0.01
    """Standard deviation (m) of the signed error the line predicts, at the root."""
    model_noise_slope: float = 0.1
    """Its growth per metre of predicted error."""
    root_step: float = 0.004
    """Grid spacing of the root (scale units)."""
    beyond: float = 0.25
    """The root grid reaches this share beyond the largest feasible scale."""
    slope_min: float = 1.0
    """Smallest slope of the grid (m per unit scale)."""
    slope_max: float = 25.0
    """Largest slope of the grid (m per unit scale)."""
    n_slopes: int = 12
    """Slopes of the grid (log-spaced)."""
    relative_slope: tuple[float, float] = (0.5, 3.0)
    """The prior's range of the slope relative to the target distance over the root,
    k s* / D: a throw's range grows like s^p with p between 1 and 2 from a release near the
    base (the relative slope is p (1 − x₀/D), x₀ where a throw at s → 0 lands), flat inside
    this range, falling off outside it (:attr:`relative_slope_edge`)."""
    relative_slope_edge: float = 0.25
    """How fast the prior falls off outside that range: a Gaussian of this standard deviation
    in the log of the relative slope."""
    beyond_confidence: float = 0.95
    """Posterior probability of a root beyond the feasible scales that declares beyond reach."""
    refine_after: int = 3
    """Confident misses (expected hit probability ≥ 1/2) before the sideways refinement."""
    refine_budget: int = 15
    """Searching throws without a hit before the sideways refinement (the search alone hits
    within 11 on the default grid)."""
    lateral_span: float = 0.5
    """The refinement's grid of lateral offsets reaches ± this (m)."""
    lateral_step: float = 0.01
    """Its spacing (m)."""
    yaw_joint: int = 0
    """The joint that turns the arm about the vertical axis through the base (S1)."""
    star_borders: tuple[float, float, float] | None = None
    """The model's 4★/3★/2★ borders (m); ``None``: the study's ``[raters.unsigned] borders``."""
    signed_borders: tuple[float, float] | None = None
    """The model's short / long borders (m); ``None``: the study's ``[raters.signed]``."""
    sensor_noise: float = 0.0
    """The exact sensor's standard deviation per landing coordinate (m; ``[raters.exact]``)."""

    def __post_init__(self) -> None:
        problems = []
        if not self.first_scale > 0.0:
            problems.append("first_scale must be positive")
        for name in ("hit_threshold", "beyond_confidence"):
            if not 0.0 < getattr(self, name) < 1.0:
                problems.append(f"{name} must lie in (0, 1)")
        if not 0.0 <= self.lapse < 1.0:
            problems.append("lapse must lie in [0, 1)")
        for name in ("border_spread", "model_noise_slope", "beyond"):
            if not getattr(self, name) >= 0.0:
                problems.append(f"{name} must be ≥ 0")
        for name in ("model_noise", "root_step", "slope_min", "lateral_span", "lateral_step"):
            if not getattr(self, name) > 0.0:
                problems.append(f"{name} must be positive")
        lo, hi = self.relative_slope
        if not (0.0 < lo < hi and self.relative_slope_edge > 0.0):
            problems.append("relative_slope must be two increasing positive numbers and "
                            "relative_slope_edge positive")
        if not self.slope_max > self.slope_min:
            problems.append("slope_max must exceed slope_min")
        if self.n_slopes < 2 or self.refine_after < 1 or self.refine_budget < 1:
            problems.append("n_slopes must be at least 2 and refine_after at least 1")
        if problems:
            raise ValueError("speed settings: " + "; ".join(problems))

    def rating_model(self, condition: str, target_radius: float) -> sm.RatingModel:
        """The learner's model of a condition's ratings: the exact distance, stars or signed
        buttons (a condition judged against the previous throw, ``relative``, is taken for
        stars, its default labels), with these settings' borders.

        Raises:
            ValueError: an unknown condition, or the borders it needs are not set.
        """
        kind = "unsigned" if condition == "relative" else condition
        borders: tuple[float, ...] = ()
        if kind in ("unsigned", "signed"):
            given = self.star_borders if kind == "unsigned" else self.signed_borders
            if given is None:
                raise ValueError(f"the speed learner needs the {kind} rating borders")
            borders = tuple(float(b) for b in given)
        elif kind != "exact":
            raise ValueError(f"the speed learner has no rating model for condition {condition!r}")
        return sm.RatingModel(kind=kind, target_radius=float(target_radius), borders=borders,
                              border_spread=self.border_spread, model_noise=self.model_noise,
                              model_noise_slope=self.model_noise_slope, lapse=self.lapse,
                              sensor_noise=float(self.sensor_noise))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (tuples as lists)."""
        data: dict[str, Any] = json.loads(json.dumps(asdict(self)))
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SpeedSettings:
        """From :meth:`to_dict` (or any mapping of the fields)."""
        values = dict(data)
        for name in ("star_borders", "signed_borders", "relative_slope"):
            if values.get(name) is not None:
                values[name] = tuple(float(v) for v in values[name])
        return cls(**values)


@dataclass(frozen=True)
class SpeedAxis:
    """The scaled demonstrations θ(s) = θ_r + s (θ₀ − θ_r) and the feasible scales [0, s_max],
    with the base joint's feasible offsets for the refinement."""

    theta0: FloatArray
    rest: FloatArray
    s_max: float
    yaw_index: tuple[int, int]
    """Where the yaw joint's goal and start sit in θ (its weights stay)."""
    yaw_bounds: tuple[float, float]
    """Feasible offsets (rad) of the yaw joint."""

    @classmethod
    def build(cls, theta0: FloatArray, w: slice, g: slice, y0: slice, t: FloatArray,
              q: FloatArray, qd: FloatArray, qdd: FloatArray, release_time: float,
              limits: sm.Limits, yaw_joint: int = 0) -> SpeedAxis:
        """From the demonstration's θ₀ and its rollout (T, J) on the throw's time grid."""
        theta0 = np.array(theta0, dtype=float)
        pose = sm.release_pose(t, q, release_time)
        rest = sm.rest_theta(theta0, w, g, y0, pose)
        # a hair inside the bound: the rollout of θ(s) rounds differently from s (q₀ − q_r)
        s_max = sm.feasible_scale(q, qd, qdd, pose, limits) * (1.0 - 1e-9)
        yq = q[:, yaw_joint]
        p = float(limits.position[yaw_joint])
        yaw_bounds = (float(-p - np.min(yq)) * (1 - 1e-9), float(p - np.max(yq)) * (1 - 1e-9))
        for array in (theta0, rest):
            array.flags.writeable = False
        return cls(theta0, rest, float(s_max), (g.start + yaw_joint, y0.start + yaw_joint),
                   yaw_bounds)

    def thetas(self, scales: FloatArray, yaws: FloatArray) -> FloatArray:
        """(B, n_params) the throws at these scales with these yaw offsets."""
        theta = sm.scaled_thetas(self.theta0, self.rest, scales)
        for i in self.yaw_index:
            theta[:, i] += yaws
        return theta

    def coordinates(self, thetas: FloatArray) -> FloatArray:
        """(B, 2) scale and yaw of B θ (B, n_params) on this axis (least squares; exact up to
        rounding).

        Raises:
            ValueError: a θ is not a throw of this axis.
        """
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        basis = np.zeros((self.theta0.size, 2))
        basis[:, 0] = self.theta0 - self.rest
        basis[list(self.yaw_index), 1] = 1.0
        pinv = np.linalg.pinv(basis)  # (2, n_params)
        offset = thetas - self.rest
        # row by row (a reduction per row: the same bits whatever the batch)
        coef = np.stack([(offset * pinv[0]).sum(axis=1), (offset * pinv[1]).sum(axis=1)], axis=1)
        back = self.thetas(coef[:, 0], coef[:, 1])
        if not np.all(np.abs(back - thetas) <= 1e-9 * (1.0 + np.abs(thetas))):
            raise ValueError("θ is not a scaled demonstration of this speed learner")
        return np.asarray(coef)

    def to_dict(self) -> dict[str, Any]:
        return {"theta0": self.theta0.tolist(), "rest": self.rest.tolist(), "s_max": self.s_max,
                "yaw_index": list(self.yaw_index), "yaw_bounds": list(self.yaw_bounds)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SpeedAxis:
        theta0, rest = np.array(data["theta0"], dtype=float), np.array(data["rest"], dtype=float)
        for array in (theta0, rest):
            array.flags.writeable = False
        yi, yb = data["yaw_index"], data["yaw_bounds"]
        return cls(theta0, rest, float(data["s_max"]), (int(yi[0]), int(yi[1])),
                   (float(yb[0]), float(yb[1])))


@dataclass
class _Trial:
    """One trial's ratings: scale, yaw, the observation (label code or distance), the stage."""

    scales: list[float] = field(default_factory=list)
    yaws: list[float] = field(default_factory=list)
    obs: list[float] = field(default_factory=list)
    stages: list[int] = field(default_factory=list)
    expected: list[float] = field(default_factory=list)
    """The posterior probability of a hit the learner gave each throw when it proposed it."""


class BatchSpeed:
    """B ``speed`` learners side by side (row i: one trial), for the lockstep runner.

    Args:
        axis: the speed axis of the thrower.
        settings: the learner's settings.
        models: each trial's rating model.
        targets: (B, 2) target centres (m).
    """

    def __init__(self, axis: SpeedAxis, settings: SpeedSettings,
                 models: Sequence[sm.RatingModel], targets: FloatArray) -> None:
        self.axis, self.settings = axis, settings
        self.models = list(models)
        self.targets = np.asarray(targets, dtype=float).reshape(len(self.models), 2)
        b = len(self.models)
        s = settings
        self.grid = sm.Grid.build(axis.s_max, root_step=s.root_step, beyond=s.beyond,
                                  slope_min=s.slope_min, slope_max=s.slope_max,
                                  n_slopes=s.n_slopes)
        roots = self.grid.roots
        # candidate throws: the grid's roots within the feasible scales (above zero)
        self._candidates = np.flatnonzero((roots > 0) & (roots <= axis.s_max)).astype(np.int64)
        self._s_min = float(roots[self._candidates[0]])
        n_lat = int(round(s.lateral_span / s.lateral_step))
        self.offsets = np.arange(-n_lat, n_lat + 1, dtype=float) * s.lateral_step
        self.log_post = self._log_prior()
        self.lateral_log_post = np.zeros((b, self.offsets.size))
        self.stage = np.zeros(b, dtype=np.int64)
        self.confident_misses = np.zeros(b, dtype=np.int64)
        self.trials = [_Trial() for _ in range(b)]
        self.scale = np.zeros(b)
        self.yaw = np.zeros(b)
        self.expected_hit = np.zeros(b)
        """The posterior probability of a hit of each trial's next throw."""
        self._groups: dict[sm.RatingModel, IntArray] = {}
        for i, model in enumerate(self.models):
            self._groups.setdefault(model, np.zeros(0, dtype=np.int64))
            self._groups[model] = np.append(self._groups[model], i)
        self._decide(np.arange(b))

    def _log_prior(self) -> FloatArray:
        """(B, K, R) the log prior: flat in the root, the relative slope k s* / D flat within
        :attr:`SpeedSettings.relative_slope` and log-Gaussian outside."""
        s = self.settings
        reach = np.hypot(self.targets[:, 0], self.targets[:, 1])
        with np.errstate(divide="ignore"):
            log_rel = np.log(self.grid.slopes[None, :, None] * self.grid.roots[None, None, :]
                             / reach[:, None, None])
        lo, hi = np.log(s.relative_slope[0]), np.log(s.relative_slope[1])
        outside = np.maximum(lo - log_rel, 0.0) + np.maximum(log_rel - hi, 0.0)
        return np.asarray(-0.5 * (outside / s.relative_slope_edge) ** 2, dtype=sm.GRID_DTYPE)

    # ------------------------------------------------------------------ the thrower's side
    @property
    def means(self) -> FloatArray:
        """(B, n_params) each trial's next throw (the learner does not explore around it)."""
        return self.axis.thetas(self.scale, self.yaw)

    def peek(self, n: int, trials: IntArray) -> FloatArray:
        """(R, n, n_params) the next throw and, should the thrower refuse it, slower ones."""
        shrink = 0.98 ** np.arange(n)
        scales = (self.scale[trials][:, None] * shrink[None, :]).ravel()
        yaws = np.repeat(self.yaw[trials], n)
        return self.axis.thetas(scales, yaws).reshape(trials.size, n, -1)

    def skip(self, counts: IntArray, trials: IntArray) -> None:
        """Nothing to advance: the learner draws no random numbers."""

    @property
    def stages(self) -> list[str]:
        """Each trial's stage (:data:`STAGES`)."""
        return [STAGES[i] for i in self.stage.tolist()]

    # ------------------------------------------------------------------ learning
    def update(self, ratings: Ratings) -> None:
        """Learn from each rated trial's throw (its label, or for exact the measured distance)
        and decide its next throw."""
        observations: list[str | float | None] = [None] * len(self.models)
        for i in np.flatnonzero(ratings.rated).tolist():
            observations[i] = _observation(self.models[i], ratings.row(i))
        self.observe(ratings.theta, observations)

    def observe(self, thetas: FloatArray, observations: Sequence[str | float | None]) -> None:
        """Add each trial's rated throw (``None``: nothing was thrown) and decide the next.

        Args:
            thetas: (B, n_params) the thrown θ (scaled demonstrations of this axis).
            observations: per trial the label, or for an exact rating the measured distance.
        """
        rows = [i for i, o in enumerate(observations) if o is not None]
        if not rows:
            return
        values = np.empty(len(rows))
        thetas = np.asarray(thetas, dtype=float)
        coords = self.axis.coordinates(thetas[rows])
        # a throw the learner proposed (the usual case) keeps its exact scale and yaw
        proposed = np.all(thetas[rows] == self.means[rows], axis=1)
        coords[proposed] = np.stack([self.scale, self.yaw], axis=1)[rows][proposed]
        for j, i in enumerate(rows):
            model, o = self.models[i], observations[i]
            if model.kind == "exact":
                if isinstance(o, str) or not (np.isfinite(float(o)) and float(o) >= 0):  # type: ignore[arg-type]
                    raise ValueError(f"an exact rating is a distance ≥ 0 in metres, not {o!r}")
                values[j] = float(o)  # type: ignore[arg-type]
            else:
                values[j] = float(sm.label_codes(model, [str(o)])[0])
        self._record(np.array(rows, dtype=np.int64), coords[:, 0], coords[:, 1], values)
        self._decide(np.array(rows, dtype=np.int64))

    def _record(self, rows: IntArray, scales: FloatArray, yaws: FloatArray,
                values: FloatArray) -> None:
        """Ratings of these trials into their histories and posteriors (one product per rating
        model and label: each row's numbers are those of the row alone)."""
        stages = self.stage[rows]
        for j, i in enumerate(rows.tolist()):
            trial = self.trials[i]
            trial.scales.append(float(scales[j]))
            trial.yaws.append(float(yaws[j]))
            trial.obs.append(float(values[j]))
            trial.stages.append(int(stages[j]))
            trial.expected.append(float(self.expected_hit[i]))
            model = self.models[i]
            if stages[j] == 0 and not _is_hit(model, float(values[j])) \
                    and self.expected_hit[i] >= 0.5:
                self.confident_misses[i] += 1
        for model, members in self._groups.items():
            mine = np.flatnonzero(np.isin(rows, members))
            for sel, refine in ((mine[stages[mine] != 2], False), (mine[stages[mine] == 2], True)):
                if not sel.size:
                    continue
                if refine:
                    for j in sel.tolist():
                        i = int(rows[j])
                        distance = np.abs(self.offsets + self._reach(i) * yaws[j])
                        self.lateral_log_post[i] += np.log(
                            _lateral_probability(model, distance, float(values[j])))
                    continue
                self.log_post[rows[sel]] += self._log_likelihoods(model, scales[sel],
                                                                   values[sel])

    def _log_likelihoods(self, model: sm.RatingModel, scales: FloatArray,
                         values: FloatArray) -> NDArray[Any]:
        """(N, K, R) the log likelihood of N ratings of one model on the grid (one product per
        label: each rating's numbers are those it has alone)."""
        errors = self.grid.errors(scales)
        if model.kind == "exact":
            measured = values.astype(sm.GRID_DTYPE)[:, None, None]
            return np.asarray(np.log(sm.label_probability(model, errors, measured)))
        out = np.empty(errors.shape, dtype=sm.GRID_DTYPE)
        for code in np.unique(values).tolist():
            part = values == code
            out[part] = np.log(sm.label_probability(model, errors[part], code))
        return out

    def _replay(self, i: int, trial: _Trial) -> None:
        """Trial i's recorded ratings into its history and posteriors, as :meth:`_record` took
        them one by one (each rating's likelihood computed at once, added in the same order)."""
        scales, values = np.array(trial.scales), np.array(trial.obs)
        stages = np.array(trial.stages, dtype=np.int64)
        model = self.models[i]
        search = np.flatnonzero(stages != 2)
        lls = self._log_likelihoods(model, scales[search], values[search]) if search.size \
            else None
        k = 0
        mine = self.trials[i]
        for j in range(len(trial.obs)):
            stage, expected = int(stages[j]), float(trial.expected[j])
            if not 0 <= stage < len(STAGES):
                raise ValueError(f"not a speed state: stage {stage}")
            mine.scales.append(float(scales[j]))
            mine.yaws.append(float(trial.yaws[j]))
            mine.obs.append(float(values[j]))
            mine.stages.append(stage)
            mine.expected.append(expected)
            if stage == 0 and not _is_hit(model, float(values[j])) and expected >= 0.5:
                self.confident_misses[i] += 1
            if stage == 2:
                distance = np.abs(self.offsets + self._reach(i) * trial.yaws[j])
                self.lateral_log_post[i] += np.log(
                    _lateral_probability(model, distance, float(values[j])))
            else:
                assert lls is not None
                self.log_post[i] += lls[k]
                k += 1
        if trial.obs:
            self.stage[i] = int(stages[-1])
            self._decide(np.array([i], dtype=np.int64))

    def _reach(self, i: int) -> float:
        return float(np.hypot(*self.targets[i]))

    def _decide(self, rows: IntArray) -> None:
        """The next throw of these trials (module doc)."""
        s = self.settings
        grid, cands = self.grid, self._candidates
        post = sm.posterior(self.log_post[rows])
        first = np.array([len(self.trials[i].obs) == 0 for i in rows.tolist()])
        for model, members in self._groups.items():
            mine = np.flatnonzero(np.isin(rows, members))
            if not mine.size:
                continue
            ph = sm.hit_probability(post[mine], grid, model.target_radius, cands)
            best = ph.argmax(axis=1)
            p_best = ph[np.arange(mine.size), best]
            marginal = sm.root_marginal(post[mine])
            median = np.clip(sm.root_quantile(marginal, 0.5), cands[0], cands[-1])
            pick = np.where(p_best >= s.hit_threshold, cands[best], median)
            p_pick = np.where(p_best >= s.hit_threshold, p_best,
                              ph[np.arange(mine.size), np.searchsorted(cands, median)])
            above = sm.mass_above(marginal, grid, self.axis.s_max)
            below = 1.0 - sm.mass_above(marginal, grid, self._s_min * (1.0 - 1e-12))
            for j, i in enumerate(rows[mine].tolist()):
                stage = int(self.stage[i])
                if stage == 0 and max(above[j], below[j]) >= s.beyond_confidence \
                        and not first[mine[j]]:
                    stage = 1
                if stage == 0 and (self.confident_misses[i] >= s.refine_after
                                   or len(self.trials[i].obs) >= s.refine_budget):
                    stage = 2
                self.stage[i] = stage
                if first[mine[j]]:
                    self.scale[i] = min(max(s.first_scale, self._s_min), self.axis.s_max)
                    self.expected_hit[i] = 0.0
                elif stage == 1:
                    self.scale[i] = self.axis.s_max if above[j] >= below[j] else self._s_min
                    self.expected_hit[i] = 0.0
                elif stage == 2:
                    # hold the scale the search trusted when it started refining, then the thrown
                    trial = self.trials[i]
                    self.scale[i] = _held_scale(model, trial, float(grid.roots[median[j]])) \
                        if trial.stages[-1] == 0 else trial.scales[-1]
                    self.yaw[i], self.expected_hit[i] = self._lateral_pick(i, model)
                else:
                    self.scale[i] = grid.roots[pick[j]]
                    self.expected_hit[i] = p_pick[j]

    def _lateral_pick(self, i: int, model: sm.RatingModel) -> tuple[float, float]:
        """The yaw offset most likely to hit under the lateral posterior, and that chance."""
        reach = self._reach(i)
        p = np.exp(self.lateral_log_post[i] - self.lateral_log_post[i].max())
        p /= p.sum()
        # a yaw δ moves the landing sideways by reach·δ: it hits the offsets within the radius
        yaws = np.clip(-self.offsets / reach, *self.axis.yaw_bounds)
        within = np.abs(self.offsets[None, :] + reach * yaws[:, None]) <= model.target_radius
        chance = within @ p
        k = int(chance.argmax())
        return float(yaws[k]), float(chance[k])

    # ------------------------------------------------------------------ single trials
    def to_json(self, trial: int) -> str:
        """Trial ``trial``'s state, exactly the JSON its :class:`SpeedLearner` writes."""
        return _state_json(self, trial)

    def learner(self, i: int) -> SpeedLearner:
        """Trial i as a :class:`SpeedLearner` (the same state: same next throws)."""
        t = self.trials[i]
        return SpeedLearner._replayed(self.axis, self.settings, self.models[i],
                                      self.targets[i].tolist(), t)


def _observation(model: sm.RatingModel, rating: Rating) -> str | float:
    """What a rating tells the model: the label, or for exact the measured distance."""
    if model.kind == "exact":
        if rating.distance is None:
            raise ValueError("the speed learner needs the measured distance of an exact rating")
        return float(rating.distance)
    if rating.label is None:
        raise ValueError(f"the speed learner needs the label of a {model.kind} rating")
    return rating.label


def _held_scale(model: sm.RatingModel, trial: _Trial, median: float) -> float:
    """The scale the sideways refinement holds: the best-rated searching throw's (the highest
    grade, or the shortest exact distance; of equals the nearest to the posterior median of the
    root), or with signed buttons, which rate every sideways miss short or long, that median."""
    if model.kind == "signed":
        return median
    grade = [-v if model.kind == "exact" else v for v in trial.obs]
    best = max(range(len(grade)), key=lambda k: (grade[k], -abs(trial.scales[k] - median)))
    return trial.scales[best]


def _is_hit(model: sm.RatingModel, value: float) -> bool:
    if model.kind == "exact":
        return value <= model.target_radius
    return int(value) == (2 if model.kind == "signed" else 4)


def _lateral_probability(model: sm.RatingModel, distance: FloatArray, value: float
                         ) -> FloatArray:
    """P(observation | distance from the centre) for the sideways refinement: stars and exact
    by the distance, signed buttons by hit or miss only (the side they name is along)."""
    if model.kind == "signed":
        hit = sm.label_probability(model, distance, 2.0)
        return hit if int(value) == 2 else 1.0 - hit + model.lapse / 5.0
    return sm.label_probability(model, distance, value)


KIND = "speed"
"""This learner's name in the registry (``[learner] kind = "speed"``)."""


def _state_json(batch: BatchSpeed, i: int) -> str:
    t = batch.trials[i]
    state = {"format": _FORMAT, "settings": batch.settings.to_dict(),
             "model": json.loads(json.dumps(asdict(batch.models[i]))),
             "axis": batch.axis.to_dict(), "target": batch.targets[i].tolist(),
             "ratings": {"scale": t.scales, "yaw": t.yaws, "obs": t.obs, "stage": t.stages,
                         "expected": t.expected}}
    return json.dumps(state, allow_nan=False)


class SpeedLearner:
    """One trial's ``speed`` learner (the web engine's), with JSON state.

    Args: as :class:`BatchSpeed` for one trial (``target`` the (x, y) target centre).
    """

    def __init__(self, axis: SpeedAxis, settings: SpeedSettings, model: sm.RatingModel,
                 target: Sequence[float]) -> None:
        self._batch = BatchSpeed(axis, settings, [model], np.asarray(target, float)[None, :])

    @classmethod
    def _replayed(cls, axis: SpeedAxis, settings: SpeedSettings, model: sm.RatingModel,
                  target: Sequence[float], trial: _Trial) -> SpeedLearner:
        learner = cls(axis, settings, model, target)
        # each rating as it was recorded (its stage and the hit chance it was thrown with), the
        # posteriors summed in the same order, then the one decision that followed the last
        if len({len(trial.scales), len(trial.yaws), len(trial.obs), len(trial.stages),
                len(trial.expected)}) != 1:
            raise ValueError("not a speed state: the ratings' lists differ in length")
        learner._batch._replay(0, trial)
        return learner

    @property
    def batch(self) -> BatchSpeed:
        """This learner as a batch of one (what the thrower takes)."""
        return self._batch

    @property
    def mean(self) -> FloatArray:
        """The next throw θ (the learner's policy: it does not explore around it)."""
        return self._batch.means[0]

    @property
    def scale(self) -> float:
        """The next throw's scale."""
        return float(self._batch.scale[0])

    @property
    def stage(self) -> str:
        """``"search"``, ``"beyond_reach"`` or ``"refine"``."""
        return self._batch.stages[0]

    @property
    def expected_hit(self) -> float:
        """The posterior probability that the next throw hits."""
        return float(self._batch.expected_hit[0])

    @property
    def n_rollouts(self) -> int:
        return len(self._batch.trials[0].obs)

    def propose(self) -> FloatArray:
        """The next throw θ."""
        return self.mean

    def peek(self, n: int) -> FloatArray:
        """(n, n_params) the next throw and slower fallbacks (:meth:`BatchSpeed.peek`)."""
        return self._batch.peek(n, np.zeros(1, dtype=np.int64))[0]

    def skip(self, n: int) -> None:
        """Nothing to advance (no random numbers)."""

    @property
    def kind(self) -> str:
        """``"speed"``."""
        return KIND

    def update(self, rating: Rating) -> None:
        """Learn from a rated throw: its label, or for exact the measured distance (m)."""
        self.observe(rating.theta, _observation(self._batch.models[0], rating))

    def observe(self, theta: FloatArray, observation: str | float) -> None:
        """Add the rated throw: its label, or for exact the measured distance (m)."""
        self._batch.observe(np.asarray(theta, dtype=float)[None, :], [observation])

    def to_json(self) -> str:
        """Settings, axis, target and every rating (the posteriors are replayed from them)."""
        return _state_json(self._batch, 0)

    @classmethod
    def from_json(cls, text: str) -> SpeedLearner:
        state = json.loads(text)
        if not isinstance(state, dict) or state.get("format") != _FORMAT:
            raise ValueError(f"not a speed learner state (expected format {_FORMAT!r})")
        model = dict(state["model"])
        model["borders"] = tuple(model["borders"])
        r = state["ratings"]
        trial = _Trial([float(v) for v in r["scale"]], [float(v) for v in r["yaw"]],
                       [float(v) for v in r["obs"]], [int(v) for v in r["stage"]],
                       [float(v) for v in r["expected"]])
        return cls._replayed(SpeedAxis.from_dict(state["axis"]),
                             SpeedSettings.from_dict(state["settings"]),
                             sm.RatingModel(**model), state["target"], trial)


class SpeedThrower(Protocol):
    """What the speed learner reads of its thrower (:class:`study.thrower.Thrower` has it): the
    demonstration's DMP and its rollout on the throw's grid, the release time, the target
    radius, the robot's limits when there are any, and the thrower's own limit check."""

    @property
    def dmp(self) -> DMP: ...

    @property
    def operator(self) -> RolloutOperator: ...

    @property
    def release_time(self) -> float: ...

    @property
    def settings(self) -> Any: ...

    def within_limits(self, thetas: FloatArray) -> NDArray[np.bool_]: ...


def axis_of(thrower: SpeedThrower, yaw_joint: int = 0) -> SpeedAxis:
    """The speed axis of a thrower: the feasible scales from its limits (the scene's position and
    speed limits, or the robot's with accelerations), checked with the thrower's own check."""
    from sim.robot import POSITION_LIMITS, VELOCITY_LIMITS

    dmp = thrower.dmp
    robot = thrower.settings.robot_limits
    limits = sm.Limits(np.array(POSITION_LIMITS), np.array(VELOCITY_LIMITS)) if robot is None \
        else sm.Limits(np.array(robot.position), np.array(robot.velocity),
                       np.array(robot.acceleration))
    traj = thrower.operator(dmp.theta, accelerations=True)
    layout = dmp.slices
    axis = SpeedAxis.build(dmp.theta, layout.w, layout.g, layout.y0, traj.t, traj.q, traj.qd,
                           traj.qdd, thrower.release_time, limits, yaw_joint)
    # the bound is analytic; the rollout rounds: shrink until the thrower's check agrees
    s_max = axis.s_max
    for _ in range(60):
        if bool(thrower.within_limits(axis.thetas(np.array([s_max]), np.zeros(1)))[0]):
            break
        s_max *= 1.0 - 1e-7
    else:
        raise ValueError("the speed learner found no feasible scale of the demonstration")
    return SpeedAxis(axis.theta0, axis.rest, s_max, axis.yaw_index, axis.yaw_bounds)


def _settings_of(settings: Any) -> SpeedSettings:
    """The learner's settings from what the registry hands over: :class:`SpeedSettings` (a
    ``[speed]`` section resolved with the study's raters) or a mapping of them."""
    if isinstance(settings, SpeedSettings):
        return settings
    if isinstance(settings, Mapping):
        return SpeedSettings.from_dict(settings)
    raise ValueError("the speed learner takes its resolved settings (SpeedSection.for_raters), "
                     f"not {type(settings).__name__}")


def _parts(settings: Any, setup: LearnerSetup) -> tuple[SpeedAxis, SpeedSettings,
                                                        sm.RatingModel, tuple[float, float]]:
    if setup.thrower is None or setup.condition is None or setup.target is None:
        raise ValueError("the speed learner needs its thrower, condition and target")
    s = _settings_of(settings)
    thrower: SpeedThrower = setup.thrower  # type: ignore[assignment]
    key = (id(thrower), s.yaw_joint)
    axis = _AXES.get(key)
    if axis is None or _AXES_OF.get(key) is not thrower:
        axis = _AXES[key] = axis_of(thrower, s.yaw_joint)
        _AXES_OF[key] = thrower
    return axis, s, s.rating_model(setup.condition, thrower.settings.target_radius), setup.target


_AXES: dict[tuple[int, int], SpeedAxis] = {}
_AXES_OF: dict[tuple[int, int], Any] = {}
"""The speed axis of each thrower (built once per thrower: its check takes a few rollouts)."""


def build(settings: Any, setup: LearnerSetup) -> SpeedLearner:
    """A fresh speed learner for one run (the registry's builder)."""
    axis, s, model, target = _parts(settings, setup)
    return SpeedLearner(axis, s, model, target)


def build_batch(settings: Any, setups: Sequence[LearnerSetup]) -> BatchSpeed:
    """B speed learners in lockstep, each row bit for bit :func:`build`'s learner."""
    parts = [_parts(settings, setup) for setup in setups]
    return BatchSpeed(parts[0][0], parts[0][1], [p[2] for p in parts],
                      np.array([p[3] for p in parts], dtype=float))


def owns(state: Mapping[str, Any]) -> bool:
    """Whether a parsed JSON state is a speed learner's."""
    return state.get("format") == _FORMAT
