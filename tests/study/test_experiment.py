"""study.batch: seeds, lockstep vs one by one, executors, chunking, the store and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from study.atomicfile import atomic_write_text
from study.batch import executors
from study.batch.runner import Chunk, RunContext, run_chunk, run_grid, run_trials
from study.batch.settings import (
    Params,
    RunSettings,
    SettingsError,
    TrialKey,
    params_from_config,
    settings_from_params,
    trial_seed,
    trial_streams,
)
from study.batch.store import (
    SETTINGS_FILE,
    TrialResult,
    TrialStore,
    check_output,
    load_results,
    prepare_output,
)
from study.batch.table import CSV_COLUMNS, ThrowTable
from study.learners import Rating
from study.thrower import MAX_PROPOSALS

PARAMS = Params.from_json(dict(
    target_radius=0.05, targets=(2.4, 3.2, 4.0), max_iterations=120, sigma_w=30.0,
    sigma_g=0.05, sigma_y0=0.005, n_best=10, tie_break="newest", star_borders=(0.25, 0.5, 1.0),
    star_noise=0.05, signed_short_border=0.4, signed_long_border=0.4, signed_noise=0.05,
    relative_jnd=0.1, relative_noise=0.05, exact_noise=0.0, exact_scale=0.5, n_kernels=25,
    alpha_z=48.0, alpha_x=2.0, dt=1 / 240, scene_preset="sim",
))
RATERS = PARAMS.raters


def _settings(**kw: object) -> RunSettings:
    args: dict = {"conditions": ("exact", "unsigned", "signed", "relative"), "n_targets": 2,
                  "trials": 2, "iterations": 12}
    args.update(kw)
    return settings_from_params(PARAMS, **args)


def _csv(settings: RunSettings, out: Path, executor: object, chunk_size: int | None) -> bytes:
    run_grid(settings, out, executor, chunk_size=chunk_size)
    return _csv_of(settings, out)


def _csv_of(settings: RunSettings, out: Path) -> bytes:
    """The run's ``throws.csv``, from its files on disk (a fresh store)."""
    ThrowTable.from_trials(load_results(settings, TrialStore(out))).write_csv(
        out / "throws.csv")
    return (out / "throws.csv").read_bytes()


def test_trial_seed_depends_only_on_base_seed_and_key() -> None:
    k = TrialKey("signed", 3, 7)
    assert trial_seed(0, k) == trial_seed(0, TrialKey("signed", 3, 7))
    others = {trial_seed(0, TrialKey(r, t, i))
              for r in ("exact", "signed") for t in range(3) for i in range(3)}
    assert len(others) == 18
    assert trial_seed(1, k) != trial_seed(0, k)
    assert 0 <= trial_seed(0, k) < 2**63


def test_results_identical_across_workers_chunks_and_lockstep(tmp_path: Path) -> None:
    settings = _settings()
    serial = executors.SerialExecutor()
    a = _csv(settings, tmp_path / "a", serial, chunk_size=None)
    b = _csv(settings, tmp_path / "b", serial, chunk_size=3)
    pool = executors.LocalExecutor(2)
    try:
        c = _csv(settings, tmp_path / "c", pool, chunk_size=5)
    finally:
        pool.close()
    one_by_one = run_chunk(Chunk(settings, tuple(settings.grid.keys()), lockstep=False))
    ThrowTable.from_trials(one_by_one).write_csv(tmp_path / "d.csv")
    assert a == b == c == (tmp_path / "d.csv").read_bytes()
    rows = a.decode().splitlines()
    assert rows[0].split(",") == list(CSV_COLUMNS)
    assert len(rows) == 1 + settings.grid.n_throws


