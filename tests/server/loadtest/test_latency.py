"""``throwlab bench latency`` runs end to end at a tiny size (no assertion on time)."""

from __future__ import annotations

import pytest

from server.loadtest.bots import parse_server_timing
from server.loadtest.latency import latency

pytestmark = pytest.mark.slow


def test_parse_server_timing() -> None:
    assert parse_server_timing("sim;dur=9.5, record;dur=7.25, bad;dur=x, total;desc=a;dur=3") == {
        "sim": 9.5, "record": 7.25, "total": 3.0}
    assert parse_server_timing("") == {}


def test_latency_benchmark_reports_every_part() -> None:
    report = latency([2], think_time=0.05, seconds=2.0, repeats=1, baseline_steps=8)
    assert "| 2 |" in report
    for part in ("db_read", "learner", "sim", "record", "db_write", "rest", "engine alone",
                 "GET participant state"):
        assert part in report
