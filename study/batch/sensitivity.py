"""Where the paper's claims hold: a sweep over offset × rater border scale × exploration size.

``throwlab sensitivity`` (:mod:`server.cli.sensitivity`) runs one small batch grid per *cell*:

- *offset* ``o`` = target − demonstration landing (m). The cell rule (:func:`cell_rule`) maps the
  offset linearly onto the paper's target range, ``T(o) = 2.4 + (o + 0.8) · 1.6 / 2.8`` (so
  −0.8 … +2.0 m → targets 2.4 … 4.0 m), and lets the generated "centre" demonstration land at
  ``L = T − o`` (2.0 … 3.2 m for the default offsets). Both stay inside what is reachable: a
  generated demonstration lands between :data:`LANDING_RANGE` (75 % speed cap), and every
  target lies in the paper's range. The price: offset and target distance move together (far
  offsets are also far targets); with metre borders the raters do not depend on the target
  distance, so what changes with the offset is mainly where the demonstration starts.
- *border scale* (×1, ×2, ×4): multiplies every simulated-rater border and noise (stars, signed
  buttons, the relative rater's just-noticeable difference), not the hit border (the target's
  rim) nor the exact sensor (``Params.border_factor``).
- *σ scale* (×0.5, ×1, ×1.5): multiplies the configuration's exploration σ_w.

Each cell is a grid of the four conditions (exact, unsigned, signed and the relative rater) ×
one target × ``trials`` trials × ``iterations`` throws, stored as its own run folder under
``OUT/cells/<name>/`` (:func:`study.batch.store.prepare_output`): a re-run skips finished trials
and refuses a cell whose settings differ. Every cell uses the same base seed, so trial *k* of a
condition draws the same random streams in every cell (common random numbers: differences
between cells are the settings', not the dice's).

Outputs: ``sensitivity.csv`` (one row per cell × reward), ``sensitivity.png``/``.svg`` and
``sensitivity.md`` (each of the paper's claims checked cell by cell, :func:`claim_verdicts`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sim.modes import PhysicsMode
from study.atomicfile import atomic_write_bytes, atomic_write_text
from study.batch.settings import (
    DEFAULT_RELATIVE_LABELS,
    Params,
    RunSettings,
    SettingsError,
    TrialKey,
    params_of,
    settings_from_params,
)
from study.batch.store import TrialStore, check_output, load_results, prepare_output
from study.config import StudyConfig
from study.raters import Condition, RelativeLabels

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from study.batch.analysis import RewardSummary
    from study.batch.executors import Executor
    from study.batch.runner import GridProgress

DEFAULT_OFFSETS: tuple[float, ...] = (-0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0)
DEFAULT_BORDER_SCALES: tuple[float, ...] = (1.0, 2.0, 4.0)
DEFAULT_SIGMA_SCALES: tuple[float, ...] = (0.5, 1.0, 1.5)
DEFAULT_TRIALS = 20
SWEEP_REWARDS: tuple[Condition, ...] = ("exact", "unsigned", "signed", "relative")
PAPER_REWARDS: tuple[Condition, ...] = ("exact", "unsigned", "signed")

OFFSET_RANGE = (-0.8, 2.0)
"""Offsets the cell rule maps onto :data:`TARGET_RANGE` (linearly)."""
TARGET_RANGE = (2.4, 4.0)
"""The paper's target range (m)."""
LANDING_RANGE = (1.2, 3.68)
"""Where a generated "centre" demonstration can land (m; 3.68 is the 75 % speed cap)."""
TARGET_LIMITS = (1.2, 4.4)
"""Targets the sweep accepts for offsets outside :data:`OFFSET_RANGE` (the rule extrapolates):
within the demonstrations' reach and at most 0.4 m beyond the paper's farthest target."""

