"""The Dockerfile's claims that can be checked without a Docker engine (none runs here).

Checked: both stages are the slim image of the newest Python ``pyproject.toml`` allows (the
one CI's second leg tests); only the builder installs a compiler, and what it builds is the
pybullet ``pyproject.toml`` requires; a non-root
user is created and is the one that runs the server; the image installs exactly with the
README's set-up commands; the data directory is ``/data`` and a volume; the port it exposes is
the server's; the ``HEALTHCHECK`` command, run as written, passes against a real server started
with the image's ``CMD`` (with the host changed to loopback: tests stay on loopback) and fails
once that server is gone, and its endpoint checks the database; ``.dockerignore`` keeps out the
environment and the data but nothing the server needs; and every compiled library the installed
dependencies load is one a slim Debian base has, or ships inside its wheel (so the image needs
no ``apt-get``).

Not checked (needs a Docker engine): that the image builds (network, PyPI), that the user can
write the volume, and the container's networking.
"""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shlex
import subprocess
import sys
import time
import tomllib
from importlib import metadata
from pathlib import Path

import httpx
import pytest
from packaging.requirements import Requirement

from server.loadtest.live import free_port

ROOT = Path(__file__).resolve().parent.parent
DOCKERFILE = ROOT / "Dockerfile"
VENV_BIN = Path(sys.executable).parent

SLIM_BASE_LIBS = {
    "libc.so.6", "libm.so.6", "libpthread.so.0", "libdl.so.2", "librt.so.1", "libutil.so.1",
    "libresolv.so.2", "libgcc_s.so.1", "libstdc++.so.6", "libz.so.1", "ld-linux-x86-64.so.2",
    "linux-vdso.so.1",
}
"""Shared libraries of python:3.13-slim (Debian trixie-slim: libc6, libgcc-s1, libstdc++6 (apt
needs it) and zlib1g are all essential packages there)."""


def all_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of the whole Dockerfile, continuation lines joined, comments
    dropped, a ``RUN``'s ``--mount=…`` options left out."""
    out: list[tuple[str, str]] = []
    current = ""
    for line in DOCKERFILE.read_text().splitlines():
        stripped = line.strip()
        if not current and (not stripped or stripped.startswith("#")):
            continue
        if stripped.startswith("#"):
            continue
        current += " " + stripped.removesuffix("\\").strip() if current else \
            stripped.removesuffix("\\").strip()
        if not stripped.endswith("\\"):
            word, _, rest = current.partition(" ")
            if word.upper() == "RUN":
                rest = re.sub(r"^(--mount=\S+\s+)+", "", rest.strip())
            out.append((word.upper(), rest.strip()))
            current = ""
    return out


def stages() -> list[list[tuple[str, str]]]:
    """The instructions of each build stage, from its ``FROM`` on."""
    out: list[list[tuple[str, str]]] = []
    for ins in all_instructions():
        if ins[0] == "FROM" or not out:
            out.append([])
        out[-1].append(ins)
    return out


def instructions() -> list[tuple[str, str]]:
    """The final (runtime) stage's instructions and the global ``ARG``s before it."""
    return stages()[-1]


def one(name: str) -> str:
    found = [args for ins, args in instructions() if ins == name]
    assert len(found) == 1, (name, found)
    return found[0]


def env() -> dict[str, str]:
    out: dict[str, str] = {}
    for ins, args in instructions():
        if ins == "ENV":
            for part in shlex.split(args):
                key, _, value = part.partition("=")
                out[key] = value
    return out


def readme_commands() -> list[str]:
    """Every line of the shell code blocks of the README and of the documentation's install and
    deployment pages."""
    text = "".join((ROOT / page).read_text()
                   for page in ("README.md", "docs/install.md", "docs/deployment.md"))
    blocks = re.findall(r"```(?:bash|sh|shell)\n(.*?)```", text, re.S)
    return [line.strip() for b in blocks for line in b.splitlines()
            if line.strip() and not line.strip().startswith("#")]


def _newest_allowed_python() -> str:
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    m = re.search(r"<3\.(\d+)\b", requires)
    assert m, requires
    return f"3.{int(m.group(1)) - 1}"


