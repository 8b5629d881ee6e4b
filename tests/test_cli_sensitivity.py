"""`throwlab sensitivity` end to end through the CLI on a tiny sweep, and its error handling."""

from __future__ import annotations

import csv
from pathlib import Path

from typer.testing import CliRunner

from server.cli import app

runner = CliRunner()
TINY = ["--offsets", "-0.4,1.2", "--border-scales", "1,2", "--sigma-scales", "1",
        "--trials", "2", "--iterations", "15", "--workers", "1"]


def test_tiny_sweep_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    result = runner.invoke(app, ["sensitivity", *TINY, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "4 cells" in result.output and "480 throws" in result.output
    assert "All rewards converge: holds in" in result.output
    with open(out / "sensitivity.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 16
    assert {r["offset"] for r in rows} == {"-0.400000", "1.200000"}
    assert {r["border_scale"] for r in rows} == {"1", "2"}
    assert sorted(p.name for p in (out / "cells").iterdir()) == [
        "o+1.20_b1_s1", "o+1.20_b2_s1", "o-0.40_b1_s1", "o-0.40_b2_s1"]

    before = (out / "sensitivity.csv").read_bytes()
    again = runner.invoke(app, ["sensitivity", *TINY, "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert "0 throws run now" in again.output
    assert (out / "sensitivity.csv").read_bytes() == before

    other = runner.invoke(app, ["sensitivity", *TINY, "--seed", "5", "--out", str(out)])
    assert other.exit_code != 0
    assert "different settings" in other.output and "seed" in other.output


def test_bad_flags_leave_nothing_behind(tmp_path: Path) -> None:
    out = tmp_path / "bad"
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[power]\nsigma_w = -1\n")
    short = tmp_path / "short.toml"
    short.write_text('[throw]\ndemonstration = "short"\n')
    cases = [
        ["--offsets", "0,abc"],
        ["--offsets", "9"],
        ["--border-scales", "0"],
        ["--sigma-scales", "-1"],
        ["--trials", "0"],
        ["--executor", "slurm"],
        ["--ray-address", "127.0.0.1:6379"],
        ["--config", str(tmp_path / "missing.toml")],
        ["--config", str(bad_toml)],
        ["--config", str(short)],
    ]
    for extra in cases:
        result = runner.invoke(app, ["sensitivity", *TINY, *extra, "--out", str(out)])
        assert result.exit_code != 0, extra
        assert not out.exists(), extra
    result = runner.invoke(app, ["sensitivity", *TINY, "--config", str(short), "--out",
                                 str(out)])
    assert "centre" in result.output

    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    result = runner.invoke(app, ["sensitivity", *TINY, "--out", str(taken)])
    assert result.exit_code != 0 and "not a sensitivity folder" in result.output
    assert sorted(p.name for p in taken.iterdir()) == ["notes.txt"]
