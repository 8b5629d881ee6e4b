"""Pydantic schemas of the HTTP API (what the OpenAPI document describes).

The names are the API contract used by the participant pages, the bots and outside clients.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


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


class RobotStatus(StrEnum):
    """Where a throw of the ``external`` executor is, as the participant page shows it."""

    waiting = "waiting"  # queued: no bridge has taken it yet
    executing = "executing"  # handed out to a bridge
    executed = "executed"  # the bridge reported it thrown: rating is open
    paused = "paused"  # the bridge aborted it: the run waits for the experimenter


class ThrowOut(BaseModel):
    """The throw waiting for a rating."""

    id: int
    iteration: int = Field(description="1-based iteration of the run.")
    recording_url: str = Field(description="The throw's .viser recording.")
    landing: tuple[float, float] | None = Field(description="Where the ball landed (x, y), m.")
    target: tuple[float, float] = Field(description="Target centre (x, y), m.")
    target_radius: float
    shown: bool = Field(description="The client reported the throw as shown: rating is enabled.")
    robot: RobotStatus | None = Field(
        default=None,
        description="With the external executor (a real robot), where the throw is; the rating "
        "opens once it is 'executed' (then `shown` is true). None: watch the recording.")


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


# ------------------------------------------------------------------------------- robot bridge


class TrajectoryPoint(BaseModel):
    """One sample, as ``trajectory_msgs/msg/JointTrajectoryPoint`` (seven joints, S1 … W2)."""

    positions: list[float] = Field(description="Joint angles (rad).")
    velocities: list[float] = Field(description="Joint velocities (rad/s).")
    accelerations: list[float] = Field(description="Joint accelerations (rad/s²).")
    time_from_start: float = Field(description="Seconds from the start of the throw.")


class JointTrajectoryOut(BaseModel):
    """A throw's joint trajectory in the shape of ROS 2 ``trajectory_msgs/msg/JointTrajectory``,
    plus the release time; within the robot's limits with the configured margin."""

    joint_names: list[str] = Field(description="S1, S2, S3, E1, E2, W1, W2.")
    points: list[TrajectoryPoint]
    release_time: float = Field(description="When the hand lets the ball go (s from the start).")


class RobotThrowOut(BaseModel):
    """A throw handed to the robot bridge (``GET /api/robot/next``)."""

    throw_id: int
    run_id: int
    iteration: int = Field(description="The learner's iteration (1-based) of this throw.")
    lease: str = Field(description="Send it back with the report; valid until lease_expires_at, "
                       "after which the throw may be handed out again under a new lease.")
    lease_expires_at: str = Field(description="ISO 8601, UTC.")
    lease_seconds: float
    theta: list[float] = Field(description="The DMP parameters θ the trajectory is rolled out of.")
    target: tuple[float, float] = Field(description="Target centre (x, y), m.")
    scene: str = Field(description="'sim' or 'real': the scene preset (sizes of target, ball).")
    trajectory: JointTrajectoryOut


class RobotReportRequest(BaseModel):
    """Body of ``POST /api/robot/throws/{throw_id}/executed``: executed (with or without a
    measured landing) or aborted, never both."""

    model_config = ConfigDict(extra="forbid")

    lease: Annotated[str, Field(min_length=1, max_length=64)] = Field(
        description="The lease the throw was handed out with.")
    landing: tuple[Annotated[float, Field(allow_inf_nan=False)],
                   Annotated[float, Field(allow_inf_nan=False)]] | None = Field(
        default=None, description="Where the ball landed (x, y) in m, if measured.")
    aborted: Annotated[str, Field(min_length=1, max_length=500)] | None = Field(
        default=None, description="Why the robot did not throw; pauses the run until the "
        "experimenter resumes it.")

    @model_validator(mode="after")
    def _one_outcome(self) -> RobotReportRequest:
        if self.aborted is not None and self.landing is not None:
            raise ValueError("an aborted throw has no landing: send either landing or aborted")
        return self


class RobotReportOut(BaseModel):
    """What the server made of a bridge's report."""

    throw_id: int
    status: str = Field(description="'executed' or 'aborted'.")
