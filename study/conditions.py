"""The rating conditions: one registry of what each one is, read by everything else.

A *rating condition* is how a throw is rated: by the exact sensor (``exact``), with five stars
(``unsigned``), with the five signed buttons (``signed``; the paper's three, §3), or, beyond the
paper and for simulated raters only, ``relative`` (a person judging each throw against the
previous one, on the labels of ``unsigned`` or ``signed``). Each condition's entry here says
everything the rest of the code needs to know of it:

==============  ============================================================================
``labels``      what a person can answer, in display order (none for exact: a distance)
``rewards``     the reward each label maps to (:mod:`study.rewards`)
``hit_label``   the label that ends a participant's run (five stars, ``hit``)
``grades``      each label's ordered grade (:mod:`study.previous_throw`; signed by quality)
``keys``        each label's keyboard shortcut on the participant page
``text_keys``   each label's text in the translation table (``server/core/strings.py``)
``spoken_keys`` for labels shown as symbols (stars), the string of their spoken name
``code``        the condition's fixed code in the batch study's seed derivation
``rater``       which simulated rater judges it (:meth:`study.raters.RaterModel.rater`)
==============  ============================================================================

Read from here: :mod:`study.rewards` (labels and rewards), :mod:`study.raters` (which rater),
:mod:`study.config` (which conditions a study may name), :mod:`study.previous_throw` (grades),
:mod:`study.batch.settings` (seed codes), ``server/core/studyconfig.py`` (the conditions a person
rates in, label keys and texts) and the participant page (its labels, hit label and spoken names
are served from here). Adding a condition is one :func:`register` call here (or an entry in
:data:`BUILT_IN`) plus its strings in the translation table (``label.*`` for each label).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal, cast

Condition = Literal["exact", "unsigned", "signed", "relative"]
"""The name of a built-in rating condition (for type checks; the registry is
:data:`CONDITIONS`)."""
RewardType = Literal["exact", "unsigned", "signed"]
"""A condition of the paper (§3), also called a reward type."""
RaterKind = Literal["exact", "unsigned", "signed", "relative"]
"""Which simulated rater judges a condition: the exact sensor, the star rater, the signed rater,
or the rater who judges against the previous throw."""


@dataclass(frozen=True)
class RatingCondition:
    """One rating condition (see the module docstring for what each field is used for)."""

    name: str
    code: int
    """Fixed code in the batch study's seed derivation: never reused nor changed."""
    rater: RaterKind
    labels: tuple[str, ...] = ()
    rewards: Mapping[str, float] = field(default_factory=dict)
    hit_label: str | None = None
    grades: Mapping[str, int] = field(default_factory=dict)
    keys: Mapping[str, str] = field(default_factory=dict)
    text_keys: Mapping[str, str] = field(default_factory=dict)
    spoken_keys: Mapping[str, str] = field(default_factory=dict)
    """Label → the string of its spoken name (filled with ``n`` = the label); only labels shown as
    symbols have one."""
    paper: bool = False
    """One of the paper's three conditions (a reward type: exact, unsigned, signed)."""
    person: bool = False
    """A person can rate in it (a participant study's condition)."""
    text: str = ""
    """The default explanation shown above the buttons (``[texts.conditions]``; ``{keys}`` is
    filled with the keyboard shortcuts)."""

    def __post_init__(self) -> None:
        for name in ("rewards", "grades", "keys", "text_keys", "spoken_keys"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        if set(self.rewards) != set(self.labels):
            raise ValueError(f"condition {self.name!r}: every label needs a reward and only "
                             f"labels have one")
        if self.hit_label is not None and self.hit_label not in self.labels:
            raise ValueError(f"condition {self.name!r}: hit label {self.hit_label!r} is not one "
                             f"of its labels")
        for name in ("grades", "keys", "text_keys", "spoken_keys"):
            if not set(getattr(self, name)) <= set(self.labels):
                raise ValueError(f"condition {self.name!r}: {name} of labels it does not have")

    @property
    def labelled(self) -> bool:
        """Whether a rating is a label (not a measured distance)."""
        return bool(self.labels)


def _signed() -> RatingCondition:
    labels = ("too_short", "short", "hit", "long", "too_long")
    return RatingCondition(
        name="signed", code=2, rater="signed", labels=labels,
        rewards={"too_short": -1 / 3, "short": -2 / 3, "hit": 1.0, "long": 2 / 3,
                 "too_long": 1 / 3},
        hit_label="hit",
        grades={"too_short": 1, "too_long": 1, "short": 2, "long": 2, "hit": 3},
        keys=dict(zip(labels, "asdfg", strict=True)),  # a s d f g, left to right
        text_keys={label: f"label.{label}" for label in labels},
        paper=True, person=True,
        text="Tell the robot where the ball landed compared with the target: too short, short, "
             "hit, long or too long (long: past the target, away from the robot). Click a "
             "button or press its key ({keys}).")


def _unsigned() -> RatingCondition:
    labels = ("1", "2", "3", "4", "5")
    return RatingCondition(
        name="unsigned", code=1, rater="unsigned", labels=labels,
        rewards={"1": 1 / 5, "2": 2 / 5, "3": 3 / 5, "4": 4 / 5, "5": 1.0},
        hit_label="5",
        grades={label: int(label) for label in labels},
        keys={label: label for label in labels},  # 1–5
        text_keys={label: f"label.{label}" for label in labels},
        spoken_keys={label: "label.stars_one" if label == "1" else "label.stars_many"
                     for label in labels},
        paper=True, person=True,
        text="Rate each throw with one to five stars: five stars for a throw that hits the "
             "target, fewer stars the worse it is. Click a button or press its key ({keys}).")


BUILT_IN: tuple[RatingCondition, ...] = (
    RatingCondition(name="exact", code=0, rater="exact", paper=True,
                    text="The distance is measured; there is nothing to rate."),
    _unsigned(),
    _signed(),
    RatingCondition(name="relative", code=3, rater="relative"),
)
"""The built-in conditions: the paper's three (in the paper's order) and ``relative``."""

_CONDITIONS: dict[str, RatingCondition] = {c.name: c for c in BUILT_IN}
CONDITIONS: Mapping[str, RatingCondition] = MappingProxyType(_CONDITIONS)
"""Every registered rating condition by name, in registration order (the built-in ones first)."""


def register(condition: RatingCondition) -> RatingCondition:
    """Add a rating condition (its name and its seed code must be new)."""
    if condition.name in _CONDITIONS:
        raise ValueError(f"condition {condition.name!r} is registered already")
    if any(c.code == condition.code for c in _CONDITIONS.values()):
        raise ValueError(f"condition code {condition.code} is taken")
    _CONDITIONS[condition.name] = condition
    return condition


def unregister(name: str) -> None:
    """Remove a registered condition (for a test that registered one; never a built-in)."""
    if name in {c.name for c in BUILT_IN}:
        raise ValueError(f"{name!r} is a built-in condition")
    _CONDITIONS.pop(name, None)


def condition(name: str) -> RatingCondition:
    """The registered condition ``name``.

    Raises:
        ValueError: no such condition (the message lists the known ones).
    """
    try:
        return _CONDITIONS[name]
    except KeyError:
        raise ValueError(f"unknown condition {name!r}; expected one of "
                         f"{', '.join(_CONDITIONS)}") from None


def names(*, paper: bool | None = None, person: bool | None = None) -> tuple[str, ...]:
    """The registered conditions' names in order, those with the given ``paper`` / ``person``
    flags (None: either)."""
    return tuple(c.name for c in _matching(paper, person))


def _matching(paper: bool | None, person: bool | None) -> Iterator[RatingCondition]:
    for c in _CONDITIONS.values():
        if (paper is None or c.paper == paper) and (person is None or c.person == person):
            yield c


def reward_types() -> tuple[str, ...]:
    """The conditions a reward is defined for on their own: every registered one but those
    judged against the previous throw (whose rewards are those of the labels they use)."""
    return tuple(c.name for c in _CONDITIONS.values() if c.rater != "relative")


def person_conditions() -> tuple[str, ...]:
    """The conditions a person can rate in (a participant study's)."""
    return names(person=True)


class _View(Mapping[str, object]):
    """A read-only mapping condition name → one of its properties, read from the registry at
    every access (so a condition registered later is in it)."""

    def __init__(self, value: Callable[[RatingCondition], object | None]) -> None:
        self._value = value

    def _items(self) -> dict[str, object]:
        return {name: v for name, c in _CONDITIONS.items() if (v := self._value(c)) is not None}

    def __getitem__(self, name: str) -> object:
        return self._items()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())

    def __repr__(self) -> str:
        return repr(self._items())


HIT_LABELS = cast(Mapping[str, str], _View(lambda c: c.hit_label))
"""The label that ends a participant's run, per labelled condition (``"5"``, ``"hit"``)."""
GRADES = cast(Mapping[str, Mapping[str, int]], _View(lambda c: c.grades or None))
"""Each label's ordered grade, per condition with labels graded (signed: by quality)."""
HIT_GRADES = cast(Mapping[str, int], _View(
    lambda c: c.grades[c.hit_label] if c.grades and c.hit_label else None))
"""The grade of a hit (5★, hit) per condition with grades."""
CODES = cast(Mapping[str, int], _View(lambda c: c.code))
"""Each condition's fixed code in the batch study's seed derivation."""
