"""Experimenter access and API: the token (generated once, stored as a hash), the login cookie,
studies (create, validate like the CLI, open/close), live progress, one participant, replays."""

from __future__ import annotations

import io
import re
import stat
import threading
from pathlib import Path

import pytest
from pydantic import SecretStr

from server.core.settings import Settings
from server.experimenter import auth
from study.config import ConfigError, parse_config
from tests.utils.admin import (
    BEARER,
    TOKEN,
    admin_client,
    create_study,
    run_participant,
    small_config,
)

# ------------------------------------------------------------------------------ the token


def test_generated_token_is_printed_once_and_stored_only_as_a_hash(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url="sqlite://")
    out = io.StringIO()
    first = auth.load_or_create(settings, out=out)
    printed = out.getvalue()
    token = re.search(r"^\s{6}(\S{40,})$", printed, re.M)
    assert token is not None, printed
    token_value = token.group(1)
    assert first.source == "file" and first.check_token(token_value)
    stored = (tmp_path / auth.TOKEN_HASH_FILE).read_text()
    assert token_value not in stored and stored.strip() == auth.token_hash(token_value)
    assert stat.S_IMODE((tmp_path / auth.TOKEN_HASH_FILE).stat().st_mode) == 0o600
    # the next start reads the hash and prints nothing
    out2 = io.StringIO()
    second = auth.load_or_create(settings, out=out2)
    assert out2.getvalue() == "" and second.hash_hex == first.hash_hex
    assert second.check_token(token_value) and not second.check_token(token_value + "x")


