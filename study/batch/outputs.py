"""What a finished batch run writes: ``throws.csv``, ``summary.md`` and the figures."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from study.atomicfile import atomic_write_text
from study.batch import analysis, figures
from study.batch.analysis import RewardSummary
from study.batch.settings import (
    RunSettings,
    load_study_config,
    params_from_config,
    params_of,
)
from study.batch.store import SETTINGS_FILE, TrialStore, load_results
from study.batch.table import CSV_COLUMNS, ThrowTable
from study.learners import DEFAULT_KIND
from study.thrower import MAX_PROPOSALS


@dataclass
class Outputs:
    """What :func:`write_outputs` wrote: the files, the statistics, and how long each part took."""

    paths: dict[str, Path]
    summaries: list[RewardSummary]
    """One summary per condition."""
    seconds: dict[str, float]
    """Wall time (s) of each part: ``load``, ``csv``, ``summary``, ``figures``."""


def write_outputs(settings: RunSettings, out_dir: Path, store: TrialStore | None = None
                  ) -> Outputs:
    """From the finished trials: ``throws.csv``, ``summary.md`` and the figures (atomically).

    Args:
        settings: the run's settings.
        out_dir: its output folder.
        store: the store :func:`run_grid` returned, whose freshly run trials are still in
            memory; None reads every trial from ``out_dir``.
    """
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    store = store if store is not None else TrialStore(out_dir)
    table = ThrowTable.from_trials(load_results(settings, store))
    seconds["load"] = time.perf_counter() - t0
    csv_path = out_dir / "throws.csv"
    table.write_csv(csv_path)
    seconds["csv"] = time.perf_counter() - t0 - sum(seconds.values())
    summaries = analysis.summarise(table, settings.grid.conditions)
    seconds["summary"] = time.perf_counter() - t0 - sum(seconds.values())
    radius = params_from_config(settings.config).target_radius
    paths = figures.write_figures(
        summaries, out_dir, settings.relative_labels, target_radius=radius
    )
    seconds["figures"] = time.perf_counter() - t0 - sum(seconds.values())
    tuning = _shipped_tuning()
    if tuning is not None:
        atomic_write_text(out_dir / TUNING_NAME, tuning)
        paths.append(out_dir / TUNING_NAME)
    summary_path = out_dir / "summary.md"
    text = analysis.render_summary(
        summaries,
        settings_md=settings_markdown(settings) + "\n" + learner_markdown(settings, tuning),
        raters_md=raters_markdown(settings),
        relative_labels=settings.relative_labels,
        files_md=files_markdown([p for p in paths if p.suffix in (".png", ".svg")],
                                tuning is not None),
    )
    atomic_write_text(summary_path, text)
    seconds["summary"] += time.perf_counter() - t0 - sum(seconds.values())
    out = {"throws.csv": csv_path, "summary.md": summary_path}
    out.update({p.name: p for p in paths})
    return Outputs(out, summaries, seconds)


def files_markdown(figure_paths: Sequence[Path], tuning: bool = False) -> str:
    lines = [
        f"- `throws.csv`: every iteration of every trial ({', '.join(CSV_COLUMNS)}); metres "
        "(6 decimals), rewards to 6 significant digits, booleans 0/1, empty cells for "
        "infeasible throws.",
        f"- `{SETTINGS_FILE}`: the settings of this run (a re-run must match them).",
        "- `trials/`: one `.npz` per finished chunk of trials (what a resumed run keeps).",
    ]
    if tuning:
        lines.append(f"- `{TUNING_NAME}`: the sweep that chose the shipped learner settings.")
    names = sorted({p.stem for p in figure_paths})
    lines += [f"- `{n}.png`, `{n}.svg`" for n in names]
    return "\n".join(lines)


TUNING_NAME = "tuning.md"
"""The learner sweep's report (``python -m study.batch.tune --write``), shipped in the package and
copied into every output folder."""


def _shipped_tuning() -> str | None:
    try:
        return resources.files("study.batch").joinpath(TUNING_NAME).read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):
        return None


def learner_markdown(settings: RunSettings, tuning: str | None) -> str:
    """Why these learner settings: the shipped ones come from the sweep in ``tuning.md``."""
    p = params_from_config(settings.config)
    shipped = params_of(load_study_config(None))
    same = p.learner_kind == shipped.learner_kind and p.learner == shipped.learner
    if not same:
        return ("- learner: settings from the given configuration (not the shipped default, "
                f"whose choice `{TUNING_NAME}` documents).")
    if tuning is None:
        return "- learner: the shipped default (chosen by `python -m study.batch.tune`)."
    chosen = next((line for line in tuning.splitlines() if line.startswith("**Chosen")), "")
    return (f"- learner: the shipped default, one setting for every reward type, chosen by a "
            f"sweep of σ (and L) over all three paper rewards on a reduced grid with another "
            f"base seed; criterion: the largest lowest share of trials that hit within 120 "
            f"iterations. Table and reasoning: [`{TUNING_NAME}`]({TUNING_NAME}). {chosen}")


def settings_markdown(settings: RunSettings) -> str:
    """The settings section of ``summary.md``."""
    g, p = settings.grid, params_from_config(settings.config)
    t = p.thrower
    targets = ", ".join(f"{d:g}" for d in g.targets)
    return "\n".join([
        f"- grid: conditions {', '.join(g.conditions)} × {len(g.targets)} targets ({targets} m) × "
        f"{g.trials} trials × {g.iterations} iterations = {g.n_throws:,} throws",
        f"- physics: {settings.physics}; scene preset `{p.thrower.scene_preset}`, target radius "
        f"{100 * p.target_radius:g} cm; base seed {settings.seed} (each trial's own seed is in "
        "`throws.csv`)",
        _learner_line(p.learner_kind, p.learner),
        f"- DMP: {t.n_kernels} kernels per joint, α_z = {t.alpha_z:g}, β_z = α_z/4, "
        f"α_x = {t.alpha_x:g}, rollout dt = {t.dt:.6g} s, fitted to the shipped demonstration",
        f"- exact reward: r = exp(−d / {p.exact_scale:g} m), sensor noise "
        f"{100 * p.raters.exact_noise:g} cm",
        f"- relative condition: {settings.relative_labels} labels",
        f"- rater borders: {settings.border_model}",
    ])


def _learner_line(kind: str, settings: Any) -> str:
    """The learner's line of the settings section: PoWER's σ, L and tie-break, another
    learner's settings as they are."""
    rounds = f"infeasible proposals re-proposed up to {MAX_PROPOSALS} times per iteration, then θ_m"
    if kind != DEFAULT_KIND:
        return f"- learner `{kind}`: {settings.model_dump(mode='json')}; {rounds}"
    return (f"- PoWER: σ_w = {_sig(settings.sigma_w)}, σ_g = {_sig(settings.sigma_g)} rad, "
            f"σ_y0 = {_sig(settings.sigma_y0)} rad (per joint S1…W2 where a list), "
            f"L = {settings.n_best} (importance sampler), ties broken {settings.tie_break} "
            f"first; {rounds}")


