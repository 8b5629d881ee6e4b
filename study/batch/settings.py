"""The batch study's settings: the grid of trials, the run's settings, and each trial's seed.

A *trial* is one learning run: a fresh PoWER learner starts at the DMP fitted to the
demonstration and throws ``iterations`` times at one target, each throw rated by a simulated
rater of one condition. The *grid* is conditions × targets × trials. Batch trials continue to
the maximum number of iterations and the first hit is read off afterwards
(:mod:`study.batch.analysis`).

Conditions (:mod:`study.conditions`, the one registry; :data:`study.raters.CONDITIONS`):

- ``exact``: the exact sensor measures the distance from the target; ``reward_for("exact", d)``.
- ``unsigned``: a simulated person gives one to five stars (absolute borders with noise).
- ``signed``: a simulated person presses too short / short / hit / long / too long.
- ``relative``: beyond the paper, a simulated person who judges each throw against the
  previous one (:class:`study.raters.RelativeRater`) on the labels named by
  ``RunSettings.relative_labels`` (five stars by default, see :data:`DEFAULT_RELATIVE_LABELS`).

Determinism: every trial owns its seed, derived by :func:`trial_seed` from the base seed and
(condition, target index, trial index) with :class:`numpy.random.SeedSequence`, never from the
worker or the chunk that runs it. The trial's seed is split once more into the learner's
exploration stream and the rater's noise stream. So results are the same whatever the executor,
the number of workers and the chunk size.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.modes import PHYSICS_MODES, PhysicsMode
from study import conditions
from study.config import StudyConfig, default_config, load_config
from study.learners import DEFAULT_KIND
from study.raters import (
    BORDER_MODELS,
    RELATIVE_LABELS,
    BorderModel,
    Condition,
    RaterModel,
    RelativeLabels,
)
from study.rewards import REWARD_TYPES
from study.thrower import ThrowerSettings

PAPER_CONDITIONS: tuple[Condition, ...] = REWARD_TYPES
"""The default grid: the paper's three conditions (reward types)."""

CONDITION_CODES: Mapping[str, int] = conditions.CODES
"""Fixed code of each condition in the seed derivation (independent of which run in a grid;
:attr:`study.conditions.RatingCondition.code`)."""

DEFAULT_RELATIVE_LABELS: RelativeLabels = "unsigned"
"""Label set of the ``relative`` condition: five stars given relative to the previous throw.

The paper explains that people did better with signed buttons than with stars because "people
tend to rate the shots in comparison to the previous one". Star ratings are where a relative
judgement changes the reward's meaning (a better-than-last throw earns many stars even far from
the target), so the fourth condition is the relative rater on the five-star labels, compared
with the absolute ``unsigned`` rater.
"""

STORE_FORMAT = 3
"""Version of the on-disk trial store; part of the settings a resume must match (3: one file
per chunk of trials, 2: one per trial)."""


class SettingsError(ValueError):
    """A grid or run setting is invalid, or does not match the results already on disk."""


@dataclass(frozen=True, order=True)
class TrialKey:
    """Which trial: condition, index of the target in the grid, index of the trial."""

    condition: Condition
    target_index: int
    trial: int

    @property
    def name(self) -> str:
        """File stem of this trial in the store."""
        return f"{self.condition}-t{self.target_index:03d}-k{self.trial:04d}"


@dataclass(frozen=True)
class Grid:
    """Conditions × targets × trials × iterations.

    Attributes:
        conditions: conditions, each one of :mod:`study.conditions`.
        targets: target distances (m from the robot base along +x).
        trials: trials per (condition, target).
        iterations: throws per trial.
    """

    conditions: tuple[Condition, ...]
    targets: tuple[float, ...]
    trials: int
    iterations: int

    def validate(self) -> None:
        check_conditions(self.conditions)
        if len(set(self.conditions)) != len(self.conditions):
            raise SettingsError(f"reward types repeated: {', '.join(self.conditions)}")
        if not self.targets:
            raise SettingsError("no targets given")
        if any(not np.isfinite(d) or d <= 0 for d in self.targets):
            raise SettingsError(f"target distances must be positive metres, got {self.targets}")
        if self.trials < 1:
            raise SettingsError(f"trials must be at least 1, got {self.trials}")
        if self.iterations < 1:
            raise SettingsError(f"iterations must be at least 1, got {self.iterations}")

    def keys(self) -> list[TrialKey]:
        """Every trial of the grid, in a fixed order (condition, target, trial)."""
        return [
            TrialKey(condition, target_index, trial)
            for condition in self.conditions
            for target_index in range(len(self.targets))
            for trial in range(self.trials)
        ]

    @property
    def n_trials(self) -> int:
        return len(self.conditions) * len(self.targets) * self.trials

    @property
    def n_throws(self) -> int:
        return self.n_trials * self.iterations


