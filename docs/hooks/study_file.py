"""MkDocs hook: the study file reference (``study/config_reference.py``) goes into
``docs/study-file.md`` where the page says ``<!-- study-file-reference -->``, at every build."""

from __future__ import annotations

from typing import Any

MARKER = "<!-- study-file-reference -->"


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    if MARKER not in markdown:
        return markdown
    from study.config_reference import reference_markdown

    return markdown.replace(MARKER, reference_markdown(level=2))
