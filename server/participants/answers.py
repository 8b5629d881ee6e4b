"""Checking one questionnaire answer against its item (``[[questionnaire]]`` of the study)."""

from __future__ import annotations

import math

from server.core.schemas import AnswerValue, QuestionOut


def _number(value: AnswerValue) -> float | None:
    """``value`` as a finite number, or None (booleans and text are not numbers)."""
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return None


def answer_problem(item: QuestionOut, value: AnswerValue) -> str | None:
    """Why ``value`` is no answer to ``item`` (a phrase after "answer to 'id'"), or None."""
    if item.kind == "choice":
        choices = item.choices or []
        return None if value in choices else f"must be one of: {', '.join(choices)}"
    if item.kind == "scale":
        points = item.points or 5
        point = _number(value)
        ok = point is not None and point == int(point) and 1 <= point <= points
        return None if ok else f"must be a whole number from 1 to {points}"
    if item.kind == "text":
        limit = item.max_length or 2000
        if not isinstance(value, str):
            return "must be text"
        return None if len(value) <= limit else f"must be at most {limit} characters long"
    if item.kind == "number":
        number = _number(value)
        if number is None:
            return "must be a number"
        if item.integer and number != int(number):
            return "must be a whole number"
        if (item.min is not None and number < item.min) or (
                item.max is not None and number > item.max):
            low = "" if item.min is None else f"at least {item.min:g}"
            high = "" if item.max is None else f"at most {item.max:g}"
            return "must be " + " and ".join(part for part in (low, high) if part)
        return None
    return f"has an unknown kind {item.kind!r}"  # pragma: no cover - configurations are checked
