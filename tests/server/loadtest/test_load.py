"""``throwlab bench load`` works (tiny sizes, no assertion on time): the capacity search, a step
of bots against a real server on SQLite and on PostgreSQL, the report."""

from __future__ import annotations

import pytest

from server.core.studyconfig import rater_factory
from server.loadtest.load import Search, Step, fresh_server, report, run_step, search


def test_step_pass_rule() -> None:
    s = Step(bots=3, latencies=[10.0] * 30)
    assert s.passes(300.0) and not s.passes(5.0)
    s.errors.append("bot 1: boom")
    assert not s.passes(300.0)
    assert not Step(bots=3, latencies=[1.0] * 5).passes(300.0)  # too few ratings to say


def test_search_doubles_bisects_and_confirms() -> None:
    calls: list[int] = []

    def measure(n: int, seed: int) -> Step:  # p95 = 5 ms per bot: 60 bots reach 300 ms
        calls.append(n)
        return Step(bots=n, latencies=[5.0 * n] * 50)

    out = search("sqlite", 2, measure, limit_ms=300.0, start=10, maximum=320, resolution=5,
                 repeats=3)
    assert out.capacity == 55
    assert calls == [1, 10, 20, 40, 80, 60, 50, 55, 55, 55, 55]
    # a capacity whose confirmation fails is lowered and confirmed again
    flaky = iter([True, False, False, True])  # passes the search, fails 2 of 3 repeats

    def measure2(n: int, seed: int) -> Step:
        ok = n < 12 or (n == 12 and next(flaky))
        return Step(bots=n, latencies=[100.0 if ok else 900.0] * 50)

    out = search("postgres", 1, measure2, limit_ms=300.0, start=12, maximum=12, resolution=5,
                 repeats=3)
    assert out.capacity == 7 and [s.bots for s in out.confirm] == [7, 7, 7]


@pytest.mark.slow
def test_a_step_against_real_servers_and_the_report(postgres_server_url: str) -> None:
    results = []
    for database in ("sqlite", "postgres"):
        with fresh_server(database, 1, postgres_server_url) as server:
            step = run_step(server, 2, 0.05, 0.2, 3.0, rater_factory(None), seed=1)
        assert not step.errors and not step.hung, step.errors
        assert step.latencies and len(step.timings) == len(step.latencies)
        assert step.part("sim") > 0 and step.part("record") > 0 and step.server_cpu > 0
        results.append(Search(database, 1, steps=[step], capacity=2, confirm=[step],
                              baseline=step))
    text = report(results, think=0.05, limit_ms=300.0, seconds=3.0, ramp=0.2,
                  engine=(20.0, 25.0))
    assert "| sqlite | 1 | 2 |" in text and "| postgres | 1 | 2 |" in text
    assert "db_write" in text and "First errors" not in text


@pytest.mark.slow
def test_the_benchmark_runs_without_rate_limits() -> None:
    """The benchmark's bots enrol from one address within seconds: its servers run with
    ``THROWLAB_RATE_LIMITS=false``, so even a limit of one enrolment an hour changes nothing."""
    with fresh_server("sqlite", 1, None, {"THROWLAB_ENROL_LIMIT_PER_ADDRESS": "1/hour",
                                          "THROWLAB_ENROL_LIMIT_PER_STUDY": "1/hour"}) as server:
        step = run_step(server, 3, 0.05, 0.2, 2.0, rater_factory(None), seed=2)
        log = (server.data_dir / "server.log").read_text()
    assert not step.errors and not step.hung, step.errors
    assert step.latencies and "rate limit" not in log and " 429 " not in log


@pytest.mark.slow
def test_one_host_against_two_in_the_same_run(postgres_server_url: str) -> None:
    """``--hosts-bots``: the bots on one host, then split across two behind one database, each
    with the recordings and the rate limits shared; both without an error."""
    from server.loadtest.hosts import compare

    lines: list[str] = []
    text = compare(4, 1, postgres_server_url, rater_factory(None), think=0.05, ramp=0.2,
                   seconds=3.0, repeats=1, log=lines.append)
    assert [line.split(",")[0].strip() for line in lines] == [
        "1 host(s) x 1 worker(s)", "2 host(s) x 1 worker(s)", "1 host(s) x 2 worker(s)"]
    rows = [line.split("|") for line in text.splitlines() if line.startswith(("| 1 ", "| 2 "))]
    assert [(r[1].strip(), r[2].strip()) for r in rows] == [("1", "1"), ("2", "1"), ("1", "2")]
    assert [r[6].strip() for r in rows] == ["0", "0", "0"]  # errors
    assert all(int(r[5]) > 0 for r in rows) and "First errors" not in text
