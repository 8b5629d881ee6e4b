"""The θ of a logged throw or of a run's current mean policy, with its study configuration:
what ``throwlab trajectory`` turns into a controller's trajectory
(:class:`study.trajectory.TrajectoryPlanner`)."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.models import Participant, Run, Throw
from server.participants.context import load_study_params
from study.config import StudyConfig


class UnknownRowError(LookupError):
    """No throw or run with that id (or no policy to read from it)."""


@dataclass(frozen=True)
class LoggedPolicy:
    """θ and the configuration it belongs to."""

    theta: list[float]
    config: StudyConfig
    what: str
    """E.g. ``"throw 12 (run 3, iteration 4, explore)"``."""


def throw_policy(session: Session, throw_id: int) -> LoggedPolicy:
    """The θ of any logged throw (shown or rejected)."""
    row = session.execute(
        select(Throw.theta, Throw.run_id, Throw.iteration, Throw.kind, Participant.config_id)
        .join(Run, Run.id == Throw.run_id).join(Participant, Participant.id == Run.participant_id)
        .where(Throw.id == throw_id)
    ).first()
    if row is None:
        raise UnknownRowError(f"no throw {throw_id}")
    config = load_study_params(session, row.config_id).config
    return LoggedPolicy([float(v) for v in row.theta], config,
                        f"throw {throw_id} (run {row.run_id}, iteration {row.iteration}, "
                        f"{row.kind})")


def mean_policy(session: Session, run_id: int) -> LoggedPolicy:
    """A run's current mean θ_m (after its latest rating), from its stored learner state."""
    from study.power import PoWER

    row = session.execute(
        select(Run.learner_state, Run.iterations, Participant.config_id)
        .join(Participant, Participant.id == Run.participant_id).where(Run.id == run_id)
    ).first()
    if row is None:
        raise UnknownRowError(f"no run {run_id}")
    config = load_study_params(session, row.config_id).config
    try:
        mean = PoWER.from_json(row.learner_state).mean
    except ValueError as exc:
        raise UnknownRowError(f"run {run_id}'s learner state cannot be read: {exc}") from None
    return LoggedPolicy([float(v) for v in mean], config,
                        f"the mean policy of run {run_id} after {row.iterations} ratings")
