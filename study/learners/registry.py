"""The learners a study can choose (``[learner] kind``), by name, and how each is built.

Every learner kind registers one :class:`LearnerKind`: its name, the configuration section that
holds its settings (``[power]`` for PoWER; validated there, :mod:`study.config`), how to build
one learner (:func:`build_learner`) and B learners in lockstep (:func:`build_batch`; a kind
without a vectorised form runs as a :class:`study.learners.LearnerList`), and how to tell and
restore its JSON state (:func:`learner_from_json`). The settings reach the builder as the
validated section object; the builder takes what it needs of it and of the
:class:`study.learners.LearnerSetup` (initial θ and layout, seed, condition, target, the thrower's
DMP and limits).

Adding a learner: a module in ``study/learners/`` with the class (the
:class:`study.learners.Learner` protocol), its settings section in :class:`study.config.StudyConfig`
and one :func:`register` call here (and its section in ``study/default_study.toml`` and the docs).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from study.learners.base import BatchLearners, FloatArray, Learner, LearnerList, LearnerSetup
from study.learners.exploration import rest_directions
from study.learners.ordinal import FORMAT as ORDINAL_FORMAT
from study.learners.ordinal import KIND as ORDINAL
from study.learners.ordinal import OrdinalLearner, OrdinalSettings, RatingModel
from study.learners.power import FORMATS, KIND, PoWER
from study.learners.power_batch import BatchPoWER

DEFAULT_KIND = "power"
"""The learner of a study that does not choose one: PoWER, the paper's."""


@dataclass(frozen=True)
class LearnerKind:
    """One learner a study can choose.

    Attributes:
        kind: its name (``[learner] kind``).
        section: the configuration section holding its settings (``"power"``: ``[power]``).
        build: (settings section, setup) → a fresh learner.
        owns: whether a parsed JSON state (a dict) is one of this kind's.
        from_json: the state text → the learner, continuing bit for bit.
        build_batch: (settings section, setups) → B learners in lockstep, bit for bit each one
            :attr:`build` makes; ``None``: a :class:`~study.learners.LearnerList` of them.
    """

    kind: str
    section: str
    build: Callable[[Any, LearnerSetup], Learner]
    owns: Callable[[Mapping[str, Any]], bool]
    from_json: Callable[[str], Learner]
    build_batch: Callable[[Any, Sequence[LearnerSetup]], BatchLearners] | None = None


_LEARNERS: dict[str, LearnerKind] = {}
LEARNERS: Mapping[str, LearnerKind] = MappingProxyType(_LEARNERS)
"""Every registered learner kind, by name."""


def register(kind: LearnerKind) -> LearnerKind:
    """Add a learner kind to :data:`LEARNERS` (a name registers once)."""
    if kind.kind in _LEARNERS:
        raise ValueError(f"learner kind {kind.kind!r} is registered already")
    _LEARNERS[kind.kind] = kind
    return kind


def unregister(name: str) -> None:
    """Remove a learner kind (for a test that registered one)."""
    _LEARNERS.pop(name, None)


def learner_kind(name: str) -> LearnerKind:
    """The registered learner kind ``name``.

    Raises:
        ValueError: no such kind (the message lists the known ones).
    """
    try:
        return _LEARNERS[name]
    except KeyError:
        raise ValueError(f"unknown learner kind {name!r}; choose from "
                         f"{', '.join(_LEARNERS)}") from None


def build_learner(name: str, settings: Any, setup: LearnerSetup) -> Learner:
    """A fresh learner of kind ``name`` with its ``settings`` (its configuration section)."""
    return learner_kind(name).build(settings, setup)


def build_batch(name: str, settings: Any, setups: Sequence[LearnerSetup]) -> BatchLearners:
    """B learners of kind ``name`` in lockstep, one per setup: the kind's vectorised form, or a
    :class:`~study.learners.LearnerList` of per-trial learners."""
    kind = learner_kind(name)
    if kind.build_batch is not None:
        return kind.build_batch(settings, setups)
    return LearnerList([kind.build(settings, setup) for setup in setups])


def learner_from_json(text: str) -> Learner:
    """Any learner restored from its ``to_json()`` (the kind is told from the state).

    Raises:
        ValueError: not the state of any registered learner (the message says, for each
            kind, why not).
    """
    state = json.loads(text)
    if isinstance(state, dict):
        for kind in _LEARNERS.values():
            if kind.owns(state):
                return kind.from_json(text)
    why = []  # each kind's own words for why it is not its state
    for kind in _LEARNERS.values():
        try:
            kind.from_json(text)
        except ValueError as error:
            why.append(str(error))
    raise ValueError(f"not a learner state: {'; '.join(why)}")


