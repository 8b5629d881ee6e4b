"""Atomic file writes: a temporary file in the same folder, fsync, then a rename over the target,
so a reader sees the old file or the whole new one, never a part."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
"""Mode of written files: what ``open()`` would give (``mkstemp`` alone makes them 0600)."""


def atomic_write_bytes(path: Path, write: Callable[[BinaryIO], object], *,
                       fsync: bool = True) -> None:
    """Write a file through ``write(fileobj)`` into a temporary file, then rename it to ``path``.

    ``fsync=False`` skips flushing the file to the disk before the rename: the file then survives
    a killed process but not necessarily a power cut (for files written on a latency-bound path).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, lambda f: f.write(text.encode()))