def test_trial_contents_are_sane() -> None:
    settings = _settings(conditions=("exact", "unsigned", "signed", "relative"), iterations=20)
    results = run_trials(settings, settings.grid.keys())
    for r in results:
        assert r.seed == trial_seed(settings.seed, r.key)
        ok = r.feasible
        assert np.all(np.isfinite(r.distance[ok])) and np.all(np.isnan(r.distance[~ok]))
        assert np.allclose(r.distance[ok], np.hypot(r.signed_error[ok], r.lateral_error[ok]))
        assert np.allclose(r.landing_x[ok] - r.target_distance, r.signed_error[ok], atol=1e-9)
        assert np.array_equal(r.hit, ok & (r.distance <= PARAMS.target_radius))
        assert np.all((r.proposals >= 1) & (r.proposals <= MAX_PROPOSALS + 1))
        labels = set(r.label[ok].tolist())
        if r.key.condition in ("unsigned", "relative"):
            assert labels <= {"1", "2", "3", "4", "5"}
            assert np.all(np.isin(r.reward[ok], [0.2, 0.4, 0.6, 0.8, 1.0]))
        elif r.key.condition == "signed":
            assert labels <= {"too_short", "short", "hit", "long", "too_long"}
            short = r.signed_error[ok] < -PARAMS.target_radius
            assert np.all(r.reward[ok][short] < 0)
        else:
            measured = np.array([float(v) for v in r.label[ok]])
            assert np.allclose(measured, r.distance[ok], atol=1e-6)  # noise-free sensor
            assert np.allclose(r.reward[ok], np.exp(-r.distance[ok] / PARAMS.exact_scale))


def test_resume_keeps_finished_trials_and_refuses_other_settings(tmp_path: Path) -> None:
    settings = _settings(conditions=("exact",), iterations=8)
    out = tmp_path / "run"
    store = prepare_output(out, settings)
    keys = settings.grid.keys()
    # a run that stopped after two chunks (one and two trials)
    store.save(run_trials(settings, keys[:1]))
    store.save(run_trials(settings, keys[1:3]))
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in store.files()}
    assert len(before) == 2

    class Counting:
        def __init__(self) -> None:
            self.started: tuple[int, int] | None = None

        def start(self, total: int, done: int, iterations: int) -> None:
            self.started = (total, done)

        def advance(self, trials: int, throws: int) -> None:
            pass

    progress = Counting()
    run_grid(settings, out, executors.SerialExecutor(), progress=progress)
    assert progress.started == (len(keys), 3)
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in list(before)} == before
    assert len(store.files()) > 2 and TrialStore(out).done(keys) == set(keys)
    fresh = tmp_path / "fresh"
    run_grid(settings, fresh, executors.SerialExecutor())
    assert _csv_of(settings, out) == _csv_of(settings, fresh)
    assert not list((out / "trials").glob(".*"))  # no temporary files left

    other = _settings(conditions=("exact",), iterations=9)
    with pytest.raises(SettingsError, match=r"grid\.iterations: 8 on disk vs 9 now"):
        run_grid(other, out, executors.SerialExecutor())
    with pytest.raises(SettingsError, match="not a ThrowLab run folder"):
        (tmp_path / "junk").mkdir()
        (tmp_path / "junk" / "x.txt").write_text("x")
        check_output(tmp_path / "junk", settings)
    assert json.loads((out / SETTINGS_FILE).read_text())["grid"]["iterations"] == 8


_KILLED_RUN = """
import json, sys, time
from pathlib import Path
from study.batch import executors
from study.batch.runner import run_grid
from study.batch.settings import RunSettings

class Slow:  # a long run: the kill lands while chunks are still under way
    def start(self, total, done, iterations):
        pass

    def advance(self, trials, throws):
        time.sleep(0.2)

settings = RunSettings.from_json(json.loads(Path(sys.argv[1]).read_text()))
pool = executors.LocalExecutor(2)
run_grid(settings, Path(sys.argv[2]), pool, chunk_size=1, progress=Slow())
"""


