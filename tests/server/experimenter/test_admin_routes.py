"""Every experimenter endpoint refuses requests without the experimenter token.

The routes are enumerated from the app itself, so an endpoint added later under ``/api/admin/``
or ``/admin/`` is covered without touching this test. Each is called with no credentials, with a
wrong token, with a participant's token (as a bearer token and as the dashboard cookie), and with
a forged or expired session cookie: all are refused, the API with 401, the pages with a redirect
to the log-in form (303). With the experimenter token each answers (neither), which shows the
refusals above are about the token and not a broken route.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from server.core.settings import Settings
from server.experimenter import auth
from tests.utils.admin import BEARER, admin_client, create_study, run_participant

PUBLIC = {("GET", "/admin"), ("GET", "/admin/login"), ("POST", "/admin/login"),
          ("POST", "/admin/logout")}
"""The log-in form and its redirects: the only experimenter paths open to everyone."""


def all_routes(app: Any) -> list[tuple[str, set[str]]]:
    """(path template, methods) of every HTTP route of the app, included routers flattened."""
    try:  # FastAPI ≥ 0.16x keeps included routers as nodes of app.routes
        from fastapi.routing import iter_route_contexts
    except ImportError:  # pragma: no cover - older FastAPI: a flat list
        return [(r.path, set(r.methods)) for r in app.routes if isinstance(r, APIRoute)]
    return [(rc.path, set(rc.methods)) for rc in iter_route_contexts(app.routes)
            if rc.path is not None and rc.methods]


def experimenter_routes(app: Any) -> list[tuple[str, str]]:
    """(method, path template) of every route under /api/admin or /admin."""
    out = []
    for path, methods in all_routes(app):
        if not (path.startswith("/api/admin") or path == "/admin"
                or path.startswith("/admin/")):
            continue
        for method in sorted(methods - {"HEAD", "OPTIONS"}):
            if (method, path) not in PUBLIC:
                out.append((method, path))
    return out


def fill(path: str, values: dict[str, str]) -> str:
    """A concrete path: every ``{param}`` replaced by a real value."""
    def one(m: re.Match[str]) -> str:
        name = m.group(1).split(":")[0]
        assert name in values, f"add a value for path parameter {name!r} of {path}"
        return values[name]

    return re.sub(r"\{([^}]+)\}", one, path)


BODIES = {
    "POST /api/admin/studies": {"config_toml": "", "slug": "x"},
    "PATCH /api/admin/studies/{slug}": {"is_open": True},
    "POST /api/admin/studies/{slug}/duplicate": {"slug": "pilot-copy"},
    "PUT /api/admin/participants/{participant_id}/exclusion": {"reason": "route check"},
    "POST /api/admin/studies/{slug}/configs": {"config_toml": ""},
}


REFUSED = "refused"
"""What :func:`call` answers for a refused request: 401 from the API, or a page's redirect to the
log-in form (and back)."""


def call(c: TestClient, method: str, path: str, template: str, **kw: Any) -> int | str:
    """The status of the request, or :data:`REFUSED`."""
    body = BODIES.get(f"{method} {template}")
    r = c.request(method, path, json=body, follow_redirects=False, **kw)
    if template.startswith("/api/"):
        return REFUSED if r.status_code == 401 else r.status_code
    to_login = r.status_code == 303 and r.headers["location"].startswith("/admin/login?next=")
    return REFUSED if to_login else r.status_code


def test_every_experimenter_endpoint_refuses_without_the_token(settings: Settings) -> None:
    with admin_client(settings) as c:
        c.app.state.baseline_cache = None  # type: ignore[attr-defined]  # no simulation here
        create_study(c, "pilot")
        token = run_participant(c, "pilot", stop_after=2)
        p = c.get("/api/admin/studies/pilot/participants", headers=BEARER).json()[
            "participants"][0]
        d = c.get(f"/api/admin/participants/{p['id']}", headers=BEARER).json()
        throw_id = d["runs"][0]["throws"][0]["id"]
        values = {"slug": "pilot", "participant_id": str(p["id"]), "throw_id": str(throw_id),
                  "name": "throws.csv", "run_id": str(d["runs"][0]["id"])}
        routes = experimenter_routes(c.app)
        assert len(routes) >= 14, routes  # the API and the pages are all there
        assert {m for m, _ in routes} >= {"GET", "POST", "PATCH"}

        a = c.app.state.admin_auth  # type: ignore[attr-defined]
        expired = a.new_session(now=0.0)
        forged = a.new_session()[:-4] + "beef"
        refused: list[str] = []
        for method, template in routes:
            path = fill(template, values)
            attempts = {
                "no credentials": {},
                "wrong token": {"headers": {"Authorization": "Bearer not-the-token"}},
                "participant token": {"headers": {"Authorization": f"Bearer {token}"}},
                "basic auth": {"headers": {"Authorization": f"Basic {token}"}},
            }
            for why, kw in attempts.items():
                status = call(c, method, path, template, **kw)
                assert status == REFUSED, (method, path, why, status)
            for why, cookie in {"participant token cookie": token, "expired session": expired,
                                "forged session": forged}.items():
                c.cookies.set(auth.COOKIE_NAME, cookie)
                status = call(c, method, path, template)
                c.cookies.clear()
                assert status == REFUSED, (method, path, why, status)
            ok = call(c, method, path, template, headers=BEARER)
            assert ok != REFUSED, (method, path)
            refused.append(f"{method} {template}")
        # the answers that carried data were refused before any data was read
        r = c.get(fill("/api/admin/participants/{participant_id}", values))
        assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Bearer")
        assert set(r.json()) == {"detail"}
        assert len(refused) == len(routes)


def test_the_openapi_document_lists_the_401_of_every_admin_endpoint(settings: Settings) -> None:
    with admin_client(settings) as c:
        doc = c.get("/openapi.json").json()
        admin_ops = [(path, method, op) for path, ops in doc["paths"].items()
                     if path.startswith("/api/admin") for method, op in ops.items()]
        assert len(admin_ops) >= 10
        for path, method, op in admin_ops:
            assert "401" in op["responses"], (method, path)
