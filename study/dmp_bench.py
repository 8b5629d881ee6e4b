"""``throwlab bench dmp``: DMP rollout time, one rollout and per rollout in a batch.

The setting is the batch runner's: 7 joints, 25 kernels per joint, a 1.5 s movement rolled out
at 240 Hz (361 samples), a batch of 300 parameter vectors θ (the demonstration's θ plus PoWER-like
exploration, σ_w = 30, σ_g = 0.02 rad, σ_y0 = 0.01 rad). The demonstration is the smooth 7-joint
one of the DMP tests (minimum-jerk reaches plus rest-to-rest swings).

Baselines, measured in the same run on the same settings (α_z = 48, β_z = 12, 25 kernels,
1.5 s at 240 Hz): ``movement_primitives``' ``DMP.open_loop`` (its default, Cython RK4 step) and
``pydmps``' ``DMPs_discrete.rollout`` (τ = 1/1.5 on dt = 1/240 s). Neither has a batch mode,
so their per-rollout time in a batch is a loop over different parameter vectors. Each library
fits the demonstration itself; the RMS column shows how well its rollout reproduces it.

Every figure is the median over the repeats. The benchmark-only libraries come with the
``bench`` extra (``pip install -e '.[bench]'``); a missing one is reported and skipped.
"""

from __future__ import annotations

import importlib.metadata
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from study.dmp import DMP, ParameterLayout

N_JOINTS = 7
N_KERNELS = 25
DURATION = 1.5
RATE = 240.0
ALPHA_Z = 48.0


@dataclass(frozen=True)
class BenchRow:
    """One implementation's figures (µs per rollout; None where not measured)."""

    name: str
    single_us: float | None
    batch_us: float | None
    rms: float | None
    note: str = ""


def demonstration() -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's smooth 7-joint demonstration: t (361,), Y (361, 7)."""
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    s = (t / DURATION)[:, None]
    start = np.linspace(-0.5, 0.8, N_JOINTS)
    goal = start + np.linspace(1.2, -0.9, N_JOINTS)
    swing = np.linspace(0.4, -0.3, N_JOINTS)
    min_jerk = 10 * s**3 - 15 * s**4 + 6 * s**5
    Y = start + (goal - start) * min_jerk + swing * np.sin(np.pi * s) ** 2 * np.sin(2 * np.pi * s)
    return t, Y


def _median_us(run: Callable[[], object], per_call: int, repeats: int) -> float:
    """Median over ``repeats`` of the time of one ``run()`` divided by ``per_call``, in µs."""
    run()  # warm-up: caches, lazy imports
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) / per_call * 1e6)
    return statistics.median(times)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))
    return float(np.sqrt(np.mean((a[:n] - b[:n]) ** 2)))


def _throwlab(t: np.ndarray, Y: np.ndarray, thetas: np.ndarray, repeats: int) -> BenchRow:
    dmp = DMP.fit(t, Y, n_kernels=N_KERNELS, alpha_z=ALPHA_Z)
    singles = 10
    single = _median_us(lambda: [dmp.rollout(dt=1 / RATE) for _ in range(singles)], singles,
                        repeats)
    batch = _median_us(lambda: dmp.rollout(dt=1 / RATE, theta=thetas), len(thetas), repeats)
    return BenchRow("throwlab study.dmp", single, batch, _rms(dmp.rollout(dt=1 / RATE).q, Y))


def _movement_primitives(t: np.ndarray, Y: np.ndarray, thetas: np.ndarray, repeats: int,
                         baseline_rollouts: int) -> BenchRow:
    name = "movement_primitives DMP.open_loop"
    try:
        from movement_primitives.dmp import DMP as MPDMP
    except ImportError as error:
        return BenchRow(name, None, None, None, f"not installed ({error.name})")
    dmp = MPDMP(n_dims=N_JOINTS, execution_time=DURATION, dt=1 / RATE,
                n_weights_per_dim=N_KERNELS, alpha_y=ALPHA_Z, beta_y=ALPHA_Z / 4)
    dmp.imitate(t, Y)
    weights, start, goal = dmp.forcing_term.weights_.copy(), dmp.start_y.copy(), dmp.goal_y.copy()
    _, reproduced = dmp.open_loop()
    rms = _rms(reproduced, Y)
    single = _median_us(lambda: [dmp.open_loop() for _ in range(baseline_rollouts)],
                        baseline_rollouts, repeats)
    explored = _explored(thetas[:baseline_rollouts], weights, start, goal)

    def loop() -> None:
        for w, y0, g in explored:
            dmp.forcing_term.weights_[:, :] = w
            dmp.configure(start_y=y0, goal_y=g)
            dmp.open_loop()

    batch = _median_us(loop, len(explored), repeats)
    version = importlib.metadata.version("movement_primitives")
    return BenchRow(f"{name} {version}", single, batch, rms, "no batch mode: a loop")


