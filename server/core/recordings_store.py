"""Where the throws' recordings are kept (``THROWLAB_RECORDINGS_STORE``): files under
``<DATA_DIR>/recordings`` (``folder``, the default: one host), or rows of ``recording_blobs`` in
the database (``database``: every host behind the database serves every recording, and a
recording is stored in the same transaction as its throw). Written by
:func:`server.participants.protocol.insert_throws`; served by the participant and experimenter
recording routes; erased at a withdrawal (:mod:`server.experimenter.participants`).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from fastapi.responses import FileResponse, Response
from sqlalchemy import Connection, delete, insert, select
from sqlalchemy.orm import Session

from server.core.models import RecordingBlob
from server.core.settings import Settings

BLOB_KEY = "recording_data"
"""A ``throws`` row's recording to keep in the database (taken out by :func:`store_blobs`)."""
_INSERT = insert(RecordingBlob)


def store_blobs(conn: Connection, rows: list[dict[str, Any]], participant_id: int,
                now: dt.datetime) -> int:
    """Insert the recordings that ``throws`` rows carry under :data:`BLOB_KEY` (taking them out
    of the rows) in the caller's transaction; how many."""
    blobs = [{"path": row["recording_path"], "participant_id": participant_id, "data": data,
              "created_at": now}
             for row in rows if (data := row.pop(BLOB_KEY, None)) is not None]
    if blobs:
        conn.execute(_INSERT, blobs)
    return len(blobs)


def read_blob(session: Session, path: str) -> bytes | None:
    """The recording stored under ``path`` in the database, or None."""
    try:
        data = session.scalar(select(RecordingBlob.data).where(RecordingBlob.path == path))
    finally:
        session.rollback()
    return None if data is None else bytes(data)


def erase_blobs(session: Session, participant_id: int) -> int:
    """Delete a participant's recordings kept in the database (inside the caller's
    transaction); how many there were."""
    result = session.execute(delete(RecordingBlob)
                             .where(RecordingBlob.participant_id == participant_id))
    return int(result.rowcount or 0)  # type: ignore[attr-defined]


def recording_response(session: Session, settings: Settings, rel: str,
                       headers: dict[str, str]) -> Response | None:
    """The answer serving the recording at ``rel`` (relative to the recordings folder) from
    where ``settings`` keep them; None if it is not there."""
    if settings.recordings_store == "database":
        data = read_blob(session, rel)
        if data is None:
            return None
        return Response(data, media_type="application/octet-stream", headers=headers)
    root = settings.recordings_dir.resolve()
    path = (root / rel).resolve()
    if not path.is_relative_to(root) or not path.is_file():
        return None
    return FileResponse(Path(path), media_type="application/octet-stream", headers=headers)


__all__ = ["BLOB_KEY", "erase_blobs", "read_blob", "recording_response", "store_blobs"]
