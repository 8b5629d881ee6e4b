"""Rate limits counted in the database (``THROWLAB_RATE_LIMIT_STORAGE=database``): every worker
and every host behind one database enforces the same limits (:mod:`server.core.ratelimit`).

- The enrolment windows go through the `limits` package's moving-window strategy, on a
  :class:`DatabaseStorage` (a `limits` storage: one ``rate_limit_hits`` row per counted request,
  pruned as its window passes).
- The wrong experimenter tokens per client address: :class:`DatabaseTokenFailures`, one
  ``token_failures`` row per address (the digests of its distinct wrong tokens, its count, its
  wait), the same rules as :class:`server.core.ratelimit.TokenFailures`.

Times are Unix time (every host's clock: keep them in sync, as NTP does), not a process's
monotonic clock. Each check is one short write transaction; the enrolment check (both windows
tested, then both hit) is one transaction under a lock every host takes
(:meth:`DatabaseStorage.atomic`: PostgreSQL's ``pg_advisory_xact_lock``, SQLite's write lock).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from limits.storage import MovingWindowSupport, Storage
from sqlalchemy import Connection, Engine, delete, func, insert, select, text, update

from server.core.db import write_connection
from server.core.models import Base
from server.core.ratelimit import (
    FORGET_FAILURES_AFTER_S,
    MAX_TRACKED_ADDRESSES,
    RateLimits,
    _Failures,
    token_digest,
)
from server.core.settings import Settings

_HITS = Base.metadata.tables["rate_limit_hits"]
_FAILURES = Base.metadata.tables["token_failures"]

LOCK_KEY = 0x7468726F776C6162  # "throwlab": the advisory lock of the rate limits' checks
"""PostgreSQL advisory lock every host's rate-limit transaction takes first."""


class _Shared:
    """A write transaction of its own per call, or the one an :meth:`atomic` block holds."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._local = threading.local()

    @contextmanager
    def atomic(self) -> Iterator[Connection]:
        """One write transaction under the rate limits' lock; the calls inside it use it."""
        held: Connection | None = getattr(self._local, "conn", None)
        if held is not None:
            yield held
            return
        with write_connection(self.engine) as conn:
            if conn.dialect.name == "postgresql":
                conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": LOCK_KEY})
            self._local.conn = conn
            try:
                yield conn
            finally:
                self._local.conn = None


class DatabaseStorage(Storage, MovingWindowSupport, _Shared):
    """A `limits` storage of moving windows in the ``rate_limit_hits`` table."""

    STORAGE_SCHEME = ["throwlab-database"]

    def __init__(self, engine: Engine, clock: Callable[[], float] = time.time) -> None:
        Storage.__init__(self)
        _Shared.__init__(self, engine)
        self.clock = clock

    @property
    def base_exceptions(self) -> type[Exception] | tuple[type[Exception], ...]:
        return Exception

    def acquire_entry(self, key: str, limit: int, expiry: int, amount: int = 1) -> bool:
        if amount > limit:
            return False
        with self.atomic() as conn:
            now = self.clock()
            conn.execute(delete(_HITS).where(_HITS.c.key == key, _HITS.c.at < now - expiry))
            n = conn.scalar(select(func.count()).select_from(_HITS).where(
                _HITS.c.key == key, _HITS.c.at >= now - expiry)) or 0
            if n + amount > limit:
                return False
            conn.execute(insert(_HITS), [{"key": key, "at": now}] * amount)
            return True

    def get_moving_window(self, key: str, limit: int, expiry: int) -> tuple[float, int]:
        with self.atomic() as conn:
            now = self.clock()
            oldest, n = conn.execute(select(func.min(_HITS.c.at), func.count()).where(
                _HITS.c.key == key, _HITS.c.at >= now - expiry)).one()
            return (float(oldest), int(n)) if n else (now, 0)

    # the counter interface of a `limits` storage (the moving window does not use it)
    def incr(self, key: str, expiry: int, amount: int = 1) -> int:  # pragma: no cover
        raise NotImplementedError("DatabaseStorage keeps moving windows only")

    def get(self, key: str) -> int:
        with self.atomic() as conn:
            return int(conn.scalar(select(func.count()).select_from(_HITS)
                                   .where(_HITS.c.key == key)) or 0)

    def get_expiry(self, key: str) -> float:
        with self.atomic() as conn:
            last = conn.scalar(select(func.max(_HITS.c.at)).where(_HITS.c.key == key))
        return float(last) if last is not None else self.clock()

    def check(self) -> bool:
        with self.engine.connect() as conn:
            conn.execute(select(1))
        return True

    def reset(self) -> int | None:
        with self.atomic() as conn:
            return int(conn.execute(delete(_HITS)).rowcount or 0)

    def clear(self, key: str) -> None:
        with self.atomic() as conn:
            conn.execute(delete(_HITS).where(_HITS.c.key == key))


class DatabaseTokenFailures(_Shared):
    """:class:`server.core.ratelimit.TokenFailures` in the ``token_failures`` table."""

    def __init__(self, engine: Engine, free: int, delay_s: float, max_delay_s: float,
                 clock: Callable[[], float] = time.time) -> None:
        super().__init__(engine)
        self.free = free
        self.delay_s = delay_s
        self.max_delay_s = max_delay_s
        self.clock = clock

    def wait(self, address: str) -> float:
        with self.engine.connect() as conn:
            until = conn.scalar(select(_FAILURES.c.wait_until)
                                .where(_FAILURES.c.address == address))
        return 0.0 if until is None else max(0.0, float(until) - self.clock())

    def failed(self, address: str, token: str) -> float:
        digest = token_digest(token)
        with self.atomic() as conn:
            now = self.clock()
            tracked = conn.scalar(select(func.count()).select_from(_FAILURES)) or 0
            if tracked > MAX_TRACKED_ADDRESSES:
                conn.execute(delete(_FAILURES).where(
                    _FAILURES.c.wait_until <= now,
                    _FAILURES.c.last < now - FORGET_FAILURES_AFTER_S))
            row = conn.execute(select(_FAILURES).where(_FAILURES.c.address == address)).first()
            failures = _Failures() if row is None else _Failures(
                count=row._mapping["count"], seen=set(row.seen), wait_until=row.wait_until,
                last=row.last)
            wait = failures.note(digest, now, self.free, self.delay_s, self.max_delay_s)
            values: dict[str, Any] = {"count": failures.count, "seen": sorted(failures.seen),
                                      "wait_until": failures.wait_until, "last": failures.last}
            if row is None:
                conn.execute(insert(_FAILURES), [{"address": address, **values}])
            else:
                conn.execute(update(_FAILURES).where(_FAILURES.c.address == address)
                             .values(**values))
            return wait

    def succeeded(self, address: str) -> None:
        with self.atomic() as conn:
            conn.execute(delete(_FAILURES).where(_FAILURES.c.address == address))


def database_rate_limits(settings: Settings, engine: Engine,
                         clock: Callable[[], float] = time.time) -> RateLimits:
    """The app's rate limits, counted in the database of ``engine``."""
    storage = DatabaseStorage(engine, clock)
    failures = DatabaseTokenFailures(engine, settings.token_failures_free,
                                     settings.token_failure_delay_s,
                                     settings.token_failure_max_delay_s, clock)
    return RateLimits(settings, storage=storage, atomic=storage.atomic, token_failures=failures)


__all__ = ["DatabaseStorage", "DatabaseTokenFailures", "database_rate_limits"]
