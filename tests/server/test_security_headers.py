"""Security headers: a content security policy on every HTML response, ``nosniff`` and
``no-referrer`` on every response, framing only of the viewer and only by our own pages; the
viser client's policy hashes exactly its inline code; ``/docs`` needs no other host.

The HTML routes are found, not listed: every GET route of the app (and the viser client's
mount) is requested with its path parameters filled in (a real participant token and an unknown
one, the demo study and an unknown one, ids), as a visitor and as the logged-in experimenter;
every answer that is HTML is checked, and the set of routes that answered HTML must hold the
known pages (so the walk cannot silently miss them).
"""

from __future__ import annotations

import base64
import hashlib
import re
import secrets
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from server.app import create_app
from server.core import csp, viser_seam
from server.core.settings import Settings
from server.core.viser_seam import client_dir as viser_client_dir
from server.core.viser_seam import viewer_index_html as viser_index_html
from tests.utils.live import ADMIN_TOKEN
from tests.utils.server import ScriptedEngine, join, routes

KNOWN_HTML = {"/", "/join/{slug}", "/p/{token}", "/docs", "/admin/", "/admin/login",
              "/admin/studies/{slug}", "/admin/studies/{slug}/results",
              "/admin/participants/{participant_id}", "/viser/"}


def directives(policy: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for part in policy.split(";"):
        name, *sources = part.split()
        assert name not in out, f"{name} twice in {policy}"
        out[name] = sources
    return out


def check_headers(r: Any, where: str) -> None:
    """The headers every HTML response must carry."""
    assert r.headers["x-content-type-options"] == "nosniff", where
    assert r.headers["referrer-policy"] == "no-referrer", where
    policy = directives(r.headers["content-security-policy"])
    assert policy["default-src"] == ["'self'"], where
    assert policy["object-src"] == ["'none'"] and policy["base-uri"] == ["'none'"], where
    for name in ("script-src", "style-src", "default-src"):
        sources = policy.get(name, [])
        assert "*" not in sources, (where, name)
        if not where.startswith("/viser"):  # (the viser client's bindings need eval)
            assert "'unsafe-eval'" not in sources, (where, name)
        assert not [s for s in sources if s.startswith(("http:", "https:"))], (where, name)
    assert "'unsafe-inline'" not in policy.get("script-src", []), where
    # frames, plug-ins and forms of our own origin only (the viewer is our own frame)
    assert policy["frame-src"] == ["'self'"], where
    assert "child-src" not in policy, where
    if where.startswith("/viser"):  # only our own pages may frame the viewer
        assert policy["frame-ancestors"] == ["'self'"], where
        assert r.headers["x-frame-options"] == "SAMEORIGIN", where
    else:  # no one frames a page
        assert policy["frame-ancestors"] == ["'none'"], where
        assert r.headers["x-frame-options"] == "DENY", where


def fill(template: str, values: dict[str, str]) -> str:
    return re.sub(r"\{([^}]+)\}", lambda m: values.get(m.group(1), "1"), template)


def test_every_html_route_sends_the_security_headers(client: TestClient,
                                                     settings: Settings) -> None:
    token = join(client)
    app = create_app(settings.model_copy(update={"admin_token": SecretStr(ADMIN_TOKEN)}),
                     engine_factory=ScriptedEngine)
    html_routes: set[str] = set()
    checked = 0
    with TestClient(app) as c:
        get_routes = [p for m, p in routes(app) if m == "GET"] + ["/viser/"]
        for values in ({"token": token, "slug": "demo", "participant_id": "1"},
                       {"token": secrets.token_urlsafe(32), "slug": "no-such-study",
                        "participant_id": "999"}):
            for login in (False, True):
                c.cookies.clear()
                if login:
                    assert c.post("/admin/login", data={"token": ADMIN_TOKEN},
                                  follow_redirects=False).status_code == 303
                for template in get_routes:
                    path = fill(template, values)
                    r = c.get(path, follow_redirects=False)
                    assert r.headers["x-content-type-options"] == "nosniff", path
                    assert r.headers["referrer-policy"] == "no-referrer", path
                    if r.headers.get("content-type", "").startswith("text/html"):
                        check_headers(r, template)
                        html_routes.add(template)
                        checked += 1
        # the page of a POST that fails
        r = c.post("/join/no-such-study")
        assert r.headers["content-type"].startswith("text/html")
        check_headers(r, "/join/{slug} (POST)")
    assert html_routes >= KNOWN_HTML, KNOWN_HTML - html_routes
    assert checked >= 2 * len(KNOWN_HTML)


def test_every_response_is_nosniff_and_no_referrer(client: TestClient) -> None:
    token = join(client)
    big = b"{" + b" " * 70_000 + b"}"
    answers = [
        client.get("/api/health"),  # JSON
        client.get(f"/api/participants/{token}"),  # JSON with the token in the URL
        client.get("/static/participant.js"),  # a static file
        client.get("/docs-assets/swagger-ui-bundle.js"),
        client.get("/no/such/path"),  # 404
        client.post(f"/api/participants/{token}/next", content=big,
                    headers={"content-type": "application/json"}),  # 413 (body limit)
        client.get("/api/admin/studies"),  # 401
    ]
    assert [r.status_code for r in answers] == [200, 200, 200, 200, 404, 413, 401]
    for r in answers:
        assert r.headers["x-content-type-options"] == "nosniff", r.url
        assert r.headers["referrer-policy"] == "no-referrer", r.url
        assert "content-security-policy" not in r.headers or r.headers[
            "content-type"].startswith("text/html")


def test_the_viewer_policy_hashes_exactly_the_viser_clients_inline_code() -> None:
    index = viser_client_dir() / "index.html"
    text = index.read_text(encoding="utf-8")
    inline = re.findall(r"<script[^>]*>(.*?)</script>", text, re.S)
    assert len(inline) == 1
    loader, module, style = viser_seam.inline_code(index)
    assert loader == inline[0]
    # the loader inserts the decoded module and style sheet; data-ss/data-cs are their sizes
    assert len(style.encode()) + len(module.encode()) == sum(
        int(n) for n in re.findall(r'data-(?:ss|cs)="(\d+)"', text))
    assert "createRoot" in module and "viser" in module.lower()  # a React app: the client
    policy = directives(csp.viewer_policy(index))
    digest = base64.b64encode(hashlib.sha256(loader.encode()).digest()).decode()
    assert f"'sha256-{digest}'" in policy["script-src"]
    assert csp.source_hash(module) in policy["script-src"]
    assert policy["script-src"] == ["'self'", csp.source_hash(loader), csp.source_hash(module),
                                    "'wasm-unsafe-eval'", "'unsafe-eval'"]
    assert policy["worker-src"] == ["'self'", "blob:"]
    assert policy["connect-src"] == ["'self'", "data:"]
    assert {k: v for k, v in policy.items() if k != "script-src"} == {
        "default-src": ["'self'"], "img-src": ["'self'", "data:", "blob:"],
        "frame-src": ["'self'"], "object-src": ["'none'"], "base-uri": ["'none'"],
        "form-action": ["'none'"], "frame-ancestors": ["'self'"],
        "worker-src": ["'self'", "blob:"], "style-src": ["'self'", "'unsafe-inline'"],
        "font-src": ["'self'", "data:"], "connect-src": ["'self'", "data:"]}


def test_a_page_without_inline_code_gets_exactly_the_base_policy() -> None:
    """Written out, not read from :data:`server.core.csp.BASE`: a source added to the base
    (say ``frame-src *``) must fail here."""
    assert csp.page_policy() == (
        "default-src 'self'; img-src 'self' data:; frame-src 'self'; object-src 'none'; "
        "base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
    assert csp.page_policy(scripts=["a()"], style_attributes=["color: red"]) == (
        csp.page_policy() + f"; script-src 'self' {csp.source_hash('a()')}"
        f"; style-src 'self' 'unsafe-hashes' {csp.source_hash('color: red')}")
    assert csp.source_hash("a()") == "'sha256-" + base64.b64encode(
        hashlib.sha256(b"a()").digest()).decode() + "'"


def test_the_join_page_and_messages_allow_only_their_own_inline_code(client: TestClient) -> None:
    r = client.get("/join/demo?PROLIFIC_PID=abc")
    script = re.findall(r"<script>(.*?)</script>", r.text)
    styles = set(re.findall(r"style='([^']*)'", r.text))
    policy = directives(r.headers["content-security-policy"])
    assert script and policy["script-src"] == ["'self'", *(csp.source_hash(s) for s in script)]
    assert not styles and "style-src" not in policy  # its styles come from participant.css
    assert policy["form-action"] == ["'self'"]
    r = client.get(f"/p/{secrets.token_urlsafe(32)}")  # the "link not valid" message
    assert r.status_code == 404
    policy = directives(r.headers["content-security-policy"])
    assert "script-src" not in policy  # default-src 'self': no inline script at all
    assert not re.findall(r"style=", r.text) and "style-src" not in policy


def test_docs_load_nothing_from_another_host(client: TestClient) -> None:
    r = client.get("/docs")
    assert r.status_code == 200
    urls = re.findall(r"""(?:src|href)=["']([^"']+)["']""", r.text)
    urls += re.findall(r"url: '([^']+)'", r.text)
    assert sorted(urls) == ["/docs-assets/favicon.png", "/docs-assets/swagger-ui-bundle.js",
                            "/docs-assets/swagger-ui.css", "/openapi.json"]
    assert "cdn" not in r.text.lower() and '"validatorUrl": null' in r.text
    for url in urls:
        asset = client.get(url)
        assert asset.status_code == 200 and len(asset.content) > 1000, url
    inline = re.findall(r"<script>(.*?)</script>", r.text, re.S)
    policy = directives(r.headers["content-security-policy"])
    assert policy["script-src"] == ["'self'", *(csp.source_hash(s) for s in inline)]
    assert client.get("/redoc").status_code == 404  # ReDoc would show a logo from its CDN
    assert client.get("/docs/oauth2-redirect").status_code == 404


def test_the_viser_client_is_served_with_the_recording_player_before_its_own_code(
        client: TestClient) -> None:
    r = client.get("/viser/?hideViserLogo")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    served = r.text
    original = (viser_client_dir() / "index.html").read_text(encoding="utf-8")
    # the player is the head's first element, and nothing else of the client changed
    assert served == original.replace("<head>", '<head><script src="/static/viewer_feed.js">'
                                      "</script>", 1)
    assert served.index("viewer_feed.js") < served.index("<script data-")
    assert client.get("/static/viewer_feed.js").status_code == 200
    assert "'self'" in directives(r.headers["content-security-policy"])["script-src"]


def test_a_viser_client_without_a_head_is_refused_with_a_clear_error(
        tmp_path: Any, monkeypatch: Any) -> None:
    (tmp_path / "index.html").write_text("<html><body>a client laid out differently</body></html>")
    monkeypatch.setattr("server.core.viser_seam.client_dir", lambda: tmp_path)
    with pytest.raises(RuntimeError, match=r"has no <head>.*viser 1\.1"):
        viser_index_html.__wrapped__()  # the served page is cached; this reads the file again