def _pydmps(t: np.ndarray, Y: np.ndarray, thetas: np.ndarray, repeats: int,
            baseline_rollouts: int) -> BenchRow:
    name = "pydmps DMPs_discrete.rollout"
    try:
        from pydmps.dmp_discrete import DMPs_discrete
    except ImportError as error:
        return BenchRow(name, None, None, None, f"not installed ({error.name})")
    dmp = DMPs_discrete(n_dmps=N_JOINTS, n_bfs=N_KERNELS, dt=1 / RATE,
                        ay=np.full(N_JOINTS, ALPHA_Z), by=np.full(N_JOINTS, ALPHA_Z / 4))
    dmp.imitate_path(Y.T)
    weights, start, goal = dmp.w.copy(), dmp.y0.copy(), dmp.goal.copy()
    tau = 1 / DURATION  # pydmps runs 1 time unit; its τ speeds up: 1 unit in 1.5 s at 240 Hz
    reproduced, _, _ = dmp.rollout(tau=tau)
    rms = _rms(reproduced, Y[1:])  # pydmps records the state after each step
    single = _median_us(lambda: [dmp.rollout(tau=tau) for _ in range(baseline_rollouts)],
                        baseline_rollouts, repeats)
    explored = _explored(thetas[:baseline_rollouts], weights, start, goal)

    def loop() -> None:
        for w, y0, g in explored:
            dmp.w, dmp.y0, dmp.goal = w, y0, g
            dmp.rollout(tau=tau)

    batch = _median_us(loop, len(explored), repeats)
    version = importlib.metadata.version("pydmps")
    return BenchRow(f"{name} {version}", single, batch, rms, "no batch mode: a loop")


def _explored(thetas: np.ndarray, weights: np.ndarray, start: np.ndarray,
              goal: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A baseline's own fitted (w, y0, g), moved by the offsets of throwlab's batch."""
    layout = ParameterLayout(N_JOINTS, N_KERNELS)
    reference = layout.pack(weights, goal, start)
    explored = []
    for offset in thetas - thetas.mean(axis=0):
        w, g, y0 = layout.unpack(reference + offset)
        explored.append((w.copy(), y0.copy(), g.copy()))
    return explored


def run(repeats: int = 7, batch: int = 300, baseline_rollouts: int = 20,
        seed: int = 0) -> list[BenchRow]:
    """Measure every implementation; throwlab's row first.

    Args:
        repeats: repeats of each measurement (the median is reported).
        batch: parameter vectors in throwlab's batch.
        baseline_rollouts: rollouts per repeat for the baselines (their time per rollout does
            not depend on how many: they have no batch mode).
        seed: seed of the exploration noise.
    """
    t, Y = demonstration()
    reference = DMP.fit(t, Y, n_kernels=N_KERNELS, alpha_z=ALPHA_Z)
    sigma = reference.slices.broadcast(w=30.0, g=0.02, y0=0.01)
    rng = np.random.default_rng(seed)
    thetas = reference.theta + sigma * rng.standard_normal((batch, reference.slices.size))
    n_baseline = max(1, min(baseline_rollouts, batch))
    return [_throwlab(t, Y, thetas, repeats),
            _movement_primitives(t, Y, thetas, repeats, n_baseline),
            _pydmps(t, Y, thetas, repeats, n_baseline)]


def report(rows: list[BenchRow], repeats: int, batch: int) -> str:
    """The table of :func:`run`'s rows with the speed-ups of throwlab over each baseline."""
    def us(value: float | None) -> str:
        if value is None:
            return "—"
        return f"{value / 1000:.2f} ms" if value >= 1000 else f"{value:.1f} µs"

    own = rows[0]
    lines = [
        f"DMP rollout: {N_JOINTS} joints, {N_KERNELS} kernels, {DURATION} s at {RATE:.0f} Hz "
        f"({round(DURATION * RATE) + 1} samples), α_z = {ALPHA_Z:.0f}; median of {repeats} "
        "repeats",
        "",
        f"{'implementation':42} {'one rollout':>12} {f'per rollout, batch of {batch}':>28} "
        f"{'RMS vs demo':>12}  note",
    ]
    for row in rows:
        rms = "—" if row.rms is None else f"{row.rms:.1e}"
        lines.append(f"{row.name:42} {us(row.single_us):>12} {us(row.batch_us):>28} "
                     f"{rms:>8} rad  {row.note}")
    lines.append("")
    for row in rows[1:]:
        if row.single_us is None or row.batch_us is None:
            continue
        assert own.single_us is not None and own.batch_us is not None
        lines.append(f"throwlab vs {row.name.split()[0]}: {row.single_us / own.single_us:.1f}× "
                     f"faster for one rollout, {row.batch_us / own.batch_us:.0f}× faster per "
                     f"rollout in a batch of {batch} (target ≥ 20×)")
    return "\n".join(lines)


def main(repeats: int = 7, batch: int = 300, baseline_rollouts: int = 20) -> None:
    """Run the benchmark and print its table."""
    print(report(run(repeats, batch, baseline_rollouts), repeats, batch))
