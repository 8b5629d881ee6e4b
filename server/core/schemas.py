"""Pydantic schemas of the HTTP API (what the OpenAPI document describes).

The names are the API contract used by the participant pages, the bots and outside clients.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class Phase(StrEnum):
    """Where a participant is in the protocol."""

    consent = "consent"
    instructions = "instructions"
    rating = "rating"
    break_ = "break"
    questionnaire = "questionnaire"
    done = "done"
    declined = "declined"


PHASE_ORDER = [p.value for p in Phase]


class ErrorOut(BaseModel):
    """Every error: a human-readable ``detail``; validation errors add the pydantic ``errors``."""

    detail: str
    errors: list[dict[str, Any]] | None = None


class JoinRequest(BaseModel):
    """Body of ``POST /api/studies/{slug}/participants``."""

    model_config = ConfigDict(extra="forbid")

    external_id: Annotated[str, Field(min_length=1, max_length=200)] | None = Field(
        default=None, description="An id from a recruiting platform, e.g. Prolific's PROLIFIC_PID."
    )


class JoinOut(BaseModel):
    """A new (or, for a known external id, the existing) participant."""

    token: str = Field(description="The participant's secret; it is the key to every call.")
    url: str = Field(description="The participant's page.")


class LabelOut(BaseModel):
    """One rating the participant may give, in display order."""

    value: str = Field(description="What to send as the rating's label.")
    text: str = Field(description="What the button says.")
    key: str = Field(description="Keyboard shortcut.")


class ThrowOut(BaseModel):
    """The throw waiting for a rating."""

    id: int
    iteration: int = Field(description="1-based iteration of the run.")
    recording_url: str = Field(description="The throw's .viser recording.")
    landing: tuple[float, float] | None = Field(description="Where the ball landed (x, y), m.")
    target: tuple[float, float] = Field(description="Target centre (x, y), m.")
    target_radius: float
    shown: bool = Field(description="The client reported the throw as shown: rating is enabled.")


class RunSummary(BaseModel):
    """A finished or running condition, as the participant may see it."""

    condition: str
    iterations: int
    status: str
    end_reason: str | None


class StudyOut(BaseModel):
    """What a participant may know of the study."""

    slug: str
    title: str


class QuestionOut(BaseModel):
    """One item of the closing questionnaire (``[[questionnaire]]`` of the configuration)."""

    id: str
    text: str
    kind: str = Field(description="'choice', 'scale' (1..points), 'text' or 'number'.")
    required: bool = False
    choices: list[str] | None = Field(default=None, description="'choice': the answers.")
    points: int | None = Field(default=None, description="'scale': the highest point.")
    low_label: str | None = Field(default=None, description="'scale': what 1 means.")
    high_label: str | None = Field(default=None, description="'scale': what `points` means.")
    min: float | None = Field(default=None, description="'number': the smallest answer.")
    max: float | None = Field(default=None, description="'number': the largest answer.")
    integer: bool | None = Field(default=None, description="'number': whole numbers only.")
    max_length: int | None = Field(default=None, description="'text': the longest answer.")


class ParticipantState(BaseModel):
    """Everything a participant page needs to draw the current step."""

    phase: Phase
    study: StudyOut
    condition: str | None = Field(
        description="Rating condition being rated (or coming next in instructions/break)."
    )
    condition_index: int | None = Field(description="0 for the first condition, 1 the second.")
    n_conditions: int
    iteration: int | None = Field(description="Iteration of the current throw (1-based).")
    max_iterations: int
    throw: ThrowOut | None
    labels: list[LabelOut] = Field(description="Allowed labels for `condition`, display order.")
    runs: list[RunSummary]
    questionnaire: list[QuestionOut]
    completion_code: str | None
    completion_url: str | None = Field(
        default=None, description="Where the page sends the participant at the end (with the "
        "completion code filled in); only in `done`.")
    return_url: str | None = Field(
        default=None, description="Where a participant who declines or leaves goes back to.")


class ClientContext(BaseModel):
    """The participant's browser at consent (body of ``POST .../consent``, all optional)."""

    model_config = ConfigDict(extra="forbid")

    user_agent: Annotated[str, Field(max_length=1000)] | None = None
    viewport_width: Annotated[int, Field(ge=0, le=100_000)] | None = None
    viewport_height: Annotated[int, Field(ge=0, le=100_000)] | None = None
    device_pixel_ratio: Annotated[float, Field(gt=0, le=100)] | None = None
    webgl_renderer: Annotated[str, Field(max_length=500)] | None = Field(
        default=None, description="WEBGL_debug_renderer_info's unmasked renderer, or RENDERER.")


class PageEventRequest(BaseModel):
    """Body of ``POST /api/participants/{token}/page-events``: the page gained or lost focus."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["focus", "blur"] = Field(description="'blur': the participant left the page "
                                           "(another tab or window); 'focus': came back.")
    client_time_ms: Annotated[float, Field(ge=0, le=1e15)] | None = Field(
        default=None, description="The browser's clock (ms since the epoch), for ordering.")


AnswerValue = str | int | float | bool | None


class NextRequest(BaseModel):
    """Body of ``POST /api/participants/{token}/next`` (all optional).

    ``from_phase`` makes the call idempotent: when the participant is already past that phase
    the current state is returned unchanged (a double click cannot skip a phase).
    """

    model_config = ConfigDict(extra="forbid")

    from_phase: Phase | None = None
    answers: dict[Annotated[str, Field(max_length=100)], AnswerValue] | None = Field(
        default=None, description="Questionnaire answers (only when leaving the questionnaire)."
    )


class RatingRequest(BaseModel):
    """Body of ``POST /api/participants/{token}/throws/{throw_id}/rating``."""

    model_config = ConfigDict(extra="forbid")

    label: Annotated[str, Field(max_length=40)] = Field(
        description="'1'..'5' (unsigned) or too_short, short, hit, long, too_long (signed)."
    )
    response_time_ms: Annotated[float, Field(ge=0, le=86_400_000)] | None = Field(
        default=None, description="Client-measured time from the throw shown to the click."
    )


class StudyInfo(BaseModel):
    """Public description of a study (for join pages and bots)."""

    slug: str
    title: str
    is_open: bool
    config_version: int
    conditions: list[str]
