"""The full default grid against older revisions of the runner, in the same run.

``throwlab bench reproduce --baseline REV[,REV…]`` exports each revision from this git checkout
(``git archive`` into a temporary folder) and runs the full default kinematic grid (108,000
throws: 3 rewards × 10 targets × 30 trials × 120 iterations, each revision with its own
defaults) through that revision's own ``run_grid`` on a local pool, in a fresh Python process per
run, alternating this checkout and the revisions ``repeats`` times. Each run reports its wall time
and the CPU seconds of the process and of its worker processes, both counted from the start of
the process, its imports included (the workers are started, imported and closed inside the run;
a runner whose calling process works too uses the imports it made before ``run_grid``, so those
count as well); the figures are the medians over the runs.
Where a revision writes ``throws.csv`` the same way (the ``study.batch`` layout) and has the same
defaults, the two files are compared byte for byte.
"""

from __future__ import annotations

import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]

_DRIVER = '''
import time
WALL0 = time.perf_counter()  # before every import: the imports are part of the run
import json, resource, sys
from pathlib import Path

def cpu():
    """CPU seconds since this process started, its finished workers' included."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

def main():
    trials, workers, out = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
    try:
        from study.batch import executors
        from study.batch.bench import _grid_settings
        from study.batch.runner import run_grid
    except ImportError:  # the layout before study/batch/ (05bb29b)
        from study import executors
        from study.bench_reproduce import _grid_settings
        from study.experiment import run_grid
    settings = _grid_settings("kinematic", trials)
    pool = executors.make_executor("local", workers)
    try:
        run_grid(settings, out / "run", pool)
    finally:
        pool.close()
    wall, cpu_s = time.perf_counter() - WALL0, cpu()
    csv = ""
    try:
        from study.batch.store import TrialStore, load_results
        from study.batch.table import ThrowTable
    except ImportError:
        pass
    else:
        ThrowTable.from_trials(load_results(settings, TrialStore(out / "run"))).write_csv(
            out / "throws.csv")
        csv = str(out / "throws.csv")
    print(json.dumps({"wall": wall, "cpu": cpu_s, "throws": settings.grid.n_throws,
                      "csv": csv}))

if __name__ == "__main__":
    main()
'''


class BenchError(RuntimeError):
    """A revision cannot be benchmarked (not a git checkout, unknown revision, a failed run)."""


@dataclass
class RevisionRuns:
    """All runs of one tree: this checkout (``revision == ""``) or an exported revision."""

    revision: str
    throws: int = 0
    walls: list[float] = field(default_factory=list)
    cpus: list[float] = field(default_factory=list)
    csv: bytes | None = None
    """The first run's ``throws.csv`` (``None``: the revision does not write it that way)."""

    @property
    def name(self) -> str:
        """How the report names the tree."""
        return f"revision {self.revision}" if self.revision else "this checkout"

    @property
    def wall(self) -> float:
        """Median wall time (s)."""
        return statistics.median(self.walls)

    @property
    def cpu(self) -> float:
        """Median CPU seconds of the run's processes."""
        return statistics.median(self.cpus)


def _export(revision: str, into: Path) -> Path:
    """``git archive`` of ``revision`` of this checkout, unpacked into ``into``/``revision``."""
    tree = into / revision.replace("/", "_")
    try:
        archive = subprocess.run(["git", "-C", str(_ROOT), "archive", "--format=tar", revision],
                                 check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, "stderr", b"") or b""
        raise BenchError(f"cannot export revision {revision!r} from {_ROOT} (a git checkout is "
                         f"needed): {detail.decode(errors='replace').strip() or exc}") from None
    tree.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def _run(tree: Path, trials: int, workers: int, out: Path) -> dict[str, object]:
    """One full-grid run of the runner in ``tree``, in a fresh process."""
    driver = out.parent / "driver.py"
    driver.write_text(_DRIVER, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, str(driver), str(trials), str(workers), str(out)],
                          cwd=tree, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BenchError(f"the run in {tree} failed:\n{proc.stderr[-2000:]}")
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def against_revisions(revisions: list[str], *, repeats: int = 3, workers: int = 2,
                      trials: int = 30) -> list[RevisionRuns]:
    """This checkout and each revision on the full grid, alternated ``repeats`` times."""
    with tempfile.TemporaryDirectory(prefix="throwlab-bench-revisions-") as tmp:
        base = Path(tmp)
        trees = [(RevisionRuns(""), _ROOT)]
        trees += [(RevisionRuns(rev), _export(rev, base / "trees")) for rev in revisions]
        for repeat in range(repeats):
            for k, (runs, tree) in enumerate(trees):
                out = base / f"run-{repeat}-{k}" / "out"
                out.parent.mkdir(parents=True)
                result = _run(tree, trials, workers, out)
                runs.throws = int(str(result["throws"]))
                runs.walls.append(float(str(result["wall"])))
                runs.cpus.append(float(str(result["cpu"])))
                if repeat == 0 and result["csv"]:
                    runs.csv = Path(str(result["csv"])).read_bytes()
        return [runs for runs, _ in trees]


def report(runs: list[RevisionRuns], workers: int) -> str:
    """The comparison as a Markdown table."""
    this = runs[0]
    lines = [
        f"Full default grid, kinematic, {workers} worker processes, medians of "
        f"{len(this.walls)} alternated runs (wall and CPU each a median, both from the start "
        "of the run's process, imports included; CPU = that process and its workers).",
        "",
        "| runner | throws | wall (s) | CPU (s) | throws per CPU s | runs (wall s) | "
        "throws.csv |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    for r in runs:
        same = "—" if r is this else (
            "n/a (written otherwise)" if r.csv is None or this.csv is None
            else "byte-identical" if r.csv == this.csv else "differs (other defaults or code)")
        lines.append(f"| {r.name} | {r.throws:,} | {r.wall:.2f} | {r.cpu:.2f} | "
                     f"{r.throws / r.cpu:,.0f} | {', '.join(f'{w:.1f}' for w in r.walls)} | "
                     f"{same} |")
    return "\n".join(lines)
