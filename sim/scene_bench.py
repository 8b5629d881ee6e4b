"""``throwlab bench sim``: how fast the scene throws, against PyBullet's raw step rate.

Each repeat, in the same process and the same :class:`~sim.ThrowScene`:

* **raw step**: the time of one bare ``stepSimulation`` of the scene (arm held by constant
  torques, ball in free flight), the floor under every dynamic throw: a dynamic throw needs
  ``steps`` of them, so ``steps × raw step`` is the limit our per-step Python (state reads,
  inverse dynamics, torque commands, frame recording) is compared with;
* **dynamic**: ``throws`` throws (the demonstration and throws explored around it), ms each;
* **kinematic, single**: the same throws with ``mode="kinematic"``, one call each;
* **kinematic, batch**: ``batch`` explored throws in one :meth:`~sim.ThrowScene.throw_batch`
  call, ms per throw.

The table shows the median over the repeats (and the spread). Targets: dynamic ≤ 15 ms per
throw, kinematic ≤ 0.2 ms per throw in batch (108,000 throws of a batch study then take at most
27 min dynamic or 22 s kinematic on one core).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np
import pybullet as pb

from sim.demonstration import explore, load_demonstration
from sim.scene import ThrowScene

TARGET_DYNAMIC_MS = 15.0
TARGET_KINEMATIC_BATCH_MS = 0.2


@dataclass(frozen=True)
class SimBenchResult:
    """Medians (and min/max) over the repeats.

    Attributes:
        repeats: number of repeats.
        raw_step_us: one bare ``stepSimulation`` (µs).
        steps_per_throw: mean ``stepSimulation`` calls of a dynamic throw.
        dynamic_ms: ms per dynamic throw.
        kinematic_ms: ms per single kinematic throw.
        batch_ms: ms per throw in a kinematic batch.
        spread: (min, max) over the repeats of each of the four timings, same keys.
    """

    repeats: int
    raw_step_us: float
    steps_per_throw: float
    dynamic_ms: float
    kinematic_ms: float
    batch_ms: float
    spread: dict[str, tuple[float, float]]

    @property
    def dynamic_limit_ms(self) -> float:
        """What a dynamic throw would cost if stepping were all it did (ms)."""
        return self.steps_per_throw * self.raw_step_us / 1000.0


def _raw_step_us(scene: ThrowScene, n: int) -> float:
    c = scene._client
    pb.restoreState(scene._state, physicsClientId=c)
    hold = pb.calculateInverseDynamics(scene._robot, [0.0] * 7, [0.0] * 7, [0.0] * 7,
                                       physicsClientId=c)
    pb.setJointMotorControlArray(scene._robot, scene._joints, pb.TORQUE_CONTROL,
                                 forces=list(hold), physicsClientId=c)
    pb.resetBaseVelocity(scene._ball, (3.0, 0.0, 2.0), (0.0, 0.0, 0.0), physicsClientId=c)
    step = pb.stepSimulation
    t0 = time.perf_counter()
    for _ in range(n):
        step(physicsClientId=c)
    return (time.perf_counter() - t0) / n * 1e6


def run(repeats: int = 5, throws: int = 40, batch: int = 1000, raw_steps: int = 4000,
        seed: int = 0) -> SimBenchResult:
    """Measure; see the module docstring.

    Args:
        repeats: how many times to repeat every measurement (median reported).
        throws: dynamic (and single kinematic) throws per repeat.
        batch: throws in the kinematic batch.
        raw_steps: bare ``stepSimulation`` calls timed per repeat.
        seed: seed of the explored throws.
    """
    if min(repeats, throws, batch, raw_steps) < 1:
        raise ValueError("repeats, throws, batch and raw_steps must be positive")
    demo = load_demonstration()
    singles = [demo, *explore(demo, throws - 1, seed=seed)]
    q_batch = np.stack([d.q for d in explore(demo, batch, seed=seed + 1)])
    rows: dict[str, list[float]] = {k: [] for k in ("raw", "dynamic", "kinematic", "batch")}
    steps: list[int] = []
    with ThrowScene() as scene:
        # warm-up (first-touch page faults, caches)
        scene.throw(demo.t, demo.q, release_time=demo.release_time, mode="dynamic")
        scene.throw_batch(demo.t, q_batch[:10], release_time=demo.release_time)
        for _ in range(repeats):
            rows["raw"].append(_raw_step_us(scene, raw_steps))
            t0 = time.perf_counter()
            for d in singles:
                r = scene.throw(d.t, d.q, release_time=d.release_time, mode="dynamic")
                steps.append(r.steps)
            rows["dynamic"].append((time.perf_counter() - t0) / len(singles) * 1e3)
            t0 = time.perf_counter()
            for d in singles:
                scene.throw(d.t, d.q, release_time=d.release_time, mode="kinematic")
            rows["kinematic"].append((time.perf_counter() - t0) / len(singles) * 1e3)
            t0 = time.perf_counter()
            scene.throw_batch(demo.t, q_batch, release_time=demo.release_time)
            rows["batch"].append((time.perf_counter() - t0) / batch * 1e3)
    med = {k: float(np.median(v)) for k, v in rows.items()}
    return SimBenchResult(
        repeats=repeats, raw_step_us=med["raw"], steps_per_throw=float(np.mean(steps)),
        dynamic_ms=med["dynamic"], kinematic_ms=med["kinematic"], batch_ms=med["batch"],
        spread={k: (float(min(v)), float(max(v))) for k, v in rows.items()})


def report(res: SimBenchResult, out: TextIO = sys.stdout, throws: int = 40,
           batch: int = 1000) -> None:
    """Print the table of :func:`run`'s result."""
    s = res.spread
    out.write(f"throwlab bench sim: median of {res.repeats} repeats (min–max), one core\n\n")
    out.write("| measure | per throw | limit in the same run | target |\n")
    out.write("| --- | --- | --- | --- |\n")
    out.write(f"| raw stepSimulation (this scene) | {res.raw_step_us:.2f} µs per step "
              f"({s['raw'][0]:.2f}–{s['raw'][1]:.2f}) | — | — |\n")
    out.write(f"| dynamic, {throws} throws | {res.dynamic_ms:.2f} ms "
              f"({s['dynamic'][0]:.2f}–{s['dynamic'][1]:.2f}) | "
              f"{res.dynamic_limit_ms:.2f} ms = {res.steps_per_throw:.0f} steps × "
              f"{res.raw_step_us:.2f} µs ({res.dynamic_ms / res.dynamic_limit_ms:.1f}× the "
              f"limit) | ≤ {TARGET_DYNAMIC_MS:g} ms |\n")
    out.write(f"| kinematic, single throws | {res.kinematic_ms:.3f} ms "
              f"({s['kinematic'][0]:.3f}–{s['kinematic'][1]:.3f}) | "
              f"{res.dynamic_ms / res.kinematic_ms:.0f}× faster than dynamic | — |\n")
    out.write(f"| kinematic, batch of {batch} | {res.batch_ms:.4f} ms "
              f"({s['batch'][0]:.4f}–{s['batch'][1]:.4f}) | "
              f"{res.dynamic_ms / res.batch_ms:.0f}× faster than dynamic | "
              f"≤ {TARGET_KINEMATIC_BATCH_MS:g} ms |\n")
    ok_d = res.dynamic_ms <= TARGET_DYNAMIC_MS
    ok_k = res.batch_ms <= TARGET_KINEMATIC_BATCH_MS
    out.write(f"\ndynamic target {'met' if ok_d else 'MISSED'}, "
              f"kinematic batch target {'met' if ok_k else 'MISSED'}; "
              f"108,000 throws: {108_000 * res.dynamic_ms / 60_000:.1f} min dynamic, "
              f"{108_000 * res.batch_ms / 1000:.1f} s kinematic\n")


def main(repeats: int = 5, throws: int = 40, batch: int = 1000) -> SimBenchResult:
    """Run and print (what ``throwlab bench sim`` does)."""
    res = run(repeats=repeats, throws=throws, batch=batch)
    report(res, throws=throws, batch=batch)
    return res


if __name__ == "__main__":  # pragma: no cover
    main()
