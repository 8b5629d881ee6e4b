"""The participant's state as the API returns it (:class:`~server.core.schemas.ParticipantState`):
composed from what is known of the participant (:func:`compose_state`, :func:`compose_throw`,
also used by the throw requests' answers, which know it without a re-read), or read from the
database (:func:`build_state`, :func:`participant_state`)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.db import begin_read
from server.core.models import Participant, RobotThrow, Run, Study, Throw
from server.core.schemas import (
    ParticipantState,
    Phase,
    RobotStatus,
    RunSummary,
    StudyOut,
    ThrowOut,
)
from server.core.studyconfig import StudyParams
from server.participants.context import load_study_params, participant_by_token

ROBOT_STATUS = {
    "queued": RobotStatus.waiting,
    "leased": RobotStatus.executing,
    "executed": RobotStatus.executed,
    "aborted": RobotStatus.paused,
}
"""What the participant page is told of each status of a throw queued for the robot."""


def _runs(session: Session, participant: Participant) -> list[Run]:
    return list(
        session.scalars(
            select(Run).where(Run.participant_id == participant.id).order_by(Run.condition_index)
        )
    )


def recording_url(token: str, throw_id: int) -> str:
    """Where a participant's throw recording is served (relative: works behind a proxy)."""
    return f"/api/participants/{token}/throws/{throw_id}/recording"


def compose_throw(
    params: StudyParams,
    token: str,
    throw_id: int,
    iteration: int,
    landing: tuple[float | None, float | None],
    target: tuple[float, float],
    shown: bool,
    robot: RobotStatus | None = None,
) -> ThrowOut:
    x, y = landing
    return ThrowOut(
        id=throw_id,
        iteration=iteration,
        recording_url=recording_url(token, throw_id),
        landing=(x, y) if x is not None and y is not None else None,
        target=target,
        target_radius=params.target_radius,
        shown=shown,
        robot=robot,
    )


def compose_state(
    params: StudyParams,
    phase: Phase,
    study: StudyOut,
    condition_order: list[str],
    current_run: int | None,
    runs: list[RunSummary],
    throw: ThrowOut | None,
    completion_code: str | None,
) -> ParticipantState:
    """The state from what is known of the participant (``runs`` in condition order)."""
    cond_index: int | None = None
    if phase in (Phase.consent, Phase.instructions):
        cond_index = 0
    elif phase in (Phase.rating, Phase.break_):
        cond_index = current_run if phase is Phase.rating else len(runs)
    condition = condition_order[cond_index] if cond_index is not None else None
    return ParticipantState(
        phase=phase,
        study=study,
        condition=condition,
        condition_index=cond_index,
        n_conditions=len(condition_order),
        iteration=throw.iteration if throw is not None else None,
        max_iterations=params.max_iterations,
        throw=throw,
        labels=params.labels(condition) if condition is not None else [],
        runs=runs,
        questionnaire=params.questions if phase is Phase.questionnaire else [],
        completion_code=completion_code if phase is Phase.done else None,
        completion_url=(params.completion_url(completion_code)
                        if phase is Phase.done and completion_code else None),
        return_url=params.config.return_url,
    )


def build_state(session: Session, participant: Participant) -> ParticipantState:
    """The participant's state as the API returns it (reads only)."""
    params = load_study_params(session, participant.config_id)
    study = session.get(Study, participant.study_id)
    assert study is not None
    runs = _runs(session, participant)
    phase = Phase(participant.phase)
    throw_out: ThrowOut | None = None
    if phase is Phase.rating:
        run = next((r for r in runs if r.condition_index == participant.current_run), None)
        # the throw and its robot status in one statement: on PostgreSQL each statement of a
        # read sees its own snapshot (begin_read), and a robot report sets both at once
        row = session.execute(
            select(Throw, RobotThrow.status)
            .outerjoin(RobotThrow, RobotThrow.throw_id == Throw.id)
            .where(Throw.id == run.current_throw_id)
        ).first() if run is not None and run.current_throw_id else None
        if run is not None and row is not None:
            throw, robot_status = row
            throw_out = compose_throw(
                params, participant.token, throw.id, throw.iteration,
                (throw.landing_x, throw.landing_y), (run.target_x, run.target_y),
                throw.shown_at is not None,
                None if robot_status is None else ROBOT_STATUS[robot_status])
    return compose_state(
        params,
        phase,
        StudyOut(slug=study.slug, title=study.title),
        participant.condition_order,
        participant.current_run,
        [
            RunSummary(condition=r.condition, iterations=r.iterations, status=r.status,
                       end_reason=r.end_reason)
            for r in runs
        ],
        throw_out,
        participant.completion_code,
    )


def state(session: Session, participant: Participant) -> ParticipantState:
    """Read the state and end the (read) transaction."""
    try:
        return build_state(session, participant)
    finally:
        session.rollback()


def participant_state(session: Session, token: str) -> ParticipantState:
    """The state of the participant holding ``token`` (404 otherwise), read in a new
    transaction (a read: :func:`~server.core.db.begin_read`) that ends here."""
    begin_read(session)
    return state(session, participant_by_token(session, token))


def refetch(session: Session, token: str) -> ParticipantState:
    session.rollback()
    return participant_state(session, token)


__all__ = [
    "ROBOT_STATUS",
    "build_state",
    "compose_state",
    "compose_throw",
    "participant_state",
    "recording_url",
    "refetch",
    "state",
]
