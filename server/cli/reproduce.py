"""``throwlab reproduce``: the paper's computer-simulated study from one command.

Registered on the main CLI in :mod:`server.cli`; the work itself is :mod:`study.experiment`
(grid, trials, store), :mod:`study.executors` (where it runs), :mod:`study.analysis` (numbers,
``summary.md``) and :mod:`study.figures`.
"""

from __future__ import annotations

import datetime as _dt
import threading
import time
from pathlib import Path
from typing import Annotated, Any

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

DEFAULT_OUT = "results/reproduce-<physics>-<date>"


class _Bar:
    """The rich progress bar behind :class:`study.experiment.RunProgress`."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.task: TaskID | None = None
        self.t0 = time.perf_counter()
        self.throws = 0

    def start(self, total_trials: int, done_trials: int, iterations: int) -> None:
        self.t0 = time.perf_counter()
        self.task = self.progress.add_task(
            "trials", total=total_trials, completed=done_trials, rate="–"
        )

    def advance(self, trials: int, throws: int) -> None:
        assert self.task is not None
        self.throws += throws
        rate = self.throws / max(time.perf_counter() - self.t0, 1e-9)
        self.progress.update(self.task, advance=trials, rate=f"{rate:,.0f}")


def _fail(message: str, code: int = 2) -> typer.Exit:
    typer.secho(f"Error: {message}", err=True, fg=typer.colors.RED)
    return typer.Exit(code)


def reproduce(
    rewards: Annotated[
        str,
        typer.Option(help="Comma-separated reward types: exact, unsigned, signed, relative."),
    ] = "exact,unsigned,signed",
    targets: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Number of targets, evenly spaced over the configuration's target range "
            "(default: the configuration's targets, 10 from 2.4 to 4.0 m).",
        ),
    ] = None,
    trials: Annotated[int, typer.Option(min=1, help="Trials per reward and target.")] = 30,
    iterations: Annotated[
        int | None,
        typer.Option(min=1, help="Throws per trial (default: the configuration's maximum, 120)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help=f"Output folder (default: {DEFAULT_OUT}). Re-running into the same folder with "
            "the same settings continues an interrupted run."
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(help="Study configuration file (TOML) (default: the shipped default)."),
    ] = None,
    physics: Annotated[
        str, typer.Option(help="kinematic (closed-form, fast) or dynamic (PyBullet motors).")
    ] = "kinematic",
    workers: Annotated[
        int | None, typer.Option(min=1, help="Worker processes (default: all cores).")
    ] = None,
    executor: Annotated[str, typer.Option(help="local (process pool) or ray.")] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option(help="Address of an existing Ray cluster (ray.init(address=...)); "
                     "without it --executor ray starts a local Ray instance."),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(min=0, help="Base seed; each trial derives its own "
                     "(default: the configuration's power.seed, or 0)."),
    ] = None,
    chunk_size: Annotated[
        int | None,
        typer.Option(min=1, help="Trials per work item (changes speed only, never results)."),
    ] = None,
    relative_labels: Annotated[
        str, typer.Option(help="Labels of the relative rater: unsigned (stars) or signed.")
    ] = "unsigned",
    lockstep: Annotated[
        bool,
        typer.Option(help="Run a chunk's trials side by side (batched rollouts and throws)."),
    ] = True,
    borders: Annotated[
        str,
        typer.Option(help="Simulated raters' borders: metres (the same for every target) or "
                     "proportional (to the target distance, Weber's law; sensitivity analysis)."),
    ] = "metres",
) -> None:
    """Run the paper's computer-simulated study: rewards × targets × trials × iterations.

    Writes throws.csv (every throw), summary.md (the statistics and the paper's claims checked)
    and the figures (Fig. 2, 3, 5 as PNG and SVG) into one output folder.
    """
    from study import executors as ex
    from study import experiment as xp

    # ---- everything is checked before anything is written
    try:
        settings = _settings(rewards, targets, trials, iterations, config, physics, seed,
                             relative_labels, borders)
        settings.validate()
    except (xp.SettingsError, ValueError, OSError) as exc:
        raise _fail(str(exc)) from exc
    if executor not in ex.EXECUTORS:
        raise _fail(f"unknown executor {executor!r}; choose one of {', '.join(ex.EXECUTORS)}")
    if ray_address is not None and executor != "ray":
        raise _fail("--ray-address needs --executor ray")
    out_dir = out or Path(f"results/reproduce-{physics}-{_dt.date.today().isoformat()}")
    try:
        xp.check_output(out_dir, settings)
    except xp.SettingsError as exc:
        raise _fail(str(exc)) from exc

    n_workers = workers or ex.default_workers()
    try:
        pool = ex.make_executor(executor, n_workers, ray_address)
    except ex.ExecutorError as exc:
        raise _fail(str(exc)) from exc

    grid = settings.grid
    console = Console(stderr=True)
    console.print(
        f"reproduce: {', '.join(grid.rewards)} × {len(grid.targets)} targets × {grid.trials} "
        f"trials × {grid.iterations} iterations = {grid.n_throws:,} throws, {physics} physics, "
        f"rater borders {settings.border_model}, {executor} executor with {pool.workers} worker(s)"
        f" → {out_dir}"
    )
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
    bar = _Bar(progress)
    # The analysis and figure modules (scipy.stats, matplotlib) take seconds to import: do it
    # while the workers throw, in this otherwise idle process.
    warm = threading.Thread(target=_import_outputs, name="import-outputs", daemon=True)
    warm.start()
    try:
        with progress:
            store = xp.run_grid(settings, out_dir, pool, chunk_size=chunk_size,
                                lockstep=lockstep, progress=bar)
    except KeyboardInterrupt:
        pool.close()
        console.print(
            f"interrupted: finished trials are kept in {out_dir}; run the same command to continue"
        )
        raise typer.Exit(130) from None
    except xp.SettingsError as exc:
        pool.close()
        raise _fail(str(exc)) from exc
    pool.close()
    wall = time.perf_counter() - t0
    rate = bar.throws / wall if bar.throws else 0.0
    console.print(
        f"done in {wall:.1f} s ({bar.throws:,} throws run now, {rate:,.0f} throws/s, "
        f"{rate / pool.workers:,.0f} throws/s per worker)"
    )
    t1 = time.perf_counter()
    warm.join()
    outputs = xp.write_outputs(settings, out_dir, store)
    parts = ", ".join(f"{name} {secs:.1f} s" for name, secs in outputs.seconds.items())
    console.print(f"outputs written in {time.perf_counter() - t1:.1f} s ({parts})")
    from study.analysis import results_table

    typer.echo(results_table(outputs.summaries))
    typer.echo(f"wrote {', '.join(sorted(outputs.paths))} in {out_dir}")


def _import_outputs() -> None:
    import study.analysis
    import study.figures  # noqa: F401


def _settings(
    rewards: str,
    targets: int | None,
    trials: int,
    iterations: int | None,
    config_path: Path | None,
    physics: str,
    seed: int | None,
    relative_labels: str,
    borders: str = "metres",
) -> Any:
    from study import experiment as xp

    cfg = xp.load_study_config(config_path)
    reward_list = tuple(r.strip() for r in rewards.split(",") if r.strip())
    return xp.settings_from_config(
        cfg,
        rewards=reward_list,
        n_targets=targets,
        trials=trials,
        iterations=iterations,
        physics=physics,
        seed=seed,
        relative_labels=relative_labels,
        border_model=borders,
    )


def bench_reproduce(
    physics: Annotated[
        str, typer.Option(help="Comma-separated physics modes to measure.")
    ] = "kinematic,dynamic",
    workers: Annotated[
        int | None, typer.Option(min=1, help="Worker processes (default: all cores).")
    ] = None,
    repeats: Annotated[
        int, typer.Option(min=1, help="Repeats of each kinematic measurement (median).")
    ] = 3,
    dynamic_trials: Annotated[
        int,
        typer.Option(min=1, help="Dynamic mode: trials per (reward, target) actually run; the "
                     "full grid's wall time is extrapolated from them (30 = the full grid)."),
    ] = 3,
    trials: Annotated[int, typer.Option(min=1, help="Trials per target of the full grid.")] = 30,
) -> None:
    """Wall time of the default reproduce grid per physics mode, throws/s per core, baselines."""
    from study.bench_reproduce import bench, report

    modes = tuple(m.strip() for m in physics.split(",") if m.strip())
    bad = [m for m in modes if m not in ("kinematic", "dynamic")]
    if bad or not modes:
        raise _fail(f"unknown physics mode(s) {bad or physics!r}; use kinematic and/or dynamic")
    typer.echo(report(bench(modes, workers, repeats, dynamic_trials, trials)))