def test_a_killed_run_resumes_where_it_stopped(tmp_path: Path) -> None:
    """A run on a local pool (this process and a spawned worker) killed with SIGKILL after a
    few chunks: the resumed run keeps every chunk on disk untouched, runs only the rest, and
    ends with the fresh run's throws.csv."""
    settings = _settings(conditions=("exact", "signed"), trials=6, iterations=30)
    keys = settings.grid.keys()
    out = tmp_path / "run"
    settings_path = tmp_path / "settings.json"
    settings_path.write_text(json.dumps(settings.to_json()))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(settings_path), str(out)],
                            env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(TrialStore(out).files()) < 3 and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its worker
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    store = TrialStore(out)
    done = store.done(keys)
    assert 3 <= len(done) < len(keys)
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in store.files()}

    class Counting:
        started: tuple[int, int] | None = None
        ran = 0

        def start(self, total: int, done: int, iterations: int) -> None:
            self.started = (total, done)

        def advance(self, trials: int, throws: int) -> None:
            self.ran += trials

    progress = Counting()
    run_grid(settings, out, executors.SerialExecutor(), progress=progress)
    assert progress.started == (len(keys), len(done))
    assert progress.ran == len(keys) - len(done)
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in before} == before
    fresh = tmp_path / "fresh"
    run_grid(settings, fresh, executors.SerialExecutor())
    assert _csv_of(settings, out) == _csv_of(settings, fresh)


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(SettingsError, match="unknown reward type"):
        _settings(conditions=("exact", "stars"))
    with pytest.raises(SettingsError, match="unknown physics"):
        _settings(physics="magic")
    with pytest.raises(SettingsError, match="at least 1"):
        _settings(trials=0)
    with pytest.raises(SettingsError, match="at least 1"):
        _settings(n_targets=0)


