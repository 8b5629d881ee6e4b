"""Micro-benchmark (not a test) of the server's rating cycle outside the learning engine.

One cycle is what a bot does per throw: look up the recording
(:func:`server.participants.throws.recording_path`; ``throw_for_recording`` before it), report
the throw shown (:func:`~server.participants.throws.shown`) and rate it
(:func:`~server.participants.throws.rate`), in-process, single-threaded, with the instant
:class:`tests.utils.server.ScriptedEngine`, on an SQLite file (synchronous FULL, as served) and on a
throwaway PostgreSQL database (``THROWLAB_TEST_POSTGRES_URL``, as ``tests/run.sh`` sets it).

It compares the working tree's ``server/participants/protocol.py`` +
``server/participants/throws.py`` + ``server/core/db.py`` ("new") with the same modules at a git
revision ("old", ``--old-ref``, default ``HEAD``; ``70bc1ad`` is the code before the throw
requests were rewritten with Core statements and answers made without a re-read; before
``throws.py`` existed they were in ``protocol.py``; before the server had sub-packages they were
``server/db.py``, ``server/protocol.py`` and ``server/throws.py``, see :data:`LAYOUTS`),
loaded as separate modules and alternated in every repeat (ABBA), so both run at the same
machine load. Reported per backend and implementation: the median over repeats of the
per-repeat medians (ms) of the whole cycle, of each request, the process CPU per cycle, and
(SQLite) how long a rating holds the write lock.

    .venv/bin/python tests/server/bench_protocol.py --cycles 200 --repeats 10 --old-ref 70bc1ad
    .venv/bin/python tests/server/bench_protocol.py --only new --backends sqlite   # for py-spy
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path[:0] = [str(ROOT)]

from server.core.schemas import NextRequest, Phase, RatingRequest  # noqa: E402
from server.loadtest.pgtemp import temporary_database  # noqa: E402
from tests.utils.server import ScriptedEngine, prepare  # noqa: E402

LAYOUTS = (
    {"db": "server.core.db", "protocol": "server.participants.protocol",
     "throws": "server.participants.throws"},
    {"db": "server.db", "protocol": "server.protocol", "throws": "server.throws"},
)
"""Where the benchmarked modules are, today and at revisions before the server's sub-packages."""
MOVED = {
    "server.engine": "server.participants.engine",
    "server.models": "server.core.models",
    "server.schemas": "server.core.schemas",
    "server.studyconfig": "server.core.studyconfig",
}
"""The other server modules the flat layout's modules import, and where they are now."""
RENAMED = {"import Attempt, Engine, Iteration":
           "import Attempt, Iteration, LearningEngineProtocol as Engine"}
"""Names the old modules import that have been renamed since."""


def _git_path(module: str) -> str:
    return module.replace(".", "/") + ".py"


def load_old(ref: str, tmp: Path) -> tuple[types.ModuleType, types.ModuleType, types.ModuleType]:
    """The db, protocol and throws modules at ``ref`` as modules of their own (at a revision
    without ``throws.py`` the protocol module stands for it)."""
    def exists(module: str) -> bool:
        return subprocess.run(["git", "cat-file", "-e", f"{ref}:{_git_path(module)}"], cwd=ROOT,
                              capture_output=True).returncode == 0

    layout = next(lay for lay in LAYOUTS if exists(lay["protocol"]))
    split = exists(layout["throws"])
    mods = []
    for name in ("db", "protocol", "throws") if split else ("db", "protocol"):
        src = subprocess.run(["git", "show", f"{ref}:{_git_path(layout[name])}"], cwd=ROOT,
                             check=True, capture_output=True, text=True).stdout
        for own in ("db", "protocol"):
            src = src.replace(f"from {layout[own]} import", f"from throwlab_old_{own} import")
        for before, now in MOVED.items():
            src = src.replace(f"from {before} import", f"from {now} import")
        for before, now in RENAMED.items():
            src = src.replace(before, now)
        path = tmp / f"throwlab_old_{name}.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location(f"throwlab_old_{name}", path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        mods.append(mod)
    return mods[0], mods[1], mods[2] if split else mods[1]


HOLDS: list[float] = []  # how long each write held the SQLite write lock (ms)


