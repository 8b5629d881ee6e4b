"""``throwlab report``: registered on the main CLI in :mod:`server.cli` (the report itself is
:mod:`server.experimenter.report`, the same one the dashboard's results page offers)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def report_command(
    study: Annotated[str, typer.Option(help="Study slug.")],
    out: Annotated[Path, typer.Option("--out", help="Folder to write the figures and report.md "
                                      "into.", file_okay=False)],
    config_version: Annotated[
        int | None, typer.Option(help="Configuration version (default: the newest with "
                                 "participants).")] = None,
    baseline_timeout: Annotated[
        float, typer.Option(min=0.0, help="Seconds to wait for the simulated-rater baseline "
                            "to be computed (it is cached in the data folder).")] = 1800.0,
) -> None:
    """The paper's Figs. 2, 3, 5 from a study's participants beside the simulated raters, one
    panel per participant, and report.md (reads THROWLAB_DATABASE_URL / THROWLAB_DATA_DIR)."""
    from sqlalchemy import select

    from server.core.db import make_engine, make_sessionmaker
    from server.core.models import Study
    from server.core.settings import Settings
    from server.experimenter.report import build_report, write_report
    from server.experimenter.results import BaselineCache

    settings = Settings()
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            row = session.scalar(select(Study).where(Study.slug == study))
            if row is None:
                typer.echo(f"error: no study '{study}'", err=True)
                raise typer.Exit(2)
            typer.echo("Waiting for the simulated-rater baseline (computed once per "
                       "configuration) …")
            try:
                report = build_report(session, row, BaselineCache(settings.data_dir / "baselines"),
                                      config_version=config_version,
                                      wait_for_baseline=baseline_timeout)
            except (LookupError, TimeoutError, RuntimeError) as exc:
                typer.echo(f"error: {exc}", err=True)
                raise typer.Exit(2) from None
            paths = write_report(report, out)
    finally:
        engine.dispose()
    for p in paths:
        typer.echo(str(p))
