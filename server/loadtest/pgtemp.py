"""Throwaway PostgreSQL databases for the tests and the load benchmark.

Given the URL of a PostgreSQL server and a role that may ``CREATE DATABASE`` (``tests/run.sh``
exports one as ``THROWLAB_TEST_POSTGRES_URL``), :func:`temporary_database` creates a fresh,
uniquely named database, yields its URL and drops it afterwards (``WITH (FORCE)``, so
connections a killed server left behind do not keep it alive).
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url


def check_server(admin_url: str, timeout_s: int = 5) -> str:
    """Connect to the server behind ``admin_url``; returns its version string.

    Raises ``sqlalchemy.exc.OperationalError`` if the server cannot be reached.
    """
    engine = create_engine(admin_url, connect_args={"connect_timeout": timeout_s})
    try:
        with engine.connect() as conn:
            return str(conn.execute(text("SHOW server_version")).scalar())
    finally:
        engine.dispose()


@contextmanager
def temporary_database(admin_url: str, prefix: str = "throwlab_test") -> Iterator[str]:
    """A new empty database on the server of ``admin_url``; yields its URL, drops it after."""
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        try:
            yield make_url(admin_url).set(database=name).render_as_string(hide_password=False)
        finally:
            with admin.connect() as conn:
                conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()
