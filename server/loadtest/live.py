"""A real ``throwlab serve`` in a subprocess on a free loopback port, for the benchmarks and the
tests that drive a live server."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx


def free_port() -> int:
    """A free TCP port on the loopback interface."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def live_server(
    data_dir: Path,
    *,
    workers: int = 1,
    env: dict[str, str] | None = None,
    info: dict[str, int] | None = None,
    source: Path | None = None,
    start_timeout: float = 60.0,
    args: tuple[str, ...] = (),
) -> Iterator[str]:
    """``throwlab serve`` in a subprocess on a free loopback port; yields its base URL.

    The server gets a clean ``THROWLAB_*`` environment: ``THROWLAB_DATA_DIR=data_dir`` plus
    ``env``. Stopped (SIGTERM, then SIGKILL) on exit; its output goes to ``server.log``.
    ``info``, if given, receives the server's process id as ``"pid"``. ``source``: run the code
    of this checkout instead (its directory first on ``PYTHONPATH``; a baseline revision).
    ``start_timeout``: seconds the server may take to come up. ``args``: more options of
    ``throwlab serve`` (``--study FILE``).
    """
    port = free_port()
    environ = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
    environ["THROWLAB_DATA_DIR"] = str(data_dir)
    environ.update(env or {})
    if source is not None:
        environ["PYTHONPATH"] = os.pathsep.join([str(source), environ.get("PYTHONPATH", "")])
    log = open(data_dir / "server.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [sys.executable, "-c", "from server.cli import app; app()", "serve",
         "--host", "127.0.0.1", "--port", str(port), "--workers", str(workers), *args],
        env=environ, stdout=log, stderr=subprocess.STDOUT, cwd=source,
    )
    url = f"http://127.0.0.1:{port}"
    if info is not None:
        info["pid"] = proc.pid
    try:
        deadline = time.monotonic() + start_timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"server exited ({proc.returncode}); see {data_dir}/server.log")
            try:
                if httpx.get(f"{url}/api/studies/demo", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server did not come up within {start_timeout:g} s")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
