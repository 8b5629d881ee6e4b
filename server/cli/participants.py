"""``throwlab participants``: list, exclude and withdraw participants from the command line, on
the database of ``THROWLAB_DATABASE_URL`` / ``THROWLAB_DATA_DIR`` (what the dashboard does:
:mod:`server.experimenter.participants`). Registered on the main CLI in :mod:`server.cli`."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Annotated, TypeVar

import typer
from sqlalchemy.orm import Session

from server.core.settings import Settings

participants_app = typer.Typer(
    help="List, exclude, mark as test and withdraw a study's participants.", no_args_is_help=True)

T = TypeVar("T")


def _session() -> AbstractContextManager[tuple[Session, Settings]]:
    from server.cli.database import cli_session

    return cli_session()


def _run(action: Callable[[], T]) -> T:
    """``action()``, a refusal (unknown participant, already withdrawn) printed, exit status 2."""
    from server.experimenter.dashboard import DashboardError

    try:
        return action()
    except DashboardError as exc:
        typer.echo(f"error: {exc.detail}", err=True)
        raise typer.Exit(2) from None


ParticipantId = Annotated[int, typer.Argument(min=1, help="The participant's id (dashboard, "
                                                          "participants.csv).")]


@participants_app.command("list")
def list_command(
    study: Annotated[str, typer.Option(help="The study's slug.")] = "demo",
) -> None:
    """The study's participants: id, phase, flags, external id (a header row first)."""
    from server.experimenter.dashboard import list_participants

    with _session() as (session, _):
        data = _run(lambda: list_participants(session, study))
    typer.echo("id\tphase\tflags\texternal_id")
    for p in sorted(data.participants, key=lambda p: p.id):
        flags = [name for name, on in (("test", p.is_test), ("excluded", p.excluded),
                                       ("dropped", p.dropped), ("withdrawn", p.withdrawn)) if on]
        typer.echo(f"{p.id}\t{p.phase}\t{','.join(flags) or '-'}\t{p.external_id or ''}")


@participants_app.command("exclude")
def exclude_command(
    participant_id: ParticipantId,
    reason: Annotated[str, typer.Option(help="Why (kept with the flag).")],
) -> None:
    """Exclude a participant: kept, flagged with the reason, left out of the results."""
    from server.experimenter.participants import exclude

    if not reason.strip():
        typer.echo("error: give a reason", err=True)
        raise typer.Exit(2)
    with _session() as (session, _):
        _run(lambda: exclude(session, participant_id, reason))
    typer.echo(f"participant {participant_id} excluded: {reason.strip()}")


@participants_app.command("include")
def include_command(participant_id: ParticipantId) -> None:
    """Lift a participant's exclusion."""
    from server.experimenter.participants import include

    with _session() as (session, _):
        _run(lambda: include(session, participant_id))
    typer.echo(f"participant {participant_id} included")


@participants_app.command("mark-test")
def mark_test_command(
    participant_id: ParticipantId,
    undo: Annotated[bool, typer.Option("--undo", help="Back to a real participant.")] = False,
) -> None:
    """Mark a participant as test (not counted, left out of results and export unless asked
    for); with --undo, back to a real participant."""
    from server.experimenter.participants import mark_test

    with _session() as (session, _):
        _run(lambda: mark_test(session, participant_id, not undo))
    typer.echo(f"participant {participant_id} is {'a real' if undo else 'a test'} participant")


@participants_app.command("withdraw")
def withdraw_command(
    participant_id: ParticipantId,
    yes: Annotated[bool, typer.Option("--yes", help="Do not ask for confirmation.")] = False,
) -> None:
    """Withdraw a participant: erase their throws, ratings, learner states, recordings, answers,
    events and external id for good; a stub and one ``withdrawn`` event stay."""
    from server.experimenter.participants import withdraw

    if not yes:
        typer.confirm(f"Erase every datum of participant {participant_id}? This cannot be undone",
                      abort=True)
    with _session() as (session, settings):
        out = _run(lambda: withdraw(session, participant_id, settings.recordings_dir))
    typer.echo(f"participant {participant_id} withdrawn: erased {out.runs} runs, {out.throws} "
               f"throws, {out.events} events, {out.recordings} recording files")
