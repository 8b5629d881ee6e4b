"""Study results for the dashboard: learning curves per condition against the simulated baseline,
first-success statistics, and the effect of condition order.

Learning curves
    For each finished run the distance of the landing from the target centre (m) at each
    iteration (the throw the participant saw and rated). A participant's run stops at the first
    five-star / hit rating; after it, the run counts with the distance of that last throw
    (last observation carried forward, "the robot keeps throwing like that"), so every finished
    run contributes to every iteration and the mean does not jump as the good runs drop out. Runs
    still in progress are left out of the curves and the statistics (they are counted). The curve
    of a condition is the mean over runs at each iteration, with its standard error.

Simulated-rater baseline
    The same conditions, learned from the study configuration's simulated raters, computed with
    the batch runner (:func:`study.batch.runner.run_grid`) for the configuration's targets, in
    **kinematic** mode (forward kinematics at release + closed-form ballistics; the design's two
    modes agree on landing points), :data:`BASELINE_TRIALS` trials per condition spread over the
    targets. A batch trial continues to the maximum iteration; to compare like with like it is
    cut at the simulated rater's first five-star / hit label and carried forward exactly as a
    participant's run. Its mean is weighted over targets by how many participant runs had each
    target (uniform while there are none), i.e. "the same targets". It is computed once per
    configuration version in a separate, low-priority process (so it never holds the web worker's
    interpreter while participants rate) and cached in
    ``THROWLAB_DATA_DIR/baselines/<fingerprint>/`` (the batch runner's trial store plus
    ``curves.json``); the results page shows "computing" until it is there.

First success
    Per condition: runs, how many ended with a success rating (the participant's 5★ / hit) and at
    which iteration (median, mean, range), and the true first hit (first landing within the
    target radius, whatever the rating). Iterations to success of a run without one count as
    censored at the run's maximum iterations in the order comparison.

Condition order
    Each condition rated first vs second: runs, success rate, iterations to success (censored),
    final distance; a two-sided Mann-Whitney U test of iterations to success first vs second, and
    within participants who finished both conditions a Wilcoxon signed-rank test of iterations to
    success between the two conditions. With few participants these are descriptive; p-values are
    given with their n and are ``None`` where a test cannot be computed.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from server.core.models import SHOWN_KINDS, Participant, Run, Study, StudyConfigVersion, Throw
from study.atomicfile import atomic_write_text

if TYPE_CHECKING:
    from server.core.studyconfig import StudyParams
    from sim.modes import PhysicsMode
    from study.batch.settings import RunSettings
    from study.config import StudyConfig
    from study.rewards import RewardType

log = logging.getLogger(__name__)


BASELINE_TRIALS = 40
"""Simulated trials per condition in the baseline (spread evenly over the targets)."""

BASELINE_PHYSICS: PhysicsMode = "kinematic"
"""Physics mode of the baseline runs (see the module docstring)."""



# ------------------------------------------------------------------------------ the curves


@dataclass
class RunData:
    """One run as the results need it."""

    run_id: int
    participant_id: int
    condition: str
    position: int  # 0: rated first, 1: second
    target_index: int
    status: str
    end_reason: str | None
    max_iterations: int
    first_success_iteration: int | None
    distances: list[float]  # per iteration, of the shown throw (NaN if none was shown)

    def first_true_hit(self, radius: float) -> int | None:
        """1-based iteration of the first landing within ``radius`` of the target centre."""
        for i, d in enumerate(self.distances):
            if d == d and d <= radius:
                return i + 1
        return None

    @property
    def iterations_to_success(self) -> int:
        """Iteration of the success rating, or the maximum iterations (censored)."""
        return self.first_success_iteration or self.max_iterations

    @property
    def final_distance(self) -> float:
        """Distance of the last shown throw (m)."""
        finite = [d for d in self.distances if d == d]
        return finite[-1] if finite else math.nan


def carry_forward(distances: Sequence[float], length: int) -> np.ndarray:
    """``distances`` extended to ``length`` with the last finite value (NaN-gaps filled too)."""
    out = np.full(length, np.nan)
    last = np.nan
    for i in range(length):
        if i < len(distances) and distances[i] == distances[i]:
            last = float(distances[i])
        out[i] = last
    return out


@dataclass
class Curve:
    """Mean distance against iteration (1-based), with standard error and runs counted."""

    condition: str
    mean: list[float | None]
    se: list[float | None]
    n: list[int]

    @classmethod
    def of(cls, condition: str, rows: np.ndarray, weights: np.ndarray | None = None) -> Curve:
        """From a runs × iterations array (NaN where a run has no value)."""
        n_iter = rows.shape[1] if rows.ndim == 2 else 0
        mean: list[float | None] = []
        se: list[float | None] = []
        counts: list[int] = []
        for j in range(n_iter):
            col = rows[:, j]
            ok = np.isfinite(col)
            k = int(ok.sum())
            counts.append(k)
            if k == 0:
                mean.append(None)
                se.append(None)
                continue
            w = np.ones(k) if weights is None else weights[ok]
            w = w / w.sum()
            m = float(np.sum(w * col[ok]))
            mean.append(m)
            if k > 1:
                var = float(np.sum(w * (col[ok] - m) ** 2)) * k / (k - 1)
                n_eff = 1.0 / float(np.sum(w**2))
                se.append(math.sqrt(var / n_eff))
            else:
                se.append(None)
        return cls(condition=condition, mean=mean, se=se, n=counts)


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "mean": None, "min": None, "max": None}
    arr = np.asarray(values, dtype=float)
    return {"median": float(np.median(arr)), "mean": float(arr.mean()),
            "min": float(arr.min()), "max": float(arr.max())}


def _mannwhitney(a: Sequence[float], b: Sequence[float]) -> float | None:
    if len(a) < 2 or len(b) < 2:
        return None
    from scipy import stats

    try:
        p = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    except ValueError:
        return None
    return p if math.isfinite(p) else None


def _wilcoxon(diffs: Sequence[float]) -> float | None:
    if len(diffs) < 2 or all(d == 0 for d in diffs):
        return None
    from scipy import stats

    try:
        p = float(stats.wilcoxon(diffs).pvalue)
    except ValueError:
        return None
    return p if math.isfinite(p) else None


# ------------------------------------------------------------------------------- reading


def config_versions(session: Session, study: Study) -> list[StudyConfigVersion]:
    """The study's configuration versions, oldest first."""
    return list(session.scalars(
        select(StudyConfigVersion).where(StudyConfigVersion.study_id == study.id)
        .order_by(StudyConfigVersion.version)
    ))


