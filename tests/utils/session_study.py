"""The study of the whole-session browser tests (``test_participant_session.py``,
``test_run_ending_rating.py``): 3 iterations per run and a fixed completion code, on a live server
of its own per test module (the ``server`` fixture)."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest

from server.core.studyconfig import default_config_toml
from tests.utils.browser import LiveServer, study_server

SLUG = "browser"
ITERATIONS = 3
COMPLETION_CODE = "BROWSER-OK-42"


def study_toml() -> str:
    toml = default_config_toml()
    toml, n = re.subn(r"(?m)^max_iterations\s*=\s*\d+", f"max_iterations = {ITERATIONS}", toml)
    assert n == 1
    toml, n = re.subn(r"(?m)^#\s*completion_code\s*=.*$", f'completion_code = "{COMPLETION_CODE}"',
                      toml)
    assert n == 1
    return toml


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    studies = {SLUG: ("Browser test study", study_toml())}
    with study_server(tmp_path_factory.mktemp("data"), studies) as live:
        yield live
