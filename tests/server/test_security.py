"""No one in: token entropy, cross-participant access, experimenter routes, cookies, body
limits, and secrets in logs.

In-process tests (scripted engine, SQLite and PostgreSQL) check how tokens are made, that every
participant route refuses another participant's throws and recordings without leaking or
changing anything, and that every route of the app is either public on purpose, a participant's
(its token in the path) or the experimenter's. Live tests (a real ``throwlab serve`` on a
loopback port, the real engine) check over real HTTP: the experimenter routes refuse requests
without the token and with a participant's, the dashboard cookie's flags, the body size limits
(also for chunked bodies), and that the server's whole log holds none of the secrets it handled:
the experimenter token, participant tokens (which are in page and API paths), external
participant ids, and the database password.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import re
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr
from sqlalchemy import select
from sqlalchemy.engine import make_url

from server.app import create_app
from server.core.db import make_engine, make_sessionmaker
from server.core.http import redact
from server.core.models import Event, Participant, Run, Throw
from server.core.settings import Settings
from server.core.studyconfig import default_config_toml, rater_factory
from server.experimenter import auth
from server.loadtest.bots import run_bots
from server.participants import protocol
from tests.utils.live import ADMIN_TOKEN, BEARER, LiveServer
from tests.utils.server import ScriptedEngine, join, non_ending, rate, routes, show, to_rating

URLSAFE = re.compile(r"^[A-Za-z0-9_-]+$")

PUBLIC = {
    ("GET", "/"),
    ("GET", "/join/{slug}"),
    ("POST", "/join/{slug}"),
    ("GET", "/api/studies/{slug}"),
    ("POST", "/api/studies/{slug}/participants"),
    ("GET", "/api/health"),
    ("GET", "/openapi.json"),
    ("GET", "/docs"),
    ("GET", "/viser/"),  # the 3D viewer's client (with the standby gate), no data of its own
    ("GET", "/admin"),  # redirects to /admin/
    ("GET", "/admin/login"),
    ("POST", "/admin/login"),
    ("POST", "/admin/logout"),
}
"""Routes anyone may call: joining a study, its public description, health, the API document,
the dashboard's log-in form. Everything else needs a participant token or the experimenter's."""


# ------------------------------------------------------------------------------ tokens


def test_participant_tokens_carry_256_random_bits(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Tokens come from ``secrets.token_urlsafe(32)``: 32 bytes of the OS CSPRNG, 43 characters."""
    calls: list[int] = []
    real = secrets.token_urlsafe

    def recording(nbytes: int | None = None) -> str:
        calls.append(-1 if nbytes is None else nbytes)
        return real(nbytes)

    monkeypatch.setattr(protocol.secrets, "token_urlsafe", recording)
    tokens = [join(client) for _ in range(128)]
    assert calls == [32] * 128  # one 32-byte (256-bit) draw from `secrets` per participant
    assert len(set(tokens)) == 128
    ones = [0] * 256
    for token in tokens:
        assert len(token) == 43 and URLSAFE.match(token), token
        raw = base64.urlsafe_b64decode(token + "=")
        assert len(raw) == 32
        bits = int.from_bytes(raw, "big")
        for i in range(256):
            ones[i] += bits >> i & 1
    # every one of the 256 bits varies like a fair coin (64 ± 40: 7 standard deviations)
    assert all(24 <= n <= 104 for n in ones), ones


def test_the_generated_experimenter_token_carries_256_random_bits(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int | None] = []
    real = secrets.token_urlsafe
    monkeypatch.setattr(auth.secrets, "token_urlsafe",
                        lambda n=None: calls.append(n) or real(n))
    out = io.StringIO()
    a = auth.load_or_create(Settings(data_dir=tmp_path, database_url="sqlite://"), out=out)
    printed = re.findall(r"^\s+([A-Za-z0-9_-]{43})$", out.getvalue(), re.M)
    assert calls == [32] and len(printed) == 1 and a.check_token(printed[0])
    assert printed[0] not in (tmp_path / auth.TOKEN_HASH_FILE).read_text()


# ----------------------------------------------------------------- cross-participant


