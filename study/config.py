"""The study configuration: one TOML file, validated with pydantic.

A file holds the study's name and rating conditions, the targets, the maximum number of
iterations, the DMP and PoWER settings, the throw settings, the exact reward's scale and the
simulated raters' borders and noise. Every key is optional (the defaults are the paper's
simulated set-up, §4.1) and unknown keys are errors. ``study/default_study.toml``, shipped with
the package, spells out every default with a comment (:func:`default_config`).

A bad file raises :class:`ConfigError` whose message names each offending field by its path and
says why, e.g. ``targets.diameter: must be greater than 0 (got -0.1)``; TOML syntax errors give
the line and column.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import ErrorDetails

from sim.demonstration import Demonstration, DemonstrationError, choose_demonstration
from sim.limits import JointLimits
from sim.modes import PhysicsMode
from study import conditions
from study.dmp import ALPHA_X, ALPHA_Z, N_KERNELS, ParameterLayout
from study.learners import DEFAULT_KIND, LEARNERS, Learner, LearnerSetup, build_learner
from study.learners.ordinal import OrdinalSettings, RatingModel
from study.learners.power import PoWER, TieBreak
from study.learners.speed import SpeedSettings
from study.raters import (
    BORDER_NOISE,
    RELATIVE_JND,
    RELATIVE_NOISE,
    SIGNED_BORDER,
    STAR_BORDERS,
    Rater,
    RaterModel,
    Seed,
)
from study.rewards import reward_for
from study.texts import (
    DEFAULT_QUESTIONNAIRE,
    ITEM_KINDS,
    QUESTIONNAIRE_ITEMS,
    CompletionUrl,
    Language,
    QuestionnaireItem,
    TextSettings,
    WebUrl,
)

DEFAULT_STUDY_FILE = "default_study.toml"
"""The default configuration's file name inside the ``study`` package."""

DEFAULT_DISTANCES = (2.4, 2.578, 2.756, 2.933, 3.111, 3.289, 3.467, 3.644, 3.822, 4.0)
"""Ten target distances (m) evenly spaced from 2.4 m to 4.0 m, rounded to the millimetre."""

PRESETS: dict[str, dict[str, float]] = {
    "simulation": {"diameter": 0.10, "ball_diameter": 0.067},
    "real": {"diameter": 0.20, "ball_diameter": 0.13},
}
"""Target and ball diameters (m): the paper's simulated target (10 cm; the ball is the
simulation's 6.7 cm one) and its real basket (20 cm) with a 13 cm ball."""


class ConfigError(ValueError):
    """An invalid study configuration; the message lists every problem (``field.path: why``)."""

    def __init__(self, problems: list[str], source: str = "study configuration") -> None:
        self.problems = problems
        """One ``field.path: reason`` line per problem."""
        super().__init__(f"invalid {source}:\n  " + "\n  ".join(problems))


def _sigma(value: object) -> float | tuple[float, ...]:
    """A standard deviation: a number ≥ 0, or a non-empty list of them (one per joint)."""
    def number(v: object) -> float | None:
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) \
            and v >= 0
        return float(v) if ok else None  # type: ignore[arg-type]

    if (single := number(value)) is not None:
        return single
    if isinstance(value, list | tuple) and value:
        values = [number(v) for v in value]
        if all(v is not None for v in values):
            return tuple(v for v in values if v is not None)
    raise ValueError("must be a number ≥ 0, or a list of them (one per joint)")


def _condition_name(name: str) -> str:
    """A condition a study may name: one rewarded on its own (:func:`study.conditions.
    reward_types`, read at validation, so a registered condition is one)."""
    if name not in (kinds := conditions.reward_types()):
        quoted = [repr(k) for k in kinds]
        choices = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"
        raise ValueError(f"must be {choices}")
    return name