CONVERGE_SHARE = 0.9
"""A reward *converges* in a cell if at least this share of its trials hit within the run."""
ALMOST = 1.3
"""A reduced reward is *almost as good as exact* in a cell if its mean first hit is at most this
factor times exact's (the figure's band); :data:`study.batch.analysis.ALMOST_AS_GOOD` (1.5) is
``summary.md``'s looser reading, also counted."""
SLIGHTLY = 1.15
"""Unsigned is *slightly* better than signed if signed's mean first hit is at most this factor
later (the same reading as ``summary.md``)."""

CSV_COLUMNS = (
    "cell", "offset", "target", "demo_landing", "border_scale", "sigma_scale", "reward",
    "trials", "iterations", "hit_share", "mean_first_hit", "median_first_hit",
    "worst_first_hit", "censored",
)
"""Columns of ``sensitivity.csv``; first hits are 1-based iterations, a trial that never hit
counts as ``iterations + 1`` (so the mean and median are lower bounds when ``censored`` > 0)."""

OUTPUT_FILES = ("sensitivity.csv", "sensitivity.png", "sensitivity.svg", "sensitivity.md")
CELLS_DIR = "cells"


def cell_rule(offset: float) -> tuple[float, float]:
    """(target, demonstration landing) of an offset: ``T = 2.4 + (o + 0.8) · 1.6 / 2.8`` and
    ``L = T − o``, rounded to the micrometre so that ``T − L`` is the offset."""
    lo, hi = OFFSET_RANGE
    t_lo, t_hi = TARGET_RANGE
    target = round(t_lo + (offset - lo) * (t_hi - t_lo) / (hi - lo), 6)
    landing = round(target - offset, 6)
    return target, landing


@dataclass(frozen=True)
class Cell:
    """One cell of the sweep and the batch run that measures it."""

    offset: float
    target: float
    landing: float
    border_scale: float
    sigma_scale: float
    settings: RunSettings

    @property
    def name(self) -> str:
        return f"o{self.offset:+.2f}_b{self.border_scale:g}_s{self.sigma_scale:g}"


@dataclass(frozen=True)
class Sweep:
    """All cells of a sweep (offset-major, then border scale, then σ scale)."""

    cells: tuple[Cell, ...]
    offsets: tuple[float, ...]
    border_scales: tuple[float, ...]
    sigma_scales: tuple[float, ...]
    trials: int
    iterations: int

    @property
    def n_trials(self) -> int:
        return sum(c.settings.grid.n_trials for c in self.cells)

    @property
    def n_throws(self) -> int:
        return sum(c.settings.grid.n_throws for c in self.cells)


def _scaled(sigma: float | tuple[float, ...], factor: float) -> float | tuple[float, ...]:
    if isinstance(sigma, tuple):
        return tuple(factor * s for s in sigma)
    return factor * sigma


def _check_values(name: str, values: Sequence[float], positive: bool) -> tuple[float, ...]:
    if not values:
        raise SettingsError(f"no {name} given")
    out = tuple(float(v) for v in values)
    if any(not math.isfinite(v) for v in out):
        raise SettingsError(f"{name} must be finite numbers, got {list(values)}")
    if positive and any(v <= 0 for v in out):
        raise SettingsError(f"{name} must be positive, got {list(values)}")
    if len(set(out)) != len(out):
        raise SettingsError(f"{name} repeated: {list(values)}")
    return out


