"""The translation table (server/core/strings.py) holds every participant-facing string.

The test reads the participant page and message templates, the page's script and the modules
that answer participants with HTML, and fails on a participant-facing string written there
instead of in the table; it also checks that every key they use exists and every key is used.
"""

from __future__ import annotations

import ast
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from server.core.strings import EN, TABLE, fill, strings_for
from server.core.studyconfig import check_config, study_params
from server.participants.pages import participant_page
from study.conditions import CONDITIONS
from study.config import ConfigError

ROOT = Path(__file__).resolve().parents[3]
TEMPLATES = [ROOT / "web" / "participant" / name for name in ("index.html", "message.html")]
PAGE_SCRIPTS = sorted((ROOT / "web" / "static").glob("participant*.js"))
"""The participant page's script: participant.js and its modules (participant.*.js)."""
VIEW_SCRIPTS = [ROOT / "web" / "static" / name
                for name in ("landing_inset.js", "view_camera.js", "viewer_feed.js")]
"""The 3D view's helpers: the camera's field of view, the landing inset, the recording player."""
SCRIPTS = PAGE_SCRIPTS + VIEW_SCRIPTS
PAGE_MODULES = [ROOT / "server" / "api" / "pages.py", ROOT / "server" / "participants" / "pages.py"]

JINJA = re.compile(r"\{\{.*?\}\}|\{%.*?%\}|\{#.*?#\}", re.S)
WORDS = re.compile(r"[A-Za-z]{2,}")
TEXT_ATTRIBUTES = {"title", "aria-label", "alt", "placeholder", "value", "label"}
SCRIPT_TECHNICAL = {
    # CSS the script puts into the 3D view's frame, headers, DOM names, keys sent to the
    # viewer: never shown
    "Content-Type", "Space", "Home", "INPUT", "TEXTAREA",
}
"""String literals of the script that look like words but are not shown to anyone."""


class _Text(HTMLParser):
    """Collects the text and the text attributes of a template (its Jinja parts removed)."""

    def __init__(self) -> None:
        super().__init__()
        self.found: list[str] = []
        self.stack: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.stack.append(tag)
        for name, value in attrs:
            if name in TEXT_ATTRIBUTES and value and WORDS.search(value):
                self.found.append(f"<{tag} {name}={value!r}>")

    def handle_endtag(self, tag: str) -> None:
        while self.stack and self.stack.pop() != tag:
            pass

    def handle_data(self, data: str) -> None:
        inside = self.stack[-1] if self.stack else ""
        if inside in ("script", "style") or (inside == "kbd" and len(data.strip()) == 1):
            return  # a key cap (R) is a key, not a word
        if re.search(r"[^\W\d_]", data):
            self.found.append(data.strip())


@pytest.mark.parametrize("template", TEMPLATES, ids=lambda p: p.name)
def test_templates_write_no_words_of_their_own(template: Path) -> None:
    parser = _Text()
    parser.feed(JINJA.sub("", template.read_text("utf-8")))
    assert parser.found == [], f"{template.name}: words outside the table: {parser.found}"


def _script_literals(source: str) -> list[str]:
    """The string literals of a script (comments removed; ``${…}`` parts of templates too),
    except class names (``className = "…"``) and the ``"use strict"`` directive."""
    source = re.sub(r"(?m)(^|\s)//.*$", "", source)  # line comments (after code too)
    source = re.sub(r"/\*.*?\*/", "", source, flags=re.S)
    pattern = r'"((?:[^"\\\n]|\\.)*)"|\'((?:[^\'\\\n]|\\.)*)\'|`((?:[^`\\]|\\.)*)`'
    out = []
    for match in re.finditer(pattern, source):
        before = source[max(0, match.start() - 14):match.start()]
        text = next((x for x in match.groups() if x), "")
        if before.rstrip().endswith("className =") or text == "use strict":
            continue
        out.append(re.sub(r"\$\{[^}]*\}", "", text))
    return out


def _looks_shown(literal: str) -> bool:
    """A sentence (two words with a space) or a capitalised word, outside CSS and selectors."""
    if literal in SCRIPT_TECHNICAL or "{" in literal and ":" in literal:  # CSS rules
        return False
    if re.search(r"[\[\]=#>]|^\.|^/", literal):  # selectors and paths
        return False
    sentence = re.search(r"[A-Za-z]{2,}[,.]? [A-Za-z]{2,}", literal)
    return bool(sentence or re.fullmatch(r"[A-Z][a-z]+[.!…]*", literal))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_the_script_writes_no_words_of_its_own(script: Path) -> None:
    shown = [lit for lit in _script_literals(script.read_text("utf-8")) if _looks_shown(lit)]
    assert shown == [], f"{script.name}: strings outside the table: {shown}"


def test_the_script_modules_are_all_checked() -> None:
    names = {p.name for p in PAGE_SCRIPTS}
    assert {"participant.js", "participant.viewer.js"} <= names
    page = TEMPLATES[0].read_text("utf-8")
    assert sorted(re.findall(r'src="/static/(participant[^"]*\.js)"', page)) == sorted(names)


