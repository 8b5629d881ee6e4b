"""``throwlab bench load``: how many concurrent participants this machine serves.

The figure: the largest number N of concurrent simulated participants (:mod:`server.loadtest.bots`,
the given think time, 2 s by default) that one ``throwlab serve`` serves with a p95 rating → next
throw latency under the limit (300 ms) and not a single error, on SQLite and on PostgreSQL.

How it is measured
    Each step runs a real ``throwlab serve`` (``--workers W``) on a free loopback port on a fresh
    data directory and a fresh database (a new PostgreSQL database per step on the server of
    ``--postgres-url``), waits until every worker has built its engine, then starts N bots
    spread over a ramp of ``--ramp`` seconds and lets them work for ``--seconds`` more. The
    latency is that of every rating POST acknowledged after the ramp (steady state: N
    participants rating at once); errors count over the whole step. A step is bounded in time
    (bots stop at the deadline; a hung step is cancelled and counts as failed).

    N is searched by doubling from ``--start`` until a step fails (or ``--max``), then by
    bisection down to ``--resolution``. The largest passing N is then measured ``--repeats``
    times more; the reported p95 is the median over those repeats, and if that median fails the
    limit N is lowered by the resolution and confirmed again.

Where the time goes
    Per step: the server's own ``Server-Timing`` parts of each rating (database read, learner,
    DMP rollout, simulation, recording, recording file, database write, reading the answer)
    against the client's latency (the rest is HTTP, the framework and queueing behind other
    requests), and the CPU used by the server processes, by this process (the bots run on the
    same 2-core machine) and by the whole machine (PostgreSQL included) during the step.

Baselines (same run)
    The engine alone in-process (one PoWER step with simulation and recording, no HTTP, no
    database), and one bot alone against the same server set-up (no contention).

Nothing here asserts on time; ``tests/server/test_bench_load.py`` runs it with tiny sizes.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.loadtest.bots import Bot, RaterFactory
from server.loadtest.latency import PARTS
from server.loadtest.live import free_port
from server.loadtest.pgtemp import temporary_database

CLK_TCK = os.sysconf("SC_CLK_TCK")


# ------------------------------------------------------------------------------- server


def _proc_cpu(pid: int) -> float:
    """User + system CPU seconds of a process (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine so far."""
    values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)
    return float(sum(values) - idle), float(sum(values))


class ServerProcess:
    """``throwlab serve`` in its own process group on a free loopback port."""

    def __init__(self, data_dir: Path, database_url: str, workers: int,
                 server_env: dict[str, str] | None = None) -> None:
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
        # hundreds of bots enrol from one address within seconds: the rate limits would
        # measure themselves, not the server
        env.update(THROWLAB_DATA_DIR=str(data_dir), THROWLAB_DATABASE_URL=database_url,
                   THROWLAB_ADMIN_TOKEN="bench-load-experimenter-token-000",
                   THROWLAB_RATE_LIMITS="false")
        env.update(server_env or {})
        self.log = open(data_dir / "server.log", "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from server.cli import app; app()", "serve",
             "--host", "127.0.0.1", "--port", str(self.port), "--workers", str(workers)],
            env=env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)

    def pids(self) -> list[int]:
        """The server process and its children."""
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(self.proc.pid)],
                             capture_output=True, text=True, check=False).stdout
        return [self.proc.pid, *(int(p) for p in out.split())]

    def cpu(self) -> float:
        """CPU seconds used by the server's processes so far."""
        return sum(_proc_cpu(p) for p in self.pids())

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Until 20 health checks in a row (new connections: any worker) report the engine built."""
        deadline = time.monotonic() + timeout
        ready = 0
        while ready < 20:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited ({self.proc.returncode}); see "
                                   f"{self.data_dir / 'server.log'}")
            if time.monotonic() > deadline:
                raise RuntimeError("server not ready in time")
            try:
                r = httpx.get(f"{self.url}/api/health", timeout=5)
                ready = ready + 1 if r.status_code == 200 and r.json()["engine"] == "ready" \
                    else 0
            except httpx.HTTPError:
                ready = 0
            if ready == 0:
                time.sleep(0.1)

    def problems(self, most: int = 5) -> list[str]:
        """The server log's first error lines and worker restarts so far."""
        self.log.flush()
        text = (self.data_dir / "server.log").read_text(errors="replace")
        marks = ("ERROR", "Traceback", "died", "not ready")
        return [line for line in text.splitlines() if any(m in line for m in marks)][:most]

    def stop(self) -> None:
        """SIGTERM, then SIGKILL the group."""
        self.proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=20)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self.log.close()


