"""A throwaway PostgreSQL server of a test's own (initdb into a temporary folder, a free port),
for tests that stop or restart the database: the shared cluster of ``tests/run.sh`` serves every
other engineer's PostgreSQL tests and must stay up. The binaries of PostgreSQL 15 (Debian's
``/usr/lib/postgresql/15/bin``); run as the ``postgres`` user when the tests run as root (the
server refuses to run as root)."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from server.loadtest.live import free_port


def _pg_bin() -> Path:
    """Debian's binaries of the newest PostgreSQL here (15 on this machine), or
    ``THROWLAB_TEST_PG_BIN``."""
    if "THROWLAB_TEST_PG_BIN" in os.environ:
        return Path(os.environ["THROWLAB_TEST_PG_BIN"])
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"),
                   key=lambda p: int(p.parent.parent.name) if p.parent.parent.name.isdigit()
                   else 0)
    return found[-1].parent if found else Path("/usr/lib/postgresql/15/bin")


PG_BIN = _pg_bin()


def available() -> bool:
    """Whether the PostgreSQL binaries are here (else the tests that need them skip)."""
    return (PG_BIN / "initdb").is_file() and (PG_BIN / "pg_ctl").is_file()


class PgInstance:
    """One PostgreSQL server in ``folder`` on ``port``; :attr:`url` names its ``throwlab``
    database (role ``throwlab``, trust authentication on the loopback only)."""

    def __init__(self, folder: Path, port: int) -> None:
        self.folder = folder
        self.port = port
        self.data = folder / "data"
        self.log = folder / "server.log"
        self.url = f"postgresql+psycopg://throwlab@127.0.0.1:{port}/throwlab"

    def _run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        cmd = [str(PG_BIN / args[0]), *args[1:]]
        if os.geteuid() == 0:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        return subprocess.run(cmd, capture_output=True, text=True, check=check, timeout=120)

    def init(self) -> None:
        self._run("initdb", "-D", str(self.data), "-U", "throwlab", "--auth=trust",
                  "--no-sync", "-E", "UTF8")
        options = (f"-p {self.port} -c listen_addresses=127.0.0.1 "
                   f"-c unix_socket_directories={self.folder} -c max_connections=60")
        (self.folder / "options").write_text(options)
        self.start()
        self._run("createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "throwlab",
                  "throwlab")

    def start(self) -> None:
        options = (self.folder / "options").read_text()
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options, "-w",
                  "start")

    def restart(self) -> float:
        """Restart the server (fast shutdown: open sessions are ended, the data kept); the
        seconds it took."""
        t0 = time.monotonic()
        options = (self.folder / "options").read_text()
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options,
                  "-m", "fast", "-w", "restart")
        return time.monotonic() - t0

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop", check=False)


@contextmanager
def own_postgres() -> Iterator[PgInstance]:
    """A fresh PostgreSQL server of this test, stopped and deleted afterwards."""
    folder = Path(tempfile.mkdtemp(prefix="throwlab-pg-", dir="/tmp"))
    if os.geteuid() == 0:
        shutil.chown(folder, "postgres", "postgres")
    instance = PgInstance(folder, free_port())
    try:
        instance.init()
        yield instance
    finally:
        instance.stop()
        shutil.rmtree(folder, ignore_errors=True)