Sigma = Annotated[float | tuple[float, ...], BeforeValidator(_sigma)]
ConditionName = Annotated[str, AfterValidator(_condition_name)]
Metres = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TargetSettings(_Section):
    """``[targets]``: where the targets are and how big."""

    preset: Literal["simulation", "real"] = "simulation"
    """Sizes of the simulated target or the real basket (:data:`PRESETS`)."""
    distances: tuple[Metres, ...] = Field(default=DEFAULT_DISTANCES, min_length=1)
    """Horizontal distances (m) from the robot base, on the +x axis."""
    diameter: Metres = PRESETS["simulation"]["diameter"]
    """Target diameter (m); the preset's if omitted."""
    ball_diameter: Metres = PRESETS["simulation"]["ball_diameter"]
    """Ball diameter (m); the preset's if omitted."""

    @model_validator(mode="before")
    @classmethod
    def _sizes_from_preset(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("preset", "simulation") in PRESETS:
            return {**PRESETS[data.get("preset", "simulation")], **data}
        return data

    @property
    def radius(self) -> float:
        """Hit radius (m): a throw hits when it lands at most this far from the target centre."""
        return self.diameter / 2

    @property
    def positions(self) -> list[tuple[float, float]]:
        """Target centres (x, y) in metres."""
        return [(d, 0.0) for d in self.distances]


class DMPSettings(_Section):
    """``[dmp]``: the movement primitive (:mod:`study.dmp`)."""

    n_kernels: int = Field(default=N_KERNELS, ge=2)
    """Kernels per joint."""
    alpha_z: float = Field(default=ALPHA_Z, gt=0, allow_inf_nan=False)
    """Spring constant α_z (β_z = α_z/4)."""
    alpha_x: float = Field(default=ALPHA_X, gt=0, allow_inf_nan=False)
    """Canonical-system decay α_x."""


class PowerSettings(_Section):
    """``[power]``: exploration and update of the PoWER learner (:mod:`study.learners.power`).

    The default σ come from the sweep of ``python -m study.batch.tune`` (report:
    ``study/batch/tuning.md``), run on the kinematic model over all three paper rewards with the
    shipped raters and the centred demonstration, one setting for all of them: only the joints
    the demonstration moves (S2, E1, W1) explore, their weights with σ_w = 40 s times each
    joint's speed limit; goals and starts do not explore (σ_g = σ_y0 = 0: y0 does not move the
    landing, the spring forgets the start long before the release); L = 5.
    Exploring S1, S3 and E2 only scatters throws sideways (none of the labelled rewards tells
    the side).
    """

    sigma_w: Sigma = (0.0, 39.794, 0.0, 79.587, 0.0, 251.327, 0.0)
    """Exploration standard deviation of the kernel weights: a number, or one per joint."""
    sigma_g: Sigma = 0.0
    """Exploration standard deviation of the goals (rad): a number, or one per joint."""
    sigma_y0: Sigma = 0.0
    """Exploration standard deviation of the starts (rad): a number, or one per joint."""
    n_best: int = Field(default=5, ge=1)
    """Size L of the importance sampler."""
    tie_break: TieBreak = "newest"
    """Which of equally rewarded rollouts ranks first: ``"newest"`` or ``"oldest"``."""
    start_at_rest: bool = False
    """``true``: every proposal starts as the demonstration does (each joint's exploration
    without the direction that changes its acceleration at t = 0,
    :mod:`study.learners.exploration`), as the ``[robot]`` acceleration limits need;
    ``false`` (default): the paper's Gaussian exploration."""
    seed: int | None = Field(default=None, ge=0, lt=2**63)
    """Base seed. Omitted: every run draws a fresh seed (keep it with the run to replay it).
    Given: run ``k`` gets :meth:`seed_for_run` ``(k)``, so a whole study replays."""

    def seed_for_run(self, run: int) -> int:
        """The learner seed of run number ``run`` (≥ 0), below 2**63.

        From :class:`numpy.random.SeedSequence` of ``(seed, run)``, or of fresh OS entropy when
        no base seed is configured.
        """
        entropy = None if self.seed is None else [self.seed, run]
        state = np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0]
        return int(state >> np.uint64(1))

    def learner(self, theta: ArrayLike, layout: ParameterLayout, seed: int | None) -> PoWER:
        """A fresh :class:`~study.learners.power.PoWER` learner with these settings, starting at
        θ."""
        return PoWER(theta, layout, sigma_w=self.sigma_w, sigma_g=self.sigma_g,
                     sigma_y0=self.sigma_y0, n_best=self.n_best, seed=seed,
                     tie_break=self.tie_break)


_ORDINAL = OrdinalSettings()  # the defaults of [ordinal]


