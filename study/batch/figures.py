"""The paper's three figures from a batch run (matplotlib, written as PNG and SVG).

- ``fig2_distance``: mean distance from the target against iteration (paper Fig. 2, top), and
  below one small panel per reward with the 25–75th percentile band across trials.
- ``fig3_reward``: mean reward against iteration (paper Fig. 3, top). Signed rewards carry the
  side in their sign; their curve is the mean of |r| (the quality the learner weighs by).
- ``fig5_first_hit``: first-hit iteration per reward, top the mean with the standard deviation of
  a Nakagami fit, bottom the worst case (paper Fig. 5, computer-simulated bars).

Line styles follow the paper: exact solid, unsigned dotted, signed dashed (relative dash-dot).

The drawing is shared with ``throwlab report`` (:mod:`server.experimenter.report`), which puts a
study's participants beside the simulated raters in the same figures: curves are
:class:`Series` drawn by :func:`draw_series`, first-hit bars are :class:`FirstHitBar` drawn by
:func:`draw_first_hit` (simulated bars shaded, human bars white, as in the paper's Fig. 5), and
every figure is written by :func:`save_figure`. The report's figures are
:func:`comparison_figure` (Figs. 2 and 3: one panel per source), :func:`first_hit_comparison`
(Fig. 5) and :func:`participants_figure` (one small panel per participant).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import BinaryIO

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from study.atomicfile import atomic_write_bytes  # noqa: E402
from study.batch.analysis import RewardSummary  # noqa: E402

STYLE = {
    "exact": ("-", "#1f77b4", "exact distance"),
    "unsigned": (":", "#d62728", "unsigned (five stars)"),
    "signed": ("--", "#2ca02c", "signed (five buttons)"),
    "relative": ("-.", "#9467bd", "relative rater"),
}

FIGURES = ("fig2_distance", "fig3_reward", "fig5_first_hit")
FORMATS = ("png", "svg")


def _style(reward: str) -> tuple[str, str, str]:
    return STYLE.get(reward, ("-", "black", reward))


def _label(s: RewardSummary, relative_labels: str) -> str:
    label = _style(s.reward)[2]
    if s.reward == "relative":
        label += f" ({relative_labels} labels)"
    return label


@dataclass(frozen=True)
class Series:
    """One curve against iteration (1-based): a mean and, optionally, a band around it."""

    key: str  # the reward / condition: picks the line style (:data:`STYLE`)
    label: str
    mean: np.ndarray
    low: np.ndarray | None = None
    high: np.ndarray | None = None


def draw_series(ax: Axes, series: Sequence[Series], scale: float = 1.0,
                linewidth: float = 2.0) -> None:
    """Each series as a line in its reward's style, with its band (if any) shaded behind it."""
    for s in series:
        ls, color, _ = _style(s.key)
        it = np.arange(1, s.mean.size + 1)
        if s.low is not None and s.high is not None:
            ax.fill_between(it, scale * s.low, scale * s.high, color=color, alpha=0.2,
                            linewidth=0)
        ax.plot(it, scale * s.mean, ls, color=color, linewidth=linewidth, label=s.label)


@dataclass(frozen=True)
class FirstHitBar:
    """One bar pair of Fig. 5: the mean first-hit iteration (with the standard deviation of a
    Nakagami fit) and the worst case; ``censored`` runs never hit and count as ``iterations + 1``
    (the mean is then a lower bound). ``shaded``: simulated (the paper's shaded bars) or human
    (white)."""

    key: str
    label: str
    mean: float
    sd: float
    worst: int
    censored: int
    iterations: int
    shaded: bool = True


