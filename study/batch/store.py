"""The batch study on disk: the finished trials, the run's settings, and the folder rules.

Every finished chunk of trials is one ``.npz`` under ``DIR/trials/`` (named after its first trial
and its size; each per-iteration array stacked, one row per trial, and the trials' names and
seeds), written atomically (temporary file, fsync, rename) as soon as the chunk is done, next to
``DIR/settings.json``. A killed run keeps every chunk that was written and loses only the chunks
under way; a re-run with the same settings skips the finished trials; with different settings
it refuses (:func:`check_output`). One file per chunk, not per trial: the full default grid
writes 4 files instead of 900 (each write is flushed to the disk, which costs).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from study.atomicfile import atomic_write_bytes, atomic_write_text
from study.batch.settings import RunSettings, SettingsError, TrialKey


@dataclass
class TrialResult:
    """Every throw of one trial (arrays of length ``iterations``; metres).

    ``label`` is the rater's label (stars ``"1"``..``"5"``, signed button names, or for
    ``exact`` the measured distance printed with 6 decimals); it is ``""`` for an infeasible throw,
    which is not executed and not rated (see :func:`run_trials`). ``hit`` is the true outcome
    (landing within the target radius), not the rater's opinion.
    """

    key: TrialKey
    target_distance: float
    seed: int
    label: np.ndarray
    reward: np.ndarray
    landing_x: np.ndarray
    landing_y: np.ndarray
    signed_error: np.ndarray
    lateral_error: np.ndarray
    distance: np.ndarray
    hit: np.ndarray
    feasible: np.ndarray
    proposals: np.ndarray
    mean_landing_x: np.ndarray
    """Where the noise-free rollout of the mean θ_m the iteration's throw was drawn around
    lands (kinematic; NaN outside the limits): the policy learnt so far, without exploration."""
    mean_landing_y: np.ndarray
    mean_distance: np.ndarray
    """Distance of that landing from the target centre."""

    ARRAYS = (
        "label",
        "reward",
        "landing_x",
        "landing_y",
        "signed_error",
        "lateral_error",
        "distance",
        "hit",
        "feasible",
        "proposals",
        "mean_landing_x",
        "mean_landing_y",
        "mean_distance",
    )
    """The per-iteration arrays, in the order ``throws.csv`` has them after its key columns
    (:data:`study.batch.table.CSV_COLUMNS`) and each chunk's ``.npz`` stores them (one row per
    trial)."""

    def first_hit(self) -> int | None:
        """1-based iteration of the first hit, or ``None`` if the trial never hit."""
        hits = np.flatnonzero(self.hit)
        return int(hits[0]) + 1 if hits.size else None


class TrialStore:
    """Finished trials of one output folder: one ``.npz`` per saved chunk under ``DIR/trials/``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.dir = self.out_dir / "trials"
        self._saved: dict[TrialKey, TrialResult] = {}
        """Trials this store object saved: :meth:`load_all` returns them without reading the file
        (a ``.npz`` round trip is exact, so this only saves time)."""
        self._where: dict[str, tuple[Path, int]] | None = None
        """Trial name → its file and row, read from the files on first use."""

    def files(self) -> list[Path]:
        """The chunk files on disk, by name."""
        return sorted(self.dir.glob("*.npz")) if self.dir.is_dir() else []

    def _index(self) -> dict[str, tuple[Path, int]]:
        if self._where is None:
            self._where = {}
            for path in self.files():
                with np.load(path, allow_pickle=False) as data:
                    names = data["names"].tolist()
                self._where.update({name: (path, row) for row, name in enumerate(names)})
        return self._where

    def done(self, keys: Iterable[TrialKey]) -> set[TrialKey]:
        """Which of these trials are on disk."""
        where = self._index()
        return {k for k in keys if k.name in where}

    def save(self, results: Sequence[TrialResult]) -> Path:
        """Write these finished trials (one chunk, same iterations) as one file; its path."""
        if not results:
            raise ValueError("nothing to save")
        self.dir.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {name: np.stack([getattr(r, name) for r in results])
                                  for name in TrialResult.ARRAYS}
        arrays["names"] = np.array([r.key.name for r in results])
        arrays["meta"] = np.array(json.dumps([
            {"key": _stored_key(r.key), "target_distance": r.target_distance, "seed": r.seed}
            for r in results]))
        path = self.dir / f"{results[0].key.name}+{len(results)}.npz"
        atomic_write_bytes(path, lambda f: np.savez(f, **arrays))
        where = self._index()
        for row, result in enumerate(results):
            self._saved[result.key] = result
            where[result.key.name] = (path, row)
        return path

    def load_all(self, keys: Sequence[TrialKey]) -> list[TrialResult]:
        """These finished trials, in order, each file read once."""
        missing = [k for k in keys if k not in self._saved]
        by_file: dict[Path, list[TrialKey]] = {}
        where = self._index()
        for key in missing:
            by_file.setdefault(where[key.name][0], []).append(key)
        loaded: dict[TrialKey, TrialResult] = {}
        for path, file_keys in by_file.items():
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {name: data[name] for name in TrialResult.ARRAYS}
            for key in file_keys:
                row = where[key.name][1]
                stored = _key_from_store(meta[row]["key"])
                if stored != key:
                    raise SettingsError(f"{path} holds {stored} in row {row}, not {key}")
                loaded[key] = TrialResult(
                    key=key, target_distance=float(meta[row]["target_distance"]),
                    seed=int(meta[row]["seed"]),
                    **{name: array[row] for name, array in arrays.items()})
        return [self._saved[k] if k in self._saved else loaded[k] for k in keys]