class OrdinalConfig(_Section):
    """``[ordinal]``: the ``ordinal`` learner (:mod:`study.learners.ordinal`; every field is
    :class:`~study.learners.ordinal.OrdinalSettings`'s, validated there too). The rating borders
    it assumes default to the shipped raters' (``[raters]``); a study that changes those sets
    them here too (the batch study takes them from its raters)."""

    scale_w: Sigma = _ORDINAL.scale_w
    """Scale of the kernel weights (the unit of the explored space): a number or one per joint;
    0 = not explored. Default: the shipped PoWER σ_w."""
    scale_g: Sigma = _ORDINAL.scale_g
    """Scale of the goals (rad): a number or one per joint."""
    scale_y0: Sigma = _ORDINAL.scale_y0
    """Scale of the starts (rad): a number or one per joint."""
    prior_offset: float = _ORDINAL.prior_offset
    prior_slope: float = _ORDINAL.prior_slope
    noise: float = _ORDINAL.noise
    lapse: float = _ORDINAL.lapse
    exact_width: float = _ORDINAL.exact_width
    far: float = _ORDINAL.far
    trust_radius: float = _ORDINAL.trust_radius
    expand: float = _ORDINAL.expand
    shrink: float = _ORDINAL.shrink
    radius_min: float = _ORDINAL.radius_min
    radius_max: float = _ORDINAL.radius_max
    explore: float = _ORDINAL.explore
    explore_min: float = _ORDINAL.explore_min
    explore_max: float = _ORDINAL.explore_max
    explore_reference: float = _ORDINAL.explore_reference
    grow: float = _ORDINAL.grow
    backoff_after: int = _ORDINAL.backoff_after
    backoff: float = _ORDINAL.backoff
    start_at_rest: bool = _ORDINAL.start_at_rest
    window: int = _ORDINAL.window
    em_iterations: int = _ORDINAL.em_iterations
    hit_radius: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    """The hit border the learner assumes (m); omitted: the target radius."""
    short_border: float = Field(default=0.4, gt=0, allow_inf_nan=False)
    long_border: float = Field(default=0.4, gt=0, allow_inf_nan=False)
    star_borders: tuple[float, float, float] = (0.25, 0.5, 1.0)

    @model_validator(mode="after")
    def _valid(self) -> OrdinalConfig:
        self.settings()  # OrdinalSettings checks every value (its message names the field)
        return self

    def settings(self) -> OrdinalSettings:
        """The learner's settings."""
        data = self.model_dump(exclude={"hit_radius", "short_border", "long_border",
                                        "star_borders"})
        return OrdinalSettings(**data)

    def rating_model(self, target_radius: float) -> RatingModel:
        """The borders the learner assumes, the hit border the target radius unless given."""
        return RatingModel(hit_radius=self.hit_radius or target_radius,
                           short_border=self.short_border, long_border=self.long_border,
                           star_borders=self.star_borders)


