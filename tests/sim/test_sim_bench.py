"""The sim benchmark runs (tiny sizes; no assertion on time)."""

from __future__ import annotations

import io

from sim.scene_bench import report, run


def test_bench_sim_runs_and_reports() -> None:
    res = run(repeats=2, throws=2, batch=5, raw_steps=50)
    assert res.repeats == 2 and res.steps_per_throw > 300
    assert res.raw_step_us > 0 and res.dynamic_ms > 0 and res.batch_ms > 0
    assert res.dynamic_limit_ms > 0
    out = io.StringIO()
    report(res, out, throws=2, batch=5)
    text = out.getvalue()
    assert "raw stepSimulation" in text and "dynamic" in text and "batch of 5" in text