def check_conditions(names: Sequence[str]) -> tuple[Condition, ...]:
    """``names`` as conditions of a grid (the registered ones, :mod:`study.conditions`).

    Raises:
        SettingsError: none given, or one unknown.
    """
    if not names:
        raise SettingsError("no reward types given")
    known = conditions.names()
    unknown = [r for r in names if r not in known]
    if unknown:
        raise SettingsError(
            f"unknown reward type(s) {', '.join(map(repr, unknown))}; "
            f"choose from {', '.join(known)}"
        )
    return tuple(names)  # type: ignore[arg-type]


def target_distances(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` target distances evenly from ``lo`` to ``hi`` metres (one target: ``lo``)."""
    if n < 1:
        raise SettingsError(f"--targets must be at least 1, got {n}")
    return tuple(round(float(d), 6) for d in np.linspace(lo, hi, n))


@dataclass(frozen=True)
class RunSettings:
    """Everything that determines a batch run's results (and nothing that doesn't).

    The executor, the number of workers and the chunk size are *not* settings: they change the
    wall time only.

    Attributes:
        grid: the grid.
        physics: ``kinematic`` or ``dynamic``.
        seed: base seed of the whole run.
        config: the study configuration as JSON-able data (``StudyConfig.model_dump(mode="json")``).
        relative_labels: label set of the ``relative`` condition.
        border_model: how the simulated raters' borders depend on the target distance
            (:data:`study.raters.BorderModel`).
    """

    grid: Grid
    physics: PhysicsMode
    seed: int
    config: dict[str, Any] = field(hash=False)
    relative_labels: RelativeLabels = DEFAULT_RELATIVE_LABELS
    border_model: BorderModel = "metres"

    def validate(self) -> None:
        self.grid.validate()
        if self.physics not in PHYSICS_MODES:
            raise SettingsError(
                f"unknown physics mode {self.physics!r}; choose {' or '.join(PHYSICS_MODES)}"
            )
        if not 0 <= self.seed < 2**63:
            raise SettingsError(f"seed must be a non-negative integer below 2**63, got {self.seed}")
        if self.relative_labels not in RELATIVE_LABELS:
            raise SettingsError(
                f"relative labels must be unsigned or signed, not {self.relative_labels!r}"
            )
        if self.border_model not in BORDER_MODELS:
            raise SettingsError(
                f"unknown border model {self.border_model!r}; choose "
                f"{' or '.join(BORDER_MODELS)}"
            )

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        # settings.json keeps the grid's conditions under "rewards", its name before 2026-12:
        # runs from before resume with the same fingerprint
        data["grid"] = {"rewards" if k == "conditions" else k: v for k, v in data["grid"].items()}
        data["grid"]["rewards"] = list(self.grid.conditions)
        data["grid"]["targets"] = list(self.grid.targets)
        data["store_format"] = STORE_FORMAT
        if self.border_model == "metres":  # the default: runs from before the option match
            del data["border_model"]
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSettings:
        grid = data["grid"]
        return cls(
            grid=Grid(
                conditions=tuple(grid["rewards"]),
                targets=tuple(float(d) for d in grid["targets"]),
                trials=int(grid["trials"]),
                iterations=int(grid["iterations"]),
            ),
            physics=data["physics"],
            seed=int(data["seed"]),
            config=data["config"],
            relative_labels=data.get("relative_labels", DEFAULT_RELATIVE_LABELS),
            border_model=data.get("border_model", "metres"),
        )

    def canonical(self) -> str:
        return json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))

    def fingerprint(self) -> str:
        return hashlib.sha256(self.canonical().encode()).hexdigest()[:16]


def trial_seed(base_seed: int, key: TrialKey) -> int:
    """The seed a trial owns: from the base seed and (condition, target index, trial index).

    ``SeedSequence(base_seed, spawn_key=(condition code, target index, trial index))`` hashed
    down to one 63-bit integer, which is what ``throws.csv`` records; :func:`trial_streams` splits
    it into the learner's and the rater's generators.
    """
    ss = np.random.SeedSequence(
        base_seed, spawn_key=(CONDITION_CODES[key.condition], key.target_index, key.trial)
    )
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def trial_streams(seed: int) -> tuple[int, np.random.Generator]:
    """From a trial's seed: (the learner's integer seed, the rater's generator)."""
    learner_ss, rater_ss = np.random.SeedSequence(seed).spawn(2)
    learner_seed = int(learner_ss.generate_state(1, np.uint64)[0] >> np.uint64(1))
    return learner_seed, np.random.default_rng(rater_ss)

@dataclass(frozen=True)
class Params:
    """What a batch run needs from the study configuration (see :func:`params_from_config`).

    Lengths in metres, angles in radians.
    """

    target_radius: float
    targets: tuple[float, ...]
    max_iterations: int
    sigma_w: float | tuple[float, ...]
    sigma_g: float | tuple[float, ...]
    sigma_y0: float | tuple[float, ...]
    n_best: int
    tie_break: str
    star_borders: tuple[float, float, float]
    star_noise: float
    signed_short_border: float
    signed_long_border: float
    signed_noise: float
    relative_jnd: float
    relative_noise: float
    exact_noise: float
    exact_scale: float
    n_kernels: int
    alpha_z: float
    alpha_x: float
    dt: float
    scene_preset: str
    ball_radius: float | None = None
    release_time: float | None = None
    demonstration: str = "centre"
    demonstration_landing: float | None = None
    border_factor: float = 1.0
    """Factor on every simulated-rater border and noise, on top of :meth:`border_scale`'s (not
    on the hit border nor the sensor): ``throwlab sensitivity`` sweeps it. Left out of
    ``settings.json`` when 1, so runs from before the field keep their settings."""
    start_at_rest: bool = False
    """PoWER's ``[power] start_at_rest``; left out of ``settings.json`` when false, so runs from
    before the field keep their settings."""
    learner_kind: str = DEFAULT_KIND
    """The learner (``[learner] kind``, :mod:`study.learners`); its settings are this object's
    (PoWER's: ``sigma_*``, ``n_best``, ``tie_break``). Left out of ``settings.json`` when
    ``"power"``, so runs from before the field keep their settings."""

    def rater_model(self) -> RaterModel:
        """The simulated people and sensor of these settings."""
        return RaterModel(
            target_radius=self.target_radius, star_borders=self.star_borders,
            star_noise=self.star_noise, signed_short_border=self.signed_short_border,
            signed_long_border=self.signed_long_border, signed_noise=self.signed_noise,
            relative_jnd=self.relative_jnd, relative_noise=self.relative_noise,
            exact_noise=self.exact_noise)

    def thrower_settings(self, physics: PhysicsMode) -> ThrowerSettings:
        """The thrower of these settings in a physics mode."""
        return ThrowerSettings(
            n_kernels=self.n_kernels, alpha_z=self.alpha_z, alpha_x=self.alpha_x, dt=self.dt,
            scene_preset=self.scene_preset, target_radius=self.target_radius,
            ball_radius=self.ball_radius, release_time=self.release_time, mode=physics,
            demonstration=self.demonstration, demonstration_landing=self.demonstration_landing)

    def border_scale(self, border_model: BorderModel, target_distance: float) -> float:
        """Factor on the raters' borders and noise for a target (:data:`study.raters.BorderModel`):
        1 in metres, proportional to the distance from the middle of the target range otherwise;
        times :attr:`border_factor`."""
        if border_model == "metres":
            return float(self.border_factor)
        reference = (min(self.targets) + max(self.targets)) / 2
        return self.border_factor * float(target_distance) / reference


def params_from_config(config: dict[str, Any]) -> Params:
    """The :class:`Params` stored in ``RunSettings.config`` (JSON data) back as an object."""
    data = dict(config)
    for name in ("targets", "star_borders", "sigma_w", "sigma_g", "sigma_y0"):
        if isinstance(data.get(name), list):
            data[name] = tuple(float(d) for d in data[name])
    return Params(**data)


def params_of(cfg: StudyConfig) -> Params:
    """What a batch run takes from a :class:`study.config.StudyConfig`."""
    t, power, raters = cfg.targets, cfg.power, cfg.raters

    def sigma(v: Any) -> float | tuple[float, ...]:
        return tuple(float(x) for x in v) if isinstance(v, (tuple, list)) else float(v)

    return Params(
        target_radius=float(t.radius),
        targets=tuple(float(d) for d in t.distances),
        max_iterations=int(cfg.max_iterations),
        sigma_w=sigma(power.sigma_w),
        sigma_g=sigma(power.sigma_g),
        sigma_y0=sigma(power.sigma_y0),
        n_best=int(power.n_best),
        tie_break=str(power.tie_break),
        start_at_rest=bool(power.start_at_rest),
        star_borders=tuple(float(b) for b in raters.unsigned.borders),  # type: ignore[arg-type]
        star_noise=float(raters.unsigned.noise),
        signed_short_border=float(raters.signed.short_border),
        signed_long_border=float(raters.signed.long_border),
        signed_noise=float(raters.signed.noise),
        relative_jnd=float(raters.relative.jnd),
        relative_noise=float(raters.relative.noise),
        exact_noise=float(raters.exact.noise),
        exact_scale=float(cfg.rewards.exact_scale),
        n_kernels=int(cfg.dmp.n_kernels),
        alpha_z=float(cfg.dmp.alpha_z),
        alpha_x=float(cfg.dmp.alpha_x),
        dt=float(cfg.throw.dt),
        scene_preset="sim" if t.preset == "simulation" else "real",
        ball_radius=float(t.ball_diameter) / 2,
        release_time=None if cfg.throw.release_time is None else float(cfg.throw.release_time),
        demonstration=cfg.throw.demonstration,
        demonstration_landing=(min(t.distances) + max(t.distances)) / 2,
        learner_kind=cfg.learner.kind,
    )


def load_study_config(path: Path | None) -> StudyConfig:
    """The study configuration from a TOML file, or the shipped default (``path`` None).

    Raises:
        SettingsError: the file is missing or invalid (the message names the field and why).
    """
    if path is None:
        return default_config()
    path = Path(path)
    if not path.is_file():
        raise SettingsError(f"configuration file {path} does not exist")
    try:
        return load_config(path)
    except Exception as exc:  # pydantic.ValidationError, tomllib.TOMLDecodeError, OSError
        raise SettingsError(f"invalid configuration {path}: {exc}") from exc


def settings_from_config(
    cfg: StudyConfig,
    *,
    conditions: Sequence[Condition] = PAPER_CONDITIONS,
    n_targets: int | None = None,
    trials: int = 30,
    iterations: int | None = None,
    physics: PhysicsMode = "kinematic",
    seed: int | None = None,
    relative_labels: RelativeLabels = DEFAULT_RELATIVE_LABELS,
    border_model: BorderModel = "metres",
) -> RunSettings:
    """Run settings from a study configuration and the grid flags.

    Args:
        cfg: a :class:`study.config.StudyConfig`.
        conditions: conditions of the grid.
        n_targets: number of targets evenly spaced over the configuration's target range;
            None takes the configuration's targets as they are.
        trials: trials per (condition, target).
        iterations: throws per trial; None takes the configuration's maximum iterations.
        physics: ``kinematic`` or ``dynamic``.
        seed: base seed; None takes the configuration's ``power.seed``, or 0.
        relative_labels: labels of the ``relative`` condition.
        border_model: how the raters' borders depend on the target distance
            (:data:`study.raters.BorderModel`).
    """
    if seed is None:
        seed = cfg.power.seed if cfg.power.seed is not None else 0
    return settings_from_params(
        params_of(cfg), conditions=conditions, n_targets=n_targets, trials=trials,
        iterations=iterations, physics=physics, seed=seed, relative_labels=relative_labels,
        border_model=border_model,
    )


def settings_from_params(
    params: Params,
    *,
    conditions: Sequence[Condition] = PAPER_CONDITIONS,
    n_targets: int | None = None,
    trials: int = 30,
    iterations: int | None = None,
    physics: PhysicsMode = "kinematic",
    seed: int = 0,
    relative_labels: RelativeLabels = DEFAULT_RELATIVE_LABELS,
    border_model: BorderModel = "metres",
) -> RunSettings:
    """Like :func:`settings_from_config`, from explicit :class:`Params`."""
    targets = params.targets
    if n_targets is not None:
        targets = target_distances(min(targets), max(targets), n_targets)
    grid = Grid(
        conditions=tuple(conditions),
        targets=tuple(targets),
        trials=int(trials),
        iterations=int(iterations if iterations is not None else params.max_iterations),
    )
    data = json.loads(json.dumps(asdict(params)))  # tuples → lists: what settings.json holds
    if data.get("border_factor") == 1.0:  # the default: runs from before the field match
        del data["border_factor"]
    if data.get("start_at_rest") is False:  # the default: runs from before it match
        del data["start_at_rest"]
    if data.get("learner_kind") == DEFAULT_KIND:  # the default: runs from before it match
        del data["learner_kind"]
    settings = RunSettings(grid, physics, int(seed), data, relative_labels, border_model)
    settings.validate()
    return settings

