"""The viser seam (server/core/viser_seam.py): the pinned release has every internal the 3D view
relies on, and a release that changes one fails here, naming it."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.core import viser_seam

ROOT = Path(__file__).resolve().parents[3]


def test_the_installed_viser_has_every_internal_the_3d_view_relies_on() -> None:
    missing = viser_seam.missing_internals()
    assert missing == [], "viser changed what the 3D view relies on:\n- " + "\n- ".join(missing)


def test_pyproject_pins_exactly_the_seams_viser() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = [d for d in deps if re.match(r"viser\b", d)]
    assert pins == [f"viser=={viser_seam.VISER_VERSION}"]


def test_a_renamed_client_message_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    names = {**viser_seam.CLIENT_NAMES, "connect": "set_server_v2"}
    monkeypatch.setattr(viser_seam, "CLIENT_NAMES", names)
    missing = viser_seam.missing_internals()
    assert len(missing) == 1 and "'set_server_v2'" in missing[0]
    assert "CLIENT_NAMES['connect']" in missing[0]


def test_a_missing_python_internal_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    real = viser_seam.python_internals()

    class Messages:  # viser._messages without SetCameraLookAtMessage
        Message = SetOrientationMessage = SetPositionMessage = SetCameraPositionMessage = object

    class Serializer:  # a StateSerializer that records elsewhere
        def __init__(self) -> None:
            self.messages: list[object] = []

    fake = viser_seam.PythonInternals(Messages, Serializer, real.append_aligned_buffers,
                                      real.remap_binary_placeholder_indices)
    monkeypatch.setattr(viser_seam, "python_internals", lambda: fake)
    missing = viser_seam.missing_internals()
    assert "viser._messages.SetCameraLookAtMessage is gone" in missing
    assert "viser.infra._infra.StateSerializer._insert_message is gone" in missing
    assert any("self._time" in m for m in missing), missing


def test_a_client_without_the_loader_is_named(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "index.html").write_text("<html><head></head><body>another client</body></html>")
    monkeypatch.setattr(viser_seam, "client_dir", lambda: tmp_path)
    missing = viser_seam.missing_internals()
    assert missing and "expected one inline loader script" in missing[-1]


def test_the_feed_script_is_served_with_the_seams_client_names(client: TestClient) -> None:
    r = client.get("/static/viewer_feed.js")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/javascript")
    assert viser_seam.NAMES_MARKER not in r.text
    names = json.dumps(viser_seam.CLIENT_NAMES, separators=(",", ":"))
    assert r.text.count(names) == 1
    on_disk = viser_seam.FEED_JS.read_text()
    assert on_disk.count(viser_seam.NAMES_MARKER) == 1  # the file itself names none of them
    for name in viser_seam.CLIENT_NAMES.values():  # not written in the script's code
        assert f'"{name}"' not in on_disk and f"`{name}`" not in on_disk, name