def in_results(include_test: bool = False) -> ColumnElement[bool]:
    """The participants whose data the results use: never excluded or withdrawn ones, test
    participants only if asked for (:mod:`server.experimenter.participants`)."""
    counted = Participant.excluded_at.is_(None) & Participant.withdrawn_at.is_(None)
    return counted if include_test else counted & Participant.is_test.is_(False)


def load_runs(session: Session, config: StudyConfigVersion, include_test: bool = False
              ) -> list[RunData]:
    """Every run of the participants on configuration version ``config`` who count in the
    results (:func:`in_results`), with distances."""
    rows = session.execute(
        select(Run, Participant.id)
        .join(Participant, Participant.id == Run.participant_id)
        .where(Participant.config_id == config.id, in_results(include_test))
        .order_by(Participant.id, Run.condition_index)
    ).all()
    if not rows:
        return []
    run_ids = [r.id for r, _ in rows]
    distances: dict[int, dict[int, float]] = {rid: {} for rid in run_ids}
    for run_id, iteration, distance in session.execute(
        select(Throw.run_id, Throw.iteration, Throw.distance)
        .where(Throw.run_id.in_(run_ids), Throw.kind.in_(SHOWN_KINDS))
        .order_by(Throw.run_id, Throw.iteration, Throw.attempt)
    ):
        distances[run_id][iteration] = math.nan if distance is None else float(distance)
    out = []
    for run, pid in rows:
        per = distances[run.id]
        n = run.iterations  # rated throws only: an active run's current throw is not rated yet
        out.append(RunData(
            run_id=run.id, participant_id=pid, condition=run.condition,
            position=run.condition_index, target_index=run.target_index, status=run.status,
            end_reason=run.end_reason, max_iterations=run.max_iterations,
            first_success_iteration=run.first_success_iteration,
            distances=[per.get(i, math.nan) for i in range(1, n + 1)],
        ))
    return out


# ------------------------------------------------------------------------------- summary


