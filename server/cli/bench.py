"""``throwlab bench ...``: the benchmarks, each registered on :data:`bench_app`.

The work of each is imported only when its command runs, so ``throwlab --help`` stays fast:
:mod:`server.loadtest.latency`, :mod:`sim.scene_bench`, :mod:`study.batch.bench` (through
:func:`server.cli.reproduce.bench_reproduce`), :mod:`study.dmp_bench` and
:mod:`server.loadtest.load` and :mod:`server.loadtest.view`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from server.cli import reproduce

bench_app = typer.Typer(
    help="Benchmarks: each reports its figures against a baseline measured in the same run.",
    no_args_is_help=True,
)


@bench_app.command("learners")
def bench_learners(
    learners: Annotated[str, typer.Option(help="Comma-separated learners (PoWER first: the "
                                          "baseline).")] = "power,speed",
    repeats: Annotated[int, typer.Option(min=1, help="Repeats of each step (median).")] = 15,
) -> None:
    """CPU of a learner's step in the web path (restore, update, propose, save), PoWER as the
    baseline in the same run."""
    from study.batch.settings import SettingsError, check_learners
    from study.learners.speed_bench import bench, report

    try:
        kinds = check_learners([k.strip() for k in learners.split(",") if k.strip()])
    except SettingsError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(report(bench(kinds, repeats)))


@bench_app.command("latency")
def bench_latency(
    bots: Annotated[str, typer.Option(help="Comma-separated numbers of concurrent bots.")] = "1,20",
    think_time: Annotated[float, typer.Option(min=0.0, help="Bots' think time (s).")] = 2.0,
    seconds: Annotated[float, typer.Option(min=1.0, help="Length of each measurement (s).")] = 60.0,
    repeats: Annotated[int, typer.Option(min=1, help="Repeats (the median is reported).")] = 3,
    workers: Annotated[int, typer.Option(min=1, help="Server worker processes.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Also write the report here.")] = None,
    sqlite_synchronous: Annotated[
        str, typer.Option(help="The server's THROWLAB_SQLITE_SYNCHRONOUS: FULL or NORMAL.")
    ] = "FULL",
) -> None:
    """Latency from a rating to the next throw ready (p50, p95), and where the time goes."""
    from server.loadtest.latency import latency

    levels = [int(b) for b in bots.split(",") if b.strip()]
    report = latency(levels, think_time, seconds, repeats, workers,
                     sqlite_synchronous=sqlite_synchronous.upper())
    typer.echo(report)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(report + "\n")


@bench_app.command("view")
def bench_view_command(
    ratings: Annotated[int, typer.Option(min=1, help="Ratings per version.")] = 20,
    baseline: Annotated[str, typer.Option(
        help="The git revision measured against (checked out into a temporary worktree).")
    ] = "main",
    think: Annotated[float, typer.Option(
        min=0.0, help="Seconds the page waits with its buttons on before each click.")] = 1.5,
    width: Annotated[int, typer.Option(min=320, help="Viewport width (px).")] = 1366,
    height: Annotated[int, typer.Option(min=320, help="Viewport height (px).")] = 768,
    out: Annotated[Path | None, typer.Option(help="Also write the report here.")] = None,
) -> None:
    """Rating click → next throw playing in the real page (headless Chromium), p50 and p95,
    where the time goes, against a baseline revision in the same run."""
    from server.loadtest.view import bench_view

    report = bench_view(ratings, baseline, think, width, height)
    typer.echo(report)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(report + "\n")


@bench_app.command("sim")
def bench_sim(
    repeats: int = typer.Option(5, help="Repeats of every measurement; the median is reported."),
    throws: int = typer.Option(40, help="Dynamic (and single kinematic) throws per repeat."),
    batch: int = typer.Option(1000, help="Throws in the kinematic batch."),
) -> None:
    """Scene throw times (dynamic, kinematic, batch) against the raw stepSimulation rate."""
    from sim.scene_bench import main as run_sim_bench

    run_sim_bench(repeats=repeats, throws=throws, batch=batch)


bench_app.command("reproduce")(reproduce.bench_reproduce)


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


@bench_app.command("load")
def bench_load_command(
    databases: Annotated[str, typer.Option(help="Comma-separated: sqlite, postgres.")] = (
        "sqlite,postgres"),
    workers: Annotated[str, typer.Option(help="Comma-separated worker counts to measure.")] = "2",
    postgres_url: Annotated[str | None, typer.Option(
        envvar="THROWLAB_TEST_POSTGRES_URL",
        help="A PostgreSQL server and a role that may CREATE DATABASE (a fresh database per "
             "step).")] = None,
    think_time: Annotated[float, typer.Option(min=0.0, help="Bots' think time (s).")] = 2.0,
    p95_ms: Annotated[float, typer.Option(help="p95 latency limit (ms).")] = 300.0,
    start: Annotated[int, typer.Option(min=1, help="First number of bots.")] = 10,
    maximum: Annotated[int, typer.Option("--max", min=1, help="Largest number of bots tried.")
                       ] = 320,
    resolution: Annotated[int, typer.Option(
        min=1, help="Bisection stops at this many bots (or 10 %).")] = 5,
    ramp: Annotated[float, typer.Option(min=0.0, help="Arrivals spread over this long (s).")
                    ] = 10.0,
    seconds: Annotated[float, typer.Option(min=1.0, help="Steady state measured per step (s).")
                       ] = 30.0,
    repeats: Annotated[int, typer.Option(min=1, help="Confirmation repeats at the capacity.")
                       ] = 3,
    server_env: Annotated[list[str] | None, typer.Option(
        "--server-env", help="KEY=VALUE for the server's environment, e.g. "
        "THROWLAB_SQLITE_SYNCHRONOUS=NORMAL or THROWLAB_THREADS=4 (repeatable).")] = None,
    out: Annotated[Path | None, typer.Option(help="Also write the report here.")] = None,
    hosts_bots: Annotated[int | None, typer.Option(
        min=1, help="Also run this many bots on one host and split across two hosts behind one "
        "PostgreSQL (shared recordings and rate limits), same run: p95 and errors side by "
        "side. With --databases '' only this.")] = None,
) -> None:
    """Largest number of concurrent bots served with p95 rating latency under the limit and
    zero errors, with SQLite and PostgreSQL, and where the time goes; with --hosts-bots, one
    host against two."""
    import sys

    from server.core.studyconfig import rater_factory
    from server.loadtest.hosts import compare
    from server.loadtest.load import main

    env = dict(kv.split("=", 1) for kv in server_env or [])
    chosen = [d.strip() for d in databases.split(",") if d.strip()]
    parts = []
    if chosen:
        parts.append(main(chosen, [int(w) for w in workers.split(",") if w.strip()],
                          postgres_url, think=think_time, limit_ms=p95_ms, start=start,
                          maximum=maximum, resolution=resolution, ramp=ramp, seconds=seconds,
                          repeats=repeats, server_env=env))
    if hosts_bots is not None:
        if not postgres_url:
            raise typer.BadParameter("--hosts-bots needs --postgres-url (or "
                                     "THROWLAB_TEST_POSTGRES_URL): the hosts share PostgreSQL")
        parts.append(compare(hosts_bots, int(workers.split(",")[0]), postgres_url,
                             rater_factory(None), think=think_time, ramp=ramp, seconds=seconds,
                             repeats=repeats, server_env=env,
                             log=lambda m: print(m, file=sys.stderr, flush=True)))
    text = "\n\n".join(parts)
    typer.echo(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")

