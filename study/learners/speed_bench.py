"""``throwlab bench learners``: the CPU a learner's proposal costs in the web path, PoWER as the
baseline in the same run.

The web engine handles every rating by restoring the run's learner from its JSON state,
updating it with the rating, taking its next proposal and writing the state back
(:mod:`server.participants.engine`); this measures that learner part (no simulation, no
recording) with ``time.process_time``, for each learner after 1, 10, 60 and 119 ratings of one
run at the middle target, rated by the study's simulated signed rater. The speed learner replays
its ratings on restore, so its cost grows with the run (a participant's run ends at the first
hit); PoWER keeps at most L + 2 rollouts.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence

CHECKPOINTS = (1, 10, 60, 119)
"""Ratings after which a step is measured."""


def bench(kinds: Sequence[str] = ("power", "speed"), repeats: int = 15,
          condition: str = "signed") -> dict[tuple[str, int], float]:
    """Median CPU milliseconds of one web-path learner step, per (learner, ratings so far)."""
    from study.config import default_config
    from study.learners import LearnerSetup, Rating, learner_from_json
    from study.thrower import Thrower, ThrowerSettings

    cfg = default_config()
    thrower = Thrower(ThrowerSettings.from_config(cfg, mode="kinematic"))
    target = ((min(cfg.targets.distances) + max(cfg.targets.distances)) / 2, 0.0)
    out: dict[tuple[str, int], float] = {}
    try:
        for kind in kinds:
            rater = cfg.rater(condition, 0)
            learner = cfg.make_learner(LearnerSetup(
                theta=thrower.dmp.theta, layout=thrower.dmp.slices, seed=1, condition=condition,
                target=target, thrower=thrower), kind)
            states = {}
            for it in range(1, max(CHECKPOINTS) + 1):
                theta = learner.peek(1)[0]
                x, y = thrower.mean_landings(theta[None])[0]
                label = rater.rate(x - target[0], y - target[1])
                rating = Rating(theta, cfg.reward(condition, label), label=str(label))
                if it in CHECKPOINTS:
                    states[it] = (learner.to_json(), rating)
                learner.skip(1)
                learner.update(rating)
            for n, (state, rating) in states.items():
                times = []
                for _ in range(repeats):
                    t0 = time.process_time()
                    restored = learner_from_json(state)
                    restored.update(rating)
                    restored.peek(1)
                    restored.to_json()
                    times.append((time.process_time() - t0) * 1000.0)
                out[(kind, n)] = statistics.median(times)
    finally:
        thrower.close()
    return out


def report(results: dict[tuple[str, int], float]) -> str:
    """A Markdown table: learners × ratings so far, CPU ms, and the ratio to PoWER's."""
    kinds = list(dict.fromkeys(k for k, _ in results))
    head = "| learner | " + " | ".join(f"after {n} ratings (ms)" for n in CHECKPOINTS) + " |"
    lines = [head, "|" + "---|" * (len(CHECKPOINTS) + 1)]
    for kind in kinds:
        cells = []
        for n in CHECKPOINTS:
            ms = results[(kind, n)]
            base = results.get(("power", n))
            ratio = f" ({ms / base:.1f}× PoWER)" if base and kind != "power" else ""
            cells.append(f"{ms:.2f}{ratio}")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
