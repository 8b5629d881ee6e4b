"""axe-core in the browser tests: inject it into a page (or frame) and check what it finds.

axe-core comes from the npm registry, pinned by ``tests/browser/axe/package-lock.json``;
``tests/run.sh`` installs it with ``npm ci``. Playwright adds it to the page as a script tag from
the file (nothing is fetched from a CDN). The pages' content security policies allow only their
own scripts, so the contexts that run axe bypass them (``bypass_csp=True``);
``test_page_policies.py`` checks the policies themselves.

In our own pages a moderate, serious or critical violation fails the check, a minor one is
printed. In the viser client's document (a third-party React app in the 3D view's iframe, which
we serve but do not write) only serious and critical ones fail; its moderate findings are
printed: no ``main`` landmark, no level-one heading, content outside landmarks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

AXE_JS = (Path(__file__).resolve().parents[1] / "browser" / "axe" / "node_modules" / "axe-core"
          / "axe.min.js")
FAILING_IMPACTS = ("moderate", "serious", "critical")
"""What fails the check in our own pages."""
THIRD_PARTY_FAILING_IMPACTS = ("serious", "critical")
"""What fails the check in the viser client's document."""
TAGS = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa", "best-practice"]
"""The rule sets: WCAG 2.1 A and AA, and axe's best practices."""

VIEWER_IFRAME = "iframe[src*='/viser/']"
"""The 3D view: the viser client (a third-party React app) in an iframe. axe checks the page
around it (the iframe's title); the client's own document is checked apart
(``check_accessible(frame, ..., third_party=True)``)."""


def run_axe(frame: Any, exclude: list[str] | None = None) -> list[dict[str, Any]]:
    """axe's violations in ``frame`` (a Playwright page or frame), without the elements matching
    the CSS selectors in ``exclude``; iframes are not entered (each frame is checked on its own)."""
    assert AXE_JS.is_file(), f"{AXE_JS} is missing: run `npm ci --prefix tests/browser/axe`"
    if not frame.evaluate("() => typeof window.axe === 'object'"):
        frame.add_script_tag(path=str(AXE_JS))
    violations: list[dict[str, Any]] = frame.evaluate(
        """async ([exclude, tags]) => {
          const context = exclude.length ? {include: [document], exclude: exclude.map((s) => [s])}
                                         : document;
          const result = await window.axe.run(context, {
            iframes: false, resultTypes: ['violations'],
            runOnly: {type: 'tag', values: tags}});
          return result.violations.map((v) => ({id: v.id, impact: v.impact, help: v.help,
            nodes: v.nodes.map((n) => ({target: n.target.join(' '), html: n.html.slice(0, 160),
                                        summary: n.failureSummary}))}));
        }""", [exclude or [], TAGS])
    return violations


def describe(violations: list[dict[str, Any]]) -> str:
    """One line per violation and one per element it was found on."""
    lines = []
    for v in violations:
        lines.append(f"[{v['impact']}] {v['id']}: {v['help']}")
        lines += [f"    {n['target']}: {n['html']}" for n in v["nodes"]]
    return "\n".join(lines)


def check_accessible(frame: Any, where: str, exclude: list[str] | None = None, *,
                     third_party: bool = False) -> list[dict[str, Any]]:
    """Fail on any moderate, serious or critical violation in ``frame`` (with ``third_party``,
    the viser client's document: any serious or critical one); print the others. ``where`` names
    the page in the messages. Returns every violation found."""
    violations = run_axe(frame, exclude)
    impacts = THIRD_PARTY_FAILING_IMPACTS if third_party else FAILING_IMPACTS
    failing = [v for v in violations if v["impact"] in impacts]
    others = [v for v in violations if v["impact"] not in impacts]
    if others:
        print(f"\naxe, {where} (not failing):\n{describe(others)}")
    assert not failing, f"axe, {where}:\n{describe(failing)}"
    return violations
