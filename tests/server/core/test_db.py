"""Database sessions: reads without a transaction on PostgreSQL, writes in one."""

from __future__ import annotations

import pytest
from sqlalchemy import select, text
from sqlalchemy.exc import SAWarning

from server.core.db import begin_read, begin_write, is_sqlite, make_engine, make_sessionmaker
from server.core.models import Study
from server.core.settings import Settings


def test_begin_read_is_autocommit_on_postgresql_and_a_snapshot_on_sqlite(
    settings: Settings,
) -> None:
    url = settings.database_url
    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    try:
        with factory() as s:
            begin_read(s)
            assert s.scalars(select(Study.slug)).all() == ["demo"]
            dbapi = s.connection().connection.driver_connection
            if is_sqlite(url):  # one snapshot for the whole read
                assert dbapi.in_transaction
            else:  # no transaction: nothing to roll back (psycopg keeps its prepared statements)
                assert dbapi.autocommit and dbapi.info.transaction_status.name == "IDLE"
            s.rollback()
        with factory() as s:  # the pooled connection is back to transactions
            begin_write(s)
            s.execute(text("UPDATE studies SET title = 'T'"))
            dbapi = s.connection().connection.driver_connection
            assert dbapi.in_transaction if is_sqlite(url) else not dbapi.autocommit
            s.rollback()
            assert s.scalar(select(Study.title)) != "T"
        if not is_sqlite(url):
            with factory() as s:
                s.execute(select(1))
                with (pytest.raises(RuntimeError, match="first statement"),
                      pytest.warns(SAWarning, match="already established")):
                    begin_read(s)
    finally:
        engine.dispose()