@contextlib.contextmanager
def fresh_server(database: str, workers: int, postgres_url: str | None,
                 server_env: dict[str, str] | None = None) -> Iterator[ServerProcess]:
    """A ready server on a fresh data directory and a fresh database."""
    with tempfile.TemporaryDirectory(prefix="throwlab-load-") as tmp:
        data = Path(tmp)
        urls: Any = (temporary_database(postgres_url, prefix="throwlab_bench")
                     if database == "postgres" and postgres_url
                     else contextlib.nullcontext(f"sqlite:///{data / 'throwlab.sqlite3'}"))
        with urls as url:
            server = ServerProcess(data, url, workers, server_env)
            try:
                server.wait_ready()
                yield server
            finally:
                server.stop()


# ------------------------------------------------------------------------------- one step


class TimedBot(Bot):
    """A bot that also notes when each rating was acknowledged."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.acked_at: list[float] = []

    async def _rate(self, base: str, state: dict[str, Any]) -> dict[str, Any]:
        out = await super()._rate(base, state)
        self.acked_at.append(time.perf_counter())
        return out


@dataclass
class Step:
    """One load level: N bots for a while."""

    bots: int
    latencies: list[float] = field(default_factory=list)  # ms, steady-state ratings
    timings: list[dict[str, float]] = field(default_factory=list)
    ratings_all: int = 0
    errors: list[str] = field(default_factory=list)
    window_s: float = 0.0
    server_cpu: float = 0.0  # CPU seconds per second (1.0 = one core)
    client_cpu: float = 0.0
    machine_busy: float = 0.0  # fraction of all cores
    hung: bool = False

    def pct(self, q: float) -> float:
        """The q-th percentile of the steady-state latency (ms)."""
        return float(np.percentile(self.latencies, q)) if self.latencies else math.nan

    def passes(self, limit_ms: float) -> bool:
        """p95 under the limit, no error, and enough ratings to say so."""
        return (not self.hung and not self.errors and len(self.latencies) >= 10
                and self.pct(95) < limit_ms)

    def part(self, name: str) -> float:
        """Median of one Server-Timing part (ms)."""
        values = [t.get(name, 0.0) for t in self.timings]
        return float(np.median(values)) if values else math.nan

    def rest(self) -> float:
        """Median of latency − the server's parts (HTTP, framework, queueing), ms."""
        rest = [lat - sum(t.get(p, 0.0) for p in PARTS)
                for lat, t in zip(self.latencies, self.timings, strict=False)]
        return float(np.median(rest)) if rest else math.nan


async def _drive(urls: Sequence[str], n: int, think: float, ramp: float, seconds: float,
                 make_rater: RaterFactory, seed: int) -> tuple[list[TimedBot], float, float]:
    """N bots, bot i against ``urls[i % len(urls)]`` (several hosts: the bots split evenly)."""
    limits = httpx.Limits(max_connections=max(10, 2 * n), max_keepalive_connections=2 * n)
    start = time.perf_counter()
    window_start = start + ramp
    deadline = window_start + seconds
    async with contextlib.AsyncExitStack() as stack:
        clients = [await stack.enter_async_context(
            httpx.AsyncClient(base_url=url, timeout=60, limits=limits)) for url in urls]
        bots = [TimedBot(clients[i % len(clients)], "demo", i, think, make_rater,
                         seed * 100_003 + i, deadline=deadline) for i in range(n)]

        async def one(i: int, bot: TimedBot) -> None:
            await asyncio.sleep(ramp * i / max(1, n))  # arrivals spread over the ramp
            await bot.run()

        await asyncio.gather(*(one(i, b) for i, b in enumerate(bots)))
    return bots, window_start, deadline


