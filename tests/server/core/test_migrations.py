"""Alembic owns the schema: the migrations build exactly the models' tables."""

from __future__ import annotations

from pathlib import Path

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from server.core.db import make_engine
from server.core.migrations import alembic_config, upgrade_to_head
from server.core.models import Base


def test_migrations_match_models(database_url: str) -> None:
    engine = make_engine(database_url)
    try:
        upgrade_to_head(engine)
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            assert compare_metadata(ctx, Base.metadata) == []
            head = ScriptDirectory.from_config(alembic_config()).get_current_head()
            assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar() == head
    finally:
        engine.dispose()


def test_upgrade_is_idempotent_and_makes_every_table(database_url: str) -> None:
    engine = make_engine(database_url)
    try:
        upgrade_to_head(engine)
        upgrade_to_head(engine)
        tables = set(inspect(engine).get_table_names())
        assert set(Base.metadata.tables) <= tables
    finally:
        engine.dispose()


def test_mean_policy_columns_migrate_down_and_up_keeping_the_data(
    database_url: str, data_dir: Path
) -> None:
    """0002 adds the throws' mean-policy columns; its downgrade drops only them (the throws and
    the events pointing at them stay: SQLite's batch copy must not cascade), upgrade re-adds."""
    from fastapi.testclient import TestClient

    from alembic import command
    from server.app import create_app
    from tests.utils.server import ScriptedEngine, join, non_ending, prepare, rate, to_rating

    settings = prepare(database_url, data_dir)
    with TestClient(create_app(settings, engine_factory=ScriptedEngine)) as client:
        token = join(client)
        rate(client, token, (state := to_rating(client, token)), non_ending(state))
    engine = make_engine(database_url)
    new = {"mean_landing_x", "mean_landing_y", "mean_distance"}
    count = "SELECT (SELECT count(*) FROM throws), (SELECT count(*) FROM events)"
    try:
        with engine.connect() as conn:
            before = tuple(conn.execute(text(count)).one())
            landings = conn.execute(text("SELECT id, landing_x FROM throws ORDER BY id")).all()
            assert conn.execute(text("SELECT count(mean_distance) FROM throws")).scalar() == 2
        assert new <= {c["name"] for c in inspect(engine).get_columns("throws")}
        cfg = alembic_config(engine.url.render_as_string(hide_password=False))
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.downgrade(cfg, "0001")
        assert not new & {c["name"] for c in inspect(engine).get_columns("throws")}
        with engine.connect() as conn:
            assert tuple(conn.execute(text(count)).one()) == before
            assert conn.execute(text("SELECT id, landing_x FROM throws ORDER BY id")).all() == (
                landings)
            assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar() == (
                "0001")
        upgrade_to_head(engine)
        assert new <= {c["name"] for c in inspect(engine).get_columns("throws")}
        with engine.connect() as conn:
            assert tuple(conn.execute(text(count)).one()) == before
            assert conn.execute(text("SELECT count(mean_distance) FROM throws")).scalar() == 0
    finally:
        engine.dispose()


def test_single_head() -> None:
    assert len(ScriptDirectory.from_config(alembic_config()).get_heads()) == 1


def test_sqlite_pragmas(data_dir: Path) -> None:
    engine = make_engine(f"sqlite:///{data_dir / 'x.sqlite3'}")
    try:
        with engine.connect() as conn:
            assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
            assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
            assert (conn.execute(text("PRAGMA busy_timeout")).scalar() or 0) >= 1000
    finally:
        engine.dispose()


def test_sqlite_synchronous_mode(data_dir: Path) -> None:
    for mode, value in (("FULL", 2), ("NORMAL", 1)):
        engine = make_engine(f"sqlite:///{data_dir / 'y.sqlite3'}", sqlite_synchronous=mode)
        try:
            with engine.connect() as conn:
                assert conn.execute(text("PRAGMA synchronous")).scalar() == value
        finally:
            engine.dispose()
