"""``throwlab bots``: registered on the main CLI in :mod:`server.cli` (the bots themselves are
:mod:`server.loadtest.bots`)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated

import typer


def bots(
    url: Annotated[str, typer.Option(help="Server root URL.")] = "http://127.0.0.1:8000",
    study: Annotated[str, typer.Option(help="Study slug.")] = "demo",
    participants: Annotated[int, typer.Option(min=1, help="Simulated participants.")] = 1,
    think_time: Annotated[float, typer.Option(min=0.0, help="Seconds before each rating.")] = 2.0,
    config: Annotated[
        Path | None,
        typer.Option(help="Study configuration (TOML) whose raters to use; the default one if "
                     "omitted."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the bots' raters and timing.")] = 0,
    test: Annotated[bool, typer.Option(
        "--test", help="Enrol as test participants (not counted, left out of results and "
                       "export); needs the experimenter token.")] = False,
    admin_token: Annotated[str | None, typer.Option(
        envvar="THROWLAB_ADMIN_TOKEN", show_default=False,
        help="The experimenter token (for --test).")] = None,
    rater: Annotated[
        str, typer.Option(help="'absolute': the condition's simulated rater; 'relative': "
                          "the same labels judged against the previous throw "
                          "(study.raters.RelativeRater).")] = "absolute",
) -> None:
    """Simulated participants: go through the whole protocol, rating with simulated raters."""
    from server.core.studyconfig import rater_factory
    from server.loadtest.bots import run_bots

    if test and not admin_token:
        typer.echo("error: --test needs the experimenter token (--admin-token or "
                   "THROWLAB_ADMIN_TOKEN)", err=True)
        raise typer.Exit(2)
    if rater not in ("absolute", "relative"):
        typer.echo(f"error: --rater must be 'absolute' or 'relative', not {rater!r}", err=True)
        raise typer.Exit(2)
    make_rater = rater_factory(config.read_text() if config is not None else None,
                               relative=rater == "relative")
    report = asyncio.run(run_bots(url, study, participants, think_time, make_rater, seed=seed,
                                  admin_token=admin_token if test else None))
    typer.echo(report.summary())
    for err in report.errors[:20]:
        typer.echo(f"  error: {err}", err=True)
    if report.errors or not all(r.completed for r in report.results):
        raise typer.Exit(1)