def test_ray_executor_gives_identical_results(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    settings = _settings(conditions=("exact", "signed"), iterations=10)
    a = _csv(settings, tmp_path / "a", executors.SerialExecutor(), chunk_size=None)
    pool = executors.RayExecutor(None, 2)
    try:
        b = _csv(settings, tmp_path / "b", pool, chunk_size=3)
    finally:
        pool.close()
    assert a == b


def test_missing_ray_is_a_clear_message(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_ray(name: str, *args: object, **kwargs: object) -> object:
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(executors.ExecutorError, match=r"pip install -e '\.\[ray\]'"):
        executors.make_executor("ray", 2)


def _one_at_a_time(settings: RunSettings, key: TrialKey) -> TrialResult:
    """A trial the plain way: propose, throw alone, on an infeasible throw propose again (at most
    MAX_PROPOSALS proposals, then the mean), rate, update."""
    ctx = RunContext(settings)
    thrower = ctx.thrower
    seed = trial_seed(settings.seed, key)
    learner_seed, rater_rng = trial_streams(seed)
    learner = ctx.learner(learner_seed)
    rater = ctx.params.raters.rater(key.condition, rater_rng,
                                           relative_labels=settings.relative_labels)
    reward_of = ctx.reward_function(key.condition)
    target = np.array([[settings.grid.targets[key.target_index], 0.0]])
    rows: dict[str, list] = {n: [] for n in ("signed_error", "reward", "label", "proposals")}
    for _ in range(settings.grid.iterations):
        for proposal in range(1, MAX_PROPOSALS + 2):
            theta = learner.propose() if proposal <= MAX_PROPOSALS else learner.mean
            traj = thrower.operator(theta[None], accelerations=False)
            throw = thrower.scene.throw_batch(traj.t, traj.q, qd=traj.qd, targets=target,
                                              release_time=thrower.release_time,
                                              mode=settings.physics)
            landed = bool(throw.feasible[0]) and np.isfinite(throw.signed_error[0])
            if landed:
                break
        rows["proposals"].append(proposal)
        if not landed:
            rows["signed_error"].append(np.nan)
            rows["reward"].append(np.nan)
            rows["label"].append("")
            continue
        label = rater.rate(float(throw.signed_error[0]), float(throw.lateral_error[0]))
        reward = reward_of(label)
        learner.update(Rating(theta, reward))
        rows["signed_error"].append(float(throw.signed_error[0]))
        rows["reward"].append(reward)
        rows["label"].append(label if isinstance(label, str) else f"{label:.6f}")
    return TrialResult(key, 0.0, seed, np.array(rows["label"]), np.array(rows["reward"]),
                          *([np.array(rows["signed_error"])] * 3), np.array([]), np.array([]),
                          np.array([]), np.array([]), np.array(rows["proposals"]),
                          np.array([]), np.array([]), np.array([]))


@pytest.mark.parametrize(("physics", "trials", "iterations"),
                         [("kinematic", 2, 15), ("dynamic", 1, 6)])
def test_batched_re_proposals_equal_proposing_one_at_a_time(
        physics: str, trials: int, iterations: int) -> None:
    """The runner evaluates several upcoming proposals of every trial that threw infeasibly in
    one batch (limit-checking them all, throwing only the first within limits); each trial must
    still see exactly the proposals, rewards and labels of the plain one-at-a-time loop (here
    with a σ large enough that most iterations need re-proposals)."""
    params = replace(PARAMS, learner=PARAMS.learner.model_copy(update={
        "sigma_w": (0.0, 60.0, 0.0, 120.0, 0.0, 400.0, 0.0), "sigma_g": 0.0, "sigma_y0": 0.0,
        "n_best": 5}))
    settings = settings_from_params(params, conditions=("exact", "signed"), n_targets=2,
                                       trials=trials, iterations=iterations, physics=physics)
    keys = settings.grid.keys()
    batched = run_trials(settings, keys)
    assert np.mean([r.proposals.mean() for r in batched]) > 2  # re-proposals do happen
    assert max(r.proposals.max() for r in batched) > 2 + 1  # beyond the first round
    for got, key in zip(batched, keys, strict=True):
        want = _one_at_a_time(settings, key)
        np.testing.assert_array_equal(got.proposals, want.proposals)
        np.testing.assert_array_equal(got.signed_error, want.signed_error)
        np.testing.assert_array_equal(got.reward, want.reward)
        np.testing.assert_array_equal(got.label, want.label)


def test_csv_round_trip_and_blank_cells_for_infeasible_throws(tmp_path: Path) -> None:
    import csv

    settings = _settings(conditions=("exact", "signed"), iterations=6)
    results = run_trials(settings, settings.grid.keys())
    r = results[1]
    for name in ("reward", "landing_x", "landing_y", "signed_error", "lateral_error", "distance"):
        getattr(r, name)[2] = np.nan  # as an infeasible throw has them
    r.label[2], r.feasible[2], r.hit[2] = "", False, False
    table = ThrowTable.from_trials(results)
    table.write_csv(tmp_path / "t.csv")
    with open(tmp_path / "t.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == 1 + len(table)
    blank = rows[1 + 6 + 2]  # trial 1, iteration 3
    assert blank[CSV_COLUMNS.index("iteration")] == "3"
    for name in ("label", "reward", "landing_x", "distance"):
        assert blank[CSV_COLUMNS.index(name)] == "", name
    # every cell as the csv module would write it from Python's own formatting
    for i, name in enumerate(CSV_COLUMNS):
        col = table[name]
        for row, value in zip(rows[1:], col.tolist(), strict=True):
            if isinstance(value, bool):
                want = "1" if value else "0"
            elif isinstance(value, float):
                fmt = ".6g" if name == "reward" else ".6f"
                want = "" if not np.isfinite(value) else f"{value:{fmt}}"
            else:
                want = str(value)
            assert row[i] == want, name
    back = ThrowTable.read_csv(tmp_path / "t.csv")
    for name in CSV_COLUMNS:
        if table[name].dtype.kind == "f":
            np.testing.assert_allclose(back[name], table[name], rtol=1e-5, atol=5e-7,
                                       equal_nan=True)
        else:
            assert back[name].tolist() == table[name].tolist(), name


def test_proportional_borders_scale_with_the_target_distance() -> None:
    metres = _settings(conditions=("unsigned", "signed", "relative"), n_targets=3)
    weber = _settings(conditions=("unsigned", "signed", "relative"), n_targets=3,
                      border_model="proportional")
    assert "border_model" not in metres.to_json()  # the default: old runs still match
    assert weber.to_json()["border_model"] == "proportional"
    assert RunSettings.from_json(weber.to_json()) == weber
    assert metres.fingerprint() != weber.fingerprint()
    params = params_from_config(weber.config)
    assert params.border_scale("metres", 4.0) == 1.0
    assert params.border_scale("proportional", 3.2) == pytest.approx(1.0)  # middle of 2.4–4.0
    scale = params.border_scale("proportional", 4.0)
    assert scale == pytest.approx(1.25)
    rng = np.random.default_rng(0)
    model = params.raters
    stars = model.rater("unsigned", rng, scale=scale)
    assert stars.borders == pytest.approx(tuple(1.25 * b for b in RATERS.star_borders))
    assert stars.noise == pytest.approx(1.25 * RATERS.star_noise)
    assert stars.target_radius == PARAMS.target_radius  # the rim does not scale
    signed = model.rater("signed", rng, scale=scale)
    assert signed.short_border == pytest.approx(1.25 * RATERS.signed_short_border)
    relative = model.rater("relative", rng, relative_labels="unsigned", scale=scale)
    assert relative.jnd == pytest.approx(1.25 * RATERS.relative_jnd)
    assert relative.absolute.borders == stars.borders
    with pytest.raises(SettingsError, match="border model"):
        _settings(border_model="weber")
    # and the runs differ only through the raters
    a = run_trials(metres, metres.grid.keys()[:2])
    b = run_trials(weber, weber.grid.keys()[:2])
    assert a[0].seed == b[0].seed


def test_written_files_get_the_usual_permissions(tmp_path: Path) -> None:
    """Atomic writes go through mkstemp (mode 0600); results must be readable like any file."""
    atomic_write_text(tmp_path / "a.txt", "x")
    (tmp_path / "b.txt").write_text("x")
    mode = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert mode["a.txt"] == mode["b.txt"]


def test_mean_policy_columns_are_the_rollouts_of_each_iterations_mean() -> None:
    """mean_landing_* of iteration k is where the noise-free rollout of the mean θ_m the k-th
    throw was drawn around lands: at iteration 1 the demonstration's DMP for every trial; later
    the mean of the per-trial learner replayed with the same rated throws."""
    from study.learners import LearnerList
    from study.learners.power import PoWER

    settings = _settings(conditions=("exact", "signed"), n_targets=2, trials=1, iterations=6)
    keys = settings.grid.keys()
    results = run_trials(settings, keys)
    ctx = RunContext(settings)
    thrower = ctx.thrower
    start = thrower.mean_landings(thrower.dmp.theta[None])[0]
    for key, result in zip(keys, results, strict=True):
        assert (result.mean_landing_x[0], result.mean_landing_y[0]) == tuple(start)
        target = settings.grid.targets[key.target_index]
        assert result.mean_distance[0] == pytest.approx(np.hypot(start[0] - target, start[1]),
                                                        abs=1e-12)
        # replay the trial with a per-trial learner: the recorded means are its means
        learner_seed, _ = trial_streams(result.seed)
        learner: PoWER = ctx.learner(learner_seed)
        targets = np.array([[target, 0.0]])
        for it in range(settings.grid.iterations):
            landing = thrower.mean_landings(learner.mean[None])[0]
            assert np.array_equal(landing, [result.mean_landing_x[it], result.mean_landing_y[it]])
            selection = thrower.select(LearnerList([learner]), targets)
            if selection.landed[0]:
                learner.update(Rating(selection.theta[0], result.reward[it]))
    assert len({float(r.mean_distance[-1]) for r in results}) == len(results)
