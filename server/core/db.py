"""Database engine and sessions.

Any SQLAlchemy URL works. SQLite (the default) is opened in WAL mode with a busy timeout and
foreign keys switched on by a connect event; its transactions are issued by us (the pysqlite
driver's own implicit transactions are switched off) so a write transaction can take the write
lock up front with ``BEGIN IMMEDIATE``: see :func:`begin_write`.
"""

from __future__ import annotations

import fcntl
import os
import threading
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, SessionTransaction, sessionmaker

SQLITE_BUSY_TIMEOUT_MS = 30_000
_WRITE_OPTION = "throwlab_write"


def is_sqlite(url: str) -> bool:
    """Whether ``url`` names an SQLite database."""
    return make_url(url).get_backend_name() == "sqlite"


def make_engine(url: str, *, sqlite_synchronous: str = "FULL", **kwargs: Any) -> Engine:
    """An engine for ``url``; SQLite gets WAL, busy_timeout, foreign keys, explicit BEGINs and
    the given ``synchronous`` mode (``FULL`` or ``NORMAL``)."""
    if sqlite_synchronous not in ("FULL", "NORMAL"):
        raise ValueError(f"sqlite_synchronous must be FULL or NORMAL, not {sqlite_synchronous!r}")
    if not is_sqlite(url):
        kwargs.setdefault("pool_pre_ping", True)
        return create_engine(url, **kwargs)
    connect_args = kwargs.pop("connect_args", {})
    connect_args.setdefault("check_same_thread", False)
    connect_args.setdefault("timeout", SQLITE_BUSY_TIMEOUT_MS / 1000)
    engine = create_engine(url, connect_args=connect_args, **kwargs)
    database = make_url(url).database
    file_db = bool(database) and database != ":memory:" and not str(database).startswith("file:")
    lock = _WriteLock(f"{database}-writelock" if file_db else None)
    _WRITE_LOCKS[engine] = lock
    weakref.finalize(engine, lock.close)

    @event.listens_for(engine, "connect")
    def _sqlite_connect(dbapi_connection: Any, _record: Any) -> None:
        # Let SQLAlchemy's "begin" event below issue BEGIN, not the driver.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        # FULL (the default): an acknowledged rating survives a power cut too; NORMAL saves an
        # fsync per commit and survives a killed process (WAL), not a power cut.
        cursor.execute(f"PRAGMA synchronous={sqlite_synchronous}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _sqlite_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get(_WRITE_OPTION, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded objects usable after commit."""
    return sessionmaker(engine, expire_on_commit=False)


def begin_write(session: Session) -> None:
    """Start ``session``'s transaction as a write transaction.

    On SQLite this is ``BEGIN IMMEDIATE``: the write lock is taken (waiting up to the busy
    timeout) before anything is read, so read-then-write logic such as counterbalancing cannot
    act on a stale snapshot. The write transactions of an SQLite database also queue on a lock
    of their own first, across threads and processes (:class:`_WriteLock`): SQLite's busy
    handler polls with sleeps of up to 100 ms, which would add latency spikes under load; the
    lock hands over as soon as a writer ends.
    Other databases rely on row locks and conditional updates. Must be called before the
    session's first statement.
    """
    bind = session.get_bind()
    lock = _WRITE_LOCKS.get(bind) if isinstance(bind, Engine) else None
    if lock is not None:
        lock.acquire()
        session.info[_LOCK_KEY] = lock
    try:
        conn = session.connection(execution_options={_WRITE_OPTION: True})
        if not conn.get_execution_options().get(_WRITE_OPTION, False):
            raise RuntimeError(
                "begin_write() must come before the transaction's first statement"
            )
    except BaseException:
        _release(session)
        raise


def begin_read(session: Session) -> None:
    """Start ``session``'s transaction as a read that needs no snapshot across its statements.

    On PostgreSQL (any database but SQLite) its statements run in autocommit mode: each sees
    what was committed before it, exactly as each statement of a ``READ COMMITTED`` transaction
    (PostgreSQL's default) does, without the BEGIN and ROLLBACK round trips. It also keeps
    psycopg's prepared statements: psycopg drops them all at every ROLLBACK (``DEALLOCATE ALL``),
    so reads that end in a rollback kept the hot statements from ever being prepared. SQLite
    reads stay a (deferred) transaction: one snapshot, no round trips to save. Must be called
    before the transaction's first statement; end the read with ``session.rollback()`` as usual.
    """
    bind = session.get_bind()
    if not isinstance(bind, Engine) or bind.dialect.name == "sqlite":
        return
    conn = session.connection(execution_options={"isolation_level": "AUTOCOMMIT"})
    if conn.get_execution_options().get("isolation_level") != "AUTOCOMMIT":
        raise RuntimeError("begin_read() must come before the transaction's first statement")


class _WriteLock:
    """Serialises the writers of one SQLite database: this process's threads (a lock) and every
    process using the file (``flock`` on ``<database>-writelock``, e.g. the workers of
    ``throwlab serve --workers 2``). Both hand over the moment a writer ends; SQLite's own busy
    handler, which they spare, polls with sleeps of up to 100 ms (what that cost is in
    ``docs/server-measurements.md``)."""

    def __init__(self, path: str | None) -> None:
        self._thread = threading.Lock()
        self._path = path
        # Opened at the first write, not here: an engine on a database whose folder is missing
        # must still be made, so that using it reports the database error (e.g. /api/health 503).
        self.fd: int | None = None

    def acquire(self) -> None:
        self._thread.acquire()
        if self._path is None:
            return
        try:
            if self.fd is None:
                self.fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except BaseException:
            self._thread.release()
            raise

    def release(self) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
        self._thread.release()

    def close(self) -> None:
        """Close the lock file (when the engine is garbage-collected)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


_WRITE_LOCKS: weakref.WeakKeyDictionary[Engine, _WriteLock] = weakref.WeakKeyDictionary()
_LOCK_KEY = "throwlab_write_lock"


def _release(session: Session) -> None:
    lock = session.info.pop(_LOCK_KEY, None)
    if lock is not None:
        lock.release()


@event.listens_for(Session, "after_transaction_end")
def _after_transaction_end(session: Session, transaction: SessionTransaction) -> None:
    if transaction.parent is None:
        _release(session)


@contextmanager
def write_connection(engine: Engine) -> Iterator[Connection]:
    """A connection in a write transaction (as :func:`begin_write`: on SQLite the write lock
    first, then ``BEGIN IMMEDIATE``), committed on success, rolled back on an error."""
    lock = _WRITE_LOCKS.get(engine)
    if lock is not None:
        lock.acquire()
    try:
        with engine.connect() as conn:
            conn = conn.execution_options(**{_WRITE_OPTION: True})
            with conn.begin():
                yield conn
    finally:
        if lock is not None:
            lock.release()


@contextmanager
def write_transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session whose transaction is a write transaction, committed on success."""
    with factory() as session, session.begin():
        begin_write(session)
        yield session