def draw_first_hit(top: Axes, bottom: Axes, bars: Sequence[FirstHitBar],
                   missing: str = "never hit") -> None:
    """Top the mean ± Nakagami sd, bottom the worst case, one bar per :class:`FirstHitBar`."""
    x = np.arange(len(bars))
    colors = [_style(b.key)[1] for b in bars]
    faces = [c if b.shaded else "white" for c, b in zip(colors, bars, strict=True)]
    hatches = ["//" if b.shaded else "" for b in bars]
    means = [b.mean for b in bars]
    sds = [b.sd for b in bars]
    top_bars = top.bar(x, means, yerr=sds, color=faces, alpha=0.6, edgecolor="black",
                       capsize=6, error_kw={"linewidth": 1.2})
    worst = [b.worst for b in bars]
    bottom_bars = bottom.bar(x, worst, color=faces, alpha=0.6, edgecolor="black")
    for patches in (top_bars, bottom_bars):
        for patch, hatch, color, b in zip(patches, hatches, colors, bars, strict=True):
            patch.set_hatch(hatch)
            if not b.shaded:
                patch.set_edgecolor(color)
                patch.set_linewidth(1.8)
    top_max = max((m + sd for m, sd in zip(means, sds, strict=True)), default=1.0) * 1.25 + 1
    for xi, m, sd, b in zip(x, means, sds, bars, strict=True):
        # a censored mean (some runs never hit; they count as max + 1) is a lower bound
        text = f"≥ {m:.1f}" if b.censored else f"{m:.1f}"
        top.text(float(xi), m + sd + 0.02 * top_max, text, ha="center", va="bottom",
                 fontsize=9)
    top.set_ylabel("first-hit iteration")
    top.set_title("Average first hit ± standard deviation of a Nakagami fit "
                  "(≥: some trials never hit)", fontsize=11)
    top.set_ylim(0, top_max)
    top.grid(axis="y", alpha=0.3)
    for xi, b in zip(x, bars, strict=True):
        text = str(b.worst)
        if b.censored:
            text = f"> {b.iterations}\n({b.censored} {missing})"
        bottom.text(float(xi), b.worst + 0.01 * max(worst, default=1), text, ha="center",
                    va="bottom", fontsize=9)
    bottom.set_ylabel("first-hit iteration")
    bottom.set_title("Worst case (latest first hit over all trials)")
    bottom.set_ylim(0, max(worst, default=1) * 1.25 + 1)
    bottom.grid(axis="y", alpha=0.3)
    bottom.set_xticks(x, [b.label for b in bars])


def distance_figure(
    summaries: Sequence[RewardSummary],
    relative_labels: str = "unsigned",
    target_radius: float | None = None,
) -> Figure:
    """Top: the mean distance of every reward (the paper's Fig. 2, top), of the executed throws
    (left) and of the mean policy (right: where the noise-free rollout of the learner's mean θ_m
    lands, the throws without PoWER's exploration); below, one small panel per reward with the
    executed throws' 25–75th percentile band and both means (overlaid in one panel the bands
    hide each other)."""
    n = len(summaries)
    fig = plt.figure(figsize=(9.5, 7.0), layout="constrained")
    grid = fig.add_gridspec(2, 2 * max(n, 1), height_ratios=(2.2, 1.0))
    n_iter = max(s.iterations for s in summaries)
    peak = max(float(np.nanmax(100 * s.mean_distance)) for s in summaries)
    tops: list[Axes] = []
    for col, (curve, title) in enumerate((
            ("mean_distance", "Executed throws"),
            ("policy_distance", "Mean policy θ_m (no exploration)"))):
        ax = fig.add_subplot(grid[0, col * n:(col + 1) * n], sharey=tops[0] if tops else None)
        tops.append(ax)
        draw_series(ax, [Series(s.reward, f"{_label(s, relative_labels)}, n = {s.n_trials}",
                                getattr(s, curve)) for s in summaries], scale=100)
        if target_radius is not None:
            ax.axhline(100 * target_radius, color="grey", linewidth=0.8)
            ax.text(1, 100 * target_radius, " target radius", va="bottom", fontsize=8,
                    color="grey")
        ax.set_xlabel("iteration")
        ax.set_title(title, fontsize=10)
        ax.set_xlim(1, n_iter)
        ax.grid(alpha=0.3)
        if col == 0:
            ax.set_ylabel("mean distance from target (cm)")
            ax.set_ylim(0, 1.5 * peak)  # room for the legend above the curves
            ax.legend(loc="upper center", ncol=2, fontsize=8)
        else:
            ax.tick_params(labelleft=False)
    fig.suptitle("Mean throwing error over all trials")
    top = max(float(np.nanmax(100 * s.q75_distance)) for s in summaries) * 1.05
    first = None
    for k, s in enumerate(summaries):
        name = _style(s.reward)[2]
        sub = fig.add_subplot(grid[1, 2 * k:2 * k + 2], sharey=first)
        first = first or sub
        draw_series(sub, [Series(s.reward, name, s.mean_distance, s.q25_distance,
                                 s.q75_distance)], scale=100, linewidth=1.5)
        sub.plot(np.arange(1, s.policy_distance.size + 1), 100 * s.policy_distance, ":",
                 color="black", linewidth=1.2)
        sub.set_title(name.split(" (")[0], fontsize=9)
        sub.set_xlim(1, s.iterations)
        sub.set_ylim(0, top)
        sub.tick_params(labelsize=8)
        sub.grid(alpha=0.3)
        sub.set_xlabel("iteration", fontsize=8)
        if k == 0:
            sub.set_ylabel("distance (cm)\nexecuted 25–75 %,\nmean policy dotted", fontsize=8)
        else:
            sub.tick_params(labelleft=False)
    return fig


