"""Rate limits of one server process: enrolments per client address and per study, and a
growing wait after wrong experimenter tokens from one client address.

Enrolment (``POST /api/studies/{slug}/participants``, ``POST /join/{slug}``) is counted in a
moving window (the `limits` package) twice: per client address and per study, each with its
``COUNT/PERIOD`` from the settings. A script can then neither fill the database nor skew a
study's counterbalancing faster than that, while a lab room behind one address stays far below
the per-address default.

Wrong experimenter tokens (a wrong ``Authorization: Bearer`` token, a wrong token in the log-in
form) are counted per client address, and only *distinct* wrong tokens: a client retrying the
same stale token learns nothing new, a guesser has to send a new one each time. The first
``token_failures_free`` are free; after each further one the address must wait, starting at
``token_failure_delay_s`` and doubling up to ``token_failure_max_delay_s``. While it waits,
every request of that address that presents a token is answered 429 before the token is
checked, so the wait cannot be used to test tokens. A dashboard session cookie (which only a
right token could make) is never held up, and a right token forgets the address's failures.

Every limit answers :class:`RateLimited` (a JSON 429 with ``Retry-After``) and logs one line
with the client address and what was limited, never a token.

By default the counts live in this process's memory. With ``--workers N`` each worker counts on
its own, so a client spread over the workers gets up to N times the limits; a restart forgets
them. With ``THROWLAB_RATE_LIMIT_STORAGE=database`` they live in the database
(:mod:`server.core.shared_limits`): every worker and every host behind the database counts
together, and a restart forgets nothing.
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Protocol

from limits import RateLimitItem, parse
from limits.storage import MemoryStorage, Storage
from limits.strategies import MovingWindowRateLimiter
from starlette.requests import HTTPConnection

from server.core.settings import Settings

log = logging.getLogger(__name__)

FORGET_FAILURES_AFTER_S = 3600.0
"""An address's wrong tokens are forgotten after this long without another one."""

MAX_TRACKED_ADDRESSES = 10_000
"""Beyond this many addresses with wrong tokens, the forgettable ones are dropped at once."""

MAX_REMEMBERED_TOKENS = 1000
"""Distinct wrong tokens remembered per address (beyond that every token counts as new)."""


class RateLimited(Exception):  # noqa: N818 - the name says what the client is told
    """A request refused by a rate limit: answered 429 with ``Retry-After: retry_after``."""

    def __init__(self, detail: str, retry_after: float) -> None:
        super().__init__(detail)
        self.detail = detail
        self.retry_after = max(1, math.ceil(retry_after))


def client_address(request: HTTPConnection) -> str:
    """The client's address: the peer's, or the trusted proxy's ``X-Forwarded-For`` client
    (uvicorn's ``ProxyHeadersMiddleware`` in :func:`server.app.create_app` sets it)."""
    return request.client.host if request.client is not None else "unknown"


@dataclass
class _Failures:
    count: int = 0
    seen: set[str] = field(default_factory=set)
    wait_until: float = 0.0
    last: float = 0.0

    def note(self, digest: str, now: float, free: int, delay_s: float,
             max_delay_s: float) -> float:
        """Count the wrong token of ``digest`` at ``now``; the wait the address now has."""
        self.last = now
        if digest in self.seen:
            return max(0.0, self.wait_until - now)
        if len(self.seen) < MAX_REMEMBERED_TOKENS:
            self.seen.add(digest)
        self.count += 1
        beyond = self.count - free
        if beyond <= 0:
            return 0.0
        delay = min(delay_s * 2.0 ** (beyond - 1), max_delay_s)
        self.wait_until = now + delay
        return delay

    def forgettable(self, now: float) -> bool:
        """Done waiting and quiet for :data:`FORGET_FAILURES_AFTER_S`."""
        return self.wait_until <= now and now - self.last > FORGET_FAILURES_AFTER_S


def token_digest(token: str) -> str:
    """What is remembered of a wrong token (never the token)."""
    return hashlib.sha256(token.encode("utf-8", "replace")).hexdigest()[:32]


class FailureCounter(Protocol):
    """Where the wrong tokens are counted: :class:`TokenFailures` (this process's memory) or
    :class:`server.core.shared_limits.DatabaseTokenFailures`."""

    def wait(self, address: str) -> float: ...
    def failed(self, address: str, token: str) -> float: ...
    def succeeded(self, address: str) -> None: ...


