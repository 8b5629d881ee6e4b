"""study.batch.tune: the learner sweep's stages, criterion and report (on a tiny grid)."""

from __future__ import annotations

from study.batch import executors, tune


def test_shaped_sigma_explores_only_the_moved_joints_by_speed_limit() -> None:
    from sim.robot import VELOCITY_LIMITS

    c = tune.shaped(40.0, 0.03, 5)
    assert isinstance(c.sigma_w, tuple) and isinstance(c.sigma_g, tuple)
    assert [i for i, v in enumerate(c.sigma_w) if v] == [1, 3, 5]  # S2, E1, W1
    assert c.sigma_w[3] == round(40.0 * VELOCITY_LIMITS[3], 3)
    assert c.sigma_g[5] == round(0.03 * VELOCITY_LIMITS[5], 4)
    assert c.sigma_y0 == 0.0 and c.n_best == 5


def test_tiny_sweep_runs_every_stage_and_chooses_by_the_lowest_hit_share() -> None:
    rows, chosen = tune.sweep(executors.SerialExecutor(), trials=1, confirm_trials=1,
                              n_confirm=2, k_w=(30.0, 50.0), k_g=(0.0,), l_values=(3, 5),
                              iterations=8, progress=False)
    stages = [r.candidate.stage for r in rows]
    assert stages.count("1") == 2 and stages.count("ref") == 1
    assert stages.count("1b") == 2 and stages.count("2") == 1
    assert {r.trials for r in rows if r.candidate.stage in ("1b", "2")} == {2}
    assert chosen.candidate.stage in ("1b", "2")
    finalists = [r for r in rows if r.candidate.stage in ("1b", "2")]
    assert chosen.key() == min(r.key() for r in finalists)
    assert all(set(r.summaries) == set(tune.REWARDS) for r in rows)
    text = tune.report(rows, chosen, trials=1, confirm_trials=1, seed=1, seconds=3.0,
                       workers=1)
    assert "**(chosen)**" in text and "**Chosen:" in text and "lowest hit share" in text
    assert text.count("\n| ") == len(rows) + 1  # header and one line per run
