"""Running the batch study: trials in lockstep on workers, a whole grid with resume.

The trials of a chunk run in lockstep. Each iteration every trial's learner proposes one θ, and
the thrower (:class:`study.thrower.Thrower`) rolls all of them out at once through the DMP's
linear rollout operator (each rollout bit for bit the same whatever the batch) and throws them
in one ``ThrowScene.throw_batch`` call (kinematic mode) or one by one on the worker's scene
(dynamic mode; the scene is built once per worker process). Trials whose proposal is rejected
re-propose together under the thrower's one re-proposal policy, the policy of the web engine
too. Then each trial's rater and learner update. ``throwlab bench reproduce`` measures it
against running the trials one by one and against the bare physics.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from study.batch.settings import (
    Params,
    RunSettings,
    SettingsError,
    TrialKey,
    params_from_config,
    trial_seed,
    trial_streams,
)
from study.batch.store import TrialResult, TrialStore, prepare_output
from study.thrower import Thrower

if TYPE_CHECKING:
    from sim import PhysicsMode
    from study.batch.executors import Executor
    from study.power import PoWER
    from study.raters import Condition


@dataclass(frozen=True)
class Chunk:
    """A work item: some trials of one run (picklable; what an executor ships to a worker)."""

    settings: RunSettings
    keys: tuple[TrialKey, ...]
    lockstep: bool = True


def run_chunk(chunk: Chunk) -> list[TrialResult]:
    """Run a chunk of trials on this process's cached context (scene built once per process)."""
    ctx = _context(chunk.settings)
    if chunk.lockstep:
        return ctx.run_lockstep(chunk.keys)
    return [ctx.run_lockstep([key])[0] for key in chunk.keys]


_CONTEXTS: dict[str, RunContext] = {}


def _context(settings: RunSettings) -> RunContext:
    fp = settings.fingerprint()
    ctx = _CONTEXTS.get(fp)
    if ctx is None:
        _CONTEXTS.clear()
        ctx = _CONTEXTS[fp] = RunContext(settings)
    return ctx


class RunContext:
    """What a worker builds once per run: the settings, the thrower (demonstration, DMP, scene),
    and the factories of each trial's learner and reward function."""

    def __init__(self, settings: RunSettings) -> None:
        self.settings = settings
        self.params: Params = params_from_config(settings.config)
        self.thrower = Thrower(self.params.thrower_settings(settings.physics))

    def learner(self, seed: int) -> PoWER:
        """A fresh learner at the demonstration's DMP."""
        from study.power import PoWER

        p, dmp = self.params, self.thrower.dmp
        return PoWER(dmp.theta, layout=dmp.slices, sigma_w=p.sigma_w, sigma_g=p.sigma_g,
                     sigma_y0=p.sigma_y0, n_best=p.n_best, seed=seed,
                     tie_break=p.tie_break)  # type: ignore[arg-type]

    def reward_function(self, condition: Condition) -> Callable[[str | float], float]:
        """``label → r`` of a condition (:func:`study.rewards.reward_for`)."""
        from study.rewards import SIGNED_REWARDS, UNSIGNED_REWARDS, reward_for

        kind = self.settings.relative_labels if condition == "relative" else condition
        if kind == "exact":
            scale = self.params.exact_scale
            return lambda d: reward_for("exact", d, scale=scale)
        table = {"unsigned": UNSIGNED_REWARDS, "signed": SIGNED_REWARDS}[kind]
        return table.__getitem__  # type: ignore[return-value]

    def run_lockstep(self, keys: Sequence[TrialKey]) -> list[TrialResult]:
        """Run trials side by side: one batched rollout and one batched throw per iteration, one
        vectorised update of all the trials' learners (:class:`study.power_batch.BatchPoWER`,
        bit for bit the per-trial learners)."""
        from study.power_batch import BatchPoWER

        settings, params, thrower = self.settings, self.params, self.thrower
        grid = settings.grid
        n_iter = grid.iterations
        b = len(keys)
        seeds = [trial_seed(settings.seed, k) for k in keys]
        learner_seeds = []
        raters = []
        model = params.rater_model()
        for key, seed in zip(keys, seeds, strict=True):
            learner_seed, rater_rng = trial_streams(seed)
            learner_seeds.append(learner_seed)
            scale = params.border_scale(settings.border_model, grid.targets[key.target_index])
            raters.append(model.rater(key.reward, rater_rng,
                                      relative_labels=settings.relative_labels, scale=scale))
        dmp = thrower.dmp
        learners = BatchPoWER(dmp.theta, dmp.slices, sigma_w=params.sigma_w,
                              sigma_g=params.sigma_g, sigma_y0=params.sigma_y0,
                              seeds=learner_seeds, n_best=params.n_best,
                              tie_break=params.tie_break)  # type: ignore[arg-type]
        distances = np.array([grid.targets[k.target_index] for k in keys])
        targets = np.stack([distances, np.zeros(b)], axis=1)
        rate = [r.rate for r in raters]
        reward_of = [self.reward_function(k.reward) for k in keys]
        exact = [k.reward == "exact" for k in keys]

        label = np.empty((b, n_iter), dtype=object)
        signed_error = np.full((b, n_iter), np.nan)
        lateral_error = np.full((b, n_iter), np.nan)
        landing = np.full((b, n_iter, 2), np.nan)
        reward = np.full((b, n_iter), np.nan)
        feasible = np.zeros((b, n_iter), dtype=bool)
        proposals = np.zeros((b, n_iter), dtype=np.int64)
        mean_landing = np.full((b, n_iter, 2), np.nan)

        means = np.full_like(learners.means, np.nan)
        for it in range(n_iter):
            # the mean policy's landing again only where the mean moved (same bits, same landing)
            means, previous = learners.means, means
            moved = np.flatnonzero((means.view(np.int64) != previous.view(np.int64)).any(axis=1))
            selection = thrower.select(learners, targets, mean_landings=moved)
            assert selection.mean_landing is not None
            mean_landing[:, it] = mean_landing[:, it - 1]
            mean_landing[moved, it] = selection.mean_landing[moved]
            landed = selection.landed
            proposals[:, it] = selection.proposals
            feasible[:, it] = landed
            landing[:, it] = selection.landing
            signed_error[:, it] = selection.signed_error
            lateral_error[:, it] = selection.lateral_error
            errors = np.stack([selection.signed_error, selection.lateral_error], axis=1).tolist()
            for i in range(b):
                if not landed[i]:
                    label[i, it] = ""  # nothing could be thrown: nothing to rate
                    continue
                lab = rate[i](*errors[i])
                label[i, it] = f"{float(lab):.6f}" if exact[i] else lab
                reward[i, it] = reward_of[i](lab)
            learners.update(selection.theta, reward[:, it], mask=landed)

        distance = np.hypot(signed_error, lateral_error)
        mean_distance = np.hypot(mean_landing[..., 0] - targets[:, None, 0],
                                 mean_landing[..., 1] - targets[:, None, 1])
        hit = feasible & (distance <= params.target_radius)
        return [
            TrialResult(
                key=key,
                target_distance=float(distances[i]),
                seed=seeds[i],
                label=label[i].astype(str),
                reward=reward[i],
                landing_x=landing[i, :, 0],
                landing_y=landing[i, :, 1],
                signed_error=signed_error[i],
                lateral_error=lateral_error[i],
                distance=distance[i],
                hit=hit[i],
                feasible=feasible[i],
                proposals=proposals[i],
                mean_landing_x=mean_landing[i, :, 0],
                mean_landing_y=mean_landing[i, :, 1],
                mean_distance=mean_distance[i],
            )
            for i, key in enumerate(keys)
        ]


