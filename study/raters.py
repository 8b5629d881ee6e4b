r"""Simulated raters: computer-simulated human judgement (paper §4.1) and an exact sensor.

A rater maps a throw's landing error to what a person (or a sensor) would report:
``rate(signed_error, lateral_error)``, where the signed error is measured along the unit vector
from the robot base to the target (negative = short) and the lateral error across it, both in
metres. Every rater judges a hit the same way: the landing's distance from the target centre,
:math:`d = \sqrt{e_\parallel^2 + e_\perp^2}`, is at most the target radius. The target's rim is
what a person sees unambiguously, so the hit border carries no noise.

Border uncertainty (paper: "the variance between the reward borders, to simulate human
uncertainty"): at every judgement each configured border is moved by independent Gaussian noise
:math:`\mathcal N(0, \sigma^2)`. A throw at distance :math:`b + \delta` from a border :math:`b`
is therefore rated on the inner side with probability :math:`1 - \Phi(\delta/\sigma)`; with
:math:`\sigma = 0` a rater is exactly its border function.

- :class:`StarRater` (unsigned): 5★ hit, then 4★, 3★, 2★ out to three distance borders, 1★ beyond.
- :class:`SignedRater` (signed): ``hit``; otherwise ``short``/``long`` by the side, ``too_short``
  / ``too_long`` beyond a border on the signed error.
- :class:`RelativeRater` (beyond the paper): judges each throw against the previous one, the
  paper's explanation of why people did better with the signed buttons (§4.3: "people tend to
  rate the shots in comparison to the previous one and that way unintentionally form a
  gradient").
- :class:`ExactSensor`: the measured distance, optionally with Gaussian measurement noise on
  the landing point.

Every rater draws from one seeded numpy generator (PCG64), and :meth:`~StarRater.to_json` /
:func:`rater_from_json` round-trip the rater with its generator state and memory exactly, so a
resumed bot or batch run continues bit for bit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol, cast, get_args

import numpy as np

from study import conditions
from study.conditions import Condition

STAR_BORDERS = (0.25, 0.5, 1.0)
"""Default outer distances (m) of 4★, 3★ and 2★."""
SIGNED_BORDER = 0.4
"""Default signed error (m) beyond which a throw is too short / too long."""
BORDER_NOISE = 0.05
"""Default standard deviation (m) of the border noise."""
RELATIVE_JND = 0.1
"""Default just-noticeable improvement (m) of the relative rater."""
RELATIVE_NOISE = 0.05
"""Default standard deviation (m) of the relative rater's comparison."""

Seed = int | np.random.Generator | None
"""An integer seed, a generator to draw from, or None for fresh OS entropy."""

CONDITIONS = cast(tuple[Condition, ...], conditions.names())
"""Every built-in rating condition (:mod:`study.conditions`): the paper's three reward types
(:data:`study.rewards.REWARD_TYPES`, in that order) and, beyond the paper, ``relative``
(:class:`RelativeRater`)."""

RelativeLabels = Literal["unsigned", "signed"]
"""The labels a :class:`RelativeRater` gives: five stars or the signed buttons."""
RELATIVE_LABELS: tuple[RelativeLabels, ...] = get_args(RelativeLabels)

BorderModel = Literal["metres", "proportional"]
"""How a simulated person's rating borders depend on the target's distance.

``metres`` (the default): the configured borders and noise are distances on the floor, the same
for every target. ``proportional`` (a sensitivity analysis, Weber's law): borders, border noise
and the relative rater's just-noticeable difference and noise scale with the target distance,
equal to the configured values at the middle of the configured target range (3.2 m by
default), so on average over the targets they are as wide as in metres. The hit border is the
target's rim in either model (:meth:`RaterModel.rater`'s ``scale``)."""
BORDER_MODELS: tuple[BorderModel, ...] = get_args(BorderModel)


