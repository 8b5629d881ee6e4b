"""What the batch commands share (``throwlab reproduce``, ``throwlab sensitivity``): their common
options, the executor, a rich progress bar, and a run that can be interrupted and continued."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from study.batch.executors import Executor, ExecutorKind

T = TypeVar("T")

# ---- the options both batch commands take, declared once (typer reads them from Annotated)

WorkersOption = Annotated[
    int | None, typer.Option(min=1, help="Worker processes (default: all cores).")
]
"""``--workers``: processes of the local executor (or Ray workers)."""

ExecutorOption = Annotated[ExecutorKind, typer.Option(help="local (process pool) or ray.")]
"""``--executor``: where the trials run."""

RayAddressOption = Annotated[
    str | None,
    typer.Option(help="Address of an existing Ray cluster (ray.init(address=...)); "
                 "without it --executor ray starts a local Ray instance."),
]
"""``--ray-address``: an existing Ray cluster (only with ``--executor ray``)."""

SeedOption = Annotated[
    int | None,
    typer.Option(min=0, help="Base seed; each trial derives its own "
                 "(default: the configuration's power.seed, or 0)."),
]
"""``--seed``: the base seed of every trial's own seed."""

ConfigOption = Annotated[
    Path | None,
    typer.Option(help="Study configuration file (TOML) (default: the shipped default)."),
]
"""``--config``: the study configuration whose settings the run takes."""


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``Error: message`` in red on stderr; the exit to raise."""
    typer.secho(f"Error: {message}", err=True, fg=typer.colors.RED)
    return typer.Exit(code)


class ProgressBar:
    """A rich progress bar behind :class:`study.batch.runner.GridProgress`, counted in trials or
    (``unit="throws"``, for runs whose trials all have the same length) in throws."""

    def __init__(self, progress: Progress, unit: str = "trials") -> None:
        self.progress = progress
        self.unit = unit
        self.task: TaskID | None = None
        self.t0 = time.perf_counter()
        self.throws = 0

    def start(self, total_trials: int, done_trials: int, iterations: int) -> None:
        """Called once before any work, with what is already on disk."""
        self.t0 = time.perf_counter()
        per = iterations if self.unit == "throws" else 1
        self.task = self.progress.add_task(self.unit, total=total_trials * per,
                                           completed=done_trials * per, rate="–")

    def advance(self, trials: int, throws: int) -> None:
        """Called after each finished chunk."""
        assert self.task is not None
        self.throws += throws
        rate = self.throws / max(time.perf_counter() - self.t0, 1e-9)
        self.progress.update(self.task, advance=throws if self.unit == "throws" else trials,
                             rate=f"{rate:,.0f}")


def make_pool(executor: ExecutorKind, workers: int | None, ray_address: str | None) -> Executor:
    """The executor of a batch command, or a clean CLI error."""
    from study.batch import executors as ex

    if ray_address is not None and executor != "ray":
        raise fail("--ray-address needs --executor ray")
    try:
        return ex.make_executor(executor, workers or ex.default_workers(), ray_address)
    except ex.ExecutorError as exc:
        raise fail(str(exc)) from exc


def run_with_progress(pool: Executor, out_dir: Path, console: Console,
                      run: Callable[[ProgressBar], T], unit: str = "trials") -> T:
    """``run(bar)`` on ``pool`` under a progress bar; closes the pool. An interrupt keeps the
    finished trials (the same command continues), a settings error exits cleanly; prints how
    fast it went."""
    from study.batch.settings import SettingsError

    t0 = time.perf_counter()
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} throws/s"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=console,
    )
    bar = ProgressBar(progress, unit)
    try:
        with progress:
            result = run(bar)
    except KeyboardInterrupt:
        console.print(
            f"interrupted: finished trials are kept in {out_dir}; run the same command to continue"
        )
        raise typer.Exit(130) from None
    except SettingsError as exc:
        raise fail(str(exc)) from exc
    finally:
        pool.close()
    wall = time.perf_counter() - t0
    rate = bar.throws / wall if bar.throws else 0.0
    console.print(
        f"done in {wall:.1f} s ({bar.throws:,} throws run now, {rate:,.0f} throws/s, "
        f"{rate / pool.workers:,.0f} throws/s per worker)"
    )
    return result
