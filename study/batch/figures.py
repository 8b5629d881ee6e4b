"""The paper's three figures from a batch run (matplotlib, written as PNG and SVG).

- ``fig2_distance``: mean distance from the target against iteration (paper Fig. 2, top), and
  below one small panel per reward with the 25–75th percentile band across trials.
- ``fig3_reward``: mean reward against iteration (paper Fig. 3, top). Signed rewards carry the
  side in their sign; their curve is the mean of |r| (the quality the learner weighs by).
- ``fig5_first_hit``: first-hit iteration per reward, top the mean with the standard deviation of
  a Nakagami fit, bottom the worst case (paper Fig. 5, computer-simulated bars).

Line styles follow the paper: exact solid, unsigned dotted, signed dashed (relative dash-dot).
"""

from __future__ import annotations

from collections.abc import Sequence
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
        for s in summaries:
            ls, color, _ = _style(s.reward)
            values = getattr(s, curve)
            it = np.arange(1, values.size + 1)
            ax.plot(it, 100 * values, ls, color=color, linewidth=2,
                    label=f"{_label(s, relative_labels)}, n = {s.n_trials}")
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
        ls, color, name = _style(s.reward)
        sub = fig.add_subplot(grid[1, 2 * k:2 * k + 2], sharey=first)
        first = first or sub
        it = np.arange(1, s.iterations + 1)
        sub.fill_between(it, 100 * s.q25_distance, 100 * s.q75_distance, color=color,
                         alpha=0.25, linewidth=0)
        sub.plot(it, 100 * s.mean_distance, ls, color=color, linewidth=1.5)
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
    for s in summaries:
        ls, color, _ = _style(s.reward)
        it = np.arange(1, s.iterations + 1)
        label = _label(s, relative_labels)
        if s.reward == "signed" or (s.reward == "relative" and relative_labels == "signed"):
            label += ", |r|"
        ax.plot(it, s.mean_reward, ls, color=color, linewidth=2, label=label)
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
    x = np.arange(len(summaries))
    colors = [_style(s.reward)[1] for s in summaries]
    means = [s.mean_first_hit for s in summaries]
    sds = [s.nakagami.sd if s.nakagami else 0.0 for s in summaries]
    top.bar(x, means, yerr=sds, color=colors, alpha=0.6, edgecolor="black", hatch="//",
            capsize=6, error_kw={"linewidth": 1.2})
    top_max = max(m + sd for m, sd in zip(means, sds, strict=True)) * 1.25 + 1
    for xi, m, sd, s in zip(x, means, sds, summaries, strict=True):
        # a censored mean (some trials never hit; they count as max + 1) is a lower bound
        text = f"≥ {m:.1f}" if s.n_censored else f"{m:.1f}"
        top.text(xi, m + sd + 0.02 * top_max, text, ha="center", va="bottom", fontsize=9)
    top.set_ylabel("first-hit iteration")
    top.set_title("Average first hit ± standard deviation of a Nakagami fit "
                  "(≥: some trials never hit)", fontsize=11)
    top.set_ylim(0, top_max)
    top.grid(axis="y", alpha=0.3)

    worst = [s.worst_first_hit for s in summaries]
    bottom.bar(x, worst, color=colors, alpha=0.6, edgecolor="black", hatch="//")
    for xi, s in zip(x, summaries, strict=True):
        text = str(s.worst_first_hit)
        if s.n_censored:
            text = f"> {s.iterations}\n({s.n_censored} never hit)"
        bottom.text(xi, s.worst_first_hit + 0.01 * max(worst), text, ha="center", va="bottom",
                    fontsize=9)
    bottom.set_ylabel("first-hit iteration")
    bottom.set_title("Worst case (latest first hit over all trials)")
    bottom.set_ylim(0, max(worst) * 1.25 + 1)
    bottom.grid(axis="y", alpha=0.3)
    bottom.set_xticks(x, [_label(s, relative_labels).replace(" (", "\n(") for s in summaries])
    bottom.set_xlabel("reward")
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
        fig = make()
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
