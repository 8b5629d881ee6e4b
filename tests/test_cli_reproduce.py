"""`throwlab reproduce` end to end through the CLI on a small grid, and its error handling."""

from __future__ import annotations

import csv
import xml.etree.ElementTree as ET
from pathlib import Path

from typer.testing import CliRunner

from server.cli import app
from study.batch.table import CSV_COLUMNS

runner = CliRunner()
SMALL = ["--targets", "2", "--trials", "3", "--iterations", "30", "--workers", "1"]


def test_small_grid_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = runner.invoke(app, ["reproduce", *SMALL, "--conditions",
                                 "exact,unsigned,signed,relative", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "| reward | trials |" in result.output

    with open(out / "throws.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 4 * 2 * 3 * 30
    assert {r["condition"] for r in rows} == {"exact", "unsigned", "signed", "relative"}
    assert {r["target_distance"] for r in rows} == {"2.400000", "4.000000"}
    assert {int(r["iteration"]) for r in rows} == set(range(1, 31))
    for r in rows:
        assert r["hit"] in ("0", "1") and r["feasible"] in ("0", "1")
        if r["feasible"] == "1":
            d = float(r["distance"])
            assert 0 <= d < 5 and (r["hit"] == "1") == (d <= 0.05)
            reward = float(r["reward"])
            assert (-1 <= reward <= 1) and reward != 0
        if r["condition"] == "signed" and r["feasible"] == "1":
            assert r["label"] in {"too_short", "short", "hit", "long", "too_long"}
        if r["condition"] in ("unsigned", "relative") and r["feasible"] == "1":
            assert r["label"] in {"1", "2", "3", "4", "5"}

    summary = (out / "summary.md").read_text()
    for section in ("## Results per reward", "## The paper's claims against these numbers",
                    "## Beyond the paper: the relative rater", "## Simulated raters and why",
                    "## Settings", "first hit mean ± sd", "distance @10 (cm)",
                    "distance @30 (cm)", "All rewards converge", "almost as good as exact",
                    "better worst case", "rater borders: metres", "Borders in metres"):
        assert section in summary, section
    tuning = (out / "tuning.md").read_text()  # how the shipped learner settings were chosen
    assert "**Chosen:" in tuning and "(tuning.md)" in summary
    for name in ("fig2_distance", "fig3_reward", "fig5_first_hit"):
        png = (out / f"{name}.png").read_bytes()
        assert png.startswith(b"\x89PNG\r\n\x1a\n")
        assert ET.parse(out / f"{name}.svg").getroot().tag.endswith("svg")

    # the same command again (with --conditions' old name, kept deprecated for one release):
    # everything is on disk, nothing is re-run, same results
    before = (out / "throws.csv").read_bytes()
    again = runner.invoke(app, ["reproduce", *SMALL, "--rewards",
                                "exact,unsigned,signed,relative", "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert "--rewards is deprecated" in again.output
    assert "0 throws run now" in again.output
    assert (out / "throws.csv").read_bytes() == before

    # other settings into the same folder: refused, nothing touched
    other = runner.invoke(app, ["reproduce", *SMALL, "--seed", "5", "--out", str(out)])
    assert other.exit_code != 0
    assert "different settings" in other.output and "seed" in other.output
    assert (out / "throws.csv").read_bytes() == before


def test_bad_flags_and_config_leave_nothing_behind(tmp_path: Path) -> None:
    out = tmp_path / "bad"
    cases = [
        ["--rewards", "exact,stars"],
        ["--physics", "quantum"],
        ["--executor", "slurm"],
        ["--ray-address", "127.0.0.1:6379"],
        ["--config", str(tmp_path / "missing.toml")],
        ["--trials", "0"],
        ["--borders", "weber"],
    ]
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[power]\nsigma_w = -1\n")
    cases.append(["--config", str(bad_toml)])
    for extra in cases:
        result = runner.invoke(app, ["reproduce", *SMALL, *extra, "--out", str(out)])
        assert result.exit_code != 0, extra
        assert not out.exists(), extra
    result = runner.invoke(app, ["reproduce", *SMALL, "--config", str(bad_toml), "--out",
                                 str(out)])
    assert "sigma_w" in result.output


def test_bench_reproduce_runs_on_a_tiny_grid() -> None:
    from study.batch.bench import bench, report

    text = report(bench(("kinematic",), workers=1, repeats=1, trials=1, iterations=5))
    assert "kinematic: full grid" in text and "baseline one-by-one" in text
    assert "baseline raw sim" in text
