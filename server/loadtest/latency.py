"""``throwlab bench latency``: rating → next throw ready, with 1 bot and with 20 concurrent bots.

What is measured, in one run of the command:

- **latency** (the figure): a real ``throwlab serve`` process on a fresh data directory (SQLite, one
  worker) on a free loopback port, driven by simulated participants (:mod:`server.loadtest.bots`)
  with the given think time; the time from sending a rating POST to holding the answer, which
  carries the next throw already simulated, recorded and committed. p50 and p95 over all ratings of
  a repeat; the reported figure is the median over the repeats.
- **where the time goes**: the server's ``Server-Timing`` header of every rating (timed inside
  the server): database read, learner (PoWER restore/update/propose/serialise), DMP rollout,
  simulation, recording, writing the recording file, database write (with commit) and reading
  the answer back; *rest* is the client latency minus those (HTTP, JSON, framework, queueing).
- **baselines** (same run): the engine alone in-process (one PoWER step with simulation and
  recording, no HTTP, no database) and ``GET`` of the participant state over HTTP (HTTP plus a
  database read, no learning). The latency cannot be lower than the first; the second is what
  any request costs.

The machine is shared and noisy: figures are medians of the repeats; nothing asserts on time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from server.core.studyconfig import rater_factory
from server.loadtest.bots import BotsReport, run_bots
from server.loadtest.live import live_server

PARTS = ("db_read", "learner", "rollout", "sim", "record", "files", "db_write", "state")


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) used so far by process ``pid`` and its child processes
    (uvicorn's workers), from ``/proc``; 0 where ``/proc`` is not available."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    pids = [pid]
    with contextlib.suppress(OSError):
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                with contextlib.suppress(OSError), open(f"/proc/{entry}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        pids.append(int(entry))
    total = 0.0
    for p in pids:
        with contextlib.suppress(OSError), open(f"/proc/{p}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


@dataclass
class Scenario:
    """One load level's figures over the repeats."""

    bots: int
    p50: list[float] = field(default_factory=list)
    p95: list[float] = field(default_factory=list)
    ratings: list[int] = field(default_factory=list)
    errors: list[int] = field(default_factory=list)
    pooled: list[float] = field(default_factory=list)  # every rating's latency, all repeats
    cpu_ms: list[float] = field(default_factory=list)  # server CPU per rating, per repeat
    parts: dict[str, list[float]] = field(default_factory=dict)  # median per repeat

    def add(self, report: BotsReport) -> None:
        self.p50.append(report.percentile(50))
        self.p95.append(report.percentile(95))
        self.ratings.append(len(report.latencies_ms))
        self.errors.append(len(report.errors))
        self.pooled.extend(report.latencies_ms)
        timings = [t for r in report.results for t in r.server_timings]
        for part in (*PARTS, "total"):
            values = [t.get(part, 0.0) for t in timings]
            self.parts.setdefault(part, []).append(float(np.median(values)) if values else 0.0)
        rest = [
            lat_ - sum(t.get(p, 0.0) for p in PARTS)
            for r in report.results
            for lat_, t in zip(r.latencies_ms, r.server_timings, strict=False)
        ]
        self.parts.setdefault("rest", []).append(float(np.median(rest)) if rest else 0.0)

    def row(self) -> str:
        med = statistics.median
        pooled = np.percentile(self.pooled, [50, 95]) if self.pooled else [math.nan] * 2
        cpu = med(self.cpu_ms) if self.cpu_ms else math.nan
        return (f"| {self.bots} | {med(self.p50):.1f} | {med(self.p95):.1f} | "
                f"{min(self.p95):.1f}–{max(self.p95):.1f} | {pooled[0]:.1f} / {pooled[1]:.1f} | "
                f"{cpu:.1f} | {sum(self.ratings)} | {sum(self.errors)} |")


def engine_baseline(steps: int = 120, window: int = 30) -> dict[str, tuple[float, float]]:
    """The engine alone, in-process (update, propose, simulate, record): median and p95 (ms)
    of its first ``window`` steps and of its last ``window`` (the learner state grows with the
    run: every θ so far is in it), and the learner's share of the last steps."""
    from server.participants.engine import LearningEngine
    from study.config import default_config
    from study.learners import Rating

    config = default_config()
    engine = LearningEngine()
    times: list[float] = []
    learner: list[float] = []
    try:
        it = engine.start(config, (3.0, 0.0), seed=1)
        for _ in range(steps - 1):
            shown = it.shown
            assert shown is not None
            t0 = time.perf_counter()
            rating = Rating(np.asarray(shown.theta, dtype=float), 0.6)
            it = engine.step(config, (3.0, 0.0), it.learner_state, rating)
            times.append((time.perf_counter() - t0) * 1000.0)
            learner.append(it.timings.get("learner", 0.0))
    finally:
        engine.close()

    def stats(values: list[float]) -> tuple[float, float]:
        return float(np.median(values)), float(np.percentile(values, 95))

    return {"first": stats(times[:window]), "last": stats(times[-window:]),
            "learner_first": stats(learner[:window]), "learner_last": stats(learner[-window:])}


