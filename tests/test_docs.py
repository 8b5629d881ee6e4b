"""The documentation site (``mkdocs.yml``, ``docs/``): it builds in strict mode (a broken link or
a missing page fails), a page added without a place in the nav still builds, the built site loads
nothing from another host (it works offline), the study file reference lists every key of the
configuration models, and the README's relative links all lead somewhere."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pydantic import BaseModel

from study.config import StudyConfig

ROOT = Path(__file__).resolve().parent.parent
MKDOCS = Path(sys.executable).parent / "mkdocs"

pytestmark = pytest.mark.slow  # each build takes a few seconds

# attributes that make a browser fetch something (links to other sites, <a href>, are fine)
FETCHING = re.compile(
    r"<(?:script|img|iframe|source|audio|video|embed)\b[^>]*\bsrc=[\"']((?:https?:)?//[^\"']+)"
    r"|<link\b[^>]*\bhref=[\"']((?:https?:)?//[^\"']+)", re.I)
CSS_REMOTE = re.compile(r"@import\s+(?:url\()?[\"']?((?:https?:)?//[^\"')]+)"
                        r"|url\([\"']?((?:https?:)?//[^\"')]+)", re.I)


def _build(project: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(MKDOCS), "build", "--strict", "--site-dir", str(site)],
                          cwd=project, capture_output=True, text=True, check=False, timeout=300,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})


def _small_project(tmp_path: Path) -> Path:
    """mkdocs.yml as it is (theme, hooks, validation) but with a two-page nav, and those pages."""
    project = tmp_path / "project"
    (project / "docs").mkdir(parents=True)
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    config["nav"] = [{"Home": "index.md"}, {"Data": "data.md"}]
    config["hooks"] = [str(ROOT / h) for h in config.get("hooks", [])]
    (project / "mkdocs.yml").write_text(yaml.safe_dump(config))
    (project / "docs" / "index.md").write_text("# Home\n\nSee [the data](data.md#columns).\n")
    (project / "docs" / "data.md").write_text("# Data\n\n## Columns\n\nNone.\n")
    return project


def test_the_site_builds_strictly_and_loads_nothing_from_elsewhere(tmp_path: Path) -> None:
    site = tmp_path / "site"
    r = _build(ROOT, site)
    assert r.returncode == 0, r.stderr
    pages = list(site.rglob("*.html"))
    assert len(pages) >= 15
    remote = {str(p.relative_to(site)): [a or b for a, b in FETCHING.findall(p.read_text())]
              for p in pages}
    remote.update({str(p.relative_to(site)): [a or b for a, b in
                                              CSS_REMOTE.findall(p.read_text())]
                   for p in site.rglob("*.css")})
    assert not {k: v for k, v in remote.items() if v}
    assert "fonts.googleapis" not in "".join(p.read_text() for p in pages)
    # the study file reference: every key of every section, from the models themselves
    reference = (site / "study-file.html").read_text()
    keys: set[str] = set()

    def walk(model: type[BaseModel]) -> None:
        for name, field in model.model_fields.items():
            keys.add(field.alias or name)
            if isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
                walk(field.annotation)

    walk(StudyConfig)
    missing = sorted(k for k in keys if f"<code>{k}</code>" not in reference)
    assert len(keys) > 50 and not missing, missing
    assert "Exploration standard deviation of the kernel weights" in reference  # a docstring


def test_a_new_page_builds_without_a_nav_entry_but_a_broken_link_fails(tmp_path: Path) -> None:
    project = _small_project(tmp_path)
    (project / "docs" / "new-feature.md").write_text(
        "# A new feature\n\nSee [the data](data.md#columns).\n")
    r = _build(project, tmp_path / "site-1")
    assert r.returncode == 0, r.stderr  # built, though the nav does not name it
    assert (tmp_path / "site-1" / "new-feature.html").exists()
    (project / "docs" / "new-feature.md").write_text(
        "# A new feature\n\nSee [the missing page](no-such-page.md) and "
        "[a missing anchor](data.md#no-such-section).\n")
    r = _build(project, tmp_path / "site-2")
    assert r.returncode != 0, r.stderr
    assert "no-such-page.md" in r.stderr and "no-such-section" in r.stderr, r.stderr


def test_the_readmes_relative_links_lead_to_files() -> None:
    text = (ROOT / "README.md").read_text()
    targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text)
               if not re.match(r"[a-z]+:", t) and not t.startswith("#")]
    assert len(targets) >= 5
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, missing
