"""``throwlab bench dmp`` runs (tiny sizes; nothing asserts on time)."""

from __future__ import annotations

import pytest

from study import dmp_bench as bench


def test_dmp_bench_measures_every_implementation(capsys: pytest.CaptureFixture[str]) -> None:
    rows = bench.run(repeats=1, batch=3, baseline_rollouts=1)
    assert [row.name.split()[0] for row in rows] == ["throwlab", "movement_primitives", "pydmps"]
    own = rows[0]
    assert own.single_us is not None and own.batch_us is not None and own.single_us > 0
    assert own.rms is not None and own.rms <= 1e-3
    for row in rows[1:]:  # measured, or reported as missing when the bench extra is absent
        assert (row.single_us is not None and row.batch_us is not None) \
            or row.note.startswith("not installed")
    bench.main(repeats=1, batch=3, baseline_rollouts=1)
    table = capsys.readouterr().out
    assert "per rollout, batch of 3" in table and "throwlab study.dmp" in table
