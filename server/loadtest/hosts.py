"""``throwlab bench load --hosts-bots N``: the same N bots against one server (W workers), split
evenly across two servers (W workers each) behind one PostgreSQL database (separate data
folders, the recordings and the rate limits in the database: docs/deployment-several-hosts.md),
and against one server with 2W workers (as many server processes as the two hosts), in the same
run, alternating, each step on a fresh database.

On this one machine both servers share its cores with each other, with PostgreSQL and with the
bots, so two hosts cannot serve more here than one server with as many workers: the step shows
what splitting the bots across hosts costs in latency and that it gives no error (every rating
acknowledged, every recording served by the host it asks), not the capacity of two machines.
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from server.loadtest.bots import RaterFactory
from server.loadtest.load import ServerProcess, Step, run_step
from server.loadtest.pgtemp import temporary_database

SHARED_STORAGE = {"THROWLAB_RECORDINGS_STORE": "database",
                  "THROWLAB_RATE_LIMIT_STORAGE": "database", "THROWLAB_RATE_LIMITS": "true"}
"""What every host of a study served by several hosts sets (both set-ups here use it)."""


@contextlib.contextmanager
def fresh_hosts(hosts: int, workers: int, postgres_url: str,
                server_env: dict[str, str] | None = None) -> Iterator[list[ServerProcess]]:
    """``hosts`` ready servers, each on a data folder of its own, on one fresh database."""
    with tempfile.TemporaryDirectory(prefix="throwlab-hosts-") as tmp, \
            temporary_database(postgres_url, prefix="throwlab_bench") as url:
        servers: list[ServerProcess] = []
        try:
            for i in range(hosts):  # one after another: the first one migrates the database
                folder = Path(tmp) / f"host{i}"
                folder.mkdir()
                servers.append(ServerProcess(folder, url, workers,
                                             {**SHARED_STORAGE, **(server_env or {})}))
                servers[-1].wait_ready()
            yield servers
        finally:
            for s in servers:
                s.stop()


def compare(bots: int, workers: int, postgres_url: str, make_rater: RaterFactory, *,
            think: float, ramp: float, seconds: float, repeats: int,
            server_env: dict[str, str] | None = None,
            log: Callable[[str], None] = print) -> str:
    """One server, two, and one with twice the workers, with the same ``bots``, ``repeats``
    times each, alternating; the report (Markdown)."""
    setups = ((1, workers), (2, workers), (1, 2 * workers))
    steps: dict[tuple[int, int], list[Step]] = {s: [] for s in setups}
    for r in range(repeats):
        for hosts, w in setups:
            with fresh_hosts(hosts, w, postgres_url, server_env) as servers:
                step = run_step(servers, bots, think, ramp, seconds, make_rater, 5000 + r)
            steps[hosts, w].append(step)
            log(f"  {hosts} host(s) x {w} worker(s), {bots} bots: p50 "
                f"{step.pct(50):7.1f} ms, p95 {step.pct(95):7.1f} ms, {step.ratings_all} "
                f"ratings, {len(step.errors)} errors, server CPU {step.server_cpu:.2f} cores")
    lines = [
        f"### {bots} bots on one host and split across two (PostgreSQL, think {think:g} s, "
        f"{seconds:g} s steady state, medians of {repeats})",
        "",
        "| hosts | workers each | p50 (ms) | p95 (ms) | ratings | errors | server CPU (cores) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (hosts, w), runs in steps.items():
        lines.append(
            f"| {hosts} | {w} | {statistics.median(s.pct(50) for s in runs):.1f} | "
            f"{statistics.median(s.pct(95) for s in runs):.1f} | "
            f"{statistics.median(s.ratings_all for s in runs):.0f} | "
            f"{sum(len(s.errors) for s in runs)} | "
            f"{statistics.median(s.server_cpu for s in runs):.2f} |")
    errors = [e for runs in steps.values() for s in runs for e in s.errors][:5]
    if errors:
        lines += ["", "First errors: " + "; ".join(errors)]
    return "\n".join(lines)


__all__ = ["SHARED_STORAGE", "compare", "fresh_hosts"]
