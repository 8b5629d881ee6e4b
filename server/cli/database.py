"""The study database of a command that reads it (``throwlab export``, ``participants``,
``study``): opened from ``THROWLAB_DATABASE_URL`` / ``THROWLAB_DATA_DIR`` as the server does, or one
line saying where it was looked for (run from another folder, ``./data`` holds no database: the
driver's "unable to open database file" and a long traceback said nothing of the setting)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from sqlalchemy import inspect
from sqlalchemy.engine import make_url
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from server.core.settings import Settings


def _redacted(url: str) -> str:
    return make_url(url).render_as_string(hide_password=True)


def missing_database(settings: Settings) -> str | None:
    """Why ``settings``' database cannot be read (no file, no ThrowLab tables, no connection),
    naming the setting to change; None if it can."""
    from server.core.db import is_sqlite, make_engine

    url = settings.database_url
    hint = ("run the command in the folder where `throwlab serve` keeps its data, or set "
            "THROWLAB_DATA_DIR (or THROWLAB_DATABASE_URL)")
    if is_sqlite(url):
        database = make_url(url).database or ""
        if database and database != ":memory:" and not database.startswith("file:") \
                and not Path(database).is_file():
            return f"no ThrowLab database at {database}: {hint}"
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            if not inspect(conn).has_table("participants"):
                return f"{_redacted(url)} holds no ThrowLab tables: {hint}"
    except SQLAlchemyError as exc:
        reason = str(getattr(exc, "orig", exc)).splitlines()[0]
        return f"cannot open the database {_redacted(url)} ({reason}): {hint}"
    finally:
        engine.dispose()
    return None


@contextmanager
def cli_session() -> Iterator[tuple[Session, Settings]]:
    """A session on the configured database and the settings; a missing database is one line
    on stderr and exit status 2, before anything is written."""
    from server.core.db import make_engine, make_sessionmaker

    settings = Settings()
    problem = missing_database(settings)
    if problem is not None:
        typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            yield session, settings
    finally:
        engine.dispose()


__all__ = ["cli_session", "missing_database"]
