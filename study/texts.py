"""What participants read, answer and where they go: the parts of a study configuration that are
``[texts]``, ``[[questionnaire]]``, ``language``, ``[strings]`` and the platform links.

The texts are Markdown (rendered and sanitised by the server, never here: nothing in ``study/``
knows about HTML). Two placeholders may appear in any text: ``{max_iterations}`` (the study's
maximum number of throws per part) and, in the per-condition texts, ``{keys}`` (the keyboard
shortcuts of the condition's buttons).

The default texts are the English ones the participant page has always shown, corrected to the
real protocol: a part ends when the participant gives five stars or presses *Hit* (whatever the
landing), or after ``max_iterations`` throws.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from study import conditions

CONSENT_TEXT = """\
# Welcome

Thank you for your interest in this study. Please read the following before you decide to take
part.

## What you will do

You will watch a simulated robot arm throw a ball at a target on the floor, many times, and rate
every throw with the buttons on the screen. The study has two parts with a short break between
them.

## What we record

We record your ratings, how long you took to give them, when you replayed a throw or switched to
another tab, your browser's name, window size and graphics renderer, and your answers to a short
questionnaire at the end. If you came from a recruiting platform we store the platform's
participant id so that you can be paid. We record no name, no e-mail address and nothing from
your camera or microphone.

## Your rights

Taking part is voluntary. You can stop at any time by closing this page, without giving a reason.
Your anonymous data are used for research only and may be published in aggregated form.
"""

INSTRUCTIONS_TEXT = """\
# How it works

A robot arm stands on a stand and throws a yellow ball at a **red target** on the floor. After
every throw, a dark mark shows where the ball landed.

When the ball comes down the view moves close to the target, where the robot is out of sight: a
faint line on the floor comes from the robot and stops at the target. A throw that falls on the
line's side, towards the robot, is **short**; one that flies past the target, away from the
robot (to the right in the close view), is **long**.

Watch each throw, then tell the robot how good it was. After your rating the robot throws again.
The rating buttons switch on once the throw has been shown. You can watch a throw again with
*Replay* (key R).

There is no right or wrong: rate every throw as you see it. A part ends when you give five stars
or press *Hit*, whatever the landing, or after {max_iterations} throws.
"""

CONDITION_TEXTS = {name: conditions.condition(name).text
                   for name in ("unsigned", "signed", "exact")}
"""The default explanations of the conditions' buttons
(:attr:`study.conditions.RatingCondition.text`)."""

BREAK_TEXT = """\
# Part one is done

Thank you! Take a short break if you like.

In the second part the robot starts again from the beginning, and you rate its throws **with
different buttons**:
"""

DONE_TEXT = """\
# Thank you!

You have finished the study.
"""

DECLINED_TEXT = """\
# Thank you

You have chosen not to take part. Nothing about you has been kept. You can close this page.
"""


ITEM_ID_PATTERN = r"^[a-z][a-z0-9_]*$"
"""Questionnaire item ids: lower-case letters, digits and underscores (they name CSV columns)."""


def _web_url(url: str) -> str:
    """An absolute http(s) URL with a host."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError("must be an http:// or https:// URL")
    return url


def _completion_url(url: str) -> str:
    """A web URL with a ``{code}`` placeholder for the completion code."""
    _web_url(url.replace("{code}", "CODE"))
    if "{code}" not in url:
        raise ValueError("must contain the placeholder {code} for the completion code")
    return url


def _language(tag: str) -> str:
    """A BCP 47 language tag as ``<html lang>`` takes it: ``en``, ``de``, ``pt-BR``."""
    if not re.fullmatch(r"[a-z]{2,3}(-[A-Za-z0-9]{2,8})*", tag):
        raise ValueError("must be a language tag such as en, de or pt-BR")
    return tag