def test_both_stages_are_slim_images_of_the_newest_supported_python() -> None:
    newest = _newest_allowed_python()
    builder, runtime = stages()
    assert builder[0] == ("FROM", f"python:{newest}-slim AS builder"), builder[0]
    assert runtime[0] == ("FROM", f"python:{newest}-slim"), runtime[0]
    # the newest supported Python is the one CI's second leg tests
    assert f"newest={newest}\n" in (ROOT / ".ci" / "run").read_text()


def test_only_the_builder_has_a_compiler_and_it_builds_the_required_pybullet(
        tmp_path: Path) -> None:
    builder, runtime = stages()
    builder_runs = [args for name, args in builder if name == "RUN"]
    assert any("apt-get install" in r and "g++" in r for r in builder_runs), builder_runs
    runtime_runs = " ".join(args for name, args in runtime if name == "RUN")
    assert not re.search(r"apt-get|apk |g\+\+|gcc|build-essential", runtime_runs)
    assert ("COPY", "pyproject.toml /src/pyproject.toml") in builder
    wheel = next(r for r in builder_runs if "pip wheel" in r)
    assert "--wheel-dir /wheels" in wheel and "--no-deps" in wheel
    # the requirement it builds, run as written against this pyproject.toml
    command = re.search(r'"\$\((python3 -c .*)\)"$', wheel)
    assert command, wheel
    (tmp_path / "src").mkdir()
    script = command.group(1).replace("/src/pyproject.toml", str(ROOT / "pyproject.toml"))
    built = subprocess.run(["sh", "-c", script.replace("python3", sys.executable, 1)],
                           capture_output=True, text=True, check=True).stdout.strip()
    required = [d for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "dependencies"] if Requirement(d).name == "pybullet"]
    assert [built] == required
    # the runtime stage's installs see those wheels (mounted, so not kept in a layer)
    text = DOCKERFILE.read_text()
    assert "ARG PIP_FIND_LINKS=/wheels" in text
    pip_runs = [args for name, args in runtime if name == "RUN" and "pip install" in args]
    assert text.count("--mount=type=bind,from=builder,source=/wheels,target=/wheels") == len(
        pip_runs) == 2


def test_runs_as_a_non_root_user_it_creates() -> None:
    ins = instructions()
    users = [(i, args) for i, (name, args) in enumerate(ins) if name == "USER"]
    assert users, "no USER"
    last_user_at, user = users[-1]
    assert user not in ("root", "0") and not user.startswith("0:")
    cmd_at = next(i for i, (name, _) in enumerate(ins) if name == "CMD")
    assert last_user_at < cmd_at
    creating = [args for name, args in ins[:last_user_at] if name == "RUN"]
    assert any(re.search(rf"useradd\b.*\b{re.escape(user)}$|useradd\b.*\s{re.escape(user)}\s",
                         run) for run in creating), creating
    # the volume is made and handed to that user before the switch
    assert any("mkdir /data" in run and f"chown {user}:{user} /data" in run for run in creating)


def test_installs_with_the_readmes_set_up_commands() -> None:
    runs = [args for name, args in instructions() if name == "RUN"]
    readme = readme_commands()
    setup = next(line for line in readme if "pip install -e ." in line and "venv" in line)
    # the README's first command: create the venv, install, serve. The image does the first two
    # word for word and serves in its CMD.
    install, _, serve = setup.partition(" && .venv/bin/throwlab serve")
    assert serve == "" and install in runs, (install, runs)
    # every pip install in the image is a README command
    pip_runs = [r for r in runs if "pip install" in r]
    assert pip_runs and all(r in readme for r in pip_runs if r != install), (pip_runs, readme)
    assert ".venv/bin/pip install -e '.[postgres]'" in pip_runs  # the PostgreSQL driver
    workdir = one("WORKDIR")
    assert env()["PATH"].startswith(f"{workdir}/.venv/bin:")
    copy = one("COPY")
    assert copy.endswith(f". {workdir}") and "--chown=" in copy


