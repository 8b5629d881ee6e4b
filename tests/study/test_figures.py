"""study.batch.figures: the three figures are written as valid PNG and SVG with labelled axes."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from study.batch import analysis, figures
from study.batch.settings import TrialKey
from study.batch.store import TrialResult
from study.batch.table import ThrowTable


def _table() -> ThrowTable:
    rng = np.random.default_rng(0)
    results = []
    for reward in ("exact", "unsigned", "signed", "relative"):
        for k in range(6):
            d = np.abs(np.linspace(0.8, 0.0, 30) + rng.normal(0, 0.03, 30))
            n = len(d)
            r = 1 / (1 + d)
            results.append(TrialResult(
                key=TrialKey(reward, 0, k), target_distance=2.4, seed=k,
                label=np.array(["x"] * n), reward=-r if reward == "signed" and k % 2 else r,
                landing_x=2.4 + d, landing_y=np.zeros(n), signed_error=d,
                lateral_error=np.zeros(n), distance=d, hit=d <= 0.05,
                feasible=np.ones(n, dtype=bool), proposals=np.ones(n, dtype=np.int64),
                mean_landing_x=2.4 + d / 2, mean_landing_y=np.zeros(n), mean_distance=d / 2))
    return ThrowTable.from_trials(results)


def test_write_figures_png_and_svg(tmp_path: Path) -> None:
    summaries = analysis.summarise(_table())
    paths = figures.write_figures(summaries, tmp_path, "unsigned", target_radius=0.05)
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{f}.{x}" for f in figures.FIGURES for x in figures.FORMATS)
    for p in paths:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        else:
            root = ET.fromstring(data)
            assert root.tag.endswith("svg")
            assert b"iteration" in data
    assert not list(tmp_path.glob(".*tmp"))  # atomic writes leave no temporary files
    assert plt.get_fignums() == []  # every figure closed


def test_axes_have_labels_and_legends() -> None:
    summaries = analysis.summarise(_table())
    fig = figures.distance_figure(summaries, target_radius=0.05)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "iteration" and "(cm)" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) == 4 and labels[0].startswith("exact")
    plt.close(fig)
    fig = figures.reward_figure(summaries)
    assert any("|r|" in t.get_text() for t in fig.axes[0].get_legend().get_texts())
    plt.close(fig)
    fig = figures.first_hit_figure(summaries)
    top, bottom = fig.axes
    assert "Nakagami" in top.get_title() and "Worst" in bottom.get_title()
    assert len(bottom.get_xticklabels()) == 4
    plt.close(fig)
