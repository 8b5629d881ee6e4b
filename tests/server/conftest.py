"""Fixtures of the server tests: a database URL (SQLite, and PostgreSQL when available), a
migrated database, and apps/clients on it.

``database_url`` runs every database test on a fresh SQLite file in a temporary data directory
and on a fresh PostgreSQL database created for the test and dropped after it, on the server of
``THROWLAB_TEST_POSTGRES_URL`` (a role with CREATEDB). ``tests/run.sh`` (the test command, also
CI's) always sets it, so there the PostgreSQL variants always run; a developer running plain
``pytest`` without it sees them skipped with the reason. If the variable is set but the server
cannot be reached, the PostgreSQL variants *fail* (never a silent skip).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.exc import OperationalError

from server.app import create_app
from server.core.settings import Settings
from server.loadtest.pgtemp import check_server, temporary_database
from tests.utils.databases import BACKENDS, POSTGRES_URL
from tests.utils.server import ScriptedEngine, prepare


@pytest.fixture(scope="session")
def postgres_server_url() -> str:
    """The PostgreSQL server of the tests: skipped if not configured, an error if unreachable."""
    if not POSTGRES_URL:
        pytest.skip("THROWLAB_TEST_POSTGRES_URL is not set: the PostgreSQL variant runs under "
                    "`bash tests/run.sh`, which starts the server and sets it")
    try:
        check_server(POSTGRES_URL)
    except OperationalError as exc:
        pytest.fail(f"THROWLAB_TEST_POSTGRES_URL is set but its server cannot be reached: "
                    f"{exc.orig}", pytrace=False)
    return POSTGRES_URL


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    """A fresh THROWLAB_DATA_DIR."""
    d = tmp_path / "data"
    d.mkdir()
    return d


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, data_dir: Path) -> Iterator[str]:
    """An empty database: SQLite in the data directory, or a new PostgreSQL database."""
    if request.param == "sqlite":
        yield f"sqlite:///{data_dir / 'throwlab.sqlite3'}"
        return
    server_url: str = request.getfixturevalue("postgres_server_url")
    with temporary_database(server_url) as url:
        yield url


@pytest.fixture
def settings(database_url: str, data_dir: Path) -> Settings:
    """Settings of a migrated database with the demo study."""
    return prepare(database_url, data_dir)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """A test client of an app with the scripted engine."""
    app = create_app(settings, engine_factory=ScriptedEngine)
    with TestClient(app) as c:
        yield c