def test_data_on_a_volume_and_the_servers_port() -> None:
    e = env()
    assert e["THROWLAB_DATA_DIR"] == "/data"
    assert json.loads(one("VOLUME")) == ["/data"]
    from server.core.settings import Settings

    s = Settings(data_dir=Path(e["THROWLAB_DATA_DIR"]), database_url="")
    assert s.data_dir == Path("/data")
    assert s.database_url == "sqlite:////data/throwlab.sqlite3"  # the SQLite file on the volume
    assert one("EXPOSE") == e["THROWLAB_PORT"] == str(Settings.model_fields["port"].default)


def test_cmd_is_throwlab_serve_on_all_interfaces() -> None:
    cmd = json.loads(one("CMD"))
    assert cmd == ["throwlab", "serve", "--host", "0.0.0.0"]
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["throwlab"] == "server.cli:app" and (VENV_BIN / "throwlab").exists()
    help_text = subprocess.run([str(VENV_BIN / "throwlab"), "serve", "--help"],
                               capture_output=True, text=True, check=True,
                               env={**os.environ, "COLUMNS": "200"}).stdout
    assert "--host" in help_text and "--workers" in help_text


def _healthcheck() -> list[str]:
    args = one("HEALTHCHECK")
    options, _, cmd = args.partition("CMD ")
    for opt in ("--interval=", "--timeout=", "--start-period=", "--retries="):
        assert opt in options
    exec_form: list[str] = json.loads(cmd)
    assert exec_form[0] == "python"  # on the image's PATH: the venv's python
    return [sys.executable, *exec_form[1:]]


def test_healthcheck_path_is_the_apps_health_endpoint() -> None:
    code = _healthcheck()[-1]
    path = re.search(r"127\.0\.0\.1:%s(/[\w/]+)", code)
    assert path and path.group(1) == "/api/health"
    from server.app import create_app
    from server.core.settings import Settings

    app = create_app(Settings(data_dir=Path("/tmp/throwlab-docker-test"), database_url="sqlite://",
                              admin_token="docker-test-experimenter-token"))  # type: ignore[arg-type]
    health = app.openapi()["paths"]["/api/health"]["get"]
    assert {"200", "503"} <= set(health["responses"])


