"""The ``throwlab`` command line: one module per command (:mod:`server.cli.serve`,
:mod:`~server.cli.bots`, :mod:`~server.cli.export`, :mod:`~server.cli.reproduce`,
:mod:`~server.cli.sensitivity`, :mod:`~server.cli.robot`, :mod:`~server.cli.trajectory`) and the
``throwlab bench`` group (:mod:`server.cli.bench`), all registered here, so ``throwlab --help``
lists the whole tool.
"""

from __future__ import annotations

import typer

from server.cli import bench, bots, export, reproduce, robot, sensitivity, serve, trajectory

app = typer.Typer(
    name="throwlab",
    help="Run human-in-the-loop throwing studies: a simulated PA-10 learns from ratings.",
    no_args_is_help=True,
    add_completion=False,
)
app.add_typer(bench.bench_app, name="bench")


@app.callback()
def main() -> None:
    """ThrowLab: a simulated PA-10 learns to throw a ball at a target from ratings alone."""


app.command("serve")(serve.serve)
app.command("bots")(bots.bots)
app.command("export")(export.export_command)
app.command("reproduce")(reproduce.reproduce)
app.command("sensitivity")(sensitivity.sensitivity)
app.command("robot")(robot.robot)
app.command("trajectory")(trajectory.trajectory)
