"""``throwlab export``: registered on the main CLI in :mod:`server.cli` (the CSV files are
written by :func:`server.experimenter.export.export_all`, as the dashboard's download buttons)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def export_command(
    out: Annotated[Path, typer.Option("--out", help="Folder to write the CSV files into.",
                                      file_okay=False)],
    study: Annotated[str | None, typer.Option(help="Only this study (its slug).")] = None,
    include_test: Annotated[bool, typer.Option(
        "--include-test", help="Include test participants (Preview, bots --test).")] = False,
) -> None:
    """Write participants.csv, runs.csv, throws.csv, proposals.csv, events.csv and questionnaire.csv
    (docs/data-dictionary.md)."""
    from server.core.db import make_engine, make_sessionmaker
    from server.core.settings import Settings
    from server.experimenter.answers_export import ANSWERS_FILE, export_answers
    from server.experimenter.export import export_all

    settings = Settings()
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            try:
                written = export_all(session, out, study, include_test)
                answers = export_answers(session, out, study)
            except KeyError as exc:
                typer.echo(f"error: {exc.args[0]}", err=True)
                raise typer.Exit(2) from None
    finally:
        engine.dispose()
    for r in written:
        typer.echo(f"{r.path}: {r.rows} rows")
    typer.echo(f"{out / ANSWERS_FILE}: {answers} rows")
    typer.echo("Columns are described in docs/data-dictionary.md.")
