"""Who counts in a study's enrolment: counterbalancing, the quota and dropouts (``[enrolment]``
of the study configuration, :class:`study.config.EnrolmentSettings`).

- **Counterbalancing** counts every participant except test participants (the experimenter's
  Preview, ``throwlab bots --test``); with ``reuse_dropout_slots`` it leaves out dropouts and
  withdrawn participants too, so the next participant takes the slot of one who will not finish
  and the orders stay balanced among those who do.
- **The quota** (``max_participants``) counts finished participants (``quota_counts =
  "finished"``) or all who joined (``"all"``), never test, excluded or withdrawn ones (nor
  dropouts whose slots are reused). A study whose quota is reached is closed.
- **Dropouts**: a participant who has not finished and did nothing for
  ``inactive_after_minutes`` is marked dropped (``dropped_at``, a ``dropped`` event). The sweep
  runs when someone joins and when the dashboard lists the participants, with the study's newest
  configuration. A dropout who comes back may still finish; the flag stays, as a record that
  they were away that long.

Every function here runs inside the caller's write transaction and leaves it open.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from itertools import permutations

from sqlalchemy import ColumnElement, func, select, update
from sqlalchemy.orm import Session

from server.core.models import Event, Participant, Study
from server.core.studyconfig import StudyParams

UNFINISHED_PHASES = ("consent", "instructions", "rating", "break", "questionnaire")
"""Phases of a participant who may still drop out."""


def counted_in_balance(reuse_dropout_slots: bool) -> ColumnElement[bool]:
    """The participants whose condition orders count in counterbalancing."""
    counted: ColumnElement[bool] = Participant.is_test.is_(False)
    if reuse_dropout_slots:
        counted = counted & Participant.dropped_at.is_(None) & Participant.withdrawn_at.is_(None)
    return counted


def counted_in_quota(params: StudyParams) -> ColumnElement[bool]:
    """The participants who count against the study's quota."""
    enrolment = params.config.enrolment
    counted = (Participant.is_test.is_(False) & Participant.withdrawn_at.is_(None)
               & Participant.excluded_at.is_(None))
    if enrolment.quota_counts == "finished":
        counted = counted & (Participant.phase == "done")
    elif enrolment.reuse_dropout_slots:
        counted = counted & Participant.dropped_at.is_(None)
    return counted


def quota_reached(session: Session, study_id: int, params: StudyParams) -> bool:
    """Whether the study has as many counted participants as ``max_participants``."""
    limit = params.config.enrolment.max_participants
    if limit is None:
        return False
    n = session.scalar(select(func.count()).select_from(Participant).where(
        Participant.study_id == study_id, counted_in_quota(params)))
    return int(n or 0) >= limit


def close_when_full(session: Session, study: Study, params: StudyParams) -> bool:
    """Close ``study`` if its quota is reached; whether it is full."""
    if not quota_reached(session, study.id, params):
        return False
    study.is_open = False
    return True


def dropout_candidates(session: Session, study_id: int, params: StudyParams,
                       now: dt.datetime) -> list[int]:
    """Ids of the study's unfinished participants idle for ``inactive_after_minutes``."""
    minutes = params.config.enrolment.inactive_after_minutes
    if minutes is None:
        return []
    cutoff = now - dt.timedelta(minutes=minutes)
    return list(session.scalars(select(Participant.id).where(
        Participant.study_id == study_id, Participant.phase.in_(UNFINISHED_PHASES),
        Participant.dropped_at.is_(None), Participant.withdrawn_at.is_(None),
        Participant.last_activity_at < cutoff)))


def mark_dropouts(session: Session, study_id: int, params: StudyParams, now: dt.datetime) -> int:
    """Mark the study's idle participants dropped (with a ``dropped`` event each); how many."""
    ids = dropout_candidates(session, study_id, params, now)
    if not ids:
        return 0
    session.execute(update(Participant).where(Participant.id.in_(ids))
                    .values(dropped_at=now))
    minutes = params.config.enrolment.inactive_after_minutes
    session.add_all([Event(participant_id=i, kind="dropped", server_time=now,
                           data={"inactive_after_minutes": minutes}) for i in ids])
    return len(ids)


LEARNER_SEPARATOR = ":"
"""Between a participant's learner and condition order in ``order_key`` when the study crosses
learners with conditions (``[learner] kinds``): ``speed:signed,unsigned``."""


def cells(learners: Sequence[str], conditions: Sequence[str]) -> list[tuple[str, list[str]]]:
    """The counterbalancing cells of a study, each with its ``order_key``: every condition
    order, and with several learners every learner × order (the key then names the learner
    first, :data:`LEARNER_SEPARATOR`)."""
    orders = [list(p) for p in permutations(conditions)]
    if len(learners) == 1:
        return [(",".join(o), o) for o in orders]
    return [(f"{kind}{LEARNER_SEPARATOR}{','.join(o)}", o) for kind in learners for o in orders]


def learner_of(order_key: str, default: str) -> str:
    """The learner of a participant's cell (``default``, the study's ``[learner] kind``, when
    the study has one learner)."""
    kind, sep, _ = order_key.partition(LEARNER_SEPARATOR)
    return kind if sep else default


__all__ = [
    "LEARNER_SEPARATOR",
    "cells",
    "learner_of",
    "close_when_full",
    "counted_in_balance",
    "counted_in_quota",
    "dropout_candidates",
    "mark_dropouts",
    "quota_reached",
]