@pytest.fixture
def two(client: TestClient, settings: Settings) -> Iterator[dict[str, Any]]:
    """Participants A and B, each in a run with rated throws and a shown current one."""
    out: dict[str, Any] = {}
    for name in ("A", "B"):
        token = join(client, external_id=f"participant-{name}")
        state = to_rating(client, token)
        for _ in range(2):
            state = rate(client, token, state, non_ending(state))
        state = show(client, token, state)
        out[name] = {"token": token, "state": state}
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        for name in ("A", "B"):
            pid = s.scalars(select(Participant.id).where(
                Participant.token == out[name]["token"])).one()
            out[name]["id"] = pid
            out[name]["throws"] = list(s.scalars(
                select(Throw.id).join(Run, Throw.run_id == Run.id)
                .where(Run.participant_id == pid)))
    engine.dispose()
    yield out


def _snapshot(settings: Settings, participant_id: int) -> Any:
    engine = make_engine(settings.database_url)
    with make_sessionmaker(engine)() as s:
        throws = [(t.id, t.shown_at, t.replays, t.rated_at, t.label) for t in s.scalars(
            select(Throw).join(Run, Throw.run_id == Run.id)
            .where(Run.participant_id == participant_id).order_by(Throw.id))]
        events = [(e.id, e.kind) for e in s.scalars(
            select(Event).where(Event.participant_id == participant_id).order_by(Event.id))]
    engine.dispose()
    return throws, events


def test_a_token_reaches_only_its_own_participants_throws_and_recordings(
    client: TestClient, settings: Settings, two: dict[str, Any]
) -> None:
    a, b = two["A"], two["B"]
    before_b = _snapshot(settings, b["id"])
    throw_routes = [(m, p) for m, p in routes(client.app)
                    if "{token}" in p and "{throw_id}" in p]
    assert {p.rsplit("/", 1)[1] for _, p in throw_routes} >= {
        "shown", "replayed", "rating", "recording"}
    secrets_of_b = [b["token"], json.dumps(b["state"]["throw"]["landing"])[1:-1]]
    tried = 0
    for method, template in throw_routes:
        for tid in b["throws"]:  # B's current throw and B's rated ones, with A's token
            path = template.replace("{token}", a["token"]).replace("{throw_id}", str(tid))
            body = {"label": "3"} if path.endswith("/rating") else None
            r = client.request(method, path, json=body)
            assert r.status_code in (404, 409), (method, path, r.status_code, r.text)
            assert set(r.json()) == {"detail"}, r.text  # an error message, never data
            assert not any(x in r.text for x in secrets_of_b)
            tried += 1
    assert tried >= 4 * len(b["throws"])
    # B's recording URL with A's token: 404; with B's token it is B's
    url_b = b["state"]["throw"]["recording_url"]
    assert client.get(url_b.replace(b["token"], a["token"])).status_code == 404
    assert client.get(url_b).status_code == 200
    # A's own state mentions nothing of B's
    state_a = client.get(f"/api/participants/{a['token']}").text
    assert b["token"] not in state_a and f'"id":{b["state"]["throw"]["id"]},' not in state_a
    # and none of that touched B: no throw shown, replayed or rated, no event logged
    assert _snapshot(settings, b["id"]) == before_b


def test_every_route_is_public_a_participants_or_the_experimenters(client: TestClient) -> None:
    """A new route must be put in one of four groups on purpose (this test lists it)."""
    unclassified = []
    for method, path in routes(client.app):
        participant = "{token}" in path
        experimenter = path.startswith("/api/admin/") or path.startswith("/admin/")
        robot = path.startswith("/api/robot/")
        if (method, path) in PUBLIC:
            continue
        if robot:  # the robot bridge's: test_robot_api.py (this app has no robot token: 503)
            probe = path.replace("{throw_id}", "1")
            r = client.request(method, probe, json={"lease": "x"} if method == "POST" else None)
            assert r.status_code == 503, (method, path, r.status_code)
            continue
        if participant:
            # an unknown token is refused before anything is read
            probe = path.replace("{token}", secrets.token_urlsafe(32)).replace("{throw_id}", "1")
            body = {"label": "3"} if "rating" in path else {"kind": "blur"} \
                if "page-events" in path else None
            r = client.request(method, probe, json=body)
            assert r.status_code == 404, (method, path, r.status_code)
        elif experimenter:
            continue  # test_admin_routes.py and the live test below: 401 without the token
        else:
            unclassified.append((method, path))
    assert not unclassified, f"routes neither public, participant, experimenter nor robot: " \
                             f"{unclassified}"