class LearnerSettings(_Section):
    """``[learner]``: which learner the study's runs learn with (:mod:`study.learners`)."""

    kind: str = DEFAULT_KIND
    """``"power"`` (default): PoWER, the paper's learner, with its settings in ``[power]``.
    Each learner's settings are in a section of its own."""

    kinds: tuple[str, ...] | None = None
    """A between-participant factor: each participant learns with one of these (every run of
    theirs), counterbalanced with the condition order (each cell of learner × order as often);
    omitted: every participant with ``kind``."""

    @field_validator("kind")
    @classmethod
    def _registered(cls, kind: str) -> str:
        if kind not in LEARNERS:
            raise ValueError(f"unknown learner {kind!r}; choose from {', '.join(LEARNERS)}")
        return kind

    @field_validator("kinds")
    @classmethod
    def _all_registered(cls, kinds: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if kinds is None:
            return None
        unknown = [k for k in kinds if k not in LEARNERS]
        if unknown or not kinds or len(set(kinds)) != len(kinds):
            raise ValueError(f"kinds must name different registered learners "
                             f"({', '.join(LEARNERS)}), got {list(kinds)}")
        return kinds

    def factor(self) -> tuple[str, ...]:
        """The learners participants are assigned to: ``kinds``, or ``kind`` alone."""
        return self.kinds if self.kinds is not None else (self.kind,)


_SPEED = SpeedSettings()


class SpeedSection(_Section):
    """``[speed]``: the ``speed`` learner (:mod:`study.learners.speed`), a Bayesian search along
    the demonstration's speed axis. The defaults were chosen on the kinematic model with another
    base seed than the reproduced one (``docs/learners-speed.md``); see
    :class:`study.learners.speed.SpeedSettings` for what each one means."""

    first_scale: float = Field(default=_SPEED.first_scale, gt=0, allow_inf_nan=False)
    hit_threshold: float = Field(default=_SPEED.hit_threshold, gt=0, lt=1)
    lapse: float = Field(default=_SPEED.lapse, ge=0, lt=1)
    border_spread: NonNegative = _SPEED.border_spread
    model_noise: Metres = _SPEED.model_noise
    model_noise_slope: NonNegative = _SPEED.model_noise_slope
    root_step: float = Field(default=_SPEED.root_step, gt=0, le=0.1)
    beyond: NonNegative = _SPEED.beyond
    slope_min: float = Field(default=_SPEED.slope_min, gt=0, allow_inf_nan=False)
    slope_max: float = Field(default=_SPEED.slope_max, gt=0, allow_inf_nan=False)
    n_slopes: int = Field(default=_SPEED.n_slopes, ge=2, le=64)
    relative_slope: tuple[float, float] = _SPEED.relative_slope
    relative_slope_edge: float = Field(default=_SPEED.relative_slope_edge, gt=0)
    beyond_confidence: float = Field(default=_SPEED.beyond_confidence, gt=0, lt=1)
    refine_after: int = Field(default=_SPEED.refine_after, ge=1)
    refine_budget: int = Field(default=_SPEED.refine_budget, ge=1)
    lateral_span: Metres = _SPEED.lateral_span
    lateral_step: Metres = _SPEED.lateral_step
    yaw_joint: int = Field(default=_SPEED.yaw_joint, ge=0, le=6)
    star_borders: tuple[Metres, Metres, Metres] | None = None
    """The learner's prior of the 4★/3★/2★ borders (m); omitted: ``[raters.unsigned] borders``."""
    signed_borders: tuple[Metres, Metres] | None = None
    """The learner's prior of the short / long borders (m); omitted: ``[raters.signed]``."""

    @model_validator(mode="after")
    def _valid(self) -> SpeedSection:
        self.for_raters((0.25, 0.5, 1.0), (0.4, 0.4), 0.0)  # SpeedSettings' own checks
        return self

    def for_raters(self, star_borders: tuple[float, ...], signed_borders: tuple[float, ...],
                   sensor_noise: float) -> SpeedSettings:
        """These settings with the study's rater borders where ``[speed]`` sets none."""
        data = self.model_dump()
        data["star_borders"] = tuple(self.star_borders or star_borders)
        data["signed_borders"] = tuple(self.signed_borders or signed_borders)
        return SpeedSettings(**data, sensor_noise=float(sensor_noise))

    def for_study(self, config: StudyConfig) -> SpeedSettings:
        """:meth:`for_raters` of a study's ``[raters]``."""
        raters = config.raters
        return self.for_raters(tuple(raters.unsigned.borders),
                               (raters.signed.short_border, raters.signed.long_border),
                               raters.exact.noise)


class ThrowSettings(_Section):
    """``[throw]``: how a rollout is executed."""

    mode: PhysicsMode = "dynamic"
    """``"dynamic"``: PyBullet motors track the trajectory; ``"kinematic"``: forward kinematics
    at the release and closed-form ballistics (fast, for batch work)."""
    dt: float = Field(default=1 / 240, gt=0, allow_inf_nan=False)
    """Sample interval (s) of the DMP rollout sent to the robot."""
    release_time: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    """When the hand lets go (s from the start). Omitted: the demonstration's release time."""
    demonstration: str = Field(default="centre", min_length=1)
    """The throw the DMP is fitted to: ``"centre"`` (lands at the centre of the target range,
    at most 75 % of any joint's speed limit), ``"short"`` (the former 1.99 m throw, short of
    every target, kept for comparison) or the path of a lab's own recording (CSV or NPZ: time,
    the seven joint angles and the release time; see :mod:`sim.demonstration`)."""
    executor: Literal["pybullet", "external"] = "pybullet"
    """Who executes a participant's throw: ``"pybullet"`` (the headless scene; the participant
    watches its 3D recording) or ``"external"`` (a robot bridge fetches the planned trajectory,
    at ``dt``, held to the ``[robot]`` limits, executes it on a real robot and reports back;
    the participant watches the robot in the room)."""


class RobotSettings(_Section):
    """``[robot]``: the real robot behind the ``external`` executor (:mod:`sim.limits`)."""

    speed_margin: float = Field(default=0.9, gt=0, le=1, allow_inf_nan=False)
    """Fraction of every joint position, speed and acceleration limit a trajectory handed to the
    robot may use (0.9: 90 %)."""
    acceleration_limits: tuple[Annotated[float, Field(gt=0, allow_inf_nan=False)], ...] | None \
        = Field(default=None, min_length=7, max_length=7)
    """Joint acceleration limits (rad/s², S1 … W2) before the margin; omitted:
    :data:`sim.robot.ACCELERATION_LIMITS` (an assumption: top speed from rest in 0.1 s)."""
    lease_seconds: float = Field(default=30.0, gt=0, le=3600, allow_inf_nan=False)
    """How long a bridge holds a handed-out throw; a throw not reported within it is handed out
    again (to a bridge that replaced one that disappeared)."""

    def limits(self) -> JointLimits:
        """The limits a trajectory handed to the robot must keep."""
        return JointLimits.pa10(self.speed_margin, self.acceleration_limits)


class RewardSettings(_Section):
    """``[rewards]``: the reward functions' settings (:mod:`study.rewards`)."""

    exact_scale: Metres = 0.2
    """Length scale s (m) of the exact reward r = exp(−d/s) (0.2 m; ``python -m study.batch.tune``
    keeps it fixed while it sweeps the learner)."""


class UnsignedRaterSettings(_Section):
    """``[raters.unsigned]``: the simulated five-star rater."""

    borders: tuple[Metres, Metres, Metres] = STAR_BORDERS
    """Outer distances (m) of 4★, 3★ and 2★, increasing; within the target radius is 5★."""
    noise: NonNegative = BORDER_NOISE
    """Standard deviation (m) of the noise on each border at each judgement."""


class SignedRaterSettings(_Section):
    """``[raters.signed]``: the simulated too-short … too-long rater."""

    short_border: Metres = SIGNED_BORDER
    """How far short (m) a throw is still ``short`` rather than ``too_short``."""
    long_border: Metres = SIGNED_BORDER
    """How far long (m) a throw is still ``long`` rather than ``too_long``."""
    noise: NonNegative = BORDER_NOISE
    """Standard deviation (m) of the noise on both borders at each judgement."""


class ExactSensorSettings(_Section):
    """``[raters.exact]``: the distance sensor."""

    noise: NonNegative = 0.0
    """Standard deviation (m) of the measurement noise on each landing coordinate."""


class RelativeRaterSettings(_Section):
    """``[raters.relative]``: the rater who judges against the previous throw."""

    jnd: NonNegative = RELATIVE_JND
    """Just-noticeable improvement (m)."""
    noise: NonNegative = RELATIVE_NOISE
    """Standard deviation (m) of the perceived improvement."""


class RaterSettings(_Section):
    """``[raters.*]``: the simulated raters of batch runs and bots (:mod:`study.raters`)."""

    unsigned: UnsignedRaterSettings = UnsignedRaterSettings()
    signed: SignedRaterSettings = SignedRaterSettings()
    exact: ExactSensorSettings = ExactSensorSettings()
    relative: RelativeRaterSettings = RelativeRaterSettings()


class EnrolmentSettings(_Section):
    """``[enrolment]``: who may still join a participant study, and when one has dropped out."""

    max_participants: int | None = Field(default=None, ge=1)
    """The study closes once this many participants count (``quota_counts``); no quota if
    omitted. Test, excluded and withdrawn participants never count."""
    quota_counts: Literal["finished", "all"] = "finished"
    """What counts against the quota: finished participants only, or all who joined."""
    inactive_after_minutes: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    """A participant who has not finished and did nothing for this long is marked dropped;
    never if omitted."""
    reuse_dropout_slots: bool = False
    """A dropout's (and a withdrawn participant's) condition-order slot goes to the next
    participant, so the orders stay balanced among those who finish."""


CameraMode = Literal["follow", "fixed"]
"""How the participant's 3D view films a throw (``[view] camera``,
:mod:`server.participants.camera`)."""


class ViewSettings(_Section):
    """``[view]``: how the participant's 3D view films the throw and what it shows besides."""

    camera: CameraMode = "follow"
    """``follow`` (default): the overview of the robot until the release, then the camera moves
    to a close shot of the landing centred on the target (a 10 cm target about 36 px wide at
    1366 × 768). ``fixed``: the whole throw from one camera, robot, flight and landing zone in
    view, the plain simulation view a replication of the paper needs (the paper does not describe
    a moving camera), at the price of a small target (about 12 px wide at 1366 × 768). A stored
    configuration keeps the camera its participants saw."""

    landing_inset: StrictBool = False
    """A small top-down picture of the landing zone over the 3D view, shown once the ball has
    landed: the target and where the ball came down, nothing else (no rings or scale that would
    suggest where a rating's borders lie). Off by default: it makes the error easier to read than
    the paper's participants had it, so a study opts in (and says so), and a stored
    configuration keeps showing what its participants saw."""


class StudyConfig(_Section):
    """A whole study configuration (the TOML file's top level)."""

    name: str = Field(default="Throwing with ratings", min_length=1)
    """Study title shown to the experimenter."""
    slug: str = Field(default="throwing", pattern=r"^[a-z0-9]+(-[a-z0-9]+)*$")
    """URL name of the study: lower-case letters, digits and single hyphens."""
    conditions: tuple[ConditionName, ...] = Field(default=("unsigned", "signed"), min_length=1)
    """Rating conditions each participant goes through (order counterbalanced): conditions of
    :mod:`study.conditions` rewarded on their own (``unsigned``, ``signed``, ``exact``, …; a
    participant study takes those a person rates in)."""
    max_iterations: int = Field(default=120, ge=1)
    """Throws per run at most; a participant's run ends earlier at the first 5★ / hit."""
    external_id_params: tuple[Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")], ...] \
        = ("PROLIFIC_PID",)
    """Query parameters of the study link that carry an external participant id."""
    completion_code: str | None = Field(default=None, min_length=1, max_length=64)
    """Code shown at the end (e.g. for a crowdsourcing platform); a random one per participant
    if omitted."""
    completion_url: CompletionUrl | None = None
    """Where the participant goes at the end, after the code is shown: an http(s) URL with a
    ``{code}`` placeholder (e.g. ``https://app.prolific.com/submissions/complete?cc={code}``)."""
    return_url: WebUrl | None = None
    """Where a participant who declines or cannot take part goes back to (an http(s) URL)."""
    language: Language = "en"
    """The participant pages' language (``<html lang>`` and the translation table's strings)."""
    strings: dict[str, Annotated[str, Field(max_length=2000)]] = {}
    """``[strings]``: overrides of the translation table's strings, by key (the server checks
    the keys)."""
    texts: TextSettings = TextSettings()
    questionnaire: tuple[QuestionnaireItem, ...] = DEFAULT_QUESTIONNAIRE
    """``[[questionnaire]]``: the closing questionnaire's items in order (none: ``[]``)."""
    targets: TargetSettings = TargetSettings()
    dmp: DMPSettings = DMPSettings()
    learner: LearnerSettings = LearnerSettings()
    power: PowerSettings = PowerSettings()
    speed: SpeedSection = SpeedSection()
    ordinal: OrdinalConfig = OrdinalConfig()
    throw: ThrowSettings = ThrowSettings()
    robot: RobotSettings = RobotSettings()
    rewards: RewardSettings = RewardSettings()
    raters: RaterSettings = RaterSettings()
    enrolment: EnrolmentSettings = EnrolmentSettings()
    view: ViewSettings = ViewSettings()

    @model_validator(mode="after")
    def _consistent(self) -> StudyConfig:
        if len(set(self.conditions)) != len(self.conditions):
            raise ValueError(f"conditions: each condition at most once, got {self.conditions}")
        ids = [item.id for item in self.questionnaire]
        if twice := sorted({i for i in ids if ids.count(i) > 1}):
            raise ValueError(f"questionnaire: item ids must differ, {', '.join(twice)} repeated")
        radius = self.targets.radius
        stars = self.raters.unsigned.borders
        if not radius < stars[0] < stars[1] < stars[2]:
            raise ValueError(f"raters.unsigned.borders: must increase, beyond the target radius "
                             f"{radius} m, got {list(stars)}")
        signed = self.raters.signed
        if min(signed.short_border, signed.long_border) <= radius:
            raise ValueError(f"raters.signed: borders must lie beyond the target radius {radius} m")
        try:
            self.demonstration()
        except DemonstrationError as exc:  # the file the user named
            raise ValueError(f"throw.demonstration: {exc}") from exc
        except ValueError as exc:  # the generated throw: the targets the user wrote are too far
            if self.throw.demonstration != "centre":
                raise ValueError(f"throw.demonstration: {exc}") from exc
            raise ValueError(f"targets.distances: out of the robot's reach: the demonstration "
                             f"lands at the centre of the target range, and {exc}") from exc
        return self

    def demonstration(self) -> Demonstration:
        """The demonstration this configuration chooses (``[throw] demonstration``), for its
        target range and scene."""
        distances = self.targets.distances
        return choose_demonstration(self.throw.demonstration,
                                    centre=(min(distances) + max(distances)) / 2,
                                    preset="real" if self.targets.preset == "real" else "sim")

    def learner_settings(self, kind: str | None = None) -> Any:
        """The settings section of the study's learner, or of learner ``kind`` (``[power]``
        for PoWER)."""
        return getattr(self, LEARNERS[kind or self.learner.kind].section)

    def make_learner(self, setup: LearnerSetup, kind: str | None = None) -> Learner:
        """A fresh learner of the study's ``[learner] kind`` (or of ``kind``, a participant's
        cell of ``[learner] kinds``) with its settings (:func:`study.learners.build_learner`;
        a section that needs the rest of the study, as ``[speed]`` needs the raters' borders,
        is resolved by its ``for_study``)."""
        name = kind or self.learner.kind
        section = self.learner_settings(name)
        resolve = getattr(section, "for_study", None)
        return build_learner(name, section if resolve is None else resolve(self), setup)

    def reward(self, reward_type: str, rating: str | float) -> float:
        """The reward of a rating (:func:`study.reward_for` with this exact scale)."""
        return reward_for(reward_type, rating, scale=self.rewards.exact_scale)

    def rater_model(self) -> RaterModel:
        """The simulated people and sensor of this configuration (``[raters.*]``)."""
        r = self.raters
        return RaterModel(
            target_radius=self.targets.radius,
            star_borders=r.unsigned.borders,
            star_noise=r.unsigned.noise,
            signed_short_border=r.signed.short_border,
            signed_long_border=r.signed.long_border,
            signed_noise=r.signed.noise,
            relative_jnd=r.relative.jnd,
            relative_noise=r.relative.noise,
            exact_noise=r.exact.noise,
        )

    def rater(self, reward_type: str, seed: Seed = None, *,
              relative: bool = False) -> Rater:
        """The simulated rater of ``reward_type`` with these settings.

        Args:
            reward_type: ``"exact"``, ``"unsigned"``, ``"signed"`` (or another condition of
                :mod:`study.conditions` rewarded on its own).
            seed: integer seed, a generator to draw from, or None.
            relative: judge against the previous throw (:class:`study.RelativeRater`,
                unsigned or signed labels).
        """
        kinds = conditions.reward_types()
        if reward_type not in kinds or (relative and reward_type == "exact"):
            raise ValueError(f"no {'relative ' if relative else ''}rater for {reward_type!r}; "
                             f"expected {'unsigned or signed' if relative else kinds}")
        model = self.rater_model()
        if relative:
            return model.rater("relative", seed, relative_labels=reward_type)  # type: ignore[arg-type]
        return model.rater(reward_type, seed)

    def to_toml(self) -> str:
        """This configuration as TOML text that :func:`parse_config` reads back equal."""
        return _to_toml(self.model_dump(mode="json", exclude_none=True, by_alias=True))


def parse_config(text: str, source: str = "study configuration") -> StudyConfig:
    """Validate a study configuration from TOML text.

    Raises:
        ConfigError: bad TOML syntax (with line and column), unknown keys, wrong types or values;
            the message names each field by its dotted path and says why.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError([f"invalid TOML: {error}"], source) from None
    try:
        return StudyConfig.model_validate(data)
    except ValidationError as error:
        raise ConfigError([_describe(e) for e in _root_causes(error.errors())],
                          source) from None


def load_config(path: str | Path) -> StudyConfig:
    """Read and validate the study configuration file at ``path`` (see :func:`parse_config`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError([f"cannot read: {error}"], str(path)) from None
    return parse_config(text, str(path))


def default_config() -> StudyConfig:
    """The configuration shipped with the package (``study/default_study.toml``)."""
    text = resources.files("study").joinpath(DEFAULT_STUDY_FILE).read_text(encoding="utf-8")
    return parse_config(text, DEFAULT_STUDY_FILE)


def _describe(error: ErrorDetails) -> str:
    """One pydantic error as ``dotted.path: reason (got value)``."""
    loc = _without_union_tags(error["loc"])
    path = "".join(f"[{part}]" if isinstance(part, int) else f".{part}" for part in loc)
    path = path.lstrip(".")
    message, kind = error["msg"], error["type"]
    if kind == "union_tag_invalid":
        tag = error.get("ctx", {}).get("tag")
        return f"{path}.kind: unknown item kind {json.dumps(tag)}; kinds: {', '.join(ITEM_KINDS)}"
    if kind == "union_tag_not_found":
        return f"{path}.kind: required ({', '.join(ITEM_KINDS)})"
    if kind == "extra_forbidden":
        allowed = _allowed_keys(error["loc"][:-1])
        return f"{path}: unknown key; allowed: {', '.join(allowed)}"
    if kind == "missing":
        return f"{path}: required"
    if kind == "too_short":
        return f"{path}: must have at least {error.get('ctx', {}).get('min_length')} item(s)"
    if message.startswith("Value error, "):
        message = message.removeprefix("Value error, ")
        if not path:  # a whole-file check names its own fields
            return message
    message = re.sub(r"^\w+ should", "must", message)
    value = error.get("input")
    if isinstance(value, str | int | float | bool):
        message += f" (got {json.dumps(value)})"
    return f"{path}: {message}"


def _without_union_tags(loc: tuple[int | str, ...]) -> tuple[int | str, ...]:
    """``loc`` without the tag pydantic puts after a questionnaire item's index
    (``questionnaire.0.choice.choices`` is ``questionnaire[0].choices`` to the researcher)."""
    out: list[int | str] = []
    for i, part in enumerate(loc):
        if i == 2 and loc[0] == "questionnaire" and part in ITEM_KINDS:
            continue
        out.append(part)
    return tuple(out)


def _root_causes(errors: list[ErrorDetails]) -> list[ErrorDetails]:
    """Drop a container's length error when one of its items is itself invalid."""
    def inside(error: ErrorDetails, container: ErrorDetails) -> bool:
        outer = container["loc"]
        return len(error["loc"]) > len(outer) and error["loc"][:len(outer)] == outer

    return [e for e in errors
            if not (e["type"] == "too_short" and any(inside(other, e) for other in errors))]


def _allowed_keys(loc: tuple[int | str, ...]) -> list[str]:
    """The keys of the section at ``loc`` (pydantic's, with a questionnaire item's tag)."""
    if len(loc) == 3 and loc[0] == "questionnaire" and loc[2] in ITEM_KINDS:
        return list(QUESTIONNAIRE_ITEMS[str(loc[2])].model_fields)
    model: type[BaseModel] = StudyConfig
    for part in loc:
        annotation = model.model_fields[str(part)].annotation
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return [field.alias or name for name, field in model.model_fields.items()]


def _to_toml(data: dict[str, Any]) -> str:
    """TOML for a dict of scalars, lists of scalars and nested dicts (tables)."""
    def value(v: Any) -> str:
        if isinstance(v, dict):  # an inline table (a questionnaire item)
            pairs = (f"{key_text(k)} = {value(item)}" for k, item in v.items())
            return "{" + ", ".join(pairs) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(value(item) for item in v) + "]"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        return json.dumps(v)  # a JSON string is a valid TOML basic string

    def key_text(key: str) -> str:
        """A bare key, or a quoted one (a ``[strings]`` key such as ``"done.copy"``)."""
        return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)

    def tables(prefix: str, content: dict[str, Any]) -> list[str]:
        """This table's block (if it has plain keys), then its sub-tables' blocks."""
        lines = [f"{key_text(key)} = {value(v)}" for key, v in content.items()
                 if not isinstance(v, dict)]
        blocks = ["\n".join([f"[{prefix}]", *lines] if prefix else lines)] if lines else []
        for key, v in content.items():
            if isinstance(v, dict):
                blocks += tables(f"{prefix}.{key}" if prefix else key, v)
        return blocks

    return "\n\n".join(tables("", data)) + "\n"
