"""Study results: learning curves (carried forward after a success), first-success statistics,
condition order, and the simulated-rater baseline from the batch runner (cached per config)."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Run
from server.core.settings import Settings
from server.experimenter import results
from study.config import parse_config
from tests.utils.admin import BEARER, admin_client, create_study, run_participant, small_config
from tests.utils.server import ScriptedEngine

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def run(cond: str, pos: int, distances: list[float], success: int | None, pid: int = 1,
        max_it: int = 6, status: str = "finished", target: int = 0) -> results.RunData:
    return results.RunData(
        run_id=pid * 10 + pos, participant_id=pid, condition=cond, position=pos,
        target_index=target, status=status,
        end_reason=("success" if success else "max_iterations") if status == "finished" else None,
        max_iterations=max_it, first_success_iteration=success, distances=distances)


class Params:
    conditions = ("unsigned", "signed")
    target_radius = 0.05
    max_iterations = 6
    targets = ((2.6, 0.0), (3.4, 0.0))


def test_carry_forward_fills_after_the_end_and_over_gaps() -> None:
    out = results.carry_forward([0.5, math.nan, 0.2], 5)
    assert out.tolist() == [0.5, 0.5, 0.2, 0.2, 0.2]
    assert np.isnan(results.carry_forward([], 2)).all()


def test_curves_first_success_and_order() -> None:
    runs = [
        run("unsigned", 0, [0.9, 0.5, 0.04], 3, pid=1),
        run("signed", 1, [0.8, 0.6, 0.3, 0.2, 0.1, 0.1], None, pid=1),
        run("signed", 0, [0.7, 0.03], 2, pid=2),
        run("unsigned", 1, [1.0, 0.8, 0.6, 0.4, 0.2, 0.02], 6, pid=2),
        run("unsigned", 0, [2.0], None, pid=3, status="active"),  # in progress: left out
    ]
    res = results.summarise_study("s", "S", 1, [1], Params(), runs, participants=3,
                            participants_done=2)
    assert res.runs_finished == 4 and res.runs_active == 1 and res.longest_run == 6
    uns = next(c for c in res.curves if c.condition == "unsigned")
    assert uns.n == [2] * 6
    assert uns.mean[0] == pytest.approx(0.95) and uns.mean[2] == pytest.approx(0.32)
    assert uns.mean[5] == pytest.approx((0.04 + 0.02) / 2)  # 0.04 carried forward
    assert uns.se[0] == pytest.approx(np.std([0.9, 1.0], ddof=1) / math.sqrt(2))
    fs = {f["condition"]: f for f in res.first_success}
    assert fs["unsigned"]["successes"] == 2 and fs["unsigned"]["iteration"]["median"] == 4.5
    assert fs["signed"]["success_rate"] == 0.5 and fs["signed"]["iteration"]["min"] == 2
    assert fs["signed"]["true_hits"] == 1 and fs["unsigned"]["true_hits"] == 2
    assert fs["unsigned"]["end_reasons"] == {"success": 2}
    order = {(o["condition"], o["position"]): o for o in res.order}
    assert order[("unsigned", 0)]["iterations_to_success"]["mean"] == 3
    assert order[("signed", 1)]["iterations_to_success"]["mean"] == 6  # censored at max
    assert order[("signed", 1)]["success_rate"] == 0.0
    assert order[("signed", 0)]["final_distance"]["median"] == pytest.approx(0.03)
    assert all(t["p"] is None for t in res.order_tests)  # one run per cell: no test
    assert res.paired["n"] == 2
    # unsigned - signed within participants: 3 - 6 and 6 - 2
    assert res.paired["mean_difference"] == pytest.approx(((3 - 6) + (6 - 2)) / 2)


def test_order_tests_when_there_are_enough_runs() -> None:
    rng = np.random.default_rng(0)
    runs = []
    for pid in range(12):
        first = "unsigned" if pid % 2 else "signed"
        second = "signed" if first == "unsigned" else "unsigned"
        runs.append(run(first, 0, list(rng.uniform(0.1, 1, 6)), int(rng.integers(2, 7)), pid))
        runs.append(run(second, 1, list(rng.uniform(0.1, 1, 6)), int(rng.integers(2, 7)), pid))
    res = results.summarise_study("s", "S", 1, [1], Params(), runs, 12, 12)
    assert all(t["p"] is not None and 0 <= t["p"] <= 1 for t in res.order_tests)
    assert res.paired["n"] == 12 and 0 <= res.paired["p"] <= 1


def test_baseline_is_cut_at_the_raters_first_success_and_cached(tmp_path: Path) -> None:
    config = parse_config(small_config(max_iterations=6))
    cache = results.BaselineCache(tmp_path / "baselines")
    labels = {"unsigned": "5", "signed": "hit"}
    status, base = cache.get(config, labels)
    assert status == "computing" and base is None
    t0 = time.monotonic()
    base = cache.wait(config, labels, timeout=300)
    assert base.conditions == ["unsigned", "signed"] and base.targets == [2.6, 3.4]
    assert base.iterations == 6 and base.physics == "kinematic"
    assert base.trials_per_target == math.ceil(results.BASELINE_TRIALS / 2)
    for cond in base.conditions:
        for ti in range(2):
            assert len(base.rows[cond][ti]) == base.trials_per_target
            for row, first in zip(base.rows[cond][ti], base.first_success[cond][ti],
                                  strict=True):
                if first is not None:  # flat after the rater's success label
                    assert all(v == row[first - 1] for v in row[first - 1:])
    # the batch runner's own store is there; a second get is answered from the cache
    fp = cache.settings_for(config).fingerprint()
    assert (tmp_path / "baselines" / fp / "curves.json").is_file()
    assert (tmp_path / "baselines" / fp / "trials").is_dir()
    elapsed = time.monotonic() - t0
    t1 = time.perf_counter()
    status2, again = results.BaselineCache(tmp_path / "baselines").get(config, labels)
    assert status2 == "ready" and again == base
    assert time.perf_counter() - t1 < elapsed
    # weights: only the participants' targets count
    s_all = results.baseline_summary(base, [1.0, 1.0])
    s_far = results.baseline_summary(base, [0.0, 3.0])
    far_only = np.mean([r for r in base.rows["signed"][1]], axis=0)
    sig = next(c for c in s_far["curves"] if c["condition"] == "signed")
    assert sig["mean"] == pytest.approx(far_only.tolist())
    assert next(f for f in s_all["first_success"] if f["condition"] == "signed")["runs"] == \
        2 * base.trials_per_target
    # another configuration is another baseline
    other = parse_config(small_config(max_iterations=7))
    assert cache.settings_for(other).fingerprint() != fp


def _wait_ready(c: Any, slug: str) -> dict[str, Any]:
    deadline = time.monotonic() + 300
    while True:
        res: dict[str, Any] = c.get(f"/api/admin/studies/{slug}/results", headers=BEARER).json()
        if res["baseline"]["status"] != "computing":
            return res
        assert time.monotonic() < deadline, "baseline never finished"
        time.sleep(0.5)


def test_results_endpoint(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c, "pilot")
        run_participant(c, "pilot", succeed_at={0: 3, 1: None})
        run_participant(c, "pilot", succeed_at={0: None, 1: 2})
        run_participant(c, "pilot", stop_after=2)
        first = c.get("/api/admin/studies/pilot/results", headers=BEARER)
        assert first.status_code == 200 and first.headers["cache-control"] == "no-store"
        res = _wait_ready(c, "pilot")
        assert res["baseline"]["status"] == "ready", res["baseline"]
        assert res["participants"] == 3 and res["participants_done"] == 2
        assert res["runs_finished"] == 4 and res["runs_active"] == 1
        assert res["longest_run"] == 5  # runs without a success go to max_iterations
        assert res["conditions"] == ["unsigned", "signed"] and res["max_iterations"] == 5
        offsets = [math.hypot(o, 0.01) for o in ScriptedEngine.OFFSETS]
        for curve in res["curves"]:
            assert curve["n"] == [2] * 5
            # every run of the scripted engine throws the same sequence; iteration 1 is its first
            assert curve["mean"][0] == pytest.approx(offsets[0])
        base = res["baseline"]
        assert [c["condition"] for c in base["curves"]] == ["unsigned", "signed"]
        # exactly the simulated trials' curves, weighted by the finished runs' targets
        trials = c.app.state.baseline_cache.wait(
            parse_config(small_config(slug="pilot")), {"unsigned": "5", "signed": "hit"},
            timeout=60)
        db = make_engine(settings.database_url)
        with make_sessionmaker(db)() as s:
            finished = s.scalars(select(Run.target_index).where(Run.status == "finished")).all()
        db.dispose()
        weights = [float(finished.count(i)) for i in range(len(trials.targets))]
        assert sum(weights) == 4, weights
        assert base["curves"] == results.baseline_summary(trials, weights)["curves"]
        assert all(len(c["mean"]) == 5 for c in base["curves"])
        fs = {f["condition"]: f for f in res["first_success"]}
        assert fs["unsigned"]["runs"] == 2 and fs["signed"]["runs"] == 2
        assert sum(f["successes"] for f in fs.values()) == 2
        assert {(o["condition"], o["position"]) for o in res["order"]} == {
            ("unsigned", 0), ("unsigned", 1), ("signed", 0), ("signed", 1)}
        assert c.get("/api/admin/studies/pilot/results?config_version=9",
                     headers=BEARER).status_code == 404
        assert c.get("/api/admin/studies/nope/results", headers=BEARER).status_code == 404
