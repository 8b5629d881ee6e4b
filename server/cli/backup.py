"""``throwlab backup`` and ``throwlab restore``: registered on the main CLI in :mod:`server.cli`
(the work is :mod:`server.core.backup`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def backup_command(
    out: Annotated[Path, typer.Option("--out", help="The backup file to write (.tar.gz).",
                                      dir_okay=False)],
    recordings_only: Annotated[bool, typer.Option(
        "--recordings-only", help="Only the recordings (a PostgreSQL database is backed up "
                                  "with pg_dump).")] = False,
) -> None:
    """Back up the database (SQLite's online backup API) and the recordings while the server
    runs."""
    from server.core.backup import BackupError, backup
    from server.core.settings import Settings

    settings = Settings()
    try:
        result = backup(settings.database_url, settings.recordings_dir, out,
                        recordings_only=recordings_only)
    except BackupError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    what = "database and " if result.database else ""
    typer.echo(f"{result.path}: {what}{result.recordings} recordings, {result.bytes} bytes")


def restore_command(
    archive: Annotated[Path, typer.Argument(help="A file made by throwlab backup.",
                                            exists=True, dir_okay=False)],
    data_dir: Annotated[Path, typer.Option(
        "--data-dir", help="A fresh data directory to restore into (then start the server "
                           "with THROWLAB_DATA_DIR set to it).")],
) -> None:
    """Restore a backup into a fresh data directory (nothing is overwritten)."""
    from server.core.backup import BackupError, restore

    try:
        result = restore(archive, data_dir)
    except BackupError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    what = "the database and " if result.database else ""
    typer.echo(f"restored {what}{result.recordings} recordings into {result.path}; start it "
               f"with THROWLAB_DATA_DIR={result.path} throwlab serve")
