"""The ``throwlab`` command line: one module per command (:mod:`server.cli.serve`,
:mod:`~server.cli.bots`, :mod:`~server.cli.export`, :mod:`~server.cli.report`,
:mod:`~server.cli.reproduce`, :mod:`~server.cli.sensitivity`, :mod:`~server.cli.robot`,
:mod:`~server.cli.trajectory`), the ``throwlab bench`` group (:mod:`server.cli.bench`) and
``throwlab participants`` (:mod:`server.cli.participants`), ``throwlab study``
(:mod:`server.cli.study`), ``throwlab backup`` and ``restore``
(:mod:`server.cli.backup`), all registered here, so ``throwlab --help``
lists the whole tool.
"""

from __future__ import annotations

import typer

from server.cli import (
    backup,
    bench,
    bots,
    export,
    participants,
    report,
    reproduce,
    robot,
    sensitivity,
    serve,
    study,
    trajectory,
)

app = typer.Typer(
    name="throwlab",
    help="Run human-in-the-loop throwing studies: a simulated PA-10 learns from ratings.",
    no_args_is_help=True,
    add_completion=False,
)
app.add_typer(bench.bench_app, name="bench")
app.add_typer(participants.participants_app, name="participants")
app.add_typer(study.study_app, name="study")


@app.callback()
def main() -> None:
    """ThrowLab: a simulated PA-10 learns to throw a ball at a target from ratings alone."""


app.command("serve")(serve.serve)
app.command("bots")(bots.bots)
app.command("export")(export.export_command)
app.command("report")(report.report_command)
app.command("reproduce")(reproduce.reproduce)
app.command("sensitivity")(sensitivity.sensitivity)
app.command("backup")(backup.backup_command)
app.command("restore")(backup.restore_command)
app.command("robot")(robot.robot)
app.command("trajectory")(trajectory.trajectory)
