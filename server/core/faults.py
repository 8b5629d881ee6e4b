"""Test-only pause points: let a durability test stop a request at an exact place and kill it.

Off unless the server is started with ``THROWLAB_TEST_PAUSE_DIR`` (:class:`~server.core.settings
.Settings.test_pause_dir`); no deployment sets it, and with it unset :func:`pause_point` returns
at once without touching the file system.

With the directory set, a point named ``NAME`` is *armed* while the file ``<dir>/NAME`` exists.
A request reaching an armed point writes ``<dir>/NAME.reached`` (atomically, holding what the
caller passed, e.g. the throw id) and then waits there for as long as the point stays armed:
the test sees the ``.reached`` file and kills the server at that exact place (or removes the
arming file to let the request go on). The points in the code:

| name | where |
| --- | --- |
| ``rating-before-commit`` | a rating's write transaction, every statement executed, before COMMIT |
| ``rating-after-commit`` | a rating committed, before its answer is made and sent |
"""

from __future__ import annotations

import os
import time
from pathlib import Path

RATING_BEFORE_COMMIT = "rating-before-commit"
RATING_AFTER_COMMIT = "rating-after-commit"
_POLL_S = 0.02


def pause_point(pause_dir: Path | None, name: str, detail: str = "") -> None:
    """Wait here while the point ``name`` is armed in ``pause_dir`` (never when it is ``None``),
    after announcing it in ``<pause_dir>/<name>.reached`` with ``detail``."""
    if pause_dir is None:
        return
    armed = pause_dir / name
    if not armed.exists():
        return
    reached = pause_dir / f"{name}.reached"
    partial = pause_dir / f".{name}.reached.{os.getpid()}"
    partial.write_text(detail)
    os.replace(partial, reached)  # the test never reads a half-written announcement
    while armed.exists():
        time.sleep(_POLL_S)