def _generator(seed: Seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.Generator(np.random.PCG64(seed))


def _restore_generator(state: dict[str, Any]) -> np.random.Generator:
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = state
    return rng


def distance(signed_error: float, lateral_error: float) -> float:
    """Distance (m) of the landing from the target centre.

    :math:`d = \\sqrt{e_\\parallel^2 + e_\\perp^2}`; a throw hits when it is at most the target
    radius.
    """
    return math.hypot(signed_error, lateral_error)


class Rater(Protocol):
    """What every simulated rater offers."""

    @property
    def reward_type(self) -> str:
        """``"exact"``, ``"unsigned"`` or ``"signed"``: the reward its ratings feed."""
        ...

    def rate(self, signed_error: float, lateral_error: float) -> str | float:
        """The label (or measured distance) for a throw with these errors (m)."""
        ...

    def to_json(self) -> str:
        """The rater with its generator state and memory, for :func:`rater_from_json`."""
        ...


class StarRater:
    """Five stars by distance from the target, with noisy borders (unsigned reward).

    Args:
        target_radius: hit border (m): at most this far from the centre is 5★.
        borders: outer distances (m) of 4★, 3★ and 2★, increasing; beyond the last is 1★.
        noise: standard deviation (m) of the noise added to each border at each judgement.
        seed: integer seed, a generator to draw from, or None.
    """

    reward_type: ClassVar[str] = "unsigned"
    kind: ClassVar[str] = "star"

    def __init__(self, target_radius: float, borders: Sequence[float] = STAR_BORDERS,
                 noise: float = BORDER_NOISE, seed: Seed = None) -> None:
        self.target_radius = _positive("target_radius", target_radius)
        self.borders = tuple(float(b) for b in borders)
        if len(self.borders) != 3 or not (
                self.target_radius < self.borders[0] < self.borders[1] < self.borders[2]):
            raise ValueError("borders must be three increasing distances (4★, 3★, 2★) beyond "
                             f"the target radius {self.target_radius}, got {self.borders}")
        self.noise = _non_negative("noise", noise)
        self.rng = _generator(seed)

    def judgement_borders(self) -> np.ndarray:
        """The 4★, 3★ and 2★ borders (m) of one judgement: each configured border moved by its
        own Gaussian noise draw (the hit border, the target's rim, is never moved)."""
        return np.asarray(self.borders) + self.noise * self.rng.standard_normal(3)

    def rate(self, signed_error: float, lateral_error: float) -> str:
        """``"5"`` for a hit, else one star plus one per (noisy) border the landing is within."""
        d = distance(signed_error, lateral_error)
        perturbed = self.judgement_borders()
        if d <= self.target_radius:
            return "5"
        return str(1 + int(np.count_nonzero(d <= perturbed)))

    def to_json(self) -> str:
        """This rater, its settings and generator state as JSON."""
        return json.dumps(self._state())

    def _state(self) -> dict[str, Any]:
        return {"kind": self.kind, "target_radius": self.target_radius,
                "borders": list(self.borders), "noise": self.noise,
                "generator": self.rng.bit_generator.state}

    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> StarRater:
        return cls(state["target_radius"], state["borders"], state["noise"],
                   _restore_generator(state["generator"]))


class SignedRater:
    """Too short / short / hit / long / too long, with noisy borders (signed reward).

    Args:
        target_radius: hit border (m) on the distance from the centre.
        short_border: how far short (m, along the throw) a throw still is ``short``; beyond
            it is ``too_short``.
        long_border: how far long (m) a throw still is ``long``; beyond it is ``too_long``.
        noise: standard deviation (m) of the noise added to both borders at each judgement.
        seed: integer seed, a generator to draw from, or None.

    A miss with signed error ≥ 0 counts as long (a purely lateral miss has no side).
    """

    reward_type: ClassVar[str] = "signed"
    kind: ClassVar[str] = "signed"

    def __init__(self, target_radius: float, short_border: float = SIGNED_BORDER,
                 long_border: float = SIGNED_BORDER, noise: float = BORDER_NOISE,
                 seed: Seed = None) -> None:
        self.target_radius = _positive("target_radius", target_radius)
        self.short_border = _positive("short_border", short_border)
        self.long_border = _positive("long_border", long_border)
        self.noise = _non_negative("noise", noise)
        self.rng = _generator(seed)

    def judgement_borders(self) -> tuple[float, float]:
        """The short and long borders (m) of one judgement: each moved by its own Gaussian noise
        draw (one judgement uses only one of them, so only their draws show their independence;
        the hit border, the target's rim, is never moved)."""
        short, long = np.array([self.short_border, self.long_border]) \
            + self.noise * self.rng.standard_normal(2)
        return float(short), float(long)

    def rate(self, signed_error: float, lateral_error: float) -> str:
        """``hit`` within the target radius, else the side and whether beyond its noisy border."""
        short, long = self.judgement_borders()
        if distance(signed_error, lateral_error) <= self.target_radius:
            return "hit"
        if signed_error < 0:
            return "too_short" if -signed_error > short else "short"
        return "too_long" if signed_error > long else "long"

    def to_json(self) -> str:
        """This rater, its settings and generator state as JSON."""
        return json.dumps(self._state())

    def _state(self) -> dict[str, Any]:
        return {"kind": self.kind, "target_radius": self.target_radius,
                "short_border": self.short_border, "long_border": self.long_border,
                "noise": self.noise, "generator": self.rng.bit_generator.state}

    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> SignedRater:
        return cls(state["target_radius"], state["short_border"], state["long_border"],
                   state["noise"], _restore_generator(state["generator"]))


class RelativeRater:
    """A person who rates each throw relative to the previous one (beyond the paper).

    Labels are those of the wrapped absolute rater (stars or signed buttons). A hit is always
    rated a hit. Otherwise the rater compares this throw with the previous one: it perceives the
    improvement :math:`\\Delta = d_{prev} - d + \\mathcal N(0, \\sigma^2)` in distance from the
    target and moves one grade up if :math:`\\Delta >` ``jnd`` (clearly closer), one grade down
    if :math:`\\Delta < -` ``jnd`` (clearly farther), and repeats the previous grade otherwise.
    Grades are 1★…4★ for stars, and (``too_short``, ``short``) or (``too_long``, ``long``) on
    each side for signed buttons; a hit grade is reached only by hitting. The first throw, a
    throw after a hit and (signed) a throw on the other side of the target than the previous one
    are rated by the wrapped absolute rater.

    Args:
        absolute: the :class:`StarRater` or :class:`SignedRater` for absolute judgements; its
            generator is this rater's too (one stream, so the pair round-trips exactly).
        jnd: just-noticeable improvement (m).
        noise: standard deviation (m) of the perceived improvement.
    """

    kind: ClassVar[str] = "relative"

    def __init__(self, absolute: StarRater | SignedRater, jnd: float = RELATIVE_JND,
                 noise: float = RELATIVE_NOISE) -> None:
        self.absolute = absolute
        self.jnd = _non_negative("jnd", jnd)
        self.noise = _non_negative("noise", noise)
        self.previous: tuple[float, str] | None = None
        """Distance (m) and label of the previous throw; None before the first."""

    @property
    def reward_type(self) -> str:
        """The wrapped rater's reward type (``"unsigned"`` or ``"signed"``)."""
        return self.absolute.reward_type

    def rate(self, signed_error: float, lateral_error: float) -> str:
        """The label of this throw judged against the previous one (see the class)."""
        d = distance(signed_error, lateral_error)
        grades = self._grades(signed_error)
        if d <= self.absolute.target_radius:
            label = "5" if self.absolute.reward_type == "unsigned" else "hit"
        elif self.previous is None or self.previous[1] not in grades:
            label = self.absolute.rate(signed_error, lateral_error)
        else:
            previous_distance, previous_label = self.previous
            improvement = previous_distance - d + self.noise * self.absolute.rng.standard_normal()
            step = int(improvement > self.jnd) - int(improvement < -self.jnd)
            grade = min(max(grades.index(previous_label) + step, 0), len(grades) - 1)
            label = grades[grade]
        self.previous = (d, label)
        return label

    def _grades(self, signed_error: float) -> tuple[str, ...]:
        if self.absolute.reward_type == "unsigned":
            return ("1", "2", "3", "4")
        return ("too_short", "short") if signed_error < 0 else ("too_long", "long")

    def to_json(self) -> str:
        """This rater, the wrapped one, the generator state and the previous throw as JSON."""
        return json.dumps({"kind": self.kind, "absolute": self.absolute._state(),
                           "jnd": self.jnd, "noise": self.noise,
                           "previous": None if self.previous is None else list(self.previous)})

    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> RelativeRater:
        absolute = _ABSOLUTE[state["absolute"]["kind"]]._from_state(state["absolute"])
        rater = cls(absolute, state["jnd"], state["noise"])
        if state["previous"] is not None:
            rater.previous = (float(state["previous"][0]), str(state["previous"][1]))
        return rater


class ExactSensor:
    """The exact reward's sensor: the landing's distance from the target centre (m).

    Args:
        noise: standard deviation (m) of Gaussian measurement noise on each coordinate of the
            landing point; 0 measures exactly.
        seed: integer seed, a generator to draw from, or None.
    """

    reward_type: ClassVar[str] = "exact"
    kind: ClassVar[str] = "exact"

    def __init__(self, noise: float = 0.0, seed: Seed = None) -> None:
        self.noise = _non_negative("noise", noise)
        self.rng = _generator(seed)

    def rate(self, signed_error: float, lateral_error: float) -> float:
        """The measured distance :math:`\\sqrt{(e_\\parallel+n_1)^2 + (e_\\perp+n_2)^2}`."""
        n_along, n_across = self.noise * self.rng.standard_normal(2)
        return distance(signed_error + n_along, lateral_error + n_across)

    def to_json(self) -> str:
        """This sensor, its settings and generator state as JSON."""
        return json.dumps({"kind": self.kind, "noise": self.noise,
                           "generator": self.rng.bit_generator.state})

    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> ExactSensor:
        return cls(state["noise"], _restore_generator(state["generator"]))


_ABSOLUTE: dict[str, type[StarRater] | type[SignedRater]] = {
    StarRater.kind: StarRater, SignedRater.kind: SignedRater}


def rater_from_json(text: str) -> StarRater | SignedRater | RelativeRater | ExactSensor:
    """Restore any rater from its ``to_json()``; it continues exactly where that one was."""
    state = json.loads(text)
    kinds: dict[str, Any] = {**_ABSOLUTE, RelativeRater.kind: RelativeRater,
                             ExactSensor.kind: ExactSensor}
    kind = state.get("kind") if isinstance(state, dict) else None
    if kind not in kinds:
        raise ValueError(f"not a rater state (kind must be one of {', '.join(kinds)})")
    rater: StarRater | SignedRater | RelativeRater | ExactSensor = kinds[kind]._from_state(state)
    return rater


@dataclass(frozen=True)
class RaterModel:
    """The simulated people and the sensor of a study: every border and noise (m).

    The one place raters are built from settings, for batch runs (:mod:`study.batch`), bots and
    the dashboard's baseline (:meth:`study.config.StudyConfig.rater`).
    """

    target_radius: float
    star_borders: tuple[float, float, float]
    star_noise: float
    signed_short_border: float
    signed_long_border: float
    signed_noise: float
    relative_jnd: float
    relative_noise: float
    exact_noise: float

    def rater(self, condition: str, seed: Seed = None, *,
              relative_labels: RelativeLabels = "unsigned", scale: float = 1.0
              ) -> StarRater | SignedRater | RelativeRater | ExactSensor:
        """The simulated rater of a condition.

        Args:
            condition: a registered condition (:mod:`study.conditions`: ``exact``, ``unsigned``,
                ``signed``, ``relative``, …); its entry says which rater judges it.
            seed: integer seed, a generator to draw from, or None; one generator serves the
                whole rater (a relative rater's absolute judgements included).
            relative_labels: the labels of a ``relative`` rater.
            scale: factor on every border and noise of the person model (:data:`BorderModel`);
                not on the hit border (the target's rim) nor on the sensor's noise.
        """
        if condition not in conditions.CONDITIONS:
            raise ValueError(f"no rater for {condition!r}; expected one of "
                             f"{', '.join(conditions.CONDITIONS)}")
        kind = conditions.condition(condition).rater
        rng = _generator(seed)
        if kind == "exact":
            return ExactSensor(self.exact_noise, rng)
        if kind == "relative":
            return RelativeRater(self._absolute(relative_labels, rng, scale),
                                 scale * self.relative_jnd, scale * self.relative_noise)
        return self._absolute(kind, rng, scale)

    def _absolute(self, labels: str, rng: np.random.Generator, scale: float
                  ) -> StarRater | SignedRater:
        if labels == "unsigned":
            return StarRater(self.target_radius, tuple(scale * b for b in self.star_borders),
                             scale * self.star_noise, rng)
        if labels == "signed":
            return SignedRater(self.target_radius, scale * self.signed_short_border,
                               scale * self.signed_long_border, scale * self.signed_noise, rng)
        raise ValueError(f"relative labels must be unsigned or signed, not {labels!r}")


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number of metres, got {value!r}")
    return float(value)


def _non_negative(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a number of metres ≥ 0, got {value!r}")
    return float(value)
