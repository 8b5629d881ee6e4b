"""Putting a shown throw in the robot bridge's queue (``[throw] executor = "external"``), inside
the transaction that stores the throw; handing it out and its reports are
:mod:`server.participants.robot`."""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import Connection, insert

from server.core.models import ROBOT_THROWS as _RT
from server.participants.events import event_row


def queue(conn: Connection, events: list[dict[str, Any]], participant_id: int, run_id: int,
          throw_id: int, now: dt.datetime) -> None:
    """Queue a new shown throw for the robot bridge (inside the transaction that stores it)."""
    conn.execute(insert(_RT), [{"throw_id": throw_id, "run_id": run_id, "status": "queued",
                                "handed_out": 0, "created_at": now}])
    events.append(event_row(participant_id, "robot_queued", now, run_id, throw_id))
