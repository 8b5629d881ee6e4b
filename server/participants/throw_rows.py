"""An iteration's attempts as ``throws`` rows: built (their recordings written) before the write
transaction, so an SQLite writer holds the write lock only for the statements, then inserted in
one call with their events, by a run's start and by a rating."""

from __future__ import annotations

import datetime as dt
import time
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, insert

from server.core.models import THROWS as _T
from server.core.recordings_store import BLOB_KEY, store_blobs
from server.participants.context import Context
from server.participants.engine import Iteration
from server.participants.events import event_row
from server.participants.recording_files import write_recording

# One statement for all of an iteration's attempts on PostgreSQL (SQLite: one per row); the ids
# come back in the order of the rows.
_INSERT_THROWS = insert(_T).returning(_T.c.id, sort_by_parameter_order=True)


def throw_rows(
    ctx: Context,
    participant_id: int,
    run_index: int,
    it: Iteration,
    iteration: int,
    written: list[Path],
    timings: dict[str, float] | None = None,
) -> list[dict[str, Any]]:
    """An iteration's attempts as ``throws`` rows (without ``run_id`` and ``created_at``), their
    recordings written (and listed in ``written``): all of it before the write transaction, so
    an SQLite writer holds the write lock only for the statements."""
    rows: list[dict[str, Any]] = []
    for n, a in enumerate(it.attempts):
        rel, size = (None, None)
        if a.recording is not None and a.showable:
            tw = time.perf_counter()
            rel, size = write_recording(ctx, participant_id, run_index, a, iteration)
            if not ctx.recordings_in_database:
                written.append(ctx.recordings_dir / rel)
            if timings is not None:
                timings["files"] = timings.get("files", 0.0) + elapsed_ms(tw)
        landing, mean_landing = a.landing, a.mean_landing
        rows.append({
            "iteration": iteration,
            "attempt": n,
            "kind": a.kind,
            "theta": a.theta,
            "feasible": a.feasible,
            "violation": a.violation,
            "landing_x": landing[0] if landing is not None else None,
            "landing_y": landing[1] if landing is not None else None,
            "signed_error": a.signed_error,
            "lateral_error": a.lateral_error,
            "distance": a.distance,
            "flight_time": a.flight_time,
            "mean_landing_x": mean_landing[0] if mean_landing is not None else None,
            "mean_landing_y": mean_landing[1] if mean_landing is not None else None,
            "mean_distance": a.mean_distance,
            "recording_path": rel,
            "recording_bytes": size,
            "timings": dict(it.timings) if a is it.shown else (a.timings or None),
        })
        if rel is not None and ctx.recordings_in_database:
            rows[-1][BLOB_KEY] = a.recording
    return rows


def insert_throws(
    conn: Connection,
    events: list[dict[str, Any]],
    participant_id: int,
    run_id: int,
    it: Iteration,
    rows: list[dict[str, Any]],
    now: dt.datetime,
) -> int | None:
    """Insert an iteration's attempts (``rows`` from :func:`throw_rows`: infeasible ones, then
    the shown one) in one call and queue their events; returns the shown throw's id."""
    if not rows:
        return None
    store_blobs(conn, rows, participant_id, now)  # THROWLAB_RECORDINGS_STORE=database
    for row in rows:
        row["run_id"] = run_id
        row["created_at"] = now
    ids = conn.execute(_INSERT_THROWS, rows).scalars().all()
    shown_id: int | None = None
    shown = it.shown
    for a, row, throw_id in zip(it.attempts, rows, ids, strict=True):
        if a is shown:
            shown_id = throw_id
            events.append(event_row(participant_id, "throw_created", now, run_id, throw_id,
                                    iteration=row["iteration"], throw_kind=a.kind))
        else:
            events.append(event_row(participant_id, "throw_rejected", now, run_id, throw_id,
                                    iteration=row["iteration"], throw_kind=a.kind,
                                    violation=a.violation))
    return shown_id


def elapsed_ms(t0: float) -> float:
    """Milliseconds since ``t0`` (a :func:`time.perf_counter` reading)."""
    return (time.perf_counter() - t0) * 1000.0


__all__ = ["elapsed_ms", "insert_throws", "throw_rows"]
