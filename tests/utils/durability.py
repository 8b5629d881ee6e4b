"""What a server killed at any moment must leave on disk (the durability tests
``test_kill_mid_rating.py`` and ``test_reliability.py``): no half-written rating, no throw
without its event or its recording, no recording that no throw owns beyond the allowed ones."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Throw
from server.core.studyconfig import default_config_toml
from server.experimenter.studies import create_study

RATING_COLUMNS = ("rated_at", "label", "reward", "response_time_ms", "server_response_ms")
"""The columns a rating fills, all at once."""


def recording_files(data_dir: Path) -> set[str]:
    """The recordings on disk, as paths relative to ``recordings/``."""
    root = data_dir / "recordings"
    return {p.relative_to(root).as_posix() for p in root.rglob("*.viser")}


def check_consistent(s: Any, data_dir: Path, orphans_allowed: set[str]) -> None:
    """No half-written row, no throw without its event or its recording, no recording without a
    throw beyond ``orphans_allowed``."""
    throws = s.scalars(select(Throw)).all()
    for t in throws:
        set_columns = [c for c in RATING_COLUMNS if getattr(t, c) is not None]
        assert set_columns in ([], list(RATING_COLUMNS)), (t.id, set_columns)
        created = s.scalar(select(func.count()).select_from(Event).where(
            Event.throw_id == t.id, Event.kind.in_(("throw_created", "throw_rejected"))))
        assert created == 1, (t.id, created)
        rated = s.scalar(select(func.count()).select_from(Event).where(
            Event.throw_id == t.id, Event.kind == "rated"))
        assert rated == (1 if t.rated_at is not None else 0), (t.id, rated)
    owned = {t.recording_path for t in throws if t.recording_path is not None}
    on_disk = recording_files(data_dir)
    assert owned <= on_disk, owned - on_disk  # every throw's recording is there
    assert on_disk - owned <= orphans_allowed, on_disk - owned - orphans_allowed


STUDY = "crash"


def make_study(database_url: str, max_iterations: int) -> None:
    """A study like the demo one, with short runs (so the bots finish quickly)."""
    text = re.sub(r"(?m)^max_iterations = \d+", f"max_iterations = {max_iterations}",
                  default_config_toml())
    assert f"max_iterations = {max_iterations}" in text
    engine = make_engine(database_url)
    try:
        with make_sessionmaker(engine)() as s:
            create_study(s, STUDY, "Crash test", text)
    finally:
        engine.dispose()
