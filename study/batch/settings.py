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
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from sim.modes import PHYSICS_MODES, PhysicsMode
from study import conditions
from study.config import StudyConfig, default_config, load_config
from study.learners import DEFAULT_KIND, LEARNERS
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
    """Which trial: condition, index of the target in the grid, index of the trial, and the
    learner (``"power"`` unless a grid compares learners, :attr:`Grid.learners`)."""

    condition: Condition
    target_index: int
    trial: int
    learner: str = DEFAULT_KIND

    @property
    def name(self) -> str:
        """File stem of this trial in the store (PoWER's without the learner: as before)."""
        stem = f"{self.condition}-t{self.target_index:03d}-k{self.trial:04d}"
        return stem if self.learner == DEFAULT_KIND else f"{self.learner}-{stem}"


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
    learners: tuple[str, ...] = (DEFAULT_KIND,)
    """The learners compared (:mod:`study.learners`), each on every trial of the grid with the
    same trial seeds (the same raters' noise), PoWER's trials exactly as without the others."""

    def learner_of(self, key: TrialKey, configured: str) -> str:
        """The learner that runs trial ``key``: its own in a grid that compares learners, the
        configuration's ``[learner] kind`` (``configured``) in the default one-slot grid."""
        return configured if self.learners == (DEFAULT_KIND,) else key.learner

    def validate(self) -> None:
        check_learners(self.learners)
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
        """Every trial of the grid, in a fixed order (learner, condition, target, trial)."""
        return [
            TrialKey(condition, target_index, trial, learner)
            for learner in self.learners
            for condition in self.conditions
            for target_index in range(len(self.targets))
            for trial in range(self.trials)
        ]

    @property
    def n_trials(self) -> int:
        return len(self.learners) * len(self.conditions) * len(self.targets) * self.trials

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