def reward_figure(summaries: Sequence[RewardSummary], relative_labels: str = "unsigned") -> Figure:
    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    series = []
    for s in summaries:
        label = _label(s, relative_labels)
        if s.reward == "signed" or (s.reward == "relative" and relative_labels == "signed"):
            label += ", |r|"
        series.append(Series(s.reward, label, s.mean_reward))
    draw_series(ax, series)
    ax.set_xlabel("iteration")
    ax.set_ylabel("mean reward r (dimensionless)")
    ax.set_title("Mean reward of the executed throws")
    ax.set_xlim(1, max(s.iterations for s in summaries))
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def first_hit_figure(
    summaries: Sequence[RewardSummary], relative_labels: str = "unsigned"
) -> Figure:
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.5), layout="constrained", sharex=True)
    draw_first_hit(top, bottom, [
        FirstHitBar(s.reward, _label(s, relative_labels).replace(" (", "\n("),
                    s.mean_first_hit, s.nakagami.sd if s.nakagami else 0.0,
                    s.worst_first_hit, s.n_censored, s.iterations)
        for s in summaries])
    bottom.set_xlabel("reward")
    return fig


def comparison_figure(
    panels: Sequence[tuple[str, Sequence[Series]]],
    *,
    title: str,
    ylabel: str,
    scale: float = 1.0,
    ylim: tuple[float, float] | None = None,
    target_radius: float | None = None,
) -> Figure:
    """Side-by-side panels sharing their axes, one per source (the paper's Figs. 2 and 3: the
    simulated raters' panel and the people's), each with its curves and their bands."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels) + 0.8, 4.6),
                             layout="constrained", sharey=True, squeeze=False)
    n_iter = max((s.mean.size for _, series in panels for s in series), default=1)
    for k, (ax, (name, series)) in enumerate(zip(axes[0], panels, strict=True)):
        draw_series(ax, series, scale=scale)
        if target_radius is not None:
            ax.axhline(scale * target_radius, color="grey", linewidth=0.8)
            ax.text(1, scale * target_radius, " target radius", va="bottom", fontsize=8,
                    color="grey")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("iteration")
        ax.set_xlim(1, max(n_iter, 2))
        ax.grid(alpha=0.3)
        if series:
            ax.legend(loc="upper right", fontsize=8)
        if k == 0:
            ax.set_ylabel(ylabel)
    if ylim is not None:
        axes[0][0].set_ylim(*ylim)
    else:
        axes[0][0].set_ylim(bottom=0)
    fig.suptitle(title)
    return fig


def first_hit_comparison(bars: Sequence[FirstHitBar], *, what: str = "first success") -> Figure:
    """The paper's Fig. 5: per condition the simulated (shaded) and human (white) bars."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(1.6 * len(bars) + 3.5, 6.5),
                                      layout="constrained", sharex=True)
    draw_first_hit(top, bottom, bars, missing="without")
    top.set_title(f"Average {what} ± standard deviation of a Nakagami fit "
                  f"(≥: some runs had none)", fontsize=11)
    bottom.set_title(f"Worst case (latest {what} over all runs)")
    top.set_ylabel(f"{what} iteration")
    bottom.set_ylabel(f"{what} iteration")
    bottom.set_xlabel("condition (shaded: simulated raters, white: participants)")
    return fig