class TokenFailures:
    """Distinct wrong experimenter tokens per client address, and the wait they cost.

    ``clock`` is monotonic seconds (injectable for tests).
    """

    def __init__(self, free: int, delay_s: float, max_delay_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.free = free
        self.delay_s = delay_s
        self.max_delay_s = max_delay_s
        self.clock = clock
        self._by_address: dict[str, _Failures] = {}
        self._lock = threading.Lock()

    def wait(self, address: str) -> float:
        """Seconds the address must still wait before it may present a token (0: none)."""
        with self._lock:
            failures = self._by_address.get(address)
            return 0.0 if failures is None else max(0.0, failures.wait_until - self.clock())

    def failed(self, address: str, token: str) -> float:
        """Note a wrong ``token`` from ``address``; the wait it now has (0 while still free)."""
        digest = token_digest(token)
        now = self.clock()
        with self._lock:
            if len(self._by_address) > MAX_TRACKED_ADDRESSES:
                self._forget_old(now)
            failures = self._by_address.setdefault(address, _Failures())
            return failures.note(digest, now, self.free, self.delay_s, self.max_delay_s)

    def succeeded(self, address: str) -> None:
        """The address presented the right token: forget its wrong ones."""
        with self._lock:
            self._by_address.pop(address, None)

    def _forget_old(self, now: float) -> None:
        for address in [a for a, f in self._by_address.items() if f.forgettable(now)]:
            del self._by_address[address]


class RateLimits:
    """The rate limits of one app (``app.state.rate_limits``); all no-ops when switched off."""

    def __init__(self, settings: Settings,
                 clock: Callable[[], float] = time.monotonic, *,
                 storage: Storage | None = None,
                 atomic: Callable[[], AbstractContextManager[object]] | None = None,
                 token_failures: FailureCounter | None = None) -> None:
        """In this process's memory, or (``storage``, ``atomic``, ``token_failures``) shared:
        :func:`server.core.shared_limits.database_rate_limits`."""
        self.enabled = settings.rate_limits
        self.enrol_per_address: RateLimitItem = parse(settings.enrol_limit_per_address)
        self.enrol_per_study: RateLimitItem = parse(settings.enrol_limit_per_study)
        self._windows = MovingWindowRateLimiter(storage or MemoryStorage())
        # test-then-hit of both windows as one step (across hosts when shared)
        self._enrol_lock: Callable[[], AbstractContextManager[object]] = \
            atomic or _thread_lock(threading.Lock())
        self.token_failures: FailureCounter = token_failures or TokenFailures(
            settings.token_failures_free, settings.token_failure_delay_s,
            settings.token_failure_max_delay_s, clock)

    def check_enrolment(self, address: str, slug: str) -> None:
        """Count one enrolment into study ``slug`` from ``address``; raise
        :class:`RateLimited` if either window is full (then nothing is counted)."""
        if not self.enabled:
            return
        with self._enrol_lock():
            self._check_enrolment(address, slug)

    def _check_enrolment(self, address: str, slug: str) -> None:
        for item, keys, what in (
            (self.enrol_per_address, ("enrol-address", address),
             "too many enrolments from your network address"),
            (self.enrol_per_study, ("enrol-study", slug),
             f"too many enrolments into study {slug!r}"),
        ):
            if not self._windows.test(item, *keys):
                retry = self._windows.get_window_stats(item, *keys).reset_time - time.time()
                self._refuse(f"{what} (at most {item}); try again later", retry, address)
        self._windows.hit(self.enrol_per_address, "enrol-address", address)
        self._windows.hit(self.enrol_per_study, "enrol-study", slug)

    def check_token_wait(self, address: str) -> None:
        """Before a token is checked: raise :class:`RateLimited` while ``address`` waits."""
        if not self.enabled:
            return
        wait = self.token_failures.wait(address)
        if wait > 0:
            self._refuse("too many wrong experimenter tokens from your network address; "
                         "wait before trying again", wait, address)

    def token_failed(self, address: str, token: str) -> None:
        """Note a wrong experimenter token (it is answered 401 as before)."""
        if not self.enabled:
            return
        wait = self.token_failures.failed(address, token)
        if wait > 0:
            log.warning("rate limit: wrong experimenter tokens from %s; it waits %.0f s",
                        address, wait)

    def token_succeeded(self, address: str) -> None:
        """The right experimenter token: the address's wrong ones are forgotten."""
        if self.enabled:
            self.token_failures.succeeded(address)

    @staticmethod
    def _refuse(detail: str, retry_after: float, address: str) -> None:
        refused = RateLimited(detail, retry_after)
        log.warning("rate limit: refused a request from %s (%s; Retry-After %d s)",
                    address, detail, refused.retry_after)
        raise refused


def _thread_lock(lock: threading.Lock) -> Callable[[], AbstractContextManager[object]]:
    return lambda: lock


def get_rate_limits(request: HTTPConnection) -> RateLimits:
    """The app's :class:`RateLimits` (set by :func:`server.app.create_app`)."""
    limits: RateLimits = request.app.state.rate_limits
    return limits