def sweep_settings(
    cfg: StudyConfig | Params,
    *,
    offsets: Sequence[float] = DEFAULT_OFFSETS,
    border_scales: Sequence[float] = DEFAULT_BORDER_SCALES,
    sigma_scales: Sequence[float] = DEFAULT_SIGMA_SCALES,
    trials: int = DEFAULT_TRIALS,
    iterations: int | None = None,
    seed: int = 0,
    physics: PhysicsMode = "kinematic",
    relative_labels: RelativeLabels = DEFAULT_RELATIVE_LABELS,
    rewards: Sequence[Condition] = SWEEP_REWARDS,
) -> Sweep:
    """Every cell's run settings, validated (nothing is written).

    Raises:
        SettingsError: a value out of range, a cell outside the reachable range, or a
            configuration whose demonstration is not the generated "centre" one.
    """
    params = cfg if isinstance(cfg, Params) else params_of(cfg)
    offsets = _check_values("offsets", offsets, positive=False)
    border_scales = _check_values("border scales", border_scales, positive=True)
    sigma_scales = _check_values("σ scales", sigma_scales, positive=True)
    if params.demonstration != "centre":
        raise SettingsError(
            f"the sweep moves the demonstration's landing, so it needs [throw] demonstration = "
            f"\"centre\"; this configuration has {params.demonstration!r}"
        )
    if trials < 1:
        raise SettingsError(f"trials must be at least 1, got {trials}")
    for o in offsets:
        target, landing = cell_rule(o)
        if not LANDING_RANGE[0] <= landing <= LANDING_RANGE[1]:
            raise SettingsError(
                f"offset {o:+g} m: the demonstration would land at {landing:.3f} m, outside "
                f"{LANDING_RANGE[0]}–{LANDING_RANGE[1]} m where one can be generated"
            )
        if not TARGET_LIMITS[0] <= target <= TARGET_LIMITS[1]:
            raise SettingsError(
                f"offset {o:+g} m: the target would be at {target:.3f} m, outside "
                f"{TARGET_LIMITS[0]}–{TARGET_LIMITS[1]} m"
            )
    cells: list[Cell] = []
    for o in sorted(offsets):
        target, landing = cell_rule(o)
        for b in border_scales:
            for s in sigma_scales:
                cell_params = replace(
                    params, targets=(target,), demonstration_landing=landing,
                    border_factor=b, sigma_w=_scaled(params.sigma_w, s))
                settings = settings_from_params(
                    cell_params, rewards=rewards, trials=trials, iterations=iterations,
                    physics=physics, seed=seed, relative_labels=relative_labels)
                cells.append(Cell(o, target, landing, b, s, settings))
    n_iter = cells[0].settings.grid.iterations
    return Sweep(tuple(cells), tuple(sorted(offsets)), border_scales, sigma_scales,
                 int(trials), n_iter)