def test_participant_page_sends_no_referrer(client: TestClient) -> None:
    """The page's URL holds the token: it must not travel in a Referer header to anyone."""
    token = join(client)
    r = client.get(f"/p/{token}")
    assert r.status_code == 200
    assert r.headers["referrer-policy"] == "no-referrer"
    assert "no-store" in r.headers["cache-control"]


def test_redaction_of_log_lines() -> None:
    token = secrets.token_urlsafe(32)
    line = (f'127.0.0.1:5 - "GET /api/participants/{token}/throws/7/recording HTTP/1.1" 200 '
            f'"GET /p/{token}" "/join/demo?PROLIFIC_PID=5f1d9a&x=1"')
    out = redact(line)
    assert token not in out and "5f1d9a" not in out
    assert "/api/participants/<token>/throws/7/recording" in out and "/p/<token>" in out
    assert "/join/demo?PROLIFIC_PID=<redacted>&x=<redacted>" in out


# -------------------------------------------------------------------- live server


@pytest.fixture
def live(database_url: str, data_dir: Path) -> Iterator[LiveServer]:
    from tests.utils.server import prepare

    prepare(database_url, data_dir)
    with LiveServer(data_dir, database_url) as server:
        yield server


def _refused(r: httpx.Response, template: str) -> bool:
    """Refused without the experimenter's token: 401 from the API, a dashboard page's redirect
    to the log-in form."""
    if template.startswith("/api/"):
        return r.status_code == 401
    return r.status_code == 303 and r.headers["location"].startswith("/admin/login?next=")


