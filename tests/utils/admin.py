"""Helpers of the experimenter-dashboard tests: an app with a known experimenter token, a small
study configuration, and participants driven through the participant API."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from fastapi.testclient import TestClient
from pydantic import SecretStr

from server.app import create_app
from server.core.settings import Settings
from server.core.studyconfig import default_config_toml
from tests.utils.server import ScriptedEngine

TOKEN = "test-experimenter-token-0123456789"
BEARER = {"Authorization": f"Bearer {TOKEN}"}


def small_config(max_iterations: int = 5, distances: str = "[2.6, 3.4]", slug: str = "small"
                 ) -> str:
    """The default configuration with few iterations and two targets."""
    text = default_config_toml()
    text = re.sub(r"(?m)^max_iterations = \d+", f"max_iterations = {max_iterations}", text)
    text = re.sub(r"(?m)^distances = \[[^\]]*\]", f"distances = {distances}", text)
    text = re.sub(r'(?m)^slug = "[^"]*"', f'slug = "{slug}"', text)
    assert f"max_iterations = {max_iterations}" in text and f"distances = {distances}" in text
    return text


def with_token(settings: Settings) -> Settings:
    """``settings`` with the test experimenter token (as if from THROWLAB_ADMIN_TOKEN)."""
    return settings.model_copy(update={"admin_token": SecretStr(TOKEN)})


@contextmanager
def admin_client(settings: Settings, **kw: Any) -> Iterator[TestClient]:
    """A test client of an app (scripted engine) whose experimenter token is :data:`TOKEN`."""
    app = create_app(with_token(settings), engine_factory=ScriptedEngine)
    with TestClient(app, **kw) as c:
        yield c


def create_study(client: TestClient, slug: str = "small", **config: Any) -> dict[str, Any]:
    """A new study through the experimenter API."""
    r = client.post("/api/admin/studies", headers=BEARER,
                    json={"config_toml": small_config(slug=slug, **config)})
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def _label(state: dict[str, Any], succeed_at: int | None) -> str:
    it = state["iteration"]
    signed = state["condition"] == "signed"
    if succeed_at is not None and it >= succeed_at:
        return "hit" if signed else "5"
    off = state["throw"]["landing"][0] - state["throw"]["target"][0]
    if signed:
        return ("too_short" if off < -0.3 else "short") if off < 0 else \
            ("too_long" if off > 0.3 else "long")
    return "2" if abs(off) > 0.3 else "4"


def run_participant(
    client: TestClient,
    slug: str,
    *,
    succeed_at: dict[int, int | None] | None = None,
    external_id: str | None = None,
    stop_after: int | None = None,
) -> str:
    """Take a participant through the protocol (or ``stop_after`` ratings); returns the token.

    ``succeed_at[condition_index]`` is the iteration at which the participant gives the success
    label (None: never, the run goes to its maximum).
    """
    succeed_at = succeed_at if succeed_at is not None else {0: 3, 1: None}
    r = client.post(f"/api/studies/{slug}/participants",
                    json={"external_id": external_id} if external_id else None)
    assert r.status_code == 201, r.text
    token = str(r.json()["token"])
    base = f"/api/participants/{token}"
    state = client.post(f"{base}/consent").json()
    ratings = 0
    while state["phase"] != "done":
        if state["phase"] in ("instructions", "break"):
            state = client.post(f"{base}/next", json={"from_phase": state["phase"]}).json()
        elif state["phase"] == "questionnaire":
            state = client.post(f"{base}/next", json={
                "from_phase": "questionnaire",
                "answers": {"easier": "buttons", "comments": "=cmd|' /C calc'!A0"},
            }).json()
        elif state["phase"] == "rating":
            if stop_after is not None and ratings >= stop_after:
                return token
            tid = state["throw"]["id"]
            assert client.post(f"{base}/throws/{tid}/shown").status_code == 200
            if ratings % 3 == 1:
                assert client.post(f"{base}/throws/{tid}/replayed").status_code == 200
            label = _label(state, succeed_at.get(state["condition_index"]))
            r = client.post(f"{base}/throws/{tid}/rating",
                            json={"label": label, "response_time_ms": 1000.0 + 17.25 * ratings})
            assert r.status_code == 200, r.text
            state = r.json()
            ratings += 1
        else:  # pragma: no cover
            raise AssertionError(state["phase"])
    return token
