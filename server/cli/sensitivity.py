"""``throwlab sensitivity``: where the paper's claims hold (:mod:`study.batch.sensitivity`).

A sweep over offset (target − demonstration landing) × rater border scale × σ_w scale, each cell
a small grid of all rewards, run through one executor with one progress bar, resumable like
``throwlab reproduce`` (:mod:`server.cli.reproduce`), validated before anything is written.
"""

from __future__ import annotations

import datetime as _dt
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

if TYPE_CHECKING:
    from study.batch.sensitivity import Sweep

DEFAULT_OUT = "results/sensitivity-<date>"


def _floats(name: str, text: str) -> tuple[float, ...]:
    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise fail(f"--{name} must be comma-separated numbers, got {text!r}") from None


def sensitivity(
    out: Annotated[
        Path | None,
        typer.Option(help=f"Output folder (default: {DEFAULT_OUT}). Re-running into the same "
                     "folder with the same settings continues an interrupted sweep."),
    ] = None,
    trials: Annotated[int, typer.Option(min=1, help="Trials per reward and cell.")] = 20,
    iterations: Annotated[
        int | None,
        typer.Option(min=1, help="Throws per trial (default: the configuration's maximum, 120)."),
    ] = None,
    offsets: Annotated[
        str,
        typer.Option(help="Comma-separated offsets, target − demonstration landing (m); "
                     "each maps to target T = 2.4 + (o + 0.8)·1.6/2.8 and landing T − o."),
    ] = "-0.8,-0.4,0,0.4,0.8,1.2,1.6,2.0",
    border_scales: Annotated[
        str,
        typer.Option(help="Comma-separated factors on every simulated-rater border and noise."),
    ] = "1,2,4",
    sigma_scales: Annotated[
        str, typer.Option(help="Comma-separated factors on the configuration's σ_w.")
    ] = "0.5,1,1.5",
    workers: WorkersOption = None,
    executor: ExecutorOption = "local",
    ray_address: RayAddressOption = None,
    seed: SeedOption = None,
    config: ConfigOption = None,
) -> None:
    """Where the paper's claims hold: offset × rater border scale × σ_w scale (kinematic).

    Writes sensitivity.csv, sensitivity.png/.svg and sensitivity.md (each claim checked cell by
    cell) into one output folder, each cell's run under cells/<name>/. Every cell runs with the
    same base seed.
    """
    from study.batch.sensitivity import check_sweep_output, run_sweep
    from study.batch.settings import SettingsError, load_study_config

    # ---- everything is checked before anything is written
    offs = _floats("offsets", offsets)
    borders = _floats("border-scales", border_scales)
    sigmas = _floats("sigma-scales", sigma_scales)
    try:
        sweep = _sweep(load_study_config(config), offs, borders, sigmas, trials, iterations,
                       seed)
    except (SettingsError, ValueError, OSError) as exc:
        raise fail(str(exc)) from exc
    out_dir = out or Path(f"results/sensitivity-{_dt.date.today().isoformat()}")
    try:
        check_sweep_output(out_dir, sweep)
    except SettingsError as exc:
        raise fail(str(exc)) from exc

    pool = make_pool(executor, workers, ray_address)
    console = Console(stderr=True)
    console.print(
        f"sensitivity: {len(sweep.offsets)} offsets × {len(sweep.border_scales)} border scales × "
        f"{len(sweep.sigma_scales)} σ scales = {len(sweep.cells)} cells, each "
        f"{', '.join(sweep.cells[0].settings.grid.conditions)} × {sweep.trials} trials × "
        f"{sweep.iterations} iterations = {sweep.n_throws:,} throws, {executor} executor with "
        f"{pool.workers} worker(s) → {out_dir}"
    )
    stores = run_with_progress(pool, out_dir, console,
                               lambda bar: run_sweep(sweep, out_dir, pool, progress=bar),
                               unit="throws")
    from study.batch.sensitivity import verdict_lines, write_sensitivity_outputs

    t1 = time.perf_counter()
    results, paths = write_sensitivity_outputs(sweep, out_dir, stores)
    console.print(f"outputs written in {time.perf_counter() - t1:.1f} s")
    for line in verdict_lines(sweep, results):
        typer.echo(line)
    typer.echo(f"wrote {', '.join(p.name for p in paths)} in {out_dir}")


def _sweep(cfg: object, offsets: tuple[float, ...], borders: tuple[float, ...],
           sigmas: tuple[float, ...], trials: int, iterations: int | None,
           seed: int | None) -> Sweep:
    from study.batch.sensitivity import sweep_settings
    from study.config import StudyConfig

    assert isinstance(cfg, StudyConfig)
    if seed is None:
        seed = cfg.power.seed if cfg.power.seed is not None else 0
    return sweep_settings(cfg, offsets=offsets, border_scales=borders, sigma_scales=sigmas,
                          trials=trials, iterations=iterations, seed=seed)