def run_step(server: ServerProcess | Sequence[ServerProcess], n: int, think: float, ramp: float,
             seconds: float, make_rater: RaterFactory, seed: int) -> Step:
    """N bots against ``server`` (or split across several): ramp, then ``seconds`` of steady
    state."""
    servers = [server] if isinstance(server, ServerProcess) else list(server)
    step = Step(bots=n)

    def cpu() -> float:
        return sum(s.cpu() for s in servers)

    cpu0, me0, (busy0, total0) = cpu(), time.process_time(), _machine_busy()
    t0 = time.perf_counter()
    try:
        bots, w0, w1 = asyncio.run(asyncio.wait_for(
            _drive([s.url for s in servers], n, think, ramp, seconds, make_rater, seed),
            timeout=ramp + seconds + 90))
    except TimeoutError:
        step.hung = True
        step.errors.append("step did not finish in time")
        return step
    wall = time.perf_counter() - t0
    busy1, total1 = _machine_busy()
    step.server_cpu = (cpu() - cpu0) / wall
    step.client_cpu = (time.process_time() - me0) / wall
    step.machine_busy = (busy1 - busy0) / max(1.0, total1 - total0)
    step.window_s = w1 - w0
    for b in bots:
        step.errors += [f"bot {b.result.index}: {e}" for e in b.result.errors]
        step.ratings_all += len(b.result.latencies_ms)
        timings = b.result.server_timings
        for k, (lat, at) in enumerate(zip(b.result.latencies_ms, b.acked_at, strict=True)):
            if w0 <= at - lat / 1000.0 <= w1:  # sent within the steady-state window
                step.latencies.append(lat)
                if k < len(timings):
                    step.timings.append(timings[k])
    if step.errors:  # the server's side of it, before its log goes with the data directory
        step.errors += [f"server log: {line}" for s in servers for line in s.problems()]
    return step


# ------------------------------------------------------------------------------ search


@dataclass
class Search:
    """The capacity search for one database and worker count."""

    database: str
    workers: int
    steps: list[Step] = field(default_factory=list)
    capacity: int = 0
    confirm: list[Step] = field(default_factory=list)
    baseline: Step | None = None


def search(database: str, workers: int, measure: Callable[[int, int], Step], *,
           limit_ms: float, start: int, maximum: int, resolution: int, repeats: int) -> Search:
    """Doubling, then bisection, then confirmation repeats (see the module docstring).

    ``measure(n, seed)`` runs one step with ``n`` bots.
    """
    out = Search(database, workers)
    out.baseline = measure(1, 7)
    lo, hi = 0, None
    n = start
    while n <= maximum:
        step = measure(n, n)
        out.steps.append(step)
        if step.passes(limit_ms):
            lo = n
            n *= 2
        else:
            hi = n
            break
    if hi is None:
        hi = min(n, maximum + 1)
    while hi - lo > max(resolution, math.ceil(lo * 0.1)):
        mid = (lo + hi) // 2
        step = measure(mid, mid)
        out.steps.append(step)
        if step.passes(limit_ms):
            lo = mid
        else:
            hi = mid
    while lo > 0:  # confirm: the median p95 of repeats must pass too
        out.confirm = [measure(lo, 1000 + lo * 10 + r) for r in range(repeats)]
        p95 = statistics.median(s.pct(95) for s in out.confirm)
        if p95 < limit_ms and all(not s.errors for s in out.confirm):
            break
        out.steps += out.confirm
        out.confirm = []
        lo = max(0, lo - max(resolution, math.ceil(lo * 0.1)))
    out.capacity = lo
    return out


def engine_alone(steps: int = 30) -> tuple[float, float]:
    """Median and p95 (ms) of one in-process engine step (update, propose, simulate, record)."""
    from server.participants.engine import LearningEngine
    from study.config import default_config
    from study.learners import Rating

    config = default_config()
    engine = LearningEngine()
    times = []
    try:
        it = engine.start(config, (3.0, 0.0), seed=1)
        for _ in range(steps):
            shown = it.shown
            assert shown is not None
            t0 = time.perf_counter()
            rating = Rating(np.asarray(shown.theta, dtype=float), 0.6)
            it = engine.step(config, (3.0, 0.0), it.learner_state, rating)
            times.append((time.perf_counter() - t0) * 1000.0)
    finally:
        engine.close()
    return float(np.median(times)), float(np.percentile(times, 95))


