"""Where the trials of a batch run execute: in this process, on a local process pool, or on Ray.

An executor maps one function over a list of work items (chunks of trials) and yields the
results as they finish, in any order. Results never depend on the executor: every trial owns
its seed (see :func:`study.batch.settings.trial_seed`), so which worker ran which chunk, and in
which order, changes nothing but the wall time.

- :class:`SerialExecutor` runs everything in the calling process (``workers=1``).
- :class:`LocalExecutor` runs ``workers`` processes: the calling process and a
  :class:`concurrent.futures.ProcessPoolExecutor` of ``workers - 1`` more, started with
  ``spawn`` (no fork of a process that already holds threads or a physics client). Each process
  builds its physics scene once and reuses it for every chunk. The caller works too because it
  has its imports already: a spawned process spends about half a second of CPU importing
  numpy, scipy, pydantic and PyBullet before its first chunk.
- :class:`RayExecutor` submits one Ray task per chunk, either to a local Ray instance it starts
  (``ray.init(num_cpus=workers)``) or to an existing cluster (``ray.init(address=...)``). Ray is
  an optional extra: ``pip install -e '.[ray]'``. Ray reuses its worker processes, so each of
  them also builds its scene once.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Literal, Protocol, TypeVar, get_args

T = TypeVar("T")
R = TypeVar("R")

ExecutorKind = Literal["local", "ray"]
"""Where a batch run's chunks run: a local process pool or a Ray cluster."""
EXECUTORS: tuple[ExecutorKind, ...] = get_args(ExecutorKind)
RAY_MISSING = (
    "Ray is not installed in this environment. Install the optional extra with "
    "`pip install -e '.[ray]'` (from the repository root), or use `--executor local`."
)


class ExecutorError(RuntimeError):
    """An executor could not be set up (e.g. Ray missing or the cluster unreachable)."""


class Executor(Protocol):
    """Maps a function over work items, yielding ``(item, result)`` pairs as they finish."""

    workers: int

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[T, R]]: ...

    def close(self) -> None: ...


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class SerialExecutor:
    """Runs every item in the calling process, in order."""

    def __init__(self) -> None:
        self.workers = 1

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[T, R]]:
        for item in items:
            yield item, fn(item)

    def close(self) -> None:
        return None


class LocalExecutor:
    """``workers`` processes on this machine: this one and a pool of ``workers - 1`` spawned ones.

    The pool has at most two items per process in flight, so an interrupted run has submitted
    little that it then has to throw away, and results stream back as they finish. Between
    collecting the pool's results this process runs the next item itself; once nothing is left
    to submit it only collects.
    """

    def __init__(self, workers: int) -> None:
        if workers < 2:
            raise ExecutorError(f"a local pool needs at least 2 workers, got {workers} "
                                "(one worker runs in this process: SerialExecutor)")
        self.workers = workers
        self._pool = ProcessPoolExecutor(
            max_workers=workers - 1, mp_context=multiprocessing.get_context("spawn")
        )

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[T, R]]:
        pending: dict[Future[R], T] = {}
        queue = list(items)[::-1]
        limit = 2 * (self.workers - 1)
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    item = queue.pop()
                    pending[self._pool.submit(fn, item)] = item
                for future in [f for f in pending if f.done()]:
                    yield pending.pop(future), future.result()
                if queue:
                    item = queue.pop()
                    yield item, fn(item)
                elif pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        yield pending.pop(future), future.result()
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """One Ray task per item, on a local Ray instance or an existing cluster.

    Args:
        address: a cluster address for ``ray.init(address=...)`` (e.g. ``"auto"`` or
            ``"ray://head:10001"``). ``None`` starts a private local instance with
            ``num_cpus=workers``.
        workers: CPUs of the private local instance; with an address, the cluster decides and
            ``workers`` only sizes the number of tasks kept in flight.
    """

    def __init__(self, address: str | None, workers: int) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ExecutorError(RAY_MISSING) from exc
        self._ray: Any = ray
        self._owns_instance = False
        if not ray.is_initialized():
            try:
                if address is None:
                    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(address=address, log_to_driver=False)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ...
                where = "a local Ray instance" if address is None else f"Ray at {address!r}"
                raise ExecutorError(f"could not start or reach {where}: {exc}") from exc
            self._owns_instance = True
        cpus = int(ray.cluster_resources().get("CPU", workers))
        self.workers = max(1, cpus)

    def map_unordered(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[T, R]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=2)(fn)
        pending: dict[Any, T] = {}
        queue = list(items)[::-1]
        limit = 2 * self.workers
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    item = queue.pop()
                    pending[remote.remote(item)] = item
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    item = pending.pop(ref)
                    yield item, ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owns_instance:
            self._ray.shutdown()


def make_executor(kind: ExecutorKind, workers: int, ray_address: str | None = None) -> Executor:
    """Build the executor named ``kind`` (``local`` or ``ray``).

    ``local`` with one worker runs in this process (no pool), which is what profiling wants.
    """
    if kind == "local":
        if ray_address is not None:
            raise ExecutorError("--ray-address needs --executor ray")
        return SerialExecutor() if workers == 1 else LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(ray_address, workers)
    raise ExecutorError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTORS)}")
