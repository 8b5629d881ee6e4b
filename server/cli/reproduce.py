"""``throwlab reproduce``: the paper's computer-simulated study from one command.

Registered on the main CLI in :mod:`server.cli`; the work itself is :mod:`study.batch`: the
settings and grid, the runner and its store, the executors (where it runs), the analysis
(numbers, ``summary.md``) and the figures.
"""

from __future__ import annotations

import datetime as _dt
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

from server.cli.batchrun import (
    ConfigOption,
    ExecutorOption,
    RayAddressOption,
    SeedOption,
    WorkersOption,
    fail,
    make_pool,
    run_with_progress,
)
from sim.modes import PHYSICS_MODES, PhysicsMode
from study.raters import BorderModel, RelativeLabels

if TYPE_CHECKING:
    from study.batch.settings import RunSettings

DEFAULT_OUT = "results/reproduce-<physics>-<date>"
DEFAULT_CONDITIONS = "exact,unsigned,signed"


def reproduce(
    conditions: Annotated[
        str,
        typer.Option(help="Comma-separated rating conditions: exact, unsigned, signed, "
                     "relative."),
    ] = DEFAULT_CONDITIONS,
    rewards: Annotated[
        str | None,
        typer.Option(hidden=True, help="The old name of --conditions (deprecated: it goes in "
                     "the next release)."),
    ] = None,
    targets: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Number of targets, evenly spaced over the configuration's target range "
            "(default: the configuration's targets, 10 from 2.4 to 4.0 m).",
        ),
    ] = None,
    trials: Annotated[int, typer.Option(min=1, help="Trials per condition and target.")] = 30,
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
    config: ConfigOption = None,
    physics: Annotated[
        PhysicsMode,
        typer.Option(help="kinematic (closed-form, fast) or dynamic (PyBullet motors)."),
    ] = "kinematic",
    workers: WorkersOption = None,
    executor: ExecutorOption = "local",
    ray_address: RayAddressOption = None,
    seed: SeedOption = None,
    chunk_size: Annotated[
        int | None,
        typer.Option(min=1, help="Trials per work item (changes speed only, never results)."),
    ] = None,
    relative_labels: Annotated[
        RelativeLabels,
        typer.Option(help="Labels of the relative rater: unsigned (stars) or signed."),
    ] = "unsigned",
    lockstep: Annotated[
        bool,
        typer.Option(help="Run a chunk's trials side by side (batched rollouts and throws)."),
    ] = True,
    borders: Annotated[
        BorderModel,
        typer.Option(help="Simulated raters' borders: metres (the same for every target) or "
                     "proportional (to the target distance, Weber's law; sensitivity analysis)."),
    ] = "metres",
) -> None:
    """Run the paper's computer-simulated study: conditions × targets × trials × iterations.

    Writes throws.csv (every throw), summary.md (the statistics and the paper's claims checked)
    and the figures (Fig. 2, 3, 5 as PNG and SVG) into one output folder.
    """
    from study.batch.outputs import write_outputs
    from study.batch.runner import run_grid
    from study.batch.settings import SettingsError
    from study.batch.store import check_output

    # ---- everything is checked before anything is written
    if rewards is not None:
        if conditions != DEFAULT_CONDITIONS:
            raise fail("give --conditions only (--rewards is its old name)")
        typer.echo("warning: --rewards is deprecated and goes in the next release; use "
                   "--conditions", err=True)
        conditions = rewards
    try:
        settings = _settings(conditions, targets, trials, iterations, config, physics, seed,
                             relative_labels, borders)
        settings.validate()
    except (SettingsError, ValueError, OSError) as exc:
        raise fail(str(exc)) from exc
    out_dir = out or Path(f"results/reproduce-{physics}-{_dt.date.today().isoformat()}")
    try:
        check_output(out_dir, settings)
    except SettingsError as exc:
        raise fail(str(exc)) from exc

    pool = make_pool(executor, workers, ray_address)
    grid = settings.grid
    console = Console(stderr=True)
    console.print(
        f"reproduce: {', '.join(grid.conditions)} × {len(grid.targets)} targets × {grid.trials} "
        f"trials × {grid.iterations} iterations = {grid.n_throws:,} throws, {physics} physics, "
        f"rater borders {settings.border_model}, {executor} executor with {pool.workers} worker(s)"
        f" → {out_dir}"
    )
    # The analysis and figure modules (scipy.stats, matplotlib) take seconds to import: do it
    # while the workers throw, in this otherwise idle process.
    warm = threading.Thread(target=_import_outputs, name="import-outputs", daemon=True)
    warm.start()
    store = run_with_progress(pool, out_dir, console, lambda bar: run_grid(
        settings, out_dir, pool, chunk_size=chunk_size, lockstep=lockstep, progress=bar))
    t1 = time.perf_counter()
    warm.join()
    outputs = write_outputs(settings, out_dir, store)
    parts = ", ".join(f"{name} {secs:.1f} s" for name, secs in outputs.seconds.items())
    console.print(f"outputs written in {time.perf_counter() - t1:.1f} s ({parts})")
    from study.batch.analysis import results_table

    typer.echo(results_table(outputs.summaries))
    typer.echo(f"wrote {', '.join(sorted(outputs.paths))} in {out_dir}")