def test_workers_starting_together_agree_on_one_token(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url="sqlite://")
    outs = [io.StringIO() for _ in range(8)]
    results: list[auth.AdminAuth] = []
    barrier = threading.Barrier(len(outs))

    def start(out: io.StringIO) -> None:
        barrier.wait()
        results.append(auth.load_or_create(settings, out=out))

    threads = [threading.Thread(target=start, args=(o,)) for o in outs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({r.hash_hex for r in results}) == 1
    assert sum(bool(o.getvalue()) for o in outs) == 1  # printed by exactly one


def test_env_token_is_used_and_never_stored(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, database_url="sqlite://",
                        admin_token=SecretStr(TOKEN))
    out = io.StringIO()
    a = auth.load_or_create(settings, out=out)
    assert a.source == "env" and a.check_token(TOKEN) and out.getvalue() == ""
    assert not (tmp_path / auth.TOKEN_HASH_FILE).exists()
    with pytest.raises(RuntimeError, match="at least"):
        auth.load_or_create(Settings(data_dir=tmp_path, database_url="sqlite://",
                                     admin_token=SecretStr("short")))


def test_sessions_are_signed_and_expire() -> None:
    a = auth.AdminAuth(hash_hex=auth.token_hash(TOKEN), source="env")
    other = auth.AdminAuth(hash_hex=auth.token_hash(TOKEN + "2"), source="env")
    value = a.new_session(now=1000.0)
    assert TOKEN not in value
    assert a.check_session(value, now=1001.0)
    assert not a.check_session(value, now=1000.0 + auth.SESSION_SECONDS + 1)
    assert not other.check_session(value, now=1001.0)  # a new token ends the old sessions
    head, mac = value.rsplit(".", 1)
    assert not a.check_session(f"{head}.{'0' * len(mac)}", now=1001.0)
    expires = int(value.split(".")[1])
    forged = value.replace(f".{expires}.", f".{expires + 10**6}.")
    assert not a.check_session(forged, now=1001.0)
    for junk in ("", "v1", "v1.x.y.z", TOKEN):
        assert not a.check_session(junk)


# ------------------------------------------------------------------------------ logging in


def test_login_sets_an_httponly_samesite_cookie(settings: Settings) -> None:
    with admin_client(settings) as c:
        page = c.get("/admin/login")
        assert page.status_code == 200 and 'name="token"' in page.text
        bad = c.post("/admin/login", data={"token": "wrong", "next": "/admin/"},
                     follow_redirects=False)
        assert bad.status_code == 401 and "not the experimenter token" in bad.text
        assert "set-cookie" not in bad.headers
        r = c.post("/admin/login", data={"token": TOKEN, "next": "/admin/studies/demo"},
                   follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/admin/studies/demo"
        cookie = r.headers["set-cookie"]
        assert cookie.startswith(f"{auth.COOKIE_NAME}=")
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie
        assert "Secure" not in cookie  # plain http here
        assert TOKEN not in cookie
        # the cookie opens the API and the pages
        assert c.get("/api/admin/studies").status_code == 200
        assert c.get("/admin/").status_code == 200
        out = c.post("/admin/logout", follow_redirects=False)
        assert out.status_code == 303
        c.cookies.clear()
        assert c.get("/api/admin/studies").status_code == 401


def test_cookie_is_secure_over_https(settings: Settings) -> None:
    with admin_client(settings, base_url="https://testserver") as c:
        r = c.post("/admin/login", data={"token": TOKEN}, follow_redirects=False)
        assert r.status_code == 303 and "Secure" in r.headers["set-cookie"]


@pytest.mark.parametrize("target", ["https://evil.example/", "//evil.example/admin",
                                    "/p/whatever", "/admin\\@evil", ""])
def test_login_never_redirects_off_the_dashboard(settings: Settings, target: str) -> None:
    with admin_client(settings) as c:
        r = c.post("/admin/login", data={"token": TOKEN, "next": target},
                   follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/admin/"


def test_cookie_requests_from_another_origin_cannot_change_anything(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.post("/admin/login", data={"token": TOKEN}, follow_redirects=False)
        r = c.patch("/api/admin/studies/demo", json={"is_open": False},
                    headers={"Origin": "https://evil.example"})
        assert r.status_code == 401
        assert c.get("/api/studies/demo").json()["is_open"] is True
        r = c.patch("/api/admin/studies/demo", json={"is_open": False},
                    headers={"Origin": "http://testserver"})
        assert r.status_code == 200 and r.json()["is_open"] is False


def test_refused_pages_send_the_browser_to_the_login_form_and_back(settings: Settings) -> None:
    """A page without the token redirects to the log-in form, which answers 200 (a 401 page
    would be an error in the browser's console) and then leads back to the page asked for."""
    with admin_client(settings) as c:
        r = c.get("/admin/studies/demo/results?config_version=1", follow_redirects=False)
        assert r.status_code == 303 and r.headers["cache-control"] == "no-store"
        assert r.headers["location"] == (
            "/admin/login?next=%2Fadmin%2Fstudies%2Fdemo%2Fresults%3Fconfig_version%3D1")
        assert "set-cookie" not in r.headers
        form = c.get(r.headers["location"])
        assert form.status_code == 200 and 'name="token"' in form.text
        assert 'value="/admin/studies/demo/results?config_version=1"' in form.text
        assert "frame-ancestors 'none'" in form.headers["content-security-policy"]
        assert "www-authenticate" not in form.headers
        logged_in = c.post("/admin/login", data={"token": TOKEN, "next": "/admin/studies/demo/"
                                                 "results?config_version=1"},
                           follow_redirects=False)
        assert logged_in.headers["location"] == "/admin/studies/demo/results?config_version=1"
        c.cookies.clear()
        ok = c.get("/admin/studies/demo/results", headers=BEARER)
        assert ok.status_code == 200 and 'data-page="results"' in ok.text
        assert "frame-ancestors 'none'" in ok.headers["content-security-policy"]


# ------------------------------------------------------------------------------ studies


def test_create_study_validates_with_the_cli_messages(settings: Settings) -> None:
    bad = small_config().replace("[targets]", "[targets]\ndiameter = -0.1", 1)
    with pytest.raises(ConfigError) as cli_error:
        parse_config(bad, "mine.toml")  # what `throwlab reproduce --config mine.toml` reports
    with admin_client(settings) as c:
        r = c.post("/api/admin/studies", headers=BEARER,
                   json={"config_toml": bad, "source": "mine.toml"})
        assert r.status_code == 422
        assert r.json()["detail"] == str(cli_error.value)
        assert "targets.diameter" in r.json()["detail"]
        r = c.post("/api/admin/studies", headers=BEARER,
                   json={"config_toml": "max_iterations = [", "source": "x.toml"})
        assert r.status_code == 422 and "invalid TOML" in r.json()["detail"]
        r = c.post("/api/admin/studies", headers=BEARER,
                   json={"config_toml": small_config(), "slug": "Bad Slug"})
        assert r.status_code == 422
        only_exact = small_config().replace('conditions = ["unsigned", "signed"]',
                                            'conditions = ["exact"]')
        r = c.post("/api/admin/studies", headers=BEARER, json={"config_toml": only_exact})
        assert r.status_code == 422 and "conditions" in r.json()["detail"]
        s = create_study(c, "pilot")
        assert s["slug"] == "pilot" and s["is_open"] and s["config_version"] == 1
        assert s["join_path"] == "/join/pilot" and s["max_iterations"] == 5
        assert s["title"] == "Throwing with ratings"  # the file's name
        r = c.post("/api/admin/studies", headers=BEARER,
                   json={"config_toml": small_config(slug="pilot")})
        assert r.status_code == 409
        slugs = [x["slug"] for x in c.get("/api/admin/studies", headers=BEARER).json()]
        assert slugs == ["pilot", "demo"]
        default = c.get("/api/admin/config/default", headers=BEARER).json()["config_toml"]
        assert "max_iterations = 120" in default and default.startswith("#")


def test_open_close_and_the_participant_link(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c, "pilot")
        assert c.get("/join/pilot", follow_redirects=False).status_code == 200
        r = c.post("/join/pilot", follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"].rsplit("/", 2)[-2] == "p"
        closed = c.patch("/api/admin/studies/pilot", headers=BEARER, json={"is_open": False})
        assert closed.status_code == 200 and closed.json()["is_open"] is False
        assert c.post("/api/studies/pilot/participants").status_code == 409
        assert c.get("/join/pilot", follow_redirects=False).status_code == 409
        assert c.post("/join/pilot", follow_redirects=False).status_code == 409
        c.patch("/api/admin/studies/pilot", headers=BEARER, json={"is_open": True})
        assert c.post("/api/studies/pilot/participants").status_code == 201
        assert c.patch("/api/admin/studies/nope", headers=BEARER,
                       json={"is_open": True}).status_code == 404
        r = c.post("/api/admin/studies/pilot/configs", headers=BEARER,
                   json={"config_toml": small_config(max_iterations=7, slug="pilot")})
        assert r.status_code == 201
        detail = r.json()
        assert [v["version"] for v in detail["configs"]] == [1, 2]
        assert detail["configs"][0]["participants"] == 2 and detail["max_iterations"] == 7


def test_live_progress_and_one_participant(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c, "pilot")
        done = run_participant(c, "pilot", succeed_at={0: 3, 1: None}, external_id="PROL-1")
        midway = run_participant(c, "pilot", stop_after=2)
        listing = c.get("/api/admin/studies/pilot/participants", headers=BEARER).json()
        assert listing["study"]["participants"] == 2 and listing["study"]["done"] == 1
        rows = {p["external_id"]: p for p in listing["participants"]}
        first, second = rows["PROL-1"], rows[None]
        assert first["phase"] == "done" and first["completed_at"] is not None
        assert [r["end_reason"] for r in first["runs"]] == ["success", "max_iterations"]
        assert first["runs"][0]["first_success_iteration"] == 3
        assert first["runs"][1]["iterations"] == 5
        assert second["phase"] == "rating" and second["iteration"] == 3
        assert second["condition"] == second["condition_order"][0]
        assert second["max_iterations"] == 5
        assert sorted([first["condition_order"], second["condition_order"]]) == [
            ["signed", "unsigned"], ["unsigned", "signed"]]  # counterbalanced
        # the participant with all runs and throws
        pid = first["id"]
        d = c.get(f"/api/admin/participants/{pid}", headers=BEARER).json()
        assert d["progress"]["id"] == pid and d["study_slug"] == "pilot"
        assert d["questionnaire"]["easier"] == "buttons"
        run0, run1 = d["runs"]
        shown0 = [t for t in run0["throws"] if t["recording_url"]]
        assert [t["iteration"] for t in shown0] == [1, 2, 3]
        assert all(t["label"] and t["reward"] is not None and t["distance"] is not None
                   and t["response_time_ms"] is not None for t in shown0)
        assert shown0[-1]["label"] in ("5", "hit")
        assert any(not t["feasible"] and t["recording_url"] is None for t in run1["throws"])
        # a replay of any throw, with the experimenter's token
        rec = c.get(shown0[0]["recording_url"], headers=BEARER)
        assert rec.status_code == 200 and rec.content.startswith(b"recording ")
        assert rec.headers["content-type"] == "application/octet-stream"
        assert c.get(shown0[0]["recording_url"]).status_code == 401
        assert c.get("/api/admin/throws/999999/recording", headers=BEARER).status_code == 404
        assert c.get("/api/admin/participants/999999", headers=BEARER).status_code == 404
        # participant tokens appear nowhere in the experimenter's answers
        for path in ("/api/admin/studies/pilot/participants", f"/api/admin/participants/{pid}",
                     "/api/admin/studies/pilot", "/api/admin/studies"):
            text = c.get(path, headers=BEARER).text
            assert done not in text and midway not in text


def test_no_participant_reaches_another_participants_data(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c, "pilot")
        a = run_participant(c, "pilot", external_id="A")
        b = run_participant(c, "pilot", stop_after=1, external_id="B")
        shown: dict[str, list[int]] = {}
        for p in c.get("/api/admin/studies/pilot/participants", headers=BEARER).json()[
                "participants"]:
            d = c.get(f"/api/admin/participants/{p['id']}", headers=BEARER).json()
            shown[p["external_id"]] = [t["id"] for r in d["runs"] for t in r["throws"]
                                       if t["recording_url"]]
        ids_a, ids_b = shown["A"], shown["B"]
        assert len(ids_a) > 5 and len(ids_b) == 2
        # b's state shows only b's current throw, a's throws are unknown to b's token
        sb = c.get(f"/api/participants/{b}").json()
        assert sb["throw"]["id"] in ids_b and sb["throw"]["id"] not in ids_a
        for tid in ids_a:
            r = c.get(f"/api/participants/{b}/throws/{tid}/recording")
            assert r.status_code == 404
            for action in ("shown", "replayed"):
                assert c.post(f"/api/participants/{b}/throws/{tid}/{action}").status_code == 404
            assert c.post(f"/api/participants/{b}/throws/{tid}/rating",
                          json={"label": "3"}).status_code in (404, 422)
        for tid in ids_b:
            assert c.get(f"/api/participants/{a}/throws/{tid}/recording").status_code == 404
        # the participant page shell carries no data of anyone
        page = c.get(f"/p/{b}").text
        assert a not in page and b not in page
        # and a participant's token opens nothing of the experimenter's
        for token in (a, b):
            assert c.get("/api/admin/studies",
                         headers={"Authorization": f"Bearer {token}"}).status_code == 401
            c.cookies.set(auth.COOKIE_NAME, token)
            assert c.get("/api/admin/studies").status_code == 401
            assert c.get("/admin/", follow_redirects=False).status_code == 303  # to the login
            c.cookies.clear()
