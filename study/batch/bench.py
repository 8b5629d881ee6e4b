"""Benchmark of ``throwlab reproduce``: wall time of the default grid, throws per second per core.

Run with ``throwlab bench reproduce``. For each physics mode it measures, in the same run:

- **grid**: the whole default grid (3 rewards × 10 targets × 30 trials × 120 iterations =
  108,000 throws) through :func:`study.batch.runner.run_grid` on a local process pool, median of
  ``repeats`` runs (kinematic). Dynamic mode runs ``dynamic_trials`` trials per (reward, target)
  and extrapolates to the full grid (clearly labelled), unless ``dynamic_trials`` is the grid's 30.
- **baseline, one by one**: the same trials without lockstep (every trial rolled out and thrown
  alone, one process): what the batching buys.
- **baseline, raw sim**: only the physics of the same number of throws (rollouts precomputed):
  ``ThrowScene.throw_batch`` in chunks of 75 (kinematic: vectorised; dynamic: one PyBullet throw
  after the other), one process. The learning loop cannot be faster per core than this.
- **rollouts** (kinematic section): the same number of DMP rollouts in chunks of 75, through the
  linear operator the runner uses (:meth:`study.dmp.DMP.operator`) and through the step loop of
  :meth:`study.dmp.DMP.rollout` (what the runner used before).

Every row gives the wall time, throws per second (per core: divided by the processes used), the
CPU seconds of this process and its workers, throws per CPU second, and the 1-minute load
average before and after. The machine may be shared with other work: the wall time then says
what this run got, the CPU figures what the code costs. Each figure is the run of median wall
time of the repeats, and baselines are measured in the same run. Nothing here asserts on time.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.modes import PHYSICS_MODES, PhysicsMode
from study.batch import executors
from study.batch.runner import RunContext, run_grid
from study.batch.settings import RunSettings, load_study_config, settings_from_config
from study.thrower import Thrower


@dataclass
class Measurement:
    name: str
    throws: int
    seconds: float  # median wall time
    cores: int
    note: str = ""
    cpu_seconds: float = float("nan")  # CPU time of this process and its workers (median run)
    load: tuple[float, float] = (float("nan"), float("nan"))  # 1-min load average before, after

    @property
    def throws_per_s(self) -> float:
        return self.throws / self.seconds if self.seconds > 0 else float("nan")

    @property
    def per_core(self) -> float:
        return self.throws_per_s / self.cores

    @property
    def per_cpu_second(self) -> float:
        """Throws per CPU second: what a core gives when it is not shared."""
        return self.throws / self.cpu_seconds if self.cpu_seconds > 0 else float("nan")


@dataclass
class _Timing:
    wall: float
    cpu: float
    load: tuple[float, float]


def _cpu_now() -> float:
    """CPU seconds of this process and of its finished (waited-for) children."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover - not available
        return float("nan")