@dataclass
class StudyResults:
    """What the results page shows (JSON-able through :func:`dataclasses.asdict`)."""

    slug: str
    title: str
    config_version: int
    config_versions: list[int]
    conditions: list[str]
    target_radius: float
    max_iterations: int
    targets: list[list[float]]
    participants: int
    participants_done: int
    runs_finished: int
    runs_active: int
    longest_run: int  # iterations of the longest finished run (the curves' informative range)
    curves: list[Curve]
    first_success: list[dict[str, Any]]
    order: list[dict[str, Any]]
    order_tests: list[dict[str, Any]]
    paired: dict[str, Any]
    baseline: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    # Counted apart, never in the curves: dropouts (their runs are unfinished), and the
    # participants left out (excluded; test ones unless included).
    participants_dropped: int = 0
    participants_excluded: int = 0
    participants_test: int = 0
    include_test: bool = False


def summarise_study(
    slug: str,
    title: str,
    config_version: int,
    versions: list[int],
    params: StudyParams,
    runs: list[RunData],
    participants: int,
    participants_done: int,
) -> StudyResults:
    """The results of a set of runs (pure; :func:`study_results` reads them from the DB)."""
    conditions = list(params.conditions)
    radius = float(params.target_radius)
    finished = [r for r in runs if r.status == "finished"]
    length = max([params.max_iterations] + [len(r.distances) for r in finished])
    curves = []
    first_success = []
    order = []
    order_tests = []
    for cond in conditions:
        mine = [r for r in finished if r.condition == cond]
        rows = (np.vstack([carry_forward(r.distances, length) for r in mine])
                if mine else np.empty((0, length)))
        curves.append(Curve.of(cond, rows))
        succ = [r.first_success_iteration for r in mine if r.first_success_iteration]
        true = [h for r in mine if (h := r.first_true_hit(radius)) is not None]
        first_success.append({
            "condition": cond,
            "runs": len(mine),
            "successes": len(succ),
            "success_rate": len(succ) / len(mine) if mine else None,
            "iteration": _stats(succ),
            "true_hits": len(true),
            "true_hit_iteration": _stats(true),
            "end_reasons": {k: sum(r.end_reason == k for r in mine)
                            for k in sorted({r.end_reason or "" for r in mine})},
        })
        by_pos = []
        for pos in range(len(conditions)):
            sub = [r for r in mine if r.position == pos]
            s = [r.first_success_iteration for r in sub if r.first_success_iteration]
            row = {
                "condition": cond,
                "position": pos,
                "runs": len(sub),
                "successes": len(s),
                "success_rate": len(s) / len(sub) if sub else None,
                "iterations_to_success": _stats([r.iterations_to_success for r in sub]),
                "final_distance": _stats([r.final_distance for r in sub
                                          if r.final_distance == r.final_distance]),
            }
            order.append(row)
            by_pos.append([float(r.iterations_to_success) for r in sub])
        if len(by_pos) >= 2:
            order_tests.append({
                "condition": cond,
                "test": "Mann-Whitney U, iterations to success, first vs second",
                "n_first": len(by_pos[0]), "n_second": len(by_pos[1]),
                "p": _mannwhitney(by_pos[0], by_pos[1]),
            })
    paired: dict[str, Any] = {"test": None, "n": 0, "p": None}
    if len(conditions) == 2:
        a, b = conditions
        per_p: dict[int, dict[str, RunData]] = {}
        for r in finished:
            per_p.setdefault(r.participant_id, {})[r.condition] = r
        diffs = [float(d[a].iterations_to_success - d[b].iterations_to_success)
                 for d in per_p.values() if a in d and b in d]
        paired = {
            "test": f"Wilcoxon signed-rank, iterations to success, {a} − {b}, within participants",
            "n": len(diffs),
            "mean_difference": float(np.mean(diffs)) if diffs else None,
            "p": _wilcoxon(diffs),
        }
    return StudyResults(
        slug=slug,
        title=title,
        config_version=config_version,
        config_versions=versions,
        conditions=conditions,
        target_radius=radius,
        max_iterations=int(params.max_iterations),
        targets=[list(map(float, t)) for t in params.targets],
        participants=participants,
        participants_done=participants_done,
        runs_finished=len(finished),
        runs_active=sum(r.status != "finished" for r in runs),
        longest_run=max((len(r.distances) for r in finished), default=0),
        curves=curves,
        first_success=first_success,
        order=order,
        order_tests=order_tests,
        paired=paired,
    )


def target_weights(runs: list[RunData], n_targets: int) -> list[float]:
    """How many finished participant runs had each target (uniform if none)."""
    counts = [0.0] * n_targets
    for r in runs:
        if r.status == "finished" and 0 <= r.target_index < n_targets:
            counts[r.target_index] += 1
    return counts if sum(counts) else [1.0] * n_targets


# ------------------------------------------------------------------------------ baseline


