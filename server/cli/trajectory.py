"""``throwlab trajectory``: a logged throw or a run's mean policy as a controller's trajectory
(:mod:`study.trajectory`; the θ from :mod:`server.experimenter.trajectories`)."""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer


class Format(StrEnum):
    json = "json"
    csv = "csv"


def trajectory(
    throw: Annotated[int | None, typer.Option("--throw", min=1,
                                              help="A logged throw's id.")] = None,
    run: Annotated[int | None, typer.Option("--run", min=1,
                                            help="A run's id (with --mean).")] = None,
    mean: Annotated[bool, typer.Option("--mean", help="The run's current mean policy θ_m.")]
    = False,
    fmt: Annotated[Format, typer.Option("--format", help="json: the ROS 2 JointTrajectory "
                                        "shape plus release_time; csv: one row per sample.")]
    = Format.json,
    rate: Annotated[float | None, typer.Option(min=1.0, max=100_000.0, help="Samples per "
                                               "second (default: the study's throw.dt).")]
    = None,
    out: Annotated[Path | None, typer.Option("--out", dir_okay=False,
                                             help="Write here (default: standard output).")]
    = None,
) -> None:
    """Write a throw's joint trajectory with its release time, checked against the robot's
    limits (the robot section of the study configuration: positions, speeds,
    accelerations, with its margin). Reads
    THROWLAB_DATABASE_URL. Exit 2: bad options or unknown id; 3: outside the limits (nothing
    written)."""
    from server.core.db import make_engine, make_sessionmaker
    from server.core.settings import Settings
    from server.experimenter.trajectories import UnknownRowError, mean_policy, throw_policy
    from server.participants.robot import planner
    from study.trajectory import UnsafeTrajectoryError

    if (throw is None) == (run is None) or (run is not None and not mean) \
            or (throw is not None and mean):
        typer.echo("error: give either --throw ID or --run ID --mean", err=True)
        raise typer.Exit(2)
    engine = make_engine(Settings().database_url)
    try:
        with make_sessionmaker(engine)() as session:
            try:
                policy = throw_policy(session, throw) if throw is not None \
                    else mean_policy(session, run)  # type: ignore[arg-type]
            except UnknownRowError as exc:
                typer.echo(f"error: {exc}", err=True)
                raise typer.Exit(2) from None
    finally:
        engine.dispose()
    try:
        planned = planner(policy.config).safe(policy.theta, rate)
    except UnsafeTrajectoryError as exc:
        typer.echo(f"error: {policy.what} is {exc}; nothing written", err=True)
        raise typer.Exit(3) from None
    text = planned.to_csv() if fmt is Format.csv else json.dumps(planned.to_message()) + "\n"
    if out is None:
        sys.stdout.write(text)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"{out}: {policy.what}, {planned.t.size} samples at "
                   f"{1.0 / (planned.t[1] - planned.t[0]):.6g} Hz, release at "
                   f"{planned.release_time:.4f} s", err=True)
