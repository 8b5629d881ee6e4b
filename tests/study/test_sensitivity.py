"""The sensitivity sweep (study.batch.sensitivity): cell rule, a tiny sweep's outputs, resume."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from study.batch.executors import SerialExecutor
from study.batch.sensitivity import (
    CLAIMS,
    CSV_COLUMNS,
    DEFAULT_OFFSETS,
    LANDING_RANGE,
    TARGET_RANGE,
    cell_rule,
    factor_text,
    run_sweep,
    sweep_settings,
    write_sensitivity_outputs,
)
from study.batch.settings import SettingsError, load_study_config, params_of

TINY = dict(offsets=(0.0, 1.2), border_scales=(1.0, 2.0), sigma_scales=(1.0,), trials=2,
            iterations=15)


@pytest.mark.parametrize("offset", DEFAULT_OFFSETS)
def test_cell_rule_keeps_target_and_landing_in_range(offset: float) -> None:
    target, landing = cell_rule(offset)
    assert TARGET_RANGE[0] - 1e-9 <= target <= TARGET_RANGE[1] + 1e-9
    assert LANDING_RANGE[0] <= landing <= LANDING_RANGE[1]
    assert round(target - landing, 9) == offset
    assert cell_rule(-0.8) == (2.4, 3.2) and cell_rule(2.0) == (4.0, 2.0)


def test_cells_carry_their_settings() -> None:
    cfg = load_study_config(None)
    params = params_of(cfg)
    sweep = sweep_settings(cfg, offsets=(0.4,), border_scales=(1.0, 4.0), sigma_scales=(0.5,),
                           trials=3, iterations=10)
    assert sweep.n_throws == 2 * 4 * 3 * 10
    one, four = sweep.cells
    target, landing = cell_rule(0.4)
    assert one.settings.grid.targets == (target,)
    assert one.settings.config["demonstration_landing"] == landing
    assert "border_factor" not in one.settings.config  # ×1: the settings.json of old runs
    assert four.settings.config["border_factor"] == 4.0
    assert one.settings.config["sigma_w"] == [0.5 * s for s in params.learner.sigma_w]
    assert one.name != four.name


def test_border_factor_scales_the_raters_not_the_default() -> None:
    params = params_of(load_study_config(None))
    assert params.border_scale("metres", 3.0) == 1.0
    assert replace(params, border_factor=2.0).border_scale("metres", 3.0) == 2.0
    assert replace(params, border_factor=2.0).border_scale("proportional", 3.2) == \
        pytest.approx(2.0)


@pytest.mark.parametrize("bad", [
    dict(offsets=(5.0,)), dict(offsets=(-3.0,)), dict(offsets=()),
    dict(border_scales=(0.0,)), dict(sigma_scales=(-1.0,)), dict(offsets=(0.0, 0.0)),
    dict(trials=0),
])
def test_bad_sweeps_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(SettingsError):
        sweep_settings(load_study_config(None), **{**TINY, **bad})  # type: ignore[arg-type]


def test_tiny_sweep_writes_its_outputs_and_resumes(tmp_path: Path) -> None:
    sweep = sweep_settings(load_study_config(None), **TINY)  # type: ignore[arg-type]
    out = tmp_path / "sweep"
    stores = run_sweep(sweep, out, SerialExecutor())
    _, paths = write_sensitivity_outputs(sweep, out, stores)
    assert {p.name for p in paths} == {"sensitivity.csv", "sensitivity.png", "sensitivity.svg",
                                       "sensitivity.md"}
    with open(out / "sensitivity.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 4 * 4  # cells × rewards
    for r in rows:
        assert float(r["target"]) - float(r["demo_landing"]) == pytest.approx(float(r["offset"]))
        assert 0 <= float(r["hit_share"]) <= 1 and int(r["trials"]) == 2
        assert 1 <= float(r["mean_first_hit"]) <= 16 and 0 <= int(r["censored"]) <= 2
    assert (out / "sensitivity.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert ET.parse(out / "sensitivity.svg").getroot().tag.endswith("svg")
    md = (out / "sensitivity.md").read_text()
    for name, _, _ in CLAIMS:
        assert md.count(f"## {name}") == 1
    assert md.count("**Holds in ") == len(CLAIMS)

    # resume: everything is on disk, nothing runs again
    class Counting(SerialExecutor):
        calls = 0

        def map_unordered(self, fn, items):  # type: ignore[no-untyped-def]
            Counting.calls += len(items)
            return super().map_unordered(fn, items)

    before = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.npz")}
    run_sweep(sweep, out, Counting())
    assert Counting.calls == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.npz")} == before

    # an interrupted cell: only its missing trial runs
    missing = next((out / "cells").rglob("*.npz"))
    missing.unlink()
    run_sweep(sweep, out, Counting())
    assert Counting.calls == 1 and missing.exists()

    # other settings into the same folder: refused before anything is written
    other = sweep_settings(load_study_config(None), **{**TINY, "trials": 3})  # type: ignore
    with pytest.raises(SettingsError, match="different settings"):
        run_sweep(other, out, SerialExecutor())
    settings = json.loads(next((out / "cells").glob("*/settings.json")).read_text())
    assert settings["grid"]["trials"] == 2


def test_a_factor_is_never_rounded_onto_its_threshold() -> None:
    # 46.6 / 46.7 fails "unsigned better on average" (signed is faster): "1.00" beside its ✗
    # would read as a tie, so it gets the digits that show which side it is on
    assert factor_text(46.6 / 46.7, 1.0) == "0.998"
    assert factor_text(120.85 / 121.0, 1.0) == "0.999"
    assert factor_text(1.3004, 1.3) == "1.3004"
    assert factor_text(1.0, 1.0) == "1.00" and factor_text(1.3, 1.3) == "1.30"
    assert factor_text(1.2345, 1.0) == "1.23" and factor_text(0.996, 1.0) == "0.996"
