"""Rate limits: enrolment per client address and per study, wrong experimenter tokens per client
address with a growing wait, each a JSON 429 with ``Retry-After`` and one log line without
tokens; the client address from a trusted proxy's ``X-Forwarded-For`` only; all of it off with
``THROWLAB_RATE_LIMITS=false``.

In-process (scripted engine, SQLite and PostgreSQL), each with the counts in the process's memory
and in the database (``THROWLAB_RATE_LIMIT_STORAGE``; two apps sharing the database count
together: ``test_shared_limits``). The wait after wrong tokens runs on a fake clock, so the
doubling is checked to the second without sleeping.
"""

from __future__ import annotations

import logging
import secrets
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr, ValidationError

from server.app import create_app
from server.core.ratelimit import RateLimits
from server.core.settings import Settings
from server.core.shared_limits import database_rate_limits
from server.experimenter import auth
from tests.utils.live import ADMIN_TOKEN, BEARER
from tests.utils.server import ScriptedEngine


class Clock:
    """A monotonic clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def make_client(settings: Settings, clock: Clock | None = None, **overrides: Any) -> TestClient:
    settings = settings.model_copy(update={"admin_token": SecretStr(ADMIN_TOKEN), **overrides})
    app = create_app(settings, engine_factory=ScriptedEngine)
    if clock is not None:
        app.state.rate_limits = (
            database_rate_limits(settings, app.state.sessionmaker.kw["bind"], clock)
            if settings.rate_limit_storage == "database" else RateLimits(settings, clock=clock))
    return TestClient(app)


@pytest.fixture(params=["memory", "database"])
def settings(settings: Settings, request: pytest.FixtureRequest) -> Settings:
    """The settings of conftest, with the rate limits counted in memory or in the database."""
    return settings.model_copy(update={"rate_limit_storage": request.param})


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def tight(settings: Settings) -> Iterator[TestClient]:
    """Enrolment limited to 5 per address and 8 per study per hour; the test client is a
    trusted proxy (so ``X-Forwarded-For`` names the client)."""
    with make_client(settings, enrol_limit_per_address="5/hour", enrol_limit_per_study="8/hour",
                     trusted_proxies="testclient") as c:
        yield c


def enrol(client: TestClient, address: str | None = None, *, page: bool = False) -> Any:
    headers = {"X-Forwarded-For": address} if address else {}
    if page:  # the join link's form
        return client.post("/join/demo", headers=headers, follow_redirects=False)
    return client.post("/api/studies/demo/participants", headers=headers)


def assert_429(r: Any, most: int) -> int:
    assert r.status_code == 429, (r.status_code, r.text)
    assert r.headers["content-type"] == "application/json"
    assert set(r.json()) == {"detail"} and "too many" in r.json()["detail"]
    retry = int(r.headers["retry-after"])
    assert 1 <= retry <= most
    return retry


def test_a_burst_of_enrolments_from_one_address_is_refused_with_retry_after(
    tight: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, "server.core.ratelimit")
    # the API and the join link's form count together: 5 per address
    answers = [enrol(tight, "198.51.100.7", page=i % 2 == 1).status_code for i in range(5)]
    assert answers == [201, 303, 201, 303, 201]
    for page in (False, True, False):
        r = enrol(tight, "198.51.100.7", page=page)
        assert_429(r, 3600)
        assert "network address" in r.json()["detail"]
    # another address still enrols, until the study's window (8 per hour) is full
    assert [enrol(tight, "198.51.100.8").status_code for _ in range(3)] == [201] * 3
    r = enrol(tight, "203.0.113.9")
    assert_429(r, 3600)
    assert "study 'demo'" in r.json()["detail"]
    # refused enrolments made no participant
    studies = tight.get("/api/admin/studies", headers=BEARER).json()
    assert next(s for s in studies if s["slug"] == "demo")["participants"] == 8
    hits = [r.getMessage() for r in caplog.records if "rate limit" in r.getMessage()]
    assert len(hits) == 4
    assert sum("198.51.100.7" in h for h in hits) == 3 and "203.0.113.9" in hits[-1]


def test_x_forwarded_for_counts_only_from_a_trusted_proxy(settings: Settings) -> None:
    """From a peer that is not a trusted proxy, ``X-Forwarded-For`` is ignored: a client cannot
    escape its limit by inventing addresses."""
    with make_client(settings, enrol_limit_per_address="3/hour") as c:  # trusts 127.0.0.1
        codes = [enrol(c, f"192.0.2.{i}").status_code for i in range(1, 6)]
    assert codes == [201, 201, 201, 429, 429]
    with make_client(settings, enrol_limit_per_address="3/hour", trusted_proxies="") as c:
        r = c.post("/admin/login", data={"token": ADMIN_TOKEN},
                   headers={"X-Forwarded-Proto": "https"}, follow_redirects=False)
        assert r.status_code == 303 and "secure" not in r.headers["set-cookie"].lower()
    with make_client(settings, enrol_limit_per_address="3/hour",
                     trusted_proxies="10.0.0.0/8, testclient") as c:
        codes = [enrol(c, f"192.0.2.{i}").status_code for i in range(1, 6)]
        assert codes == [201] * 5  # five clients behind the proxy
        # the client is the right-most address the proxies did not add
        codes = [enrol(c, f"192.0.2.99, 10.1.2.{i}").status_code for i in range(4)]
        assert codes == [201, 201, 201, 429]


def test_wrong_tokens_wait_longer_and_longer(settings: Settings, clock: Clock,
                                             caplog: pytest.LogCaptureFixture) -> None:
    """5 distinct wrong tokens are free; then each costs a wait that doubles (1, 2, 4 ... 300 s);
    while waiting even the right token is refused; a cookie session is never held up."""
    caplog.set_level(logging.WARNING, "server.core.ratelimit")
    with make_client(settings, clock) as c:
        r = c.post("/admin/login", data={"token": ADMIN_TOKEN}, follow_redirects=False)
        session = r.cookies[auth.COOKIE_NAME]
        c.cookies.clear()
        wrong = [secrets.token_urlsafe(16) for _ in range(20)]

        def bearer(token: str) -> Any:
            return c.get("/api/admin/studies", headers={"Authorization": f"Bearer {token}"})

        assert [bearer(t).status_code for t in wrong[:5]] == [401] * 5
        assert bearer(wrong[0]).status_code == 401  # the same wrong token again costs nothing
        waits = []
        for token in wrong[5:16]:
            assert bearer(token).status_code == 401  # noted; now the address waits
            retry = assert_429(bearer(token), 300)
            assert_429(bearer(ADMIN_TOKEN), 300)  # no oracle while waiting
            # the dashboard session still works, and the log-in form waits as well
            c.cookies.set(auth.COOKIE_NAME, session)
            assert c.get("/api/admin/studies").status_code == 200
            c.cookies.clear()
            assert_429(c.post("/admin/login", data={"token": ADMIN_TOKEN}), 300)
            waits.append(retry)
            clock.now += retry
        assert waits == [1, 2, 4, 8, 16, 32, 64, 128, 256, 300, 300]
        # the right token, once the wait is over, forgets the failures
        assert bearer(ADMIN_TOKEN).status_code == 200
        assert [bearer(t).status_code for t in wrong[16:]] == [401] * 4
    hits = [r.getMessage() for r in caplog.records if "rate limit" in r.getMessage()]
    assert len(hits) >= 11 and all("testclient" in h for h in hits)
    assert not any(t in h for h in hits for t in [ADMIN_TOKEN, *wrong, session])


def test_the_login_form_counts_wrong_tokens_too(settings: Settings, clock: Clock) -> None:
    with make_client(settings, clock, token_failures_free=2, token_failure_delay_s=5.0) as c:
        for _ in range(3):
            r = c.post("/admin/login", data={"token": secrets.token_urlsafe(16)})
            assert r.status_code == 401 and "not the experimenter token" in r.text
        assert assert_429(c.post("/admin/login", data={"token": "x" * 20}), 5) == 5
        assert assert_429(c.get("/api/admin/session", headers=BEARER), 5) == 5
        assert c.get("/api/admin/session").status_code == 401  # no token: nothing to wait for


def test_everything_is_off_with_rate_limits_false(settings: Settings) -> None:
    with make_client(settings, rate_limits=False, enrol_limit_per_address="2/hour",
                     enrol_limit_per_study="2/hour", token_failures_free=0) as c:
        assert [enrol(c).status_code for _ in range(12)] == [201] * 12
        codes = [c.get("/api/admin/session",
                       headers={"Authorization": f"Bearer {secrets.token_urlsafe(16)}"}
                       ).status_code for _ in range(12)]
        assert codes == [401] * 12


def test_the_defaults_and_their_validation(tmp_path: Any) -> None:
    s = Settings(data_dir=tmp_path, database_url="sqlite://")
    assert s.rate_limits is True and s.trusted_proxies == "127.0.0.1"
    assert (s.enrol_limit_per_address, s.enrol_limit_per_study) == ("200/hour", "1000/hour")
    assert (s.token_failures_free, s.token_failure_delay_s, s.token_failure_max_delay_s) == (
        5, 1.0, 300.0)
    with pytest.raises(ValidationError, match="is not a rate such as"):
        Settings(data_dir=tmp_path, enrol_limit_per_address="lots")


def test_the_openapi_document_declares_the_429s(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    enrol_429 = paths["/api/studies/{slug}/participants"]["post"]["responses"]["429"]
    assert "Retry-After" in enrol_429["headers"]
    admin_ops = [op for p, ops in paths.items() if p.startswith("/api/admin/")
                 for op in ops.values()]
    assert admin_ops and all("429" in op["responses"] for op in admin_ops)


def test_only_addresses_done_waiting_and_quiet_for_an_hour_are_forgotten(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Beyond the tracked addresses' cap, an address is forgotten only when its wait is over
    *and* its last wrong token is more than an hour (3600 s) old: one still waiting, or one seen
    recently, keeps its count."""
    from server.core import ratelimit

    assert (ratelimit.FORGET_FAILURES_AFTER_S, ratelimit.MAX_TRACKED_ADDRESSES) == (3600.0, 10_000)
    monkeypatch.setattr(ratelimit, "MAX_TRACKED_ADDRESSES", 3)
    clock = Clock()
    clock.now = 0.0
    failures = ratelimit.TokenFailures(free=0, delay_s=1.0, max_delay_s=100_000.0, clock=clock)
    assert failures.failed("quiet", "q1") == 1.0  # waits until 1, last seen at 0
    for i in range(13):  # 1, 2, 4, … 4096 s: waits until 4096, last seen at 0
        failures.failed("waiting", f"w{i}")
    assert failures.wait("waiting") == 4096.0
    clock.now = 1.0
    failures.failed("edge", "e1")  # last seen at 1: exactly 3600 s old at 3601
    clock.now = 3000.0
    assert failures.failed("recent", "r1") == 1.0  # waits until 3001, last seen at 3000
    clock.now = 3601.0
    assert failures.failed("new", "n1") == 1.0  # 4 tracked > 3: the forgettable go first
    assert set(failures._by_address) == {"waiting", "edge", "recent", "new"}
    assert failures.wait("waiting") == 4096.0 - 3601.0
    # the forgotten address starts again at its first wrong token, the others count on
    assert failures.failed("quiet", "q2") == 1.0
    assert failures.failed("recent", "r2") == 2.0
    assert failures.failed("edge", "e2") == 2.0
