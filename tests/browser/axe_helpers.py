"""axe-core in the browser tests: inject it into a page (or frame) and check what it finds.

axe-core comes from the npm registry, pinned by ``tests/browser/axe/package-lock.json``;
``tests/run.sh`` installs it with ``npm ci``. Playwright adds it to the page as a script tag from
the file (nothing is fetched from a CDN). The pages' content security policies allow only their
own scripts, so the contexts that run axe bypass them (``bypass_csp=True``);
``test_page_policies.py`` checks the policies themselves.

A serious or critical violation fails the check; the others (minor, moderate) are printed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

AXE_JS = Path(__file__).resolve().parent / "axe" / "node_modules" / "axe-core" / "axe.min.js"
FAILING_IMPACTS = ("serious", "critical")
TAGS = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa", "best-practice"]
"""The rule sets: WCAG 2.1 A and AA, and axe's best practices."""

VIEWER_IFRAME = "iframe[src*='/viser/']"
"""The 3D view: the viser client (a third-party React app) in an iframe. axe checks the page
around it (the iframe's title); the client's own document is checked apart with
:func:`check_viewer_frame`."""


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


def check_accessible(frame: Any, where: str, exclude: list[str] | None = None
                     ) -> list[dict[str, Any]]:
    """Fail on any serious or critical violation in ``frame``; print the others. ``where`` names
    the page in the messages. Returns every violation found."""
    violations = run_axe(frame, exclude)
    failing = [v for v in violations if v["impact"] in FAILING_IMPACTS]
    others = [v for v in violations if v["impact"] not in FAILING_IMPACTS]
    if others:
        print(f"\naxe, {where} (not failing):\n{describe(others)}")
    assert not failing, f"axe, {where}:\n{describe(failing)}"
    return violations