@pytest.mark.slow
def test_healthcheck_passes_against_the_images_cmd_and_fails_without_it(tmp_path: Path) -> None:
    port = free_port()
    environ = {k: v for k, v in os.environ.items() if not k.startswith("THROWLAB_")}
    environ.update({k: v for k, v in env().items() if k.startswith("THROWLAB_")})
    environ.update(THROWLAB_DATA_DIR=str(tmp_path), THROWLAB_PORT=str(port),
                   THROWLAB_ADMIN_TOKEN="docker-test-experimenter-token")
    cmd = json.loads(one("CMD"))
    cmd[0] = str(VENV_BIN / cmd[0])
    cmd[cmd.index("--host") + 1] = "127.0.0.1"  # loopback only in tests
    check = _healthcheck()
    with open(tmp_path / "server.log", "wb") as log:
        proc = subprocess.Popen(cmd, env=environ, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while True:
            assert proc.poll() is None, (tmp_path / "server.log").read_text()
            r = subprocess.run(check, env=environ, capture_output=True, timeout=10, check=False)
            if r.returncode == 0:
                break
            assert time.monotonic() < deadline, r.stderr
            time.sleep(0.3)
        health = httpx.get(f"http://127.0.0.1:{port}/api/health").json()
        assert health["database"] == "ok" and health["schema_version"]
        assert (tmp_path / "throwlab.sqlite3").exists()  # the SQLite file in the data dir
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    r = subprocess.run(check, env=environ, capture_output=True, timeout=10, check=False)
    assert r.returncode != 0


def test_health_is_503_when_the_database_does_not_answer(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.core.settings import Settings

    missing = tmp_path / "no" / "such" / "dir" / "db.sqlite3"
    app = create_app(Settings(data_dir=tmp_path, database_url=f"sqlite:///{missing}",
                              admin_token="docker-test-experimenter-token"))  # type: ignore[arg-type]
    r = TestClient(app).get("/api/health")
    assert r.status_code == 503 and "database" in r.json()["detail"]
    # an existing but un-migrated database is unhealthy too
    empty = tmp_path / "empty.sqlite3"
    app = create_app(Settings(data_dir=tmp_path, database_url=f"sqlite:///{empty}",
                              admin_token="docker-test-experimenter-token"))  # type: ignore[arg-type]
    assert TestClient(app).get("/api/health").status_code == 503


def _ignored(rel: str, patterns: list[str]) -> bool:
    parts = rel.split("/")
    prefixes = ["/".join(parts[:i]) for i in range(1, len(parts) + 1)]
    return any(fnmatch.fnmatch(p, pat) or fnmatch.fnmatch(p, pat.removeprefix("**/"))
               or fnmatch.fnmatch(parts[-1], pat.removeprefix("**/"))
               for pat in patterns for p in prefixes)


def test_dockerignore_keeps_out_the_environment_but_nothing_the_server_needs() -> None:
    patterns = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
                if line.strip() and not line.startswith("#")]
    assert not any(p.startswith("!") for p in patterns)  # no exceptions to reason about
    for kept_out in (".venv", ".git", "data", "data/throwlab.sqlite3", "tests/run.sh",
                     "server/__pycache__/app.cpython-311.pyc"):
        assert _ignored(kept_out, patterns), kept_out
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    needed = ["pyproject.toml", pyproject["project"]["readme"], "alembic.ini", "alembic/env.py",
              "web/participant/index.html", "docs/data-dictionary.md"]
    for package in ("sim", "study", "server", "alembic", "web"):
        needed += [p.relative_to(ROOT).as_posix() for p in (ROOT / package).rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts]
    assert len(needed) > 30
    leaked = [p for p in needed if _ignored(p, patterns)]
    assert not leaked, leaked


def _runtime_distributions() -> set[str]:
    """The distributions ``pip install -e '.[postgres]'`` installs (names, normalised)."""
    def norm(name: str) -> str:
        return re.sub(r"[-_.]+", "-", name).lower()

    seen: set[str] = set()
    todo = [("throwlab", frozenset({"postgres"}))]
    while todo:
        name, extras = todo.pop()
        if norm(name) in seen:
            continue
        seen.add(norm(name))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        for req in dist.requires or []:
            r = Requirement(req)
            if r.marker is not None and not any(
                    r.marker.evaluate({"extra": e}) for e in (extras or {""})):
                continue
            todo.append((r.name, frozenset(r.extras)))
    return seen


@pytest.mark.slow
def test_compiled_dependencies_need_no_system_library_beyond_the_slim_base() -> None:
    dists = _runtime_distributions()
    assert {"pybullet", "numpy", "psycopg-binary", "uvicorn", "viser"} <= dists
    site = Path(str(metadata.distribution("numpy").locate_file("")))
    foreign: dict[str, set[str]] = {}
    checked = 0
    for name in sorted(dists):
        try:
            files = metadata.distribution(name).files or []
        except metadata.PackageNotFoundError:
            continue
        for f in files:
            if not re.search(r"\.so(\.\d+)*$", str(f)):
                continue
            path = Path(str(f.locate())).resolve()
            out = subprocess.run(["ldd", str(path)], capture_output=True, text=True,
                                 check=False).stdout
            checked += 1
            for line in out.splitlines():
                line = line.strip()
                lib = line.split()[0] if line else ""
                target = line.split("=>", 1)[1].split("(")[0].strip() if "=>" in line else ""
                if "not found" in line:
                    if not (path.parent / lib).exists():  # a sibling in the wheel's .libs is fine
                        foreign.setdefault(name, set()).add(f"{lib} (not found)")
                elif target.startswith(str(site)) or not target:
                    continue  # bundled in a wheel's .libs, or the loader itself
                elif Path(lib).name not in SLIM_BASE_LIBS:
                    foreign.setdefault(name, set()).add(lib)
    assert checked > 20
    assert not foreign, foreign