SETTINGS_FILE = "settings.json"


def check_output(out_dir: Path, settings: RunSettings) -> None:
    """Refuse an output folder that holds a different run or other files (writes nothing).

    A folder that already holds a run must hold one with exactly these settings (its finished
    trials are then reused); anything else is refused with the differing settings named. Only a
    missing or empty folder is taken for a new run.
    """
    out_dir = Path(out_dir)
    settings_path = out_dir / SETTINGS_FILE
    if settings_path.exists():
        try:
            on_disk = json.loads(settings_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise SettingsError(
                f"{settings_path} is unreadable ({exc}); use another --out"
            ) from exc
        mine = json.loads(settings.canonical())
        if on_disk != mine:
            diff = "; ".join(_diff(on_disk, mine)) or "(format)"
            raise SettingsError(
                f"{out_dir} holds a run with different settings ({diff}). Re-run with the "
                f"settings stored in {settings_path}, or choose another --out."
            )
    elif out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise SettingsError(
            f"{out_dir} exists and is not a ThrowLab run folder (no {SETTINGS_FILE}); "
            f"choose another --out"
        )


def prepare_output(out_dir: Path, settings: RunSettings) -> TrialStore:
    """:func:`check_output`, then record the settings in a new folder; the trial store."""
    check_output(out_dir, settings)
    settings_path = Path(out_dir) / SETTINGS_FILE
    if not settings_path.exists():
        text = json.dumps(settings.to_json(), indent=2, sort_keys=True) + "\n"
        atomic_write_text(settings_path, text)
    return TrialStore(Path(out_dir))


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    if a != b:
        return [f"{prefix.rstrip('.')}: {a!r} on disk vs {b!r} now"]
    return []


def load_results(settings: RunSettings, store: TrialStore) -> list[TrialResult]:
    """Every trial of the grid from the store (all must be finished)."""
    keys = settings.grid.keys()
    done = store.done(keys)
    missing = [k for k in keys if k not in done]
    if missing:
        raise SettingsError(
            f"{len(missing)} trials are not finished yet (first: {missing[0].name})"
        )
    return store.load_all(keys)


def _stored_key(key: TrialKey) -> dict[str, Any]:
    """A trial's key as the store's files hold it: the condition under ``"reward"``, its name
    before 2026-12, so the files of older runs and of new ones read alike."""
    return {"reward" if name == "condition" else name: value
            for name, value in asdict(key).items()}


def _key_from_store(stored: dict[str, Any]) -> TrialKey:
    """The :class:`TrialKey` of a stored key (:func:`_stored_key`)."""
    return TrialKey(stored["reward"], int(stored["target_index"]), int(stored["trial"]))
