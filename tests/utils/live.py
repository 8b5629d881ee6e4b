"""A real ``throwlab serve`` process for the reliability, security and worker tests.

:class:`LiveServer` runs the installed ``throwlab`` command (the README's) in its own process
group on a free loopback port, with a clean ``THROWLAB_*`` environment, a given data directory
and database URL, and appends its output to ``server.log`` in the data directory. It can be
stopped gracefully, killed with SIGKILL (the whole group: the uvicorn parent and its workers),
and started again on the same database and port.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from server.loadtest.live import free_port

THROWLAB = Path(sys.executable).parent / "throwlab"
ADMIN_TOKEN = "reliability-test-experimenter-token-7f3a9c"
BEARER = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


class LiveServer:
    """``throwlab serve`` in a subprocess; a context manager that always stops it."""

    def __init__(
        self,
        data_dir: Path,
        database_url: str,
        *,
        workers: int = 1,
        env: dict[str, str] | None = None,
        admin_token: str | None = ADMIN_TOKEN,
    ) -> None:
        self.data_dir = data_dir
        self.database_url = database_url
        self.workers = workers
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = data_dir / "server.log"
        self.proc: subprocess.Popen[bytes] | None = None
        environ = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
        environ.update(THROWLAB_DATA_DIR=str(data_dir), THROWLAB_DATABASE_URL=database_url)
        if admin_token is not None:
            environ["THROWLAB_ADMIN_TOKEN"] = admin_token
        environ.update(env or {})
        self.environ = environ

    def start(self, timeout: float = 90.0, *, engine_ready: bool = True) -> LiveServer:
        """Start the server and wait until ``/api/health`` is 200 (and the engine built)."""
        assert self.proc is None, "already running"
        with open(self.log_path, "ab") as log:
            log.write(f"\n==== start (workers={self.workers}) ====\n".encode())
            log.flush()
            self.proc = subprocess.Popen(
                [str(THROWLAB), "serve", "--host", "127.0.0.1", "--port", str(self.port),
                 "--workers", str(self.workers)],
                env=self.environ, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,  # its own process group: kill() reaches the workers
            )
        deadline = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None:
                code = self.proc.returncode
                self.proc = None
                raise RuntimeError(f"server exited with {code}:\n{self.log()[-3000:]}")
            try:
                r = httpx.get(f"{self.url}/api/health", timeout=2)
                if r.status_code == 200 and (not engine_ready or r.json()["engine"] == "ready"):
                    return self
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"server not ready within {timeout} s:\n{self.log()[-3000:]}")
            time.sleep(0.1)

    @property
    def pid(self) -> int:
        """The ``throwlab serve`` process (uvicorn's parent when there are workers)."""
        assert self.proc is not None
        return self.proc.pid

    def worker_pids(self) -> list[int]:
        """The server's child processes (uvicorn workers; empty with one worker)."""
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(self.pid)],
                             capture_output=True, text=True, check=False).stdout
        return [int(p) for p in out.split()]

    def kill(self) -> None:
        """SIGKILL the whole process group (no shutdown code runs anywhere)."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self.proc = None

    def stop(self) -> None:
        """SIGTERM (uvicorn shuts down gracefully), then SIGKILL whatever is left."""
        if self.proc is None:
            return
        self.proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=20)
        self.kill()

    def log(self) -> str:
        """Everything the server printed so far (all starts)."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

