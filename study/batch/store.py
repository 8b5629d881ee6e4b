"""The batch study on disk: each finished trial, the run's settings, and the folder rules.

Every finished trial is one ``.npz`` under ``DIR/trials/``, written atomically (temporary file +
rename), next to ``DIR/settings.json``. A re-run with the same settings skips finished trials;
with different settings it refuses (:func:`check_output`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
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
    (:data:`study.batch.table.CSV_COLUMNS`) and the ``.npz`` of each trial stores them."""

    def first_hit(self) -> int | None:
        """1-based iteration of the first hit, or ``None`` if the trial never hit."""
        hits = np.flatnonzero(self.hit)
        return int(hits[0]) + 1 if hits.size else None


class TrialStore:
    """Finished trials of one output folder, one ``.npz`` each under ``DIR/trials/``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.dir = self.out_dir / "trials"
        self._saved: dict[TrialKey, TrialResult] = {}
        """Trials this store object saved: :meth:`load` returns them without reading the file
        (a ``.npz`` round trip is exact, so this only saves time)."""

    def path(self, key: TrialKey) -> Path:
        return self.dir / f"{key.name}.npz"

    def done(self, keys: Iterable[TrialKey]) -> set[TrialKey]:
        if not self.dir.is_dir():
            return set()
        present = {p.stem for p in self.dir.glob("*.npz")}
        return {k for k in keys if k.name in present}

    def save(self, result: TrialResult) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {name: getattr(result, name) for name in TrialResult.ARRAYS}
        arrays["meta"] = np.array(
            json.dumps(
                {
                    "key": asdict(result.key),
                    "target_distance": result.target_distance,
                    "seed": result.seed,
                }
            )
        )
        atomic_write_bytes(self.path(result.key), lambda f: np.savez(f, **arrays))
        self._saved[result.key] = result

    def load(self, key: TrialKey) -> TrialResult:
        if key in self._saved:
            return self._saved[key]
        with np.load(self.path(key), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            stored = TrialKey(**meta["key"])
            if stored != key:
                raise SettingsError(f"{self.path(key)} holds {stored}, not {key}")
            return TrialResult(
                key=key,
                target_distance=float(meta["target_distance"]),
                seed=int(meta["seed"]),
                **{name: data[name] for name in TrialResult.ARRAYS},
            )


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
    return [store.load(k) for k in keys]