def _import_outputs() -> None:
    import study.batch.analysis
    import study.batch.figures  # noqa: F401


def _settings(
    conditions: str,
    targets: int | None,
    trials: int,
    iterations: int | None,
    config_path: Path | None,
    physics: PhysicsMode,
    seed: int | None,
    relative_labels: RelativeLabels,
    borders: BorderModel = "metres",
) -> RunSettings:
    from study.batch.settings import check_conditions, load_study_config, settings_from_config

    cfg = load_study_config(config_path)
    names = check_conditions([c.strip() for c in conditions.split(",") if c.strip()])
    return settings_from_config(
        cfg,
        conditions=names,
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
    workers: WorkersOption = None,
    repeats: Annotated[
        int, typer.Option(min=1, help="Repeats of each kinematic measurement (median).")
    ] = 3,
    dynamic_trials: Annotated[
        int,
        typer.Option(min=1, help="Dynamic mode: trials per (reward, target) actually run; the "
                     "full grid's wall time is extrapolated from them (30 = the full grid)."),
    ] = 3,
    trials: Annotated[int, typer.Option(min=1, help="Trials per target of the full grid.")] = 30,
    baseline: Annotated[
        str, typer.Option(help="Comma-separated git revisions whose runner runs the full "
                          "kinematic grid too, alternating with this checkout (\"\": none).")
    ] = "05bb29b",
    baseline_only: Annotated[
        bool, typer.Option(help="Only the comparison with the baseline revisions.")
    ] = False,
) -> None:
    """Wall time of the default reproduce grid per physics mode, throws/s per core, baselines."""
    from study.batch import bench_revisions
    from study.batch.bench import bench, report
    from study.batch.executors import default_workers

    names = [m.strip() for m in physics.split(",") if m.strip()]
    modes = tuple(m for m in PHYSICS_MODES if m in names)
    bad = [m for m in names if m not in PHYSICS_MODES]
    if bad or not modes:
        raise fail(f"unknown physics mode(s) {bad or physics!r}; use kinematic and/or dynamic")
    revisions = [r.strip() for r in baseline.split(",") if r.strip()]
    if revisions:
        n = workers or default_workers()
        try:
            runs = bench_revisions.against_revisions(revisions, repeats=repeats, workers=n,
                                                     trials=trials)
        except bench_revisions.BenchError as exc:
            raise fail(str(exc)) from None
        typer.echo(bench_revisions.report(runs, n) + "\n")
    if not baseline_only:
        typer.echo(report(bench(modes, workers, repeats, dynamic_trials, trials)))