def _power() -> LearnerKind:
    """PoWER (:mod:`study.learners.power`), its settings in ``[power]``; the batch form
    :class:`~study.learners.power_batch.BatchPoWER`."""
    def build(settings: Any, setup: LearnerSetup) -> Learner:
        return PoWER(setup.theta, setup.layout, sigma_w=settings.sigma_w,
                     sigma_g=settings.sigma_g, sigma_y0=settings.sigma_y0,
                     n_best=settings.n_best, seed=setup.seed, tie_break=settings.tie_break,
                     rest=_power_rest(settings, setup))

    def batch(settings: Any, setups: Sequence[LearnerSetup]) -> BatchLearners:
        return BatchPoWER(np.stack([setup.theta for setup in setups]), setups[0].layout,
                          sigma_w=settings.sigma_w, sigma_g=settings.sigma_g,
                          sigma_y0=settings.sigma_y0,
                          seeds=[setup.seed for setup in setups], n_best=settings.n_best,
                          tie_break=settings.tie_break, rest=_power_rest(settings, setups[0]))

    return LearnerKind(kind=KIND, section="power", build=build,
                       owns=lambda state: state.get("format") in FORMATS,
                       from_json=PoWER.from_json, build_batch=batch)


def _power_rest(settings: Any, setup: LearnerSetup) -> FloatArray | None:
    """PoWER's ``rest`` directions when its settings ask for ``start_at_rest`` (from the
    thrower's DMP), else ``None``."""
    if not getattr(settings, "start_at_rest", False):
        return None
    sigma = setup.layout.broadcast(settings.sigma_w, settings.sigma_g, settings.sigma_y0)
    return _rest(setup, sigma)


def _rest(setup: LearnerSetup, scale: FloatArray) -> FloatArray:
    """The directions that move the acceleration at t = 0, in units of ``scale``."""
    if setup.thrower is None:
        raise ValueError("exploration that starts at rest needs the thrower's DMP")
    dmp = setup.thrower.dmp
    return rest_directions(setup.layout, scale, dmp.alpha_z, dmp.alpha_x)


def _ordinal() -> LearnerKind:
    """The ``ordinal`` learner (:mod:`study.learners.ordinal`), its settings in ``[ordinal]``;
    a batch runs it as a :class:`~study.learners.LearnerList`."""
    def build(settings: Any, setup: LearnerSetup) -> Learner:
        learner_settings, model = _ordinal_settings(settings, setup)
        rest = None
        if learner_settings.start_at_rest and setup.thrower is not None:
            rest = _rest(setup, setup.layout.broadcast(learner_settings.scale_w,
                                                       learner_settings.scale_g,
                                                       learner_settings.scale_y0))
        return OrdinalLearner(setup.theta, setup.layout, learner_settings, model,
                              seed=setup.seed, rest=rest)

    return LearnerKind(kind=ORDINAL, section="ordinal", build=build,
                       owns=lambda state: state.get("format") == ORDINAL_FORMAT,
                       from_json=OrdinalLearner.from_json)


def _ordinal_settings(settings: Any, setup: LearnerSetup) -> tuple[OrdinalSettings, RatingModel]:
    """The ordinal learner's settings and assumed rating borders from what a builder is given:
    the ``[ordinal]`` section (its ``settings()`` and ``rating_model(radius)``; the web engine
    and the batch study both pass it), or settings without one (their ``ordinal`` values if
    they carry them, else the defaults, with their rater borders), the hit radius theirs or the
    thrower's."""
    radius = getattr(settings, "target_radius", None)
    if radius is None:
        radius = getattr(getattr(setup.thrower, "settings", None), "target_radius", None)
    if radius is None:
        raise ValueError("the ordinal learner needs the target radius (a thrower or the batch "
                         "study's parameters)")
    if hasattr(settings, "rating_model"):  # the [ordinal] section
        return settings.settings(), settings.rating_model(float(radius))
    values = getattr(settings, "ordinal", None) or {}
    values = values if isinstance(values, Mapping) else values.model_dump()
    fields = OrdinalSettings.__dataclass_fields__
    learner_settings = OrdinalSettings.from_dict({k: v for k, v in values.items() if k in fields})
    low, middle, high = (float(b) for b in settings.star_borders)
    model = RatingModel(hit_radius=float(values.get("hit_radius") or radius),
                        short_border=float(settings.signed_short_border),
                        long_border=float(settings.signed_long_border),
                        star_borders=(low, middle, high))
    return learner_settings, model


register(_power())


def _speed() -> LearnerKind:
    """The speed-axis search (:mod:`study.learners.speed`), its settings in ``[speed]``."""
    from study.learners import speed

    return LearnerKind(kind=speed.KIND, section="speed", build=speed.build, owns=speed.owns,
                       from_json=speed.SpeedLearner.from_json, build_batch=speed.build_batch)


register(_speed())
register(_ordinal())