def test_the_checks_would_catch_a_string_written_in_the_page() -> None:
    assert _looks_shown("Rate this throw.") and _looks_shown("Copied")
    assert not _looks_shown("rating.rate") and not _looks_shown("Content-Type")
    parser = _Text()
    parser.feed(JINJA.sub("", '<p>{{ t("done.copy") }}</p><button title="Replay">Send</button>'
                              "<kbd>R</kbd>"))
    assert parser.found == ["<button title='Replay'>", "Send"]


@pytest.mark.parametrize("module", PAGE_MODULES, ids=lambda p: p.parent.name + "/" + p.name)
def test_page_modules_write_no_words_of_their_own(module: Path) -> None:
    tree = ast.parse(module.read_text("utf-8"))
    docstrings = {id(node.value) for node in ast.walk(tree)  # also an attribute's docstring
                  if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)}
    words = [node.value for node in ast.walk(tree)
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and id(node) not in docstrings and re.search(r"[A-Za-z]{2,} [A-Za-z]{2,}", node.value)
             and not node.value.startswith(("script-src", "no-"))]
    assert words == [], f"{module.name}: strings outside the table: {words}"


def _used_keys() -> set[str]:
    used: set[str] = set()
    for template in TEMPLATES:
        used |= set(re.findall(r"""t\(["']([a-z_]+\.[a-z_]+)["']\)""",
                               template.read_text("utf-8")))
    for script in SCRIPTS:
        used |= set(re.findall(r'"([a-z_]+\.[a-z_0-9]+)"', script.read_text("utf-8")))
    for module in PAGE_MODULES:
        used |= set(re.findall(r'"((?:message|join)\.(?!html")[a-z_]+)"',
                               module.read_text("utf-8")))
    # the rating labels' texts and spoken names: the strings the conditions' registry names
    used |= {key for spec in CONDITIONS.values()
             for key in (*spec.text_keys.values(), *spec.spoken_keys.values())}
    return used


def test_every_key_used_is_in_the_table_and_every_key_is_used() -> None:
    used = _used_keys()
    assert sorted(used - set(EN)) == [], "keys used but missing from the table"
    assert sorted(set(EN) - used) == [], "keys in the table that nothing uses"
    for language, table in TABLE.items():
        assert set(table) <= set(EN), language


def test_language_and_overrides_reach_the_page() -> None:
    toml = ('language = "de"\n[strings]\n"consent.agree" = "Ich stimme zu"\n'
            '"label.hit" = "Treffer"\n')
    params = study_params(9001, toml)
    page = participant_page(params, "Wurf-Studie")
    assert '<html lang="de">' in page and "Ich stimme zu" in page
    assert "I agree, start the study" not in page
    assert [lab.text for lab in params.labels("signed")][2] == "Treffer"
    assert strings_for("de")["consent.decline"] == EN["consent.decline"]  # English fallback
    assert fill(EN["progress.part_throw"], part=1, parts=2, iteration=3, max=60) == \
        "Part 1 of 2 · Throw 3 of 60"


def test_every_step_has_one_level_one_heading() -> None:
    """The throw page and the loading step have a visually hidden one; a study text brings its
    own (the default texts do), and one without gets a visually hidden one naming the step."""
    def h1s(page: str, phase: str) -> list[str]:
        section = re.search(rf'<section [^>]*data-phase="{phase}".*?</section>', page, re.S)
        assert section is not None, phase
        return re.findall(r"<h1[^>]*>.*?</h1>", section.group(0), re.S)

    default = participant_page(study_params(9002, ""), "Throwing")
    plain = participant_page(study_params(9003, (
        '[texts]\nconsent = "Please read this."\ninstructions = "## Rules\\n\\nWatch."\n'
        'break = "Have a rest."\ndone = "Bye."\ndeclined = "OK."\n')), "Throwing")
    for phase, own, fallback in (
            ("consent", "Welcome", "consent.heading"),
            ("instructions", "How it works", "instructions.heading"),
            ("break", "Part one is done", "break.heading"),
            ("done", "Thank you!", "done.heading"),
            ("declined", "Thank you", "declined.heading")):
        assert h1s(default, phase) == [f"<h1>{own}</h1>"], phase
        assert h1s(plain, phase) == [f'<h1 class="visually-hidden">{EN[fallback]}</h1>'], phase
    for page in (default, plain):
        assert h1s(page, "rating") == [
            f'<h1 class="visually-hidden">{EN["rating.heading"]}</h1>'.replace("'", "&#39;")]
        assert h1s(page, "loading") == ['<h1 class="visually-hidden">Throwing</h1>']
        assert len(h1s(page, "error")) == len(h1s(page, "questionnaire")) == 1


def test_an_unknown_string_key_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"strings\.consent\.agre: unknown string"):
        check_config('[strings]\n"consent.agre" = "Ja"\n')
