"""The append-only event log as Core rows: what a run's start, a rating and the robot queue write
in their own transactions (the ORM's ``Event`` rows are the same table)."""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import insert

from server.core.models import EVENTS

INSERT_EVENTS = insert(EVENTS)
"""One insert of a list of :func:`event_row` rows."""


def event_row(
    participant_id: int,
    kind: str,
    now: dt.datetime,
    run_id: int | None = None,
    throw_id: int | None = None,
    **data: Any,
) -> dict[str, Any]:
    """An ``events`` row for a Core insert (what the protocol's ``_event`` adds through the ORM)."""
    return {
        "participant_id": participant_id,
        "run_id": run_id,
        "throw_id": throw_id,
        "kind": kind,
        "server_time": now,
        "data": data or None,
    }
