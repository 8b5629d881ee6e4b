"""``throwlab serve``: registered on the main CLI in :mod:`server.cli`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from server.core.settings import Settings


def prepare_database(settings: Settings) -> None:
    """Upgrade the database to the newest migration and make sure the demo study exists."""
    from server.core.db import make_engine, make_sessionmaker
    from server.core.migrations import upgrade_to_head
    from server.experimenter.studies import ensure_demo_study

    settings.ensure_dirs()
    engine = make_engine(settings.database_url)
    try:
        upgrade_to_head(engine)
        with make_sessionmaker(engine)() as session:
            ensure_demo_study(session)
    finally:
        engine.dispose()


def serve(
    host: Annotated[str | None, typer.Option(help="Interface to listen on [THROWLAB_HOST].")] = (
        None
    ),
    port: Annotated[int | None, typer.Option(help="Port to listen on [THROWLAB_PORT].")] = None,
    workers: Annotated[int, typer.Option(min=1, help="Worker processes (state is in the DB).")] = (
        1
    ),
    study: Annotated[Path | None, typer.Option(
        "--study", dir_okay=False, help="A study configuration file: the study of its slug is "
        "made, or given the file as a new version if it differs (`throwlab study`).")] = None,
) -> None:
    """Run the study server: upgrade the database, ready the demo study (and the --study file's),
    print the links."""
    import uvicorn

    overrides: dict[str, object] = {}
    if host is not None:
        overrides["host"] = host
        os.environ["THROWLAB_HOST"] = host
    if port is not None:
        overrides["port"] = port
        os.environ["THROWLAB_PORT"] = str(port)
    settings = Settings(**overrides)  # type: ignore[arg-type]
    # Workers read the same settings from the environment: pin the resolved data directory.
    os.environ["THROWLAB_DATA_DIR"] = str(settings.data_dir)
    prepare_database(settings)
    slug = _ready_study(settings, study) if study is not None else None
    shown_host = settings.host if settings.host not in ("0.0.0.0", "::") else "127.0.0.1"
    base = f"http://{shown_host}:{settings.port}"
    typer.echo(f"ThrowLab: database {_safe_url(settings.database_url)}")
    typer.echo(f"  data directory: {settings.data_dir}")
    typer.echo(f"  participant link (demo study): {base}/join/demo")
    if slug is not None:
        typer.echo(f"  participant link ({slug}):{' ' * max(1, 13 - len(slug))}{base}/join/{slug}")
    typer.echo(f"  experimenter dashboard:        {base}/admin/")
    uvicorn.run(
        "server.app:create_app",
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=workers,
        # the app believes X-Forwarded-* from THROWLAB_TRUSTED_PROXIES only (server/app.py)
        proxy_headers=False,
        # A participant thinks between requests: keep their connection open that long, so a
        # rating rarely races the server closing an idle keep-alive connection.
        timeout_keep_alive=75,
        log_level="info",
    )


def _ready_study(settings: Settings, path: Path) -> str:
    """The slug of the study of configuration file ``path``, made or updated; an invalid file
    stops the command with the dashboard's messages (exit status 1) before the server starts."""
    from server.cli.study import ensure_study
    from server.core.db import make_engine, make_sessionmaker
    from server.experimenter.dashboard import DashboardError, validate_config

    try:
        text = path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        typer.echo(f"error: cannot read {path}: {exc}", err=True)
        raise typer.Exit(2) from None
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as session:
            typer.echo(ensure_study(session, path))
            return validate_config(text, path.name).slug
    except DashboardError as exc:
        typer.echo(exc.detail if exc.status == 422 else f"error: {exc.detail}", err=True)
        raise typer.Exit(1 if exc.status == 422 else 2) from None
    finally:
        engine.dispose()


def _safe_url(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)