async def _get_baseline(url: str, n: int = 50) -> tuple[float, float]:
    async with httpx.AsyncClient(base_url=url) as client:
        r = await client.post("/api/studies/demo/participants", json={})
        token = r.json()["token"]
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            await client.get(f"/api/participants/{token}")
            times.append((time.perf_counter() - t0) * 1000.0)
    return float(np.median(times)), float(np.percentile(times, 95))


def latency(
    bots: list[int],
    think_time: float,
    seconds: float,
    repeats: int,
    workers: int = 1,
    baseline_steps: int = 120,
    sqlite_synchronous: str = "FULL",
) -> str:
    """Run the benchmark; returns a Markdown report (progress goes to standard error)."""
    make_rater = rater_factory(None)
    load_before = os.getloadavg()
    scenarios = {n: Scenario(n) for n in bots}
    get_base: list[tuple[float, float]] = []
    window = min(30, max(1, baseline_steps // 4))
    eng_base = engine_baseline(baseline_steps, window=window)
    for rep in range(repeats):
        for n in bots:
            info: dict[str, int] = {}
            with tempfile.TemporaryDirectory(prefix="throwlab-bench-") as tmp, \
                    live_server(Path(tmp), workers=workers, info=info,
                                env={"THROWLAB_SQLITE_SYNCHRONOUS": sqlite_synchronous}) as url:
                if n == bots[0]:
                    get_base.append(asyncio.run(_get_baseline(url)))
                cpu0 = cpu_seconds(info["pid"])
                report = asyncio.run(run_bots(url, "demo", n, think_time, make_rater,
                                              seed=rep * 1000 + n, duration=seconds))
                cpu = cpu_seconds(info["pid"]) - cpu0
                scenarios[n].add(report)
                if report.latencies_ms:
                    scenarios[n].cpu_ms.append(cpu * 1000.0 / len(report.latencies_ms))
                print(f"  repeat {rep + 1}/{repeats}, {n} bots: {report.summary()}",
                      file=sys.stderr)
                for err in report.errors[:5]:
                    print(f"    error: {err}", file=sys.stderr)
    med = statistics.median
    lines = [
        f"## throwlab bench latency ({repeats} repeats × {seconds:.0f} s, think time "
        f"{think_time:g} s, {workers} worker(s), SQLite synchronous={sqlite_synchronous}, "
        f"{os.cpu_count()} CPUs)",
        "",
        f"Machine load average (1 min) before / after: {load_before[0]:.1f} / "
        f"{os.getloadavg()[0]:.1f} (the machine is shared; latencies spread with its load).",
        "",
        "Rating POST → next state with the next throw ready (ms; median over repeats):",
        "",
        "| bots | p50 | p95 | p95 range over repeats | pooled p50 / p95 | server CPU per rating "
        "| ratings | errors |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[s.row() for s in scenarios.values()],
        "",
        "Where the time goes (ms, median per rating, median over repeats; Server-Timing):",
        "",
        "| bots | " + " | ".join((*PARTS, "rest", "total")) + " |",
        "| ---: |" + " ---: |" * (len(PARTS) + 2),
    ]
    for s in scenarios.values():
        vals = [med(s.parts.get(p, [0.0])) for p in (*PARTS, "rest", "total")]
        lines.append(f"| {s.bots} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
    lines += [
        "",
        "Baselines measured in the same run:",
        "- engine alone, in-process (PoWER step + rollout + dynamic sim + recording), one run "
        f"of {baseline_steps} iterations: the first {window} p50 {eng_base['first'][0]:.1f} ms, "
        f"p95 {eng_base['first'][1]:.1f} ms; the last {window} p50 {eng_base['last'][0]:.1f} ms, "
        f"p95 {eng_base['last'][1]:.1f} ms (of which the learner, restoring and saving its "
        f"growing JSON state: {eng_base['learner_first'][0]:.1f} → "
        f"{eng_base['learner_last'][0]:.1f} ms)",
        f"- GET participant state over HTTP (1 client): p50 "
        f"{med(g[0] for g in get_base):.1f} ms, p95 {med(g[1] for g in get_base):.1f} ms",
        "",
        "(server CPU per rating = the server process's CPU time during the measurement divided "
        "by the ratings: it includes the shown/recording/state requests around each rating and "
        "depends little on how busy the rest of the machine is. "
        "rest = client latency − the server's parts: HTTP, JSON, framework, queueing behind "
        "other requests; total = the server's own time for the request. Each bot starts a "
        f"fresh run, so a {seconds:.0f} s window covers the first "
        f"~{seconds / (think_time + 0.1) if think_time > 0 else 0:.0f} iterations of a run; "
        "late iterations cost the learner more, see the engine baseline.)",
    ]
    return "\n".join(lines)
