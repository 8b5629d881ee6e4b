"""The ``throwlab`` command line.

Every sub-command lives with the room it drives and is registered here, so
``throwlab --help`` lists the whole tool.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="throwlab",
    help="Run human-in-the-loop throwing studies: a simulated PA-10 learns from ratings.",
    no_args_is_help=True,
    add_completion=False,
)
bench_app = typer.Typer(
    help="Benchmarks: each reports its figures against a baseline measured in the same run.",
    no_args_is_help=True,
)
app.add_typer(bench_app, name="bench")


@app.callback()
def main() -> None:
    """ThrowLab: a simulated PA-10 learns to throw a ball at a target from ratings alone."""


# -- server (issue 5): study server, simulated participants, latency benchmark
from server import cli_serve  # noqa: E402

app.command("serve")(cli_serve.serve)
app.command("bots")(cli_serve.bots)
bench_app.command("latency")(cli_serve.bench_latency)

# -- server (issue 6): CSV export of a study's data
from server.export import export_command  # noqa: E402

app.command("export")(export_command)


# -- sim (issue 3): physics benchmark
@bench_app.command("sim")
def bench_sim(
    repeats: int = typer.Option(5, help="Repeats of every measurement; the median is reported."),
    throws: int = typer.Option(40, help="Dynamic (and single kinematic) throws per repeat."),
    batch: int = typer.Option(1000, help="Throws in the kinematic batch."),
) -> None:
    """Scene throw times (dynamic, kinematic, batch) against the raw stepSimulation rate."""
    from sim.scene_bench import main as run_sim_bench

    run_sim_bench(repeats=repeats, throws=throws, batch=batch)


# -- study (issue 4): the paper's computer-simulated study, and its benchmark
from server import cli_reproduce  # noqa: E402

app.command("reproduce")(cli_reproduce.reproduce)
bench_app.command("reproduce")(cli_reproduce.bench_reproduce)


# -- study (issue 2): DMP rollout benchmark
@bench_app.command("dmp")
def bench_dmp(
    repeats: int = typer.Option(7, help="Repeats of every measurement; the median is reported."),
    batch: int = typer.Option(300, help="Parameter vectors in the batched rollout."),
    baseline_rollouts: int = typer.Option(
        20, help="Rollouts per repeat of the baselines (they have no batch mode)."),
) -> None:
    """DMP rollout time, one and per rollout in a batch, against movement_primitives and pydmps."""
    from study.dmp_bench import main as run_dmp_bench

    run_dmp_bench(repeats=repeats, batch=batch, baseline_rollouts=baseline_rollouts)


# -- issue 7: load benchmark (capacity with SQLite and PostgreSQL)
from server.cli_load import bench_load_command  # noqa: E402

bench_app.command("load")(bench_load_command)