class Impl:
    """One implementation (its db, protocol and throws modules) on one database."""

    def __init__(self, name: str, db: Any, protocol: Any, throws: Any, url: str,
                 recordings: Path) -> None:
        self.name, self.db, self.protocol, self.throws = name, db, protocol, throws
        self.engine = db.make_engine(url)
        self.factory = db.make_sessionmaker(self.engine)
        self.ctx = protocol.Context(engine=ScriptedEngine(), recordings_dir=recordings)
        self.tokens: list[str] = []
        # the recording's lookup: recording_path() now, throw_for_recording() before
        self.recording = getattr(throws, "recording_path", None) or throws.throw_for_recording
        self.states: dict[str, Any] = {}
        self.hold = HOLDS
        lock_cls = getattr(db, "_WriteLock", None)
        if lock_cls is not None and not getattr(lock_cls, "_bench_wrapped", False):
            acquire, release = lock_cls.acquire, lock_cls.release
            holds = HOLDS

            def timed_acquire(lock: Any) -> None:
                acquire(lock)
                lock._bench_t0 = time.perf_counter()

            def timed_release(lock: Any) -> None:
                holds.append((time.perf_counter() - lock._bench_t0) * 1000.0)
                release(lock)

            lock_cls.acquire, lock_cls.release = timed_acquire, timed_release
            lock_cls._bench_wrapped = True

    @contextmanager
    def session(self) -> Iterator[Any]:
        with self.factory() as s:
            yield s

    def new_participant(self) -> str:
        with self.session() as s:
            token: str = self.protocol.join(s, "demo", None, "http://x/").token
        with self.session() as s:
            self.protocol.consent(s, token)
        with self.session() as s:
            st = self.protocol.advance(s, self.ctx, token,
                                       NextRequest(from_phase=Phase.instructions))
        assert st.phase is Phase.rating and st.throw is not None
        self.states[token] = st
        return token

    def cycle(self, token: str, t: dict[str, list[float]]) -> None:
        st = self.states[token]
        tid = st.throw.id
        label = "short" if st.condition == "signed" else "3"
        t0 = time.perf_counter()
        with self.session() as s:
            self.recording(s, token, tid)
        t1 = time.perf_counter()
        with self.session() as s:
            self.throws.shown(s, token, tid)
        t2 = time.perf_counter()
        with self.session() as s:
            st = self.throws.rate(s, self.ctx, token, tid,
                                  RatingRequest(label=label, response_time_ms=900.0))
        t3 = time.perf_counter()
        t["recording"].append((t1 - t0) * 1000.0)
        t["shown"].append((t2 - t1) * 1000.0)
        t["rate"].append((t3 - t2) * 1000.0)
        t["cycle"].append((t3 - t0) * 1000.0)
        self.states[token] = st

    def run(self, cycles: int, width: int) -> dict[str, float]:
        """``cycles`` rating cycles over ``width`` participants in turn; per-repeat medians."""
        while len(self.tokens) < width:
            self.tokens.append(self.new_participant())
        t: dict[str, list[float]] = {k: [] for k in ("recording", "shown", "rate", "cycle")}
        del self.hold[:]
        cpu = 0.0
        for i in range(cycles):
            k = i % width
            token = self.tokens[k]
            if self.states[token].phase is not Phase.rating:  # run over: a fresh participant
                token = self.tokens[k] = self.new_participant()
            del self.hold[:]
            c0 = time.process_time()
            self.cycle(token, t)
            cpu += time.process_time() - c0
            t.setdefault("hold_rate", []).append(self.hold[-1] if self.hold else float("nan"))
        out = {k: statistics.median(v) for k, v in t.items()}
        out["cpu"] = cpu / cycles * 1000.0
        return out

    def close(self) -> None:
        self.engine.dispose()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=200, help="rating cycles per repeat")
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--width", type=int, default=10, help="participants rated in turn")
    ap.add_argument("--backends", default="sqlite,postgres")
    ap.add_argument("--old-ref", default="HEAD", help="git revision of the 'old' code")
    ap.add_argument("--only", choices=["old", "new"], help="run one implementation only")
    args = ap.parse_args()

    from server.core import db as new_db
    from server.participants import protocol as new_protocol
    from server.participants import throws as new_throws

    with tempfile.TemporaryDirectory() as tmpdir, ExitStack() as stack:
        tmp = Path(tmpdir)
        impls_src: list[tuple[str, Any, Any, Any]] = []
        if args.only != "new":
            impls_src.append(("old", *load_old(args.old_ref, tmp)))
        if args.only != "old":
            impls_src.append(("new", new_db, new_protocol, new_throws))
        print(f"load average {os.getloadavg()[0]:.2f}; {args.cycles} cycles × {args.repeats} "
              f"repeats, old = {args.old_ref}")
        for backend in args.backends.split(","):
            data = tmp / backend
            data.mkdir()
            if backend == "sqlite":
                url = f"sqlite:///{data / 'throwlab.sqlite3'}"
            else:
                server = os.environ.get("THROWLAB_TEST_POSTGRES_URL")
                if not server:
                    sys.exit("set THROWLAB_TEST_POSTGRES_URL for the postgres backend")
                url = stack.enter_context(temporary_database(server, "throwlab_bench"))
            settings = prepare(url, data)
            impls = [Impl(n, d, p, t, url, settings.recordings_dir) for n, d, p, t in impls_src]
            for impl in impls:  # warm-up: connections, statement caches, imports
                impl.run(20, args.width)
            results: dict[str, list[dict[str, float]]] = {i.name: [] for i in impls}
            for r in range(args.repeats):
                for impl in impls if r % 2 == 0 else impls[::-1]:
                    results[impl.name].append(impl.run(args.cycles, args.width))
            for impl in impls:
                impl.close()
            print(f"\n{backend}: medians over {args.repeats} repeats of per-repeat medians (ms)")
            keys = ["cycle", "recording", "shown", "rate", "cpu", "hold_rate"]
            print("impl | " + " | ".join(keys) + " | cycle per repeat")
            for name, reps in results.items():
                cells = [statistics.median(x[k] for x in reps) for k in keys]
                per = " ".join(f"{x['cycle']:.2f}" for x in reps)
                print(f"{name} | " + " | ".join(f"{c:.2f}" for c in cells) + f" | {per}")
        print(f"\nload average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