def check_learners(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` as the learners of a grid (the registered kinds, :mod:`study.learners`).

    Raises:
        SettingsError: none given, one repeated, or one unknown (the message lists the known).
    """
    from study.learners import LEARNERS

    if not names:
        raise SettingsError("no learners given")
    unknown = [n for n in names if n not in LEARNERS]
    if unknown:
        raise SettingsError(f"unknown learner(s) {', '.join(map(repr, unknown))}; "
                            f"choose from {', '.join(LEARNERS)}")
    if len(set(names)) != len(names):
        raise SettingsError(f"learners repeated: {', '.join(names)}")
    return tuple(names)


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
        if self.grid.learners == (DEFAULT_KIND,):  # the default: runs from before match
            del data["grid"]["learners"]
        else:
            data["grid"]["learners"] = list(self.grid.learners)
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
                learners=tuple(grid.get("learners", [DEFAULT_KIND])),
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

_POWER_KEYS = ("sigma_w", "sigma_g", "sigma_y0", "n_best", "tie_break")
"""PoWER's settings (``[power]`` without its seed) as ``settings.json`` holds them."""
_RATER_KEYS = tuple(f.name for f in fields(RaterModel))
"""The rater model's fields: the same names in ``settings.json``."""
_THROWER_KEYS = ("n_kernels", "alpha_z", "alpha_x", "dt", "scene_preset", "ball_radius",
                 "release_time", "demonstration", "demonstration_landing")
"""The thrower's settings ``settings.json`` holds (its target radius is the raters'; its mode is
the run's physics; a batch run keeps the scene's limits, never a robot's)."""


@dataclass(frozen=True)
class Params:
    """What a batch run needs from the study configuration: the simulated raters, the thrower
    and the learner's settings, each built by the function the web engine uses
    (:meth:`study.config.StudyConfig.rater_model`,
    :meth:`study.thrower.ThrowerSettings.from_config`,
    :meth:`study.config.StudyConfig.learner_settings`; :func:`params_of`), and the targets.

    ``RunSettings.config`` holds them as flat JSON data (:meth:`to_json`, the keys ``settings.json``
    always had), read back by :func:`params_from_config`. Lengths in metres, angles in radians.
    """

    targets: tuple[float, ...]
    max_iterations: int
    exact_scale: float
    raters: RaterModel
    """The simulated people and the sensor (``[raters.*]``, the target radius)."""
    thrower: ThrowerSettings
    """The DMP, rollout and scene (``[dmp]``, ``[throw]``, ``[targets]``); its mode is replaced
    by the run's physics (:meth:`thrower_settings`)."""
    learner: Any
    """The learner's settings: its configuration section (``[power]``, a
    :class:`study.config.PowerSettings`, without the seed: a batch run has its own)."""
    learner_kind: str = DEFAULT_KIND
    """The learner (``[learner] kind``, :mod:`study.learners`). Left out of ``settings.json``
    when ``"power"``, so runs from before the field keep their settings."""
    border_factor: float = 1.0
    """Factor on every simulated-rater border and noise, on top of :meth:`border_scale`'s (not
    on the hit border nor the sensor): ``throwlab sensitivity`` sweeps it. Left out of
    ``settings.json`` when 1, so runs from before the field keep their settings."""
    learner_sections: Mapping[str, Any] = field(default_factory=dict)
    """The settings sections of the other learners a grid compares (``--learners``), by kind.
    Left out of ``settings.json`` when empty (a one-learner run), so runs from before match."""

    def learner_settings(self, kind: str) -> Any:
        """What learner ``kind`` is built with: its section (:attr:`learner` for this run's
        ``learner_kind``, PoWER's ``[power]`` for ``"power"``); a section that needs the raters'
        borders (``for_raters``, as ``[speed]``) gets these raters'.

        Raises:
            SettingsError: the run has no settings for ``kind``.
        """
        if kind == self.learner_kind:
            section = self.learner
        elif kind in self.learner_sections:
            section = self.learner_sections[kind]
        else:
            raise SettingsError(f"no settings for learner {kind!r} in this run")
        resolve = getattr(section, "for_raters", None)
        if resolve is None:
            return section
        r = self.raters
        return resolve(r.star_borders, (r.signed_short_border, r.signed_long_border),
                       r.exact_noise)

    @property
    def target_radius(self) -> float:
        """Hit radius (m)."""
        return self.raters.target_radius

    def thrower_settings(self, physics: PhysicsMode) -> ThrowerSettings:
        """The thrower of these settings in a physics mode."""
        return replace(self.thrower, mode=physics)

    def border_scale(self, border_model: BorderModel, target_distance: float) -> float:
        """Factor on the raters' borders and noise for a target (:data:`study.raters.BorderModel`):
        1 in metres, proportional to the distance from the middle of the target range otherwise;
        times :attr:`border_factor`."""
        if border_model == "metres":
            return float(self.border_factor)
        reference = (min(self.targets) + max(self.targets)) / 2
        return self.border_factor * float(target_distance) / reference

    def to_json(self) -> dict[str, Any]:
        """These settings as ``settings.json`` holds them: flat JSON data (PoWER's settings,
        the raters' and the thrower's under their own names; another learner's section under
        ``"learner"``)."""
        data: dict[str, Any] = {"target_radius": self.raters.target_radius,
                                "targets": self.targets, "max_iterations": self.max_iterations}
        settings = self.learner.model_dump(mode="json", exclude={"seed"})
        if self.learner_kind == DEFAULT_KIND:
            data.update({key: settings[key] for key in _POWER_KEYS})
            if settings.get("start_at_rest"):  # only then: default runs keep their settings
                data["start_at_rest"] = True
        data.update({key: getattr(self.raters, key) for key in _RATER_KEYS
                     if key != "target_radius"})
        data["exact_scale"] = self.exact_scale
        data.update({key: getattr(self.thrower, key) for key in _THROWER_KEYS})
        if self.border_factor != 1.0:  # the default: runs from before the field match
            data["border_factor"] = self.border_factor
        if self.learner_kind != DEFAULT_KIND:  # likewise
            data["learner_kind"] = self.learner_kind
            data["learner"] = settings
        if self.learner_sections:  # likewise
            data["learner_sections"] = {kind: section.model_dump(mode="json", exclude={"seed"})
                                        for kind, section in self.learner_sections.items()}
        return json.loads(json.dumps(data))  # tuples → lists: what settings.json holds

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Params:
        """The :class:`Params` of :meth:`to_json`'s data (``RunSettings.config``)."""
        def floats(value: Any) -> Any:
            return tuple(float(v) for v in value) if isinstance(value, list | tuple) else value

        def section_of(kind: str) -> type[BaseModel]:
            section = StudyConfig.model_fields[LEARNERS[kind].section].annotation
            assert isinstance(section, type) and issubclass(section, BaseModel)
            return section

        kind = data.get("learner_kind", DEFAULT_KIND)
        learner = section_of(kind).model_validate(
            {key: data[key] for key in _POWER_KEYS}
            | ({"start_at_rest": True} if data.get("start_at_rest") else {})
            if kind == DEFAULT_KIND else data["learner"])
        sections = {other: section_of(other).model_validate(values)
                    for other, values in data.get("learner_sections", {}).items()}
        raters = RaterModel(**{key: floats(data[key]) for key in _RATER_KEYS})
        thrower = ThrowerSettings(
            n_kernels=int(data["n_kernels"]), alpha_z=float(data["alpha_z"]),
            alpha_x=float(data["alpha_x"]), dt=float(data["dt"]),
            scene_preset=data["scene_preset"], target_radius=raters.target_radius,
            ball_radius=data.get("ball_radius"), release_time=data.get("release_time"),
            mode="kinematic", demonstration=data.get("demonstration", "centre"),
            demonstration_landing=data.get("demonstration_landing"))
        return cls(targets=floats(data["targets"]), max_iterations=int(data["max_iterations"]),
                   exact_scale=float(data["exact_scale"]), raters=raters, thrower=thrower,
                   learner=learner, learner_kind=kind,
                   border_factor=float(data.get("border_factor", 1.0)),
                   learner_sections=sections)


def params_from_config(config: dict[str, Any]) -> Params:
    """The :class:`Params` stored in ``RunSettings.config`` (JSON data) back as an object."""
    return Params.from_json(config)


def params_of(cfg: StudyConfig) -> Params:
    """What a batch run takes from a :class:`study.config.StudyConfig`: its raters, thrower and
    learner settings as the web engine builds them."""
    learner = cfg.learner_settings()
    if "seed" in type(learner).model_fields:  # a batch run has its own base seed
        learner = learner.model_copy(update={"seed": None})
    return Params(
        targets=tuple(float(d) for d in cfg.targets.distances),
        max_iterations=int(cfg.max_iterations),
        exact_scale=float(cfg.rewards.exact_scale),
        raters=cfg.rater_model(),
        thrower=replace(ThrowerSettings.from_config(cfg, mode="kinematic"), robot_limits=None),
        learner=learner,
        learner_kind=cfg.learner.kind,
        learner_sections={kind: cfg.learner_settings(kind) for kind in LEARNERS
                          if kind != cfg.learner.kind},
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
    learners: Sequence[str] | None = None,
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
        learners: the learners compared; None: the configuration's ``[learner] kind`` alone
            (the grid's one learner slot, :meth:`Grid.learner_of`).
    """
    if seed is None:
        seed = cfg.power.seed if cfg.power.seed is not None else 0
    return settings_from_params(
        params_of(cfg), conditions=conditions, n_targets=n_targets, trials=trials,
        iterations=iterations, physics=physics, seed=seed, relative_labels=relative_labels,
        border_model=border_model, learners=learners,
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
    learners: Sequence[str] | None = None,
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
        learners=tuple(learners) if learners is not None else (DEFAULT_KIND,),
    )
    # only the compared learners' settings (none for a one-learner run: as before the field)
    compared = replace(params, learner_sections={
        kind: section for kind, section in params.learner_sections.items()
        if kind in grid.learners and kind != params.learner_kind})
    settings = RunSettings(grid, physics, int(seed), compared.to_json(), relative_labels,
                           border_model)
    settings.validate()
    return settings

