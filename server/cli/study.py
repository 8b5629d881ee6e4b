"""``throwlab study``: check a study configuration file, make a study from it or give a study a
new configuration version, from the command line, with the dashboard's messages
(:func:`server.experimenter.dashboard.validate_config`, ``create_study``, ``add_config``);
``throwlab serve --study FILE`` uses :func:`ensure_study`. Registered on the main CLI in
:mod:`server.cli`.

Exit status: 0 done, 1 the configuration is invalid (the messages on stderr, each naming the key
as written in the file), 2 anything else refused (no such file, a slug taken or unknown, no
database)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from sqlalchemy.orm import Session

study_app = typer.Typer(help="Check a study configuration file; make or update a study from it.",
                        no_args_is_help=True)

ConfigFile = Annotated[Path, typer.Argument(help="The study configuration (TOML).",
                                            dir_okay=False)]


def _read(path: Path) -> str:
    try:
        return path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        typer.echo(f"error: cannot read {path}: {exc}", err=True)
        raise typer.Exit(2) from None


def _refused(exc: Exception) -> typer.Exit:
    from server.experimenter.dashboard import DashboardError

    assert isinstance(exc, DashboardError)
    typer.echo(exc.detail if exc.status == 422 else f"error: {exc.detail}", err=True)
    return typer.Exit(1 if exc.status == 422 else 2)


@study_app.command("check")
def check_command(path: ConfigFile) -> None:
    """Check FILE as the dashboard does: its messages and exit status 1 if it is invalid; a
    summary of the study it makes if it is valid."""
    from server.experimenter.dashboard import DashboardError, validate_config

    try:
        config = validate_config(_read(path), path.name)
    except DashboardError as exc:
        raise _refused(exc) from None
    targets = ", ".join(f"{d:g}" for d in config.targets.distances)
    typer.echo(f"{path}: valid. Study '{config.name}' (slug {config.slug}): conditions "
               f"{', '.join(config.conditions)}, at most {config.max_iterations} throws each, "
               f"targets at {targets} m, {len(config.questionnaire)} questionnaire items.")


@study_app.command("create")
def create_command(
    path: ConfigFile,
    slug: Annotated[str | None, typer.Option(help="URL name (default: the file's `slug`).")] = None,
    title: Annotated[str | None, typer.Option(help="Title (default: the file's `name`).")] = None,
) -> None:
    """Make a new open study from FILE (configuration version 1)."""
    from server.cli.database import cli_session
    from server.experimenter.dashboard import DashboardError, StudyCreate, add_study

    text = _read(path)
    with cli_session() as (session, _):
        try:
            made = add_study(session, StudyCreate(config_toml=text, slug=slug, title=title,
                                                     source=path.name))
        except DashboardError as exc:
            raise _refused(exc) from None
    typer.echo(f"study '{made.slug}' made (configuration v1): participant link /join/{made.slug}")


@study_app.command("update")
def update_command(
    slug: Annotated[str, typer.Argument(help="The study's slug.")],
    path: ConfigFile,
) -> None:
    """Give study SLUG the configuration in FILE as a new version: participants who join from
    now on get it, the others keep theirs. The same text as the newest version changes nothing."""
    from server.cli.database import cli_session
    from server.experimenter.dashboard import DashboardError

    text = _read(path)
    with cli_session() as (session, _):
        try:
            version, added = ensure_config(session, slug, text, path.name)
        except DashboardError as exc:
            raise _refused(exc) from None
    typer.echo(f"study '{slug}': configuration v{version}"
               f"{' added' if added else ' unchanged (the file is the newest version)'}")


def ensure_config(session: Session, slug: str, text: str, source: str) -> tuple[int, bool]:
    """Study ``slug``'s newest configuration version after giving it ``text`` (a new version
    unless it is the newest already) and whether one was added; ``DashboardError`` as the
    dashboard's."""
    from server.experimenter.dashboard import (
        ConfigCreate,
        add_config,
        latest_config,
        study_by_slug,
        validate_config,
    )

    validate_config(text, source)
    newest = latest_config(session, study_by_slug(session, slug))
    version, same = newest.version, newest.toml == text
    session.rollback()
    if same:
        return version, False
    detail = add_config(session, slug, ConfigCreate(config_toml=text, source=source))
    return max(c.version for c in detail.configs), True


def ensure_study(session: Session, path: Path) -> str:
    """The study of configuration file ``path`` (its ``slug``): made if missing, else given the
    file as a new version if it differs from the newest (``throwlab serve --study``); a message
    saying which. ``DashboardError`` as the dashboard's."""
    from sqlalchemy import select

    from server.core.models import Study
    from server.experimenter.dashboard import StudyCreate, add_study, validate_config

    text = path.read_text("utf-8")
    slug = validate_config(text, path.name).slug
    exists = session.scalar(select(Study.id).where(Study.slug == slug)) is not None
    session.rollback()
    if not exists:
        add_study(session, StudyCreate(config_toml=text, source=path.name))
        return f"study '{slug}' made from {path.name} (configuration v1)"
    version, added = ensure_config(session, slug, text, path.name)
    return f"study '{slug}': {path.name} is configuration v{version}" + (
        " (new)" if added else "")


__all__ = ["ensure_config", "ensure_study", "study_app"]
