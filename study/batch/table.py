"""The table of all throws of a batch run: columns in memory, ``throws.csv`` on disk."""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from study.atomicfile import atomic_write_bytes
from study.batch.settings import CONDITION_CODES
from study.batch.store import TrialResult

KEY_COLUMNS = ("condition", "target_index", "target_distance", "trial", "seed", "iteration")
"""The columns that say which trial and iteration a row of ``throws.csv`` is."""

CSV_COLUMNS = KEY_COLUMNS + TrialResult.ARRAYS
"""Columns of ``throws.csv``: one row per iteration of every trial (units: metres)."""


@dataclass
class ThrowTable:
    """All throws of a run as columns (see :data:`CSV_COLUMNS`), one row per iteration."""

    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.columns["iteration"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @classmethod
    def from_trials(cls, results: Sequence[TrialResult]) -> ThrowTable:
        results = sorted(results, key=lambda r: (CONDITION_CODES[r.key.condition], r.key))
        n = [len(r.reward) for r in results]

        def rep(values: Sequence[Any], dtype: Any) -> np.ndarray:
            return np.repeat(np.asarray(values, dtype=dtype), n)

        def cat(name: str) -> np.ndarray:
            if not results:
                return np.array([])
            return np.concatenate([getattr(r, name) for r in results])

        cols: dict[str, np.ndarray] = {
            "condition": rep([r.key.condition for r in results], object),
            "target_index": rep([r.key.target_index for r in results], np.int64),
            "target_distance": rep([r.target_distance for r in results], np.float64),
            "trial": rep([r.key.trial for r in results], np.int64),
            "seed": rep([r.seed for r in results], np.uint64),
            "iteration": np.concatenate([np.arange(1, k + 1) for k in n]) if n else np.array([]),
        }
        for name in TrialResult.ARRAYS:
            cols[name] = cat(name)
        cols["label"] = cols["label"].astype(object)
        return cls({name: cols[name] for name in CSV_COLUMNS})

    def write_csv(self, path: Path) -> None:
        """Write ``throws.csv`` atomically (lengths with 6 decimals, the reward with 6 significant
        digits (an exact reward far from the target is tiny, never 0), booleans as 0/1).

        One row template applied to each row's Python values (``str.__mod__``: the same digits
        as ``f"{x:.6f}"``), then non-finite floats blanked in one pass over the text; about a
        second for the default grid's 108,000 rows.
        """
        formats = {name: _csv_format(self.columns[name]) for name in CSV_COLUMNS}
        formats["reward"] = "%.6g"
        template = ",".join(formats[name] for name in CSV_COLUMNS) + "\n"
        values = [self.columns[name].tolist() for name in CSV_COLUMNS]
        body = "".join([template % row for row in zip(*values, strict=True)])
        if any(formats[name] in ("%.6f", "%.6g") for name in CSV_COLUMNS):
            body = _NON_FINITE_CELL.sub("", body)
        text = ",".join(CSV_COLUMNS) + "\n" + body
        atomic_write_bytes(path, lambda f: f.write(text.encode("utf-8")))

    @classmethod
    def read_csv(cls, path: Path) -> ThrowTable:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
        if tuple(header) != CSV_COLUMNS:
            raise ValueError(f"{path}: unexpected columns {header}")
        raw = {name: [row[i] for row in body] for i, name in enumerate(header)}
        floats = {"target_distance", "reward", "landing_x", "landing_y", "signed_error",
                  "lateral_error", "distance", "mean_landing_x", "mean_landing_y",
                  "mean_distance"}
        cols: dict[str, np.ndarray] = {}
        for name, values in raw.items():
            if name in floats:
                cols[name] = np.array([float(v) if v else np.nan for v in values])
            elif name in ("hit", "feasible"):
                cols[name] = np.array([v == "1" for v in values], dtype=bool)
            elif name == "seed":
                cols[name] = np.array([int(v) for v in values], dtype=np.uint64)
            elif name in ("target_index", "trial", "iteration", "proposals"):
                cols[name] = np.array([int(v) for v in values], dtype=np.int64)
            else:
                cols[name] = np.array(values, dtype=object)
        return cls(cols)


_NON_FINITE_CELL = re.compile(r"(?<=,)-?(?:nan|inf)(?=[,\n])")
"""A float cell printed as nan/inf (an infeasible throw's): written as an empty cell."""


def _csv_format(col: np.ndarray) -> str:
    """The ``%`` format of one ``throws.csv`` column."""
    if col.dtype == np.bool_ or np.issubdtype(col.dtype, np.integer):
        return "%d"
    if np.issubdtype(col.dtype, np.floating):
        return "%.6f"
    if any("," in v or '"' in v or "\n" in v for v in map(str, col)):
        raise ValueError("throws.csv cells never need quoting; got a comma or quote")
    return "%s"
