"""The participant's HTML pages, filled in on the server (Jinja2, autoescaped).

:func:`participant_page` is the app shell of ``/p/{token}`` with the study's language, title and
texts (rendered and sanitised by :mod:`server.participants.texts`), the translation table's
strings for the page's script, and each condition's text. :func:`message_page` is every page that
tells a participant why they cannot go on (unknown link, closed study), with the study's title and
its ``return_url`` when the study is known; it is also the join page that posts itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import lru_cache
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape
from markupsafe import Markup

from server.core.strings import EN
from server.core.studyconfig import StudyParams
from server.participants import camera
from server.participants.texts import render_text

PAGES_DIR = Path(__file__).resolve().parent.parent.parent / "web" / "participant"


@lru_cache(maxsize=1)
def _environment() -> Environment:
    return Environment(loader=FileSystemLoader(PAGES_DIR), autoescape=select_autoescape(["html"]),
                       undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)


def _translator(strings: Mapping[str, str]) -> Callable[[str], str]:
    """The templates' ``t(key)``: the string ``key`` of the translation table."""
    def t(key: str) -> str:
        return strings[key]  # a KeyError is a page bug: the table test finds it first

    return t


def _keys(params: StudyParams, condition: str) -> str:
    return " ".join(label.key.upper() for label in params.labels(condition))


def participant_page(params: StudyParams, title: str) -> str:
    """The participant page in the language and with the texts of ``params`` (the participant's
    configuration version), under the study's ``title``; with its ``[view] landing_inset``, the
    inset's script and style (``web/static/landing_inset.js``)."""
    config, n = params.config, params.max_iterations
    texts = config.texts
    rendered = {
        "consent": render_text(texts.consent, n),
        "instructions": render_text(texts.instructions, n),
        "break": render_text(texts.break_, n),
        "done": render_text(texts.done, n),
        "declined": render_text(texts.declined, n),
        "conditions": {c: Markup(render_text(texts.conditions.of(c), n, _keys(params, c)))
                       for c in params.conditions},
    }
    safe = {k: (Markup(v) if isinstance(v, str) else v) for k, v in rendered.items()}
    # For the page's scripts: the camera's designed shape (view_camera.js) and the study's [view].
    view = {"fov_degrees": camera.FOV_DEGREES, "design_aspect": camera.DESIGN_ASPECT,
            "landing_inset": config.view.landing_inset}
    return _environment().get_template("index.html").render(
        lang=config.language, title=title, texts=safe, strings=params.strings,
        t=_translator(params.strings), return_url=config.return_url, view=view,
        conditions=params.page_conditions())


JOIN_SCRIPT = "document.forms[0].submit()"
"""The join page's one inline script: the form posts itself (its content security policy allows
exactly this text by hash)."""


def message_page(heading_key: str | None, text_key: str | None, *, title: str | None = None,
                 params: StudyParams | None = None, form_action: str | None = None) -> str:
    """A page under the study's ``title`` with a heading (the string ``heading_key``, else the
    title), a text
    (string ``text_key``) and the study's ``return_url`` if it has one; or, for the join page
    (``form_action``), the form that posts itself."""
    strings = params.strings if params is not None else EN
    heading = strings[heading_key] if heading_key else title or strings["message.home_title"]
    return_url = params.config.return_url if params is not None and not form_action else None
    return _environment().get_template("message.html").render(
        lang=params.config.language if params is not None else "en",
        brand=title or strings["message.home_title"], heading=heading,
        text=strings[text_key] if text_key else "", t=_translator(strings),
        return_url=return_url, form_action=form_action, join_script=JOIN_SCRIPT)