def _median_time(fn: object, repeats: int) -> _Timing:
    """Run ``fn`` ``repeats`` times; the run of median wall time (wall, CPU, load around it)."""
    runs = []
    for _ in range(repeats):
        load0, cpu0, t0 = _load(), _cpu_now(), time.perf_counter()
        fn()  # type: ignore[operator]
        runs.append(_Timing(time.perf_counter() - t0, _cpu_now() - cpu0, (load0, _load())))
    runs.sort(key=lambda r: r.wall)
    return runs[(len(runs) - 1) // 2]


def _grid_settings(physics: PhysicsMode, trials: int, iterations: int | None = None) -> RunSettings:
    cfg = load_study_config(None)
    return settings_from_config(cfg, trials=trials, iterations=iterations, physics=physics)


def _run_grid(settings: RunSettings, workers: int, lockstep: bool = True) -> None:
    pool = executors.make_executor("local", workers)
    try:
        with tempfile.TemporaryDirectory(prefix="throwlab-bench-") as tmp:
            run_grid(settings, Path(tmp) / "run", pool, lockstep=lockstep)
    finally:
        pool.close()


def _explored(settings: RunSettings, n: int) -> tuple[Thrower, np.ndarray, np.ndarray]:
    """The worker's thrower, ``n`` explored θ (up to 300 distinct, repeated) and their targets."""
    ctx = RunContext(settings)
    rng = np.random.default_rng(0)
    n_unique = min(n, 300)
    thetas = ctx.learner(0).peek(n_unique)
    targets = np.stack([rng.uniform(2.4, 4.0, n_unique), np.zeros(n_unique)], axis=1)
    idx = np.arange(n) % n_unique
    return ctx.thrower, thetas[idx], targets[idx]


def _raw_sim(settings: RunSettings, n_throws: int, chunk: int = 75) -> Callable[[], None]:
    """The physics alone of ``n_throws`` explored throws (one process), ready to time: the
    set-up and the rollouts happen here, outside the timing."""
    thrower, thetas, targets = _explored(settings, n_throws)
    work = [(thrower.operator(thetas[i: i + chunk], accelerations=False), targets[i: i + chunk])
            for i in range(0, n_throws, chunk)]

    def run() -> None:
        for traj, tg in work:
            thrower.scene.throw_batch(traj.t, traj.q, release_time=thrower.release_time,
                                    targets=tg, mode=settings.physics, qd=traj.qd)

    return run


def _rollouts(settings: RunSettings, n: int, step_loop: bool, chunk: int = 75
              ) -> Callable[[], None]:
    """``n`` DMP rollouts in chunks, by the operator or the step loop, ready to time."""
    thrower, thetas, _ = _explored(settings, n)

    def run() -> None:
        for i in range(0, n, chunk):
            if step_loop:
                thrower.dmp.rollout(thrower.settings.dt, theta=thetas[i: i + chunk])
            else:
                thrower.operator(thetas[i: i + chunk], accelerations=False)

    return run


def bench(
    physics: tuple[PhysicsMode, ...] = PHYSICS_MODES,
    workers: int | None = None,
    repeats: int = 3,
    dynamic_trials: int = 3,
    trials: int = 30,
    iterations: int | None = None,
) -> list[Measurement]:
    """Measure every figure of the module docstring; returns them for :func:`report`."""
    workers = workers or executors.default_workers()
    out: list[Measurement] = []

    def add(name: str, throws: int, timing: _Timing, cores: int, note: str,
            factor: float = 1.0) -> None:
        out.append(Measurement(name, throws, timing.wall * factor, cores, note,
                               timing.cpu * factor, timing.load))

    for mode in physics:
        grid_trials = trials if mode == "kinematic" else min(dynamic_trials, trials)
        settings = _grid_settings(mode, grid_trials, iterations)
        full = _grid_settings(mode, trials, iterations)
        reps = repeats if mode == "kinematic" else 1
        timing = _median_time(lambda s=settings: _run_grid(s, workers), reps)
        n = settings.grid.n_throws
        if grid_trials != trials:
            factor = full.grid.n_throws / n
            add(f"{mode}: full grid (extrapolated)", full.grid.n_throws, timing, workers,
                f"measured {n:,} throws ({grid_trials} of {trials} trials per target), "
                f"extrapolated ×{factor:g}", factor)
        else:
            add(f"{mode}: full grid", n, timing, workers, f"median of {reps}")
        # baselines on a slice: one trial per (reward, target), in this process
        base = _grid_settings(mode, 1, iterations)
        timing = _median_time(lambda b=base: _run_grid(b, 1, lockstep=True), reps)
        add(f"{mode}: lockstep, 1 process", base.grid.n_throws, timing, 1,
            "one trial per (reward, target)")
        timing = _median_time(lambda b=base: _run_grid(b, 1, lockstep=False), reps)
        add(f"{mode}: baseline one-by-one, 1 process", base.grid.n_throws, timing, 1,
            "same trials, no lockstep")
        timing = _median_time(_raw_sim(base, base.grid.n_throws), reps)
        add(f"{mode}: baseline raw sim, 1 process", base.grid.n_throws, timing, 1,
            "physics only (throw_batch), rollouts precomputed")
        if mode == "kinematic":
            n_roll = base.grid.n_throws
            for step_loop, what in ((False, "DMP operator"), (True, "DMP step loop")):
                timing = _median_time(_rollouts(base, n_roll, step_loop), reps)
                add(f"rollouts only, {what}, 1 process", n_roll, timing, 1,
                    "as many rollouts as throws, chunks of 75" + (
                        " (the runner before the operator)" if step_loop else ""))
    return out


def report(measurements: list[Measurement]) -> str:
    """The measurements as a Markdown table, with the machine's cores and load."""
    lines = [
        f"{os.cpu_count()} cores on this machine; load = 1-minute load average before → after "
        "(the machine may be shared: CPU seconds and throws per CPU second do not depend on it "
        "as much as the wall time does).",
        "",
        "| what | throws | wall time (s) | throws/s | throws/s/core | CPU (s) | "
        "throws per CPU s | load | note |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for m in measurements:
        lines.append(
            f"| {m.name} | {m.throws:,} | {m.seconds:.2f} | {m.throws_per_s:,.0f} | "
            f"{m.per_core:,.0f} | {m.cpu_seconds:.1f} | {m.per_cpu_second:,.0f} | "
            f"{m.load[0]:.1f} → {m.load[1]:.1f} | {m.note} |"
        )
    return "\n".join(lines)