def run_trials(settings: RunSettings, keys: Sequence[TrialKey]) -> list[TrialResult]:
    """Run some trials in this process (no executor, no store): the scripting entry point."""
    return run_chunk(Chunk(settings, tuple(keys)))


def chunks(
    settings: RunSettings, keys: Sequence[TrialKey], size: int, lockstep: bool = True
) -> list[Chunk]:
    """Split trials into chunks of at most ``size`` (results do not depend on ``size``)."""
    if size < 1:
        raise SettingsError(f"chunk size must be at least 1, got {size}")
    keys = list(keys)
    return [Chunk(settings, tuple(keys[i : i + size]), lockstep) for i in range(0, len(keys), size)]


def default_chunk_size(n_trials: int, workers: int, physics: PhysicsMode) -> int:
    """Big enough for the lockstep batch to pay off, small enough to balance the workers.

    Kinematic: two chunks per worker, at most 225 trials each. The lockstep batch costs less per
    trial the bigger it is (each iteration's fixed cost is shared by more trials: on the full
    default grid about 5.5 ms of CPU per trial in chunks of 75, 4.2 ms in chunks of 225, barely
    less beyond), and two chunks per worker let a process that started late do less. Dynamic:
    the throws run one by one anyway, so small chunks (at most 10) keep the progress bar and
    resume fine-grained.
    """
    cap = 225 if physics == "kinematic" else 10
    return max(1, min(cap, -(-n_trials // (2 * max(1, workers)))))


def iter_results(
    executor: Executor, work: Sequence[Chunk]
) -> Iterator[tuple[Chunk, list[TrialResult]]]:
    """Yield each chunk with its results as the executor finishes them."""
    yield from executor.map_unordered(run_chunk, work)


class GridProgress(Protocol):
    """Callbacks a front end (the CLI's progress bar) gets during :func:`run_grid`."""

    def start(self, total_trials: int, done_trials: int, iterations: int) -> None:
        """Called once before any work, with what is already on disk."""

    def advance(self, trials: int, throws: int) -> None:
        """Called after each finished chunk."""


class _Quiet:
    def start(self, total_trials: int, done_trials: int, iterations: int) -> None:
        return None

    def advance(self, trials: int, throws: int) -> None:
        return None


def run_grid(
    settings: RunSettings,
    out_dir: Path,
    executor: Executor,
    *,
    chunk_size: int | None = None,
    lockstep: bool = True,
    progress: GridProgress | None = None,
) -> TrialStore:
    """Run every trial of the grid not yet on disk, saving each chunk's trials as they finish."""
    settings.validate()
    store = prepare_output(out_dir, settings)
    keys = settings.grid.keys()
    done = store.done(keys)
    pending = [k for k in keys if k not in done]
    progress = progress or _Quiet()
    progress.start(len(keys), len(done), settings.grid.iterations)
    if pending:
        size = chunk_size or default_chunk_size(len(pending), executor.workers, settings.physics)
        work = chunks(settings, pending, size, lockstep)
        for _chunk, results in executor.map_unordered(run_chunk, work):
            store.save(results)
            progress.advance(len(results), sum(len(r.reward) for r in results))
    return store