def _sig(v: float | tuple[float, ...]) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    return f"{v:g}"


def raters_markdown(settings: RunSettings) -> str:
    """The simulated raters' section of ``summary.md`` (values and why)."""
    p = params_from_config(settings.config)
    r = p.raters
    b = ", ".join(f"{100 * x:g}" for x in r.star_borders)
    if settings.border_model == "metres":
        model = (
            "- Borders in metres (the default person model): the same distances on the floor "
            "for every target. A person judges where the ball lands against a target of fixed "
            "size (the paper does not give its simulated borders). `--borders proportional` "
            "runs the Weber's-law alternative (borders growing with the target distance) as a "
            "sensitivity analysis."
        )
    else:
        ref = (min(p.targets) + max(p.targets)) / 2
        model = (
            f"- **Borders proportional to the target distance** (Weber's law; a sensitivity "
            f"analysis, not the default): every border, border noise and the relative rater's "
            f"threshold and noise below hold at {ref:g} m (the middle of the target range) and "
            f"scale with the target's distance d as d / {ref:g} m; the hit border stays the rim."
        )
    return "\n".join([
        model,
        f"- unsigned (five stars): 5★ within the target radius ({100 * p.target_radius:g} cm, "
        f"no noise: the rim is seen unambiguously), 4★/3★/2★ out to {b} cm, 1★ beyond; each "
        f"border moved by N(0, ({100 * r.star_noise:g} cm)²) at every judgement.",
        f"- signed: hit within the radius, short/long out to {100 * r.signed_short_border:g} / "
        f"{100 * r.signed_long_border:g} cm along the throw, too short/too long beyond; borders "
        f"moved by N(0, ({100 * r.signed_noise:g} cm)²) at every judgement.",
        f"- relative: the first throw, a throw after a hit and (signed) a change of side are "
        f"judged absolutely; otherwise one grade up or down when the throw is perceived closer or "
        f"farther than the previous one by more than {100 * r.relative_jnd:g} cm (perception "
        f"noise N(0, ({100 * r.relative_noise:g} cm)²)), else the previous grade.",
        f"- exact: the distance measured with N(0, ({100 * r.exact_noise:g} cm)²) noise per "
        "coordinate.",
    ])