def report(results: list[Search], *, think: float, limit_ms: float, seconds: float,
           ramp: float, engine: tuple[float, float]) -> str:
    """The Markdown report."""
    lines = [
        f"## throwlab bench load (think time {think:g} s, p95 limit {limit_ms:g} ms, zero "
        f"errors; {ramp:g} s ramp + {seconds:g} s steady state per step; {os.cpu_count()} CPUs)",
        "",
        "| database | workers | capacity (bots) | p95 at capacity (median of repeats, ms) | "
        "p50 | ratings/s | 1 bot alone: p50 / p95 (ms) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        conf = r.confirm
        p95 = statistics.median(s.pct(95) for s in conf) if conf else math.nan
        p50 = statistics.median(s.pct(50) for s in conf) if conf else math.nan
        rate = statistics.median(len(s.latencies) / s.window_s for s in conf) if conf \
            else math.nan
        b = r.baseline
        base = f"{b.pct(50):.1f} / {b.pct(95):.1f}" if b else "–"
        lines.append(f"| {r.database} | {r.workers} | {r.capacity} | {p95:.1f} | {p50:.1f} | "
                     f"{rate:.1f} | {base} |")
    lines += [
        "",
        f"Engine alone, in-process (PoWER step + rollout + dynamic sim + recording): "
        f"p50 {engine[0]:.1f} ms, p95 {engine[1]:.1f} ms.",
        "",
        "Every step (steady-state ratings; parts are medians of the server's Server-Timing, ms; "
        "rest = latency − parts: HTTP, framework, queueing; CPU in cores):",
        "",
        "| database | workers | bots | p50 | p95 | p99 | errors | " + " | ".join(PARTS)
        + " | rest | server CPU | bots CPU | machine busy |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |" + " ---: |" * (len(PARTS) + 4),
    ]
    for r in results:
        for s in ([r.baseline] if r.baseline else []) + r.steps + r.confirm:
            parts = " | ".join(f"{s.part(p):.1f}" for p in PARTS)
            lines.append(
                f"| {r.database} | {r.workers} | {s.bots} | {s.pct(50):.1f} | {s.pct(95):.1f} | "
                f"{s.pct(99):.1f} | {len(s.errors)} | {parts} | {s.rest():.1f} | "
                f"{s.server_cpu:.2f} | {s.client_cpu:.2f} | {100 * s.machine_busy:.0f} % |")
    errors = [e for r in results for s in r.steps + r.confirm for e in s.errors][:10]
    if errors:
        lines += ["", "First errors:", *[f"- {e[:300]}" for e in errors]]
    return "\n".join(lines)


def main(databases: list[str], workers: list[int], postgres_url: str | None, *, think: float,
         limit_ms: float, start: int, maximum: int, resolution: int, ramp: float,
         seconds: float, repeats: int, server_env: dict[str, str] | None = None) -> str:
    """Run the benchmark for every database × worker count; returns the report."""
    from server.core.studyconfig import rater_factory

    make_rater = rater_factory(None)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    engine = engine_alone()
    results = []
    for database in databases:
        if database == "postgres" and not postgres_url:
            log("  postgres: no --postgres-url (or THROWLAB_TEST_POSTGRES_URL): skipped")
            continue
        for w in workers:

            def measure(n: int, seed: int, database: str = database, w: int = w) -> Step:
                with fresh_server(database, w, postgres_url, server_env) as server:
                    step = run_step(server, n, think, ramp, seconds, make_rater, seed)
                ok = "pass" if step.passes(limit_ms) else "FAIL"
                log(f"  {database}, {w} worker(s), {n:4d} bots: p50 {step.pct(50):7.1f} ms, "
                    f"p95 {step.pct(95):7.1f} ms, {len(step.latencies)} ratings, "
                    f"{len(step.errors)} errors, server CPU {step.server_cpu:.2f} cores: {ok}")
                return step

            results.append(search(database, w, measure, limit_ms=limit_ms, start=start,
                                  maximum=maximum, resolution=resolution, repeats=repeats))
    text = report(results, think=think, limit_ms=limit_ms, seconds=seconds, ramp=ramp,
                  engine=engine)
    if server_env:
        text += "\n\nServer settings: " + ", ".join(f"{k}={v}" for k, v in server_env.items())
    return text

