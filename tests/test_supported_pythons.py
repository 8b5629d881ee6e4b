"""One range of supported Pythons: ``requires-python`` in ``pyproject.toml``, the gate in
``tests/run.sh`` (which refuses any other Python before it makes an environment), the tools'
lowest target version, and the newest one CI's second leg and the Docker image use."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.specifiers import SpecifierSet

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _gate() -> tuple[str, tuple[int, ...], tuple[int, ...]]:
    """tests/run.sh's version check: the Python code and its two bounds."""
    text = (ROOT / "tests" / "run.sh").read_text()
    m = re.search(r"-c '(import sys; sys\.exit\(not \(\((\d+), (\d+), (\d+)\) <= "
                  r"sys\.version_info\[:3\] < \((\d+), (\d+)\)\)\))'", text)
    assert m, "no version gate in tests/run.sh"
    low = tuple(int(g) for g in m.groups()[1:4])
    high = tuple(int(g) for g in m.groups()[4:6])
    return m.group(1), low, high


def test_run_sh_accepts_exactly_what_requires_python_allows() -> None:
    code, low, high = _gate()
    spec = SpecifierSet(PYPROJECT["project"]["requires-python"])
    assert low == (3, 11, 2) and high == (3, 14)  # Debian 12's Python to 3.13
    for version in ("3.11.0", "3.11.1", "3.11.2", "3.11.9", "3.12.0", "3.12.3", "3.13.0",
                    "3.13.5", "3.14.0", "3.10.13"):
        parts = tuple(int(p) for p in version.split("."))
        assert (version in spec) == (low <= parts < high), version
    # and the gate, run as written, lets this interpreter through
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_tools_target_the_lowest_and_ci_and_docker_the_newest() -> None:
    _, low, high = _gate()
    lowest = f"{low[0]}.{low[1]}"
    assert PYPROJECT["tool"]["mypy"]["python_version"] == lowest
    assert PYPROJECT["tool"]["ruff"]["target-version"] == f"py{low[0]}{low[1]}"
    newest = f"{high[0]}.{high[1] - 1}"
    assert f"newest={newest}\n" in (ROOT / ".ci" / "run").read_text()
    assert f"FROM python:{newest}-slim AS builder" in (ROOT / "Dockerfile").read_text()