Language = Annotated[str, AfterValidator(_language)]
WebUrl = Annotated[str, AfterValidator(_web_url)]
CompletionUrl = Annotated[str, AfterValidator(_completion_url)]
Markdown = Annotated[str, Field(min_length=1, max_length=50_000)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ConditionTexts(_Section):
    """``[texts.conditions]``: what each rating condition's buttons mean, shown above a picture
    of the buttons in the instructions and the break."""

    unsigned: Markdown = CONDITION_TEXTS["unsigned"]
    """The five stars."""
    signed: Markdown = CONDITION_TEXTS["signed"]
    """The five signed buttons, too short … too long."""
    exact: Markdown = CONDITION_TEXTS["exact"]
    """The measured distance (nothing to rate)."""

    def of(self, condition: str) -> str:
        """The text of ``condition``: this section's, or for a condition it has no key for, the
        condition's default (:mod:`study.conditions`)."""
        if condition in type(self).model_fields:
            return str(getattr(self, condition))
        return conditions.condition(condition).text


class TextSettings(_Section):
    """``[texts]``: the pages' texts, Markdown (raw HTML is shown as text, never run)."""

    consent: Markdown = CONSENT_TEXT
    """The consent form (institution, contact, data controller: the text the ethics board
    approved); a checkbox and the agree/decline buttons follow it."""
    instructions: Markdown = INSTRUCTIONS_TEXT
    """Before the first part; the first condition's text and buttons follow it."""
    conditions: ConditionTexts = ConditionTexts()
    break_: Markdown = Field(default=BREAK_TEXT, alias="break")
    """Between the parts; the next condition's text and buttons follow it."""
    done: Markdown = DONE_TEXT
    """The end; the completion code (and the redirect to ``completion_url``) follow it."""
    declined: Markdown = DECLINED_TEXT
    """Shown after the participant declines (unless ``return_url`` sends them back)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True,
                              serialize_by_alias=True)


class _Item(_Section):
    id: str = Field(pattern=ITEM_ID_PATTERN, max_length=60)
    """Names the answer (and its export column ``q_<id>``)."""
    text: str = Field(min_length=1, max_length=2000)
    """The question (plain text)."""
    required: bool = False
    """Whether the participant must answer it to finish."""


class ChoiceItem(_Item):
    """One of several answers (radio buttons)."""

    kind: Literal["choice"]
    """The item's kind."""
    choices: tuple[Annotated[str, Field(min_length=1, max_length=200)], ...] = Field(min_length=2)
    """The answers, in the order shown."""


class ScaleItem(_Item):
    """A rating scale 1 … ``points`` with labelled ends (e.g. a Likert item)."""

    kind: Literal["scale"]
    """The item's kind."""
    points: int = Field(default=5, ge=2, le=11)
    """How many points the scale has."""
    low_label: str = Field(default="", max_length=100)
    """What 1 means (shown at the low end)."""
    high_label: str = Field(default="", max_length=100)
    """What ``points`` means (shown at the high end)."""


class TextItem(_Item):
    """Free text."""

    kind: Literal["text"]
    """The item's kind."""
    max_length: int = Field(default=2000, ge=1, le=10_000)
    """The longest answer accepted, in characters."""


class NumberItem(_Item):
    """A number between ``min`` and ``max`` (whole numbers only if ``integer``)."""

    kind: Literal["number"]
    """The item's kind."""
    min: float | None = Field(default=None, allow_inf_nan=False)
    """The smallest answer accepted; no bound if omitted."""
    max: float | None = Field(default=None, allow_inf_nan=False)
    """The largest answer accepted; no bound if omitted."""
    integer: bool = False
    """Whether only whole numbers are accepted."""

    @model_validator(mode="after")
    def _bounds_in_order(self) -> NumberItem:
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min {self.min} is greater than max {self.max}")
        return self


QuestionnaireItem = Annotated[ChoiceItem | ScaleItem | TextItem | NumberItem,
                              Field(discriminator="kind")]
QUESTIONNAIRE_ITEMS: dict[str, type[_Item]] = {
    "choice": ChoiceItem, "scale": ScaleItem, "text": TextItem, "number": NumberItem}
ITEM_KINDS = tuple(QUESTIONNAIRE_ITEMS)

DEFAULT_QUESTIONNAIRE: tuple[ChoiceItem | ScaleItem | TextItem | NumberItem, ...] = (
    ChoiceItem(id="easier", text="Which way of rating was easier for you?", kind="choice",
               choices=("stars", "buttons", "no difference")),
    ScaleItem(id="confidence", text="How sure were you of your ratings?", kind="scale",
              points=5, low_label="not at all", high_label="very"),
    TextItem(id="comments", text="Anything else you noticed?", kind="text"),
)
"""The closing questionnaire when a configuration has none: every item optional."""


def fill_placeholders(text: str, max_iterations: int, keys: str = "") -> str:
    """``text`` with ``{max_iterations}`` and ``{keys}`` filled in (other braces stay)."""
    return text.replace("{max_iterations}", str(max_iterations)).replace("{keys}", keys)
