"""The database backends every database test runs on: SQLite, and PostgreSQL on the server of
``THROWLAB_TEST_POSTGRES_URL`` (see ``tests/server/conftest.py``)."""

from __future__ import annotations

import os

import pytest

POSTGRES_URL = os.environ.get("THROWLAB_TEST_POSTGRES_URL")
BACKENDS = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]
