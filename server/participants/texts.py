"""The study's texts as participants see them: Markdown rendered on the server, then sanitised.

markdown-it-py renders CommonMark with raw HTML switched off (a ``<script>`` in a text is shown
as the text it is); nh3 (the Rust ``ammonia`` sanitiser) then keeps only the tags and attributes
Markdown itself produces, drops any URL that is not http(s) or mailto, and gives every link
``rel="noopener noreferrer"`` and ``target="_blank"`` (a link in the consent form opens beside
the study instead of replacing it). Two layers: a bug in one of them still leaves the other.
"""

from __future__ import annotations

from functools import lru_cache

import nh3
from markdown_it import MarkdownIt

from study.texts import fill_placeholders

ALLOWED_TAGS = {
    "p", "br", "hr", "h1", "h2", "h3", "h4", "h5", "h6", "strong", "em", "code", "pre",
    "blockquote", "ul", "ol", "li", "a", "table", "thead", "tbody", "tr", "th", "td",
}
"""What CommonMark (with tables) produces, less images: a page element fetched from elsewhere
would let a third party see the participant (the design's "no third party" rule)."""

ALLOWED_ATTRIBUTES = {"a": {"href", "title"}, "ol": {"start"}}
_ALIGN = {f"text-align:{side}" for side in ("left", "center", "right")}
ALLOWED_VALUES = {"th": {"style": _ALIGN}, "td": {"style": _ALIGN}}
"""A table column's alignment is the only style a text may carry."""
URL_SCHEMES = {"http", "https", "mailto"}

_MARKDOWN = MarkdownIt("commonmark", {"html": False, "linkify": False, "typographer": False}
                       ).enable("table")


@lru_cache(maxsize=512)
def render_markdown(text: str) -> str:
    """Sanitised HTML of the Markdown ``text`` (cached: texts come from immutable versions)."""
    return nh3.clean(
        _MARKDOWN.render(text),
        tags=ALLOWED_TAGS,
        attributes=ALLOWED_ATTRIBUTES,
        tag_attribute_values=ALLOWED_VALUES,
        url_schemes=URL_SCHEMES,
        link_rel="noopener noreferrer",
        set_tag_attribute_values={"a": {"target": "_blank"}},
        strip_comments=True,
    )


def render_text(text: str, max_iterations: int, keys: str = "") -> str:
    """A configured text with its placeholders filled in, rendered and sanitised."""
    return render_markdown(fill_placeholders(text, max_iterations, keys))
