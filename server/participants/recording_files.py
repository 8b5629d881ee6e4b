"""A throw's recording on disk: written atomically under ``recordings/p<participant>/`` before the
transaction that stores its row, and deleted again when that transaction does not commit (the
recordings themselves are built by :mod:`server.participants.recording`)."""

from __future__ import annotations

import contextlib
import uuid
from pathlib import Path

from server.participants.context import Context
from server.participants.engine import Attempt
from study.atomicfile import atomic_write_bytes


def write_recording(ctx: Context, participant_id: int, run_index: int, a: Attempt,
                     iteration: int) -> tuple[str, int]:
    """Write a recording atomically; returns (path relative to recordings/, size)."""
    assert a.recording is not None
    name = f"r{run_index}-i{iteration:03d}-{uuid.uuid4().hex[:12]}.viser"
    rel = Path(f"p{participant_id}") / name
    recording = a.recording
    # No fsync: this is on every rating's path; the file survives a killed server, as the rating.
    if not ctx.recordings_in_database:  # (else stored with its throw: insert_throws)
        atomic_write_bytes(ctx.recordings_dir / rel, lambda fh: fh.write(recording), fsync=False)
    return rel.as_posix(), len(recording)


def cleanup(paths: list[Path]) -> None:
    """Delete the recordings written for a transaction that did not commit."""
    for p in paths:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


__all__ = ["cleanup", "write_recording"]
