"""The house rules of the layout (README "Where things live"), checked on the source.

Arrows point one way (``server → study → sim``; inside the server, ``experimenter`` may use
``participants``, never the reverse), no import circle (module-level, inside a function or
under ``if TYPE_CHECKING:``), one room per file (no Python file outside ``tests/`` longer than 800
lines), one definition of the re-proposal limit, and the tests' helpers imported by full name.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "study", "server")
MAX_LINES = 800


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> Iterator[str]:
    """Every project module ``path`` imports: at module level, in a function or under
    ``if TYPE_CHECKING:`` (a circle of type-only imports is a circle all the same: the two
    modules cannot be read, or split, one without the other)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                name = full if full in MODULES else node.module
                if name in MODULES:
                    yield name
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name in MODULES)


GRAPH = {name: set(_imports(path)) - {name} for name, path in MODULES.items()}


def test_arrows_point_one_way() -> None:
    rank = {"sim": 0, "study": 1, "server": 2}
    upward = sorted((m, t) for m, targets in GRAPH.items() for t in targets
                    if rank[t.split(".")[0]] > rank[m.split(".")[0]])
    assert not upward, f"imports against server → study → sim: {upward}"


def test_participants_never_import_the_experimenter() -> None:
    """The experimenter's side manages participants and may use their side; what both need lives
    in ``server.core`` (the token helpers: ``server.core.tokens``)."""
    reverse = sorted((m, t) for m, targets in GRAPH.items() for t in targets
                     if m.startswith("server.participants")
                     and t.startswith("server.experimenter"))
    assert not reverse, f"server.participants imports server.experimenter: {reverse}"


def test_no_import_circle() -> None:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for module in GRAPH:
        if module not in index:
            visit(module)
    assert not circles, f"import circles: {circles}"


def test_no_file_outside_tests_is_longer_than_a_room() -> None:
    long = {str(p.relative_to(ROOT)): n for p in MODULES.values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"files over {MAX_LINES} lines: {long}"


def test_one_definition_of_the_re_proposal_limit() -> None:
    definitions = [str(p.relative_to(ROOT)) for p in MODULES.values()
                   if re.search(r"^MAX_PROPOSALS\s*[:=]", p.read_text(encoding="utf-8"), re.M)]
    assert definitions == ["study/thrower.py"]


TESTS = ROOT / "tests"


def test_tests_import_their_helpers_by_full_name() -> None:
    """A test module imported by its bare name (``from conftest import BACKENDS``, ``from
    server_helpers import …``, ``from test_security import routes``) resolves to whichever folder
    pytest put first on ``sys.path``, so a selection of folders in one order collects and in
    another fails; what tests share lives in ``tests/utils`` and is imported as
    ``tests.utils.…``."""
    stems = {p.stem for p in TESTS.rglob("*.py")
             if "node_modules" not in p.parts} - {*PACKAGES, "tests"}
    bare = []
    for path in TESTS.rglob("*.py"):
        if "node_modules" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([node.module] if isinstance(node, ast.ImportFrom) and node.level == 0
                     and node.module else [a.name for a in node.names]
                     if isinstance(node, ast.Import) else [])
            bare += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in stems]
    assert not bare, f"test helpers imported by bare name (use tests.utils.…): {bare}"