@dataclass
class BaselineTrials:
    """Per condition and target: the simulated trials' carried-forward distance rows."""

    conditions: list[str]
    targets: list[float]
    iterations: int
    rows: dict[str, list[list[list[float]]]]  # condition -> target -> trial -> distances
    first_success: dict[str, list[list[int | None]]]  # condition -> target -> trial
    true_hit: dict[str, list[list[int | None]]]
    trials_per_target: int
    physics: str
    fingerprint: str
    seconds: float
    rewards: dict[str, list[list[list[float]]]] = field(default_factory=dict)
    """Like ``rows``, the reward of each iteration (|r| for signed labels), cut at the first
    success and carried forward (empty in a baseline computed before it was kept)."""


class BaselineCache:
    """The simulated-rater baselines of this data directory, computed once per configuration.

    ``get`` answers at once: the baseline if it is on disk, else ``None`` after making sure it is
    being computed: a thread per fingerprint waits on a child process ``python -m
    server.experimenter.results`` (niced) that runs the batch runner; a lock file keeps a second
    worker process from computing the same one at the same time.
    """

    STALE_LOCK_S = 3600.0
    TIMEOUT_S = 3000.0
    RETRY_S = 300.0
    """A failed computation is reported for this long, then tried again."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._lock = threading.Lock()
        self._running: dict[str, threading.Thread] = {}
        self.errors: dict[str, tuple[float, str]] = {}  # fingerprint -> (when, message)

    def settings_for(self, config: StudyConfig, trials: int = BASELINE_TRIALS) -> RunSettings:
        """Batch-run settings of the baseline for a ``study.config.StudyConfig``."""
        from study.batch.settings import params_of, settings_from_config

        conditions = _baseline_conditions(config)
        n_targets = len(params_of(config).targets)
        per_target = max(1, math.ceil(trials / n_targets))
        seed = int(config.power.seed or 0)
        return settings_from_config(config, conditions=conditions, trials=per_target,
                                    physics=BASELINE_PHYSICS, seed=seed)

    def _dir(self, fingerprint: str) -> Path:
        return self.root / fingerprint

    def get(self, config: StudyConfig, success_labels: dict[str, str]
            ) -> tuple[str, BaselineTrials | None]:
        """(status, baseline): status ``ready``, ``computing`` or ``error: ...``."""
        settings = self.settings_for(config)
        fp = settings.fingerprint()
        path = self._dir(fp) / "curves.json"
        if path.is_file():
            with contextlib.suppress(ValueError, KeyError, TypeError):
                return "ready", BaselineTrials(**json.loads(path.read_text()))
        failed = self.errors.get(fp)
        if failed is not None and time.monotonic() - failed[0] < self.RETRY_S:
            return f"error: {failed[1]}", None
        with self._lock:
            thread = self._running.get(fp)
            if thread is None or not thread.is_alive():
                thread = threading.Thread(target=self._compute, args=(settings, success_labels),
                                          name=f"baseline-{fp}", daemon=True)
                self._running[fp] = thread
                thread.start()
        return "computing", None

    def wait(self, config: StudyConfig, success_labels: dict[str, str], timeout: float = 600.0
             ) -> BaselineTrials:
        """Compute (or read) the baseline and wait for it (for the CLI and tests)."""
        deadline = time.monotonic() + timeout
        while True:
            status, base = self.get(config, success_labels)
            if base is not None:
                return base
            if status.startswith("error"):
                raise RuntimeError(status)
            if time.monotonic() > deadline:
                raise TimeoutError("the baseline is still computing")
            thread = self._running.get(self.settings_for(config).fingerprint())
            if thread is not None:
                thread.join(timeout=0.5)
            else:
                time.sleep(0.5)

    def _lock_path(self, fingerprint: str) -> Path:
        return self.root / f"{fingerprint}.lock"

    def _take_lock(self, fingerprint: str) -> bool:
        self.root.mkdir(parents=True, exist_ok=True)
        lock = self._lock_path(fingerprint)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if time.time() - lock.stat().st_mtime > self.STALE_LOCK_S:
                lock.unlink(missing_ok=True)
                return self._take_lock(fingerprint)
            return False
        os.close(fd)
        return True

    def _compute(self, settings: RunSettings, success_labels: dict[str, str]) -> None:
        """Run :func:`compute_baseline` in a child process (low priority) and wait for it."""
        fp = settings.fingerprint()
        directory = self._dir(fp)
        if not self._take_lock(fp):
            return  # another process computes it; a later ``get`` finds curves.json
        request = self.root / f"{fp}.request.json"
        try:
            request.write_text(json.dumps({"settings": settings.to_json(),
                                           "success_labels": success_labels,
                                           "out": str(directory)}))
            done = subprocess.run(
                [sys.executable, "-m", "server.experimenter.results", str(request)],
                capture_output=True, text=True, timeout=self.TIMEOUT_S, check=False,
            )
            if done.returncode != 0 or not (directory / "curves.json").is_file():
                tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
                raise RuntimeError(f"baseline process exited {done.returncode}: {tail[0]}")
            log.info("baseline %s computed", fp)
        except Exception as exc:  # noqa: BLE001 - shown on the page instead of a result
            log.warning("baseline %s failed: %s", fp, exc)
            self.errors[fp] = (time.monotonic(), f"{type(exc).__name__}: {exc}")
        finally:
            request.unlink(missing_ok=True)
            self._lock_path(fp).unlink(missing_ok=True)


def write_baseline(settings: RunSettings, directory: Path, success_labels: dict[str, str]) -> Path:
    """Compute the baseline and write ``directory/curves.json`` atomically; returns its path."""
    t0 = time.perf_counter()
    trials = compute_baseline(settings, directory, success_labels)
    trials.seconds = time.perf_counter() - t0
    path = directory / "curves.json"
    atomic_write_text(path, json.dumps(asdict(trials)))
    return path


def _main(argv: list[str]) -> int:
    """``python -m server.experimenter.results REQUEST.json``: the baseline child process."""
    from study.batch.settings import RunSettings

    with contextlib.suppress(OSError):
        os.nice(10)  # participants' requests come first
    request = json.loads(Path(argv[0]).read_text())
    settings = RunSettings.from_json(request["settings"])
    write_baseline(settings, Path(request["out"]), request["success_labels"])
    return 0


def _baseline_conditions(config: StudyConfig) -> tuple[RewardType, ...]:
    from study.rewards import REWARD_TYPES

    conds = tuple(getattr(config, "conditions", ()) or ("unsigned", "signed"))
    return tuple(c for c in conds if c in REWARD_TYPES)


def compute_baseline(settings: RunSettings, directory: Path, success_labels: dict[str, str]
                     ) -> BaselineTrials:
    """Run the batch grid (serially, in this process) and cut each trial at its first success."""
    from study.batch.executors import SerialExecutor
    from study.batch.runner import run_grid
    from study.batch.store import load_results

    store = run_grid(settings, directory, SerialExecutor())
    results = load_results(settings, store)
    grid = settings.grid
    rows: dict[str, list[list[list[float]]]] = {}
    first: dict[str, list[list[int | None]]] = {}
    true: dict[str, list[list[int | None]]] = {}
    rewards: dict[str, list[list[list[float]]]] = {}
    for cond in grid.conditions:
        rows[cond] = [[] for _ in grid.targets]
        rewards[cond] = [[] for _ in grid.targets]
        first[cond] = [[] for _ in grid.targets]
        true[cond] = [[] for _ in grid.targets]
    for res in results:
        cond, ti = res.key.condition, res.key.target_index
        labels = [str(x) for x in res.label]
        dist = [float(x) for x in res.distance]
        success = success_labels.get(cond)
        stop = next((i for i, lab in enumerate(labels) if lab == success), None)
        kept = dist if stop is None else dist[: stop + 1]
        rows[cond][ti].append([float(v) for v in carry_forward(kept, grid.iterations)])
        quality = [abs(float(x)) for x in res.reward]
        kept_r = quality if stop is None else quality[: stop + 1]
        rewards[cond][ti].append([float(v) for v in carry_forward(kept_r, grid.iterations)])
        first[cond][ti].append(None if stop is None else stop + 1)
        true[cond][ti].append(res.first_hit())
    return BaselineTrials(
        conditions=list(grid.conditions), targets=list(grid.targets), iterations=grid.iterations,
        rows=rows, first_success=first, true_hit=true, trials_per_target=grid.trials,
        physics=settings.physics, fingerprint=settings.fingerprint(), seconds=0.0,
        rewards=rewards,
    )


def baseline_summary(base: BaselineTrials, weights: list[float]) -> dict[str, Any]:
    """Baseline curves weighted over targets, and its first-success statistics."""
    curves = []
    first = []
    for cond in base.conditions:
        rows: list[list[float]] = []
        w: list[float] = []
        for ti, trials in enumerate(base.rows[cond]):
            wt = weights[ti] if ti < len(weights) else 0.0
            for r in trials:
                rows.append(r)
                w.append(wt / max(1, len(trials)))
        arr = np.asarray(rows, dtype=float) if rows else np.empty((0, base.iterations))
        warr = np.asarray(w, dtype=float)
        keep = warr > 0
        curves.append(asdict(Curve.of(cond, arr[keep], warr[keep])))
        succ = [s for ti, ts in enumerate(base.first_success[cond]) for s in ts
                if s is not None and (weights[ti] if ti < len(weights) else 0) > 0]
        n = sum(len(ts) for ti, ts in enumerate(base.first_success[cond])
                if (weights[ti] if ti < len(weights) else 0) > 0)
        true = [h for ti, hs in enumerate(base.true_hit[cond]) for h in hs
                if h is not None and (weights[ti] if ti < len(weights) else 0) > 0]
        first.append({"condition": cond, "runs": n, "successes": len(succ),
                      "success_rate": len(succ) / n if n else None,
                      "iteration": _stats(succ), "true_hits": len(true),
                      "true_hit_iteration": _stats(true)})
    used = sum(1 for ti in range(len(base.targets)) if ti < len(weights) and weights[ti] > 0)
    return {"curves": curves, "first_success": first, "physics": base.physics,
            "trials_per_target": base.trials_per_target, "targets": base.targets,
            "targets_used": used,  # the participants' targets: the curves' n is trials × this
            "seconds": base.seconds, "fingerprint": base.fingerprint}


# --------------------------------------------------------------------------- entry point


def study_results(session: Session, study: Study, cache: BaselineCache | None,
                  config_version: int | None = None, include_test: bool = False
                  ) -> StudyResults:
    """The results of ``study`` for one configuration version (the newest with participants);
    test participants only with ``include_test``, excluded and withdrawn ones never."""
    from server.core.studyconfig import study_params
    from study.rewards import HIT_LABELS

    versions = config_versions(session, study)
    if not versions:
        raise LookupError(f"study '{study.slug}' has no configuration")
    by_version = {v.version: v for v in versions}
    if config_version is None:
        used = set(session.scalars(select(Participant.config_id)
                                   .where(Participant.study_id == study.id)))
        with_data = [v for v in versions if v.id in used]
        config = (with_data or versions)[-1]
    elif config_version in by_version:
        config = by_version[config_version]
    else:
        raise LookupError(f"study '{study.slug}' has no configuration version {config_version}")
    params = study_params(config.id, config.toml)
    runs = load_runs(session, config, include_test)
    n_part, n_done, n_dropped, n_excluded, n_test = 0, 0, 0, 0, 0
    for phase, is_test, excluded_at, dropped_at in session.execute(
            select(Participant.phase, Participant.is_test, Participant.excluded_at,
                   Participant.dropped_at)
            .where(Participant.config_id == config.id, Participant.withdrawn_at.is_(None))):
        n_test += is_test
        if is_test and not include_test:
            continue
        if excluded_at is not None:
            n_excluded += 1
            continue
        n_part += 1
        n_done += phase == "done"
        n_dropped += dropped_at is not None and phase != "done"
    res = summarise_study(study.slug, study.title, config.version, [v.version for v in versions],
                    params, runs, n_part, n_done)
    res.participants_dropped, res.participants_excluded = n_dropped, n_excluded
    res.participants_test, res.include_test = n_test, include_test
    res.notes = [
        "Curves: mean over finished runs; after a run's success rating its last distance is "
        "carried forward. Runs in progress are not included.",
        "Baseline: simulated raters of this configuration, batch runner in kinematic mode, cut "
        "at the rater's first success like a participant's run, weighted by the participants' "
        "targets.",
    ]
    if cache is None:
        res.baseline = {"status": "off"}
        return res
    labels = {c: HIT_LABELS[c] for c in params.conditions if c in HIT_LABELS}
    status, base = cache.get(params.config, labels)
    if base is None:
        res.baseline = {"status": status}
    else:
        weights = target_weights(runs, len(base.targets))
        res.baseline = {"status": status, **baseline_summary(base, weights)}
    return res


__all__ = [
    "BASELINE_PHYSICS",
    "BASELINE_TRIALS",
    "BaselineCache",
    "Curve",
    "RunData",
    "StudyResults",
    "baseline_summary",
    "carry_forward",
    "compute_baseline",
    "in_results",
    "load_runs",
    "study_results",
    "summarise_study",
    "target_weights",
]


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
