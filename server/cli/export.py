"""``throwlab export``: registered on the main CLI in :mod:`server.cli` (the files are written by
:func:`server.experimenter.export_bundle.export_folder`, as the dashboard's download buttons)."""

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
    """Write participants.csv, runs.csv, throws.csv, proposals.csv, events.csv, questionnaire.csv
    (docs/data-dictionary.md) and the studies' configuration versions (configs/*.toml)."""
    from server.cli.database import cli_session
    from server.experimenter.export_bundle import export_folder

    with cli_session() as (session, _):
        try:
            written = export_folder(session, out, study, include_test)
        except KeyError as exc:
            typer.echo(f"error: {exc.args[0]}", err=True)
            raise typer.Exit(2) from None
    for r in written:
        typer.echo(f"{r.path}: {r.rows} {'rows' if r.path.suffix == '.csv' else 'lines'}")
    typer.echo("Columns are described in docs/data-dictionary.md.")