def check_sweep_output(out_dir: Path, sweep: Sweep) -> None:
    """Refuse a folder that is neither new, empty, nor a sweep's; and any cell folder that holds
    a run with other settings (reads only)."""
    out_dir = Path(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            raise SettingsError(f"{out_dir} exists and is not a folder; choose another --out")
        others = sorted(p.name for p in out_dir.iterdir()
                        if p.name not in (CELLS_DIR, *OUTPUT_FILES))
        if others:
            raise SettingsError(
                f"{out_dir} is not a sensitivity folder (it holds {', '.join(others[:3])}"
                f"{' …' if len(others) > 3 else ''}); choose another --out"
            )
    for cell in sweep.cells:
        check_output(out_dir / CELLS_DIR / cell.name, cell.settings)


def _split(keys: Sequence[TrialKey], cap: int) -> list[tuple[TrialKey, ...]]:
    """Keys in about equal chunks of at most ``cap``."""
    if not keys:
        return []
    n = -(-len(keys) // cap)
    size = -(-len(keys) // n)
    return [tuple(keys[i:i + size]) for i in range(0, len(keys), size)]


def run_sweep(
    sweep: Sweep,
    out_dir: Path,
    executor: Executor,
    *,
    chunk_cap: int = 80,
    progress: GridProgress | None = None,
) -> dict[str, TrialStore]:
    """Run every cell's unfinished trials through one executor; each cell's store by name.

    Chunks never mix cells (a chunk is one run's lockstep batch) and are submitted cell by cell,
    offset-major, so a worker reuses the demonstration it generated for the previous cell.
    """
    from study.batch.runner import Chunk, run_chunk

    check_sweep_output(out_dir, sweep)
    stores: dict[str, TrialStore] = {}
    by_fp: dict[str, TrialStore] = {}
    work: list[Chunk] = []
    done_trials = 0
    for cell in sweep.cells:
        store = prepare_output(Path(out_dir) / CELLS_DIR / cell.name, cell.settings)
        stores[cell.name] = store
        by_fp[cell.settings.fingerprint()] = store
        keys = cell.settings.grid.keys()
        done = store.done(keys)
        done_trials += len(done)
        pending = [k for k in keys if k not in done]
        work += [Chunk(cell.settings, part) for part in _split(pending, chunk_cap)]
    if progress is not None:
        progress.start(sweep.n_trials, done_trials, sweep.iterations)
    for chunk, results in executor.map_unordered(run_chunk, work):
        store = by_fp[chunk.settings.fingerprint()]
        store.save(results)
        if progress is not None:
            progress.advance(len(results), sum(len(r.reward) for r in results))
    return stores


# ------------------------------------------------------------------------------ analysis
@dataclass(frozen=True)
class CellResult:
    """A cell and the statistics of each of its rewards."""

    cell: Cell
    summaries: dict[str, RewardSummary]

    def ratio(self, reward: str) -> float:
        """Mean first hit of ``reward`` over exact's."""
        return (self.summaries[reward].mean_first_hit
                / self.summaries["exact"].mean_first_hit)


def analyse(sweep: Sweep, stores: dict[str, TrialStore]) -> list[CellResult]:
    """Every cell's :class:`study.batch.analysis.RewardSummary` per reward (all finished)."""
    from study.batch.analysis import summarise
    from study.batch.table import ThrowTable

    out = []
    for cell in sweep.cells:
        results = load_results(cell.settings, stores[cell.name])
        summaries = summarise(ThrowTable.from_trials(results), cell.settings.grid.rewards)
        out.append(CellResult(cell, {s.reward: s for s in summaries}))
    return out


def csv_rows(results: Sequence[CellResult]) -> list[dict[str, str]]:
    rows = []
    for r in results:
        c = r.cell
        for reward, s in r.summaries.items():
            rows.append({
                "cell": c.name, "offset": f"{c.offset:.6f}", "target": f"{c.target:.6f}",
                "demo_landing": f"{c.landing:.6f}", "border_scale": f"{c.border_scale:g}",
                "sigma_scale": f"{c.sigma_scale:g}", "reward": reward,
                "trials": str(s.n_trials), "iterations": str(s.iterations),
                "hit_share": f"{s.hit_share:.4f}", "mean_first_hit": f"{s.mean_first_hit:.3f}",
                "median_first_hit": f"{s.median_first_hit:.1f}",
                "worst_first_hit": str(s.worst_first_hit), "censored": str(s.n_censored),
            })
    return rows


def write_csv(results: Sequence[CellResult], path: Path) -> None:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(csv_rows(results))
    atomic_write_text(Path(path), buf.getvalue())


# ---------------------------------------------------------------------------- the claims
@dataclass(frozen=True)
class Verdict:
    """One claim in one cell: holds (True), fails (False) or a tie (None), and the numbers."""

    cell: Cell
    holds: bool | None
    text: str


Claim = tuple[str, str, Callable[[CellResult], Verdict]]


def _converge(r: CellResult) -> Verdict:
    shares = {k: r.summaries[k].hit_share for k in PAPER_REWARDS}
    ok = all(v >= CONVERGE_SHARE for v in shares.values())
    low = min(shares.values())
    return Verdict(r.cell, ok, f"{100 * low:.0f}")


def factor_text(value: float, threshold: float) -> str:
    """A factor with 2 decimals, or as many more (up to 4) as it takes not to round it onto
    ``threshold`` from the other side: a ✗ beside "1.00" would read as a tie."""
    text = f"{value:.2f}"
    for digits in (3, 4):
        if value == threshold or float(text) != threshold:
            break
        text = f"{value:.{digits}f}"
    return text


def _almost(r: CellResult) -> Verdict:
    worse = max(r.ratio("unsigned"), r.ratio("signed"))
    return Verdict(r.cell, worse <= ALMOST, factor_text(worse, ALMOST))


def _worst(r: CellResult) -> Verdict:
    u, s = r.summaries["unsigned"], r.summaries["signed"]
    if s.n_censored and u.n_censored:
        better, tie = s.n_censored < u.n_censored, s.n_censored == u.n_censored
        text = f"never {s.n_censored}/{u.n_censored}"
    else:
        better = s.worst_first_hit < u.worst_first_hit
        tie = s.worst_first_hit == u.worst_first_hit
        text = "/".join("never" if x.n_censored else str(x.worst_first_hit) for x in (s, u))
    return Verdict(r.cell, None if tie else better, text)


def _signed_over_unsigned(r: CellResult) -> float:
    return r.summaries["signed"].mean_first_hit / r.summaries["unsigned"].mean_first_hit


def _slightly(r: CellResult) -> Verdict:
    factor = _signed_over_unsigned(r)
    return Verdict(r.cell, factor >= 1.0, factor_text(factor, 1.0))


CLAIMS: tuple[Claim, ...] = (
    ("All rewards converge",
     f"exact, unsigned and signed each hit within the run in ≥ {100 * CONVERGE_SHARE:.0f} % of "
     "trials; the entry is the lowest of the three hit shares (%)", _converge),
    ("Unsigned and signed work almost as good as exact",
     f"both mean first hits ≤ {ALMOST:g} × exact's; the entry is the larger of the two "
     "factors", _almost),
    ("Signed has a better worst case than unsigned",
     "signed's worst first hit earlier than unsigned's, or, when both have trials that never "
     "hit, fewer of them; the entry is signed/unsigned: their worst first hits (*never*: some "
     "trial did not hit within the run), or *never s/u*: how many trials of each never hit",
     _worst),
    ("Unsigned works slightly better than signed on average",
     "unsigned's mean first hit ≤ signed's; the entry is signed's mean over unsigned's "
     f"(≤ {SLIGHTLY:g} counts as *slightly*)", _slightly),
)


def claim_verdicts(results: Sequence[CellResult]) -> dict[str, list[Verdict]]:
    """Each claim's verdict in every cell (needs exact, unsigned and signed in the cells)."""
    return {name: [check(r) for r in results] for name, _, check in CLAIMS}


def _fmt_offsets(values: Sequence[float]) -> str:
    return ", ".join(f"{v:+g}" for v in values) if values else "none"


def _times(values: Sequence[float]) -> str:
    return ", ".join(f"×{v:g}" for v in values)


def render_markdown(sweep: Sweep, results: Sequence[CellResult]) -> str:
    """``sensitivity.md``: the rule, then each claim where it holds and fails, with numbers."""
    from study.batch.analysis import ALMOST_AS_GOOD

    verdicts = claim_verdicts(results)
    n_iter = sweep.iterations
    lines = [
        "# Where the paper's claims hold",
        "",
        f"{len(sweep.cells)} cells: offsets {_fmt_offsets(sweep.offsets)} m (target − "
        f"demonstration landing) × rater border scales {_times(sweep.border_scales)} × σ_w "
        f"scales {_times(sweep.sigma_scales)}; each cell "
        f"{', '.join(sweep.cells[0].settings.grid.rewards)} × {sweep.trials} trials × {n_iter} "
        f"iterations at one target ({sweep.n_throws:,} throws, "
        f"{sweep.cells[0].settings.physics} physics, base seed {sweep.cells[0].settings.seed}, "
        "the same in every cell).",
        "",
        "**Cell rule.** The offset o maps linearly onto the paper's target range: "
        f"T = {TARGET_RANGE[0]:g} + (o {'+' if OFFSET_RANGE[0] < 0 else '−'} "
        f"{abs(OFFSET_RANGE[0]):g}) · "
        f"{TARGET_RANGE[1] - TARGET_RANGE[0]:g} / {OFFSET_RANGE[1] - OFFSET_RANGE[0]:g} m, and the "
        "generated demonstration lands at L = T − o. Offset and target distance therefore move "
        "together. The border scale multiplies every simulated rater's borders and noise "
        "(not the hit border, not the exact sensor); the σ scale multiplies the "
        "configuration's σ_w.",
        "",
        "| offset (m) | " + " | ".join(f"{o:+g}" for o in sweep.offsets) + " |",
        "|---|" + "---|" * len(sweep.offsets),
        "| target (m) | " + " | ".join(f"{cell_rule(o)[0]:.3f}" for o in sweep.offsets) + " |",
        "| demonstration lands (m) | "
        + " | ".join(f"{cell_rule(o)[1]:.3f}" for o in sweep.offsets) + " |",
        "",
        f"First hits are 1-based iterations; a trial that never hits within {n_iter} counts as "
        f"{n_iter + 1}, so means are lower bounds where trials are censored (see "
        "`sensitivity.csv`, column `censored`). Each share is over "
        f"{sweep.trials} trials, so one trial moves it by {100 / sweep.trials:.1g} percentage "
        "points: verdicts near a threshold are within the noise; read the pattern over "
        "neighbouring offsets, not single cells.",
        "",
    ]
    for name, rule, _ in CLAIMS:
        vs = verdicts[name]
        n_hold = sum(v.holds is True for v in vs)
        n_tie = sum(v.holds is None for v in vs)
        lines += [f"## {name}", "", f"Rule: {rule}.", ""]
        summary = f"**Holds in {n_hold} of {len(vs)} cells**"
        if n_tie:
            summary += f", ties in {n_tie}"
        summary += f", fails in {len(vs) - n_hold - n_tie}."
        if name.startswith("Unsigned and signed"):
            loose = sum(max(r.ratio("unsigned"), r.ratio("signed")) <= ALMOST_AS_GOOD
                        for r in results)
            summary += (f" With `summary.md`'s looser reading (≤ {ALMOST_AS_GOOD:g}×) it holds "
                        f"in {loose} of {len(vs)}.")
        if name.startswith("Unsigned works"):
            slight = sum(1.0 <= _signed_over_unsigned(r) <= SLIGHTLY for r in results)
            summary += (f" Of the cells where it holds, {slight} by at most {SLIGHTLY:g}× "
                        "(slightly).")
        lines += [summary, ""]
        lines += [
            "| border × | σ × | " + " | ".join(f"{o:+g}" for o in sweep.offsets)
            + " | holds at offsets | fails at offsets |",
            "|---|---|" + "---|" * (len(sweep.offsets) + 2),
        ]
        for b in sweep.border_scales:
            for s in sweep.sigma_scales:
                row = {v.cell.offset: v for v in vs
                       if v.cell.border_scale == b and v.cell.sigma_scale == s}
                marks = []
                for o in sweep.offsets:
                    v = row[o]
                    mark = "✓" if v.holds is True else ("=" if v.holds is None else "✗")
                    marks.append(f"{mark} {v.text}")
                hold = [o for o in sweep.offsets if row[o].holds is True]
                fail = [o for o in sweep.offsets if row[o].holds is False]
                lines.append(f"| {b:g} | {s:g} | " + " | ".join(marks)
                             + f" | {_fmt_offsets(hold)} | {_fmt_offsets(fail)} |")
        lines.append("")
    lines += [
        "## Files",
        "",
        "- `sensitivity.csv`: one row per cell × reward (hit share, mean/median/worst first "
        "hit, censored trials).",
        "- `sensitivity.png`, `sensitivity.svg`: share of trials that hit and mean first hit "
        "against the offset, one column per border scale, one pair of rows per σ scale.",
        "- `cells/<name>/`: each cell's run (settings.json and every trial); re-running the "
        "same command continues an interrupted sweep.",
        "",
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ the figure
def sensitivity_figure(sweep: Sweep, results: Sequence[CellResult]) -> Figure:
    """Top of each pair: share of trials that hit within the run; bottom: mean first hit with a
    band from exact's to 1.3× exact's. x: target − demonstration landing; one column per border
    scale, one pair of rows per σ scale; one line per reward (the paper's line styles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from study.batch.figures import STYLE

    nb, ns = len(sweep.border_scales), len(sweep.sigma_scales)
    fig, axes = plt.subplots(2 * ns, nb, figsize=(3.6 * nb + 1.2, 2.5 * 2 * ns + 0.8),
                             sharex=True, squeeze=False, layout="constrained")
    by = {(r.cell.offset, r.cell.border_scale, r.cell.sigma_scale): r for r in results}
    rewards = list(sweep.cells[0].settings.grid.rewards)
    relative = sweep.cells[0].settings.relative_labels
    x = np.array(sweep.offsets)
    n_iter = sweep.iterations
    for j, b in enumerate(sweep.border_scales):
        for i, s in enumerate(sweep.sigma_scales):
            top, bottom = axes[2 * i, j], axes[2 * i + 1, j]
            cells = [by[(o, b, s)] for o in sweep.offsets]
            if "exact" in rewards:
                ex = np.array([c.summaries["exact"].mean_first_hit for c in cells])
                bottom.fill_between(x, ex, ALMOST * ex, color="#1f77b4", alpha=0.15,
                                    linewidth=0, label=f"exact … {ALMOST:g}× exact")
            for reward in rewards:
                ls, color, label = STYLE.get(reward, ("-", "black", reward))
                share = [100 * c.summaries[reward].hit_share for c in cells]
                mean = [c.summaries[reward].mean_first_hit for c in cells]
                top.plot(x, share, ls, color=color, marker="o", markersize=3, linewidth=1.6,
                         label=label)
                bottom.plot(x, mean, ls, color=color, marker="o", markersize=3, linewidth=1.6,
                            label=label)
            top.set_ylim(-5, 105)
            bottom.set_ylim(0, n_iter + 5)
            for ax in (top, bottom):
                ax.axvline(0, color="grey", linewidth=0.6)
                ax.grid(alpha=0.3)
            top.set_title(f"rater borders ×{b:g}, σ_w ×{s:g}", fontsize=9)
            if j == 0:
                top.set_ylabel(f"hit within {n_iter} (%)")
                bottom.set_ylabel("mean first hit")
            if i == ns - 1:
                bottom.set_xlabel("target − demonstration landing (m)")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    labels = [f"{lab} ({relative} labels)" if lab == STYLE["relative"][2] else lab
              for lab in labels]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 5),
               fontsize=8, frameon=False)
    fig.suptitle(f"Where the claims hold ({sweep.trials} trials per reward and cell; never-hit "
                 f"trials count as {n_iter + 1})", fontsize=10)
    return fig


def write_figure(sweep: Sweep, results: Sequence[CellResult], out_dir: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    from study.batch.figures import FORMATS, _save

    fig = sensitivity_figure(sweep, results)
    paths = []
    try:
        for fmt in FORMATS:
            path = Path(out_dir) / f"sensitivity.{fmt}"
            atomic_write_bytes(path, partial(_save, fig, fmt))
            paths.append(path)
    finally:
        plt.close(fig)
    return paths


def write_sensitivity_outputs(
    sweep: Sweep, out_dir: Path, stores: dict[str, TrialStore]
) -> tuple[list[CellResult], list[Path]]:
    """The CSV, the figure and ``sensitivity.md`` of a finished sweep; (results, paths)."""
    out_dir = Path(out_dir)
    results = analyse(sweep, stores)
    write_csv(results, out_dir / "sensitivity.csv")
    paths = [out_dir / "sensitivity.csv", *write_figure(sweep, results, out_dir)]
    atomic_write_text(out_dir / "sensitivity.md", render_markdown(sweep, results))
    paths.append(out_dir / "sensitivity.md")
    return results, paths


def verdict_lines(sweep: Sweep, results: Sequence[CellResult]) -> list[str]:
    """One line per claim for the terminal: in how many cells it holds."""
    verdicts = claim_verdicts(results)
    out = []
    for name, _, _ in CLAIMS:
        vs = verdicts[name]
        n = sum(v.holds is True for v in vs)
        out.append(f"{name}: holds in {n} of {len(vs)} cells")
    return out