@dataclass(frozen=True)
class ParticipantRun:
    """One run of a participant for :func:`participants_figure`: the distance (m) and the
    reward of each rated throw (|r| for signed labels, NaN where none)."""

    key: str
    distances: np.ndarray
    rewards: np.ndarray


def participants_figure(panels: Sequence[tuple[str, Sequence[ParticipantRun]]],
                        target_radius: float | None = None, columns: int = 4) -> Figure:
    """One small panel per participant: distance against iteration of each condition, every
    throw marked in the colour of its rating (the reward, 0 worst … 1 a hit)."""
    n = max(1, len(panels))
    cols = min(columns, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.9 * cols + 1.0, 2.3 * rows + 0.6),
                             layout="constrained", sharey=True, squeeze=False)
    cmap = plt.get_cmap("viridis")
    scatter = None
    for ax, (name, runs) in zip(axes.flat, panels, strict=False):
        for run in runs:
            ls, color, label = _style(run.key)
            it = np.arange(1, run.distances.size + 1)
            ax.plot(it, 100 * run.distances, ls, color=color, linewidth=1.2,
                    label=label.split(" (")[0])
            scatter = ax.scatter(it, 100 * run.distances, c=run.rewards, cmap=cmap, vmin=0,
                                 vmax=1, s=14, edgecolors=color, linewidths=0.6, zorder=3)
        if target_radius is not None:
            ax.axhline(100 * target_radius, color="grey", linewidth=0.6)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("distance (cm)", fontsize=8)
    for ax in axes[-1, :]:
        ax.set_xlabel("iteration", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=8)
    if scatter is not None:
        fig.colorbar(scatter, ax=axes, shrink=0.6, label="rating as reward |r|")
    fig.suptitle("Each participant: distance of every rated throw, coloured by its rating")
    return fig


def write_figures(
    summaries: Sequence[RewardSummary],
    out_dir: Path,
    relative_labels: str = "unsigned",
    target_radius: float | None = None,
) -> list[Path]:
    """Write the three figures as PNG and SVG into ``out_dir`` (atomically); return the paths."""
    made = {
        "fig2_distance": lambda: distance_figure(summaries, relative_labels, target_radius),
        "fig3_reward": lambda: reward_figure(summaries, relative_labels),
        "fig5_first_hit": lambda: first_hit_figure(summaries, relative_labels),
    }
    paths: list[Path] = []
    for name, make in made.items():
        paths += save_figure(make(), out_dir, name)
    return paths


def save_figure(fig: Figure, out_dir: Path, name: str) -> list[Path]:
    """Write ``fig`` as ``name.png`` and ``name.svg`` into ``out_dir`` (atomically) and close it."""
    paths: list[Path] = []
    try:
        for fmt in FORMATS:
            path = Path(out_dir) / f"{name}.{fmt}"
            atomic_write_bytes(path, partial(_save, fig, fmt))
            paths.append(path)
    finally:
        plt.close(fig)
    return paths


def _save(fig: Figure, fmt: str, f: BinaryIO) -> None:
    fig.savefig(f, format=fmt, dpi=150, metadata=_metadata(fmt))


def _metadata(fmt: str) -> dict[str, str | None]:
    # No creation dates in the files: the same results give the same bytes.
    if fmt == "svg":
        return {"Date": None}
    return {"Software": "ThrowLab (matplotlib)"}