def check_experimenter_routes_cookie_and_body_limits(live: LiveServer) -> None:
    app = create_app(Settings(data_dir=live.data_dir / "doc", database_url="sqlite://",
                              admin_token=SecretStr(ADMIN_TOKEN)),
                     engine_factory=ScriptedEngine)  # for its route list only
    with httpx.Client(base_url=live.url, timeout=30) as c:
        token = c.post("/api/studies/demo/participants", json={}).json()["token"]
        # every experimenter route refuses no token and a participant's token, over real HTTP
        admin = [(m, p) for m, p in routes(app)
                 if (p.startswith("/api/admin/") or p.startswith("/admin/"))
                 and (m, p) not in PUBLIC]
        assert len(admin) >= 14
        for method, template in admin:
            path = re.sub(r"\{[^}]+\}", "1", template)
            for headers in ({}, {"Authorization": f"Bearer {token}"}):
                r = c.request(method, path, headers=headers, follow_redirects=False)
                assert _refused(r, template), (method, path, headers, r.status_code)
            c.cookies.set(auth.COOKIE_NAME, token)
            assert _refused(c.request(method, path, follow_redirects=False), template)
            c.cookies.clear()

        # the dashboard's session cookie: HttpOnly, SameSite=Strict, Secure behind https
        r = c.post("/admin/login", data={"token": ADMIN_TOKEN, "next": "/admin/"},
                   follow_redirects=False)
        assert r.status_code == 303
        cookie = r.headers["set-cookie"]
        flags = {f.strip().split("=")[0].lower() for f in cookie.split(";")[1:]}
        assert {"httponly", "path", "max-age"} <= flags and "secure" not in flags
        assert re.search(r"(?i);\s*samesite=strict", cookie)
        r = c.post("/admin/login", data={"token": ADMIN_TOKEN},
                   headers={"X-Forwarded-Proto": "https"}, follow_redirects=False)
        assert re.search(r"(?i);\s*secure", r.headers["set-cookie"])  # proxy said https
        assert c.post("/admin/login", data={"token": token}).status_code == 401

        # body size limits: 64 KiB for JSON, also when the body comes chunked
        big = json.dumps({"answers": {"comments": "x" * 70_000}}).encode()
        r = c.post(f"/api/participants/{token}/next", content=big,
                   headers={"content-type": "application/json"})
        assert r.status_code == 413 and "larger than 65536" in r.json()["detail"]

        def chunks() -> Iterator[bytes]:
            for i in range(0, len(big), 8192):
                yield big[i:i + 8192]

        r = c.post(f"/api/participants/{token}/next", content=chunks(),
                   headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["detail"].startswith("request body larger")
        r = c.post("/admin/login", content=b"token=" + b"x" * 70_000,
                   headers={"content-type": "application/x-www-form-urlencoded"})
        assert r.status_code == 413
        # ... and a larger one for configuration uploads: a 60,000-character configuration
        # with non-ASCII comments is ~90 KB of JSON and is accepted
        padding = "\n".join("# Kommentar über Würfe — " + "é" * 40 for _ in range(800))
        toml = default_config_toml() + "\n" + padding + "\n"
        assert len(toml) <= 60_000
        body = json.dumps({"config_toml": toml, "slug": "big-config"}, ensure_ascii=False)
        assert len(body.encode()) > 80_000  # > the 64 KiB limit of other bodies
        r = c.post("/api/admin/studies", content=body.encode(),
                   headers={**BEARER, "content-type": "application/json"})
        assert r.status_code == 201, r.text[:300]
        huge = json.dumps({"config_toml": "#" * 600_000}).encode()
        r = c.post("/api/admin/studies", content=huge,
                   headers={**BEARER, "content-type": "application/json"})
        assert r.status_code == 413 and "524288" in r.json()["detail"]


def test_live_server_refuses_and_limits_and_its_log_holds_no_secrets(
    live: LiveServer, database_url: str
) -> None:
    """One live server: experimenter routes, cookie, body limits, then the log of all that."""
    check_experimenter_routes_cookie_and_body_limits(live)
    pid = "PROLIFIC-5f1d9a0c7e"
    with httpx.Client(base_url=live.url, timeout=30) as c:
        assert c.get(f"/join/demo?PROLIFIC_PID={pid}").status_code == 200  # the page
        r = c.post(f"/join/demo?PROLIFIC_PID={pid}", follow_redirects=False)  # what it posts
        assert r.status_code == 303
        token = r.headers["location"].rsplit("/", 1)[1]
        assert c.get(f"/p/{token}").status_code == 200
        assert c.get(f"/p/{token}x").status_code == 404
        base = f"/api/participants/{token}"
        c.post(f"{base}/consent")
        state = c.post(f"{base}/next", json={"from_phase": "instructions"}).json()
        tid = state["throw"]["id"]
        assert c.get(state["throw"]["recording_url"]).status_code == 200
        c.post(f"{base}/throws/{tid}/shown")
        label = "short" if state["condition"] == "signed" else "3"
        assert c.post(f"{base}/throws/{tid}/rating", json={"label": label}).status_code == 200
        assert c.post(f"{base}/throws/{tid}/rating", json={"label": "bad"}).status_code == 422
        assert c.get("/api/admin/studies", headers=BEARER).status_code == 200
        assert c.post("/admin/login", data={"token": ADMIN_TOKEN}).status_code in (200, 303)
        assert c.post("/admin/login", data={"token": token}).status_code == 401
        c.cookies.clear()  # a token in a query string is no credential, and is not logged
        assert c.get(f"/api/admin/studies?token={ADMIN_TOKEN}").status_code == 401
    report = asyncio.run(run_bots(live.url, "demo", 2, 0.0, rater_factory(None), seed=3,
                                  duration=4.0))
    assert not report.errors and report.latencies_ms
    bot_tokens = [r.token for r in report.results if r.token]
    live.stop()  # flush everything the server printed

    log = live.log()
    assert "GET /p/<token> HTTP/1.1" in log and "/api/participants/<token>/throws/" in log
    assert "/join/demo?PROLIFIC_PID=<redacted>" in log
    for secret in [ADMIN_TOKEN, token, pid, *bot_tokens]:
        assert secret not in log, secret
    password = make_url(database_url).password
    if password:  # the database URL is printed with its password hidden
        assert f":{password}@" not in log
    assert "Traceback" not in log
