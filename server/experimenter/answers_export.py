"""``questionnaire.csv``: one row per participant, one column per questionnaire item.

The items are the configured ``[[questionnaire]]`` items of the exported studies' configuration
versions, in order of first appearance (a study's items as its first version lists them, then
those later versions added), each a column ``q_<id>``: ``choice`` and ``text`` answers are text,
``scale`` answers int, ``number`` answers float (int if the item takes whole numbers). An empty
cell: not answered (or the item was not in the participant's version). The cells follow
``export.py``'s format (formula neutralising included); ``docs/data-dictionary.md`` describes the
file.

Test participants follow the rule of every other file: left out unless ``include_test`` (a
withdrawn test participant's stub too); their flags are ``participants.csv``'s columns (join on
``participant_id``).
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any, BinaryIO

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.models import Participant, Study, StudyConfigVersion
from server.core.studyconfig import study_params
from study.atomicfile import atomic_write_bytes

ANSWERS_FILE = "questionnaire.csv"
LEADING_COLUMNS = ("study_slug", "participant_id", "external_id")
"""The columns before the items' (as in the other files)."""

_ITEM_KINDS = {"choice": "text", "text": "text", "scale": "int", "number": "float"}


def item_columns(session: Session, study_id: int | None) -> list[tuple[str, str]]:
    """``(item id, cell kind)`` of every questionnaire item of the studies' configurations."""
    stmt = select(StudyConfigVersion.id, StudyConfigVersion.toml).order_by(
        StudyConfigVersion.study_id, StudyConfigVersion.version)
    if study_id is not None:
        stmt = stmt.where(StudyConfigVersion.study_id == study_id)
    columns: dict[str, str] = {}
    for config_id, toml in session.execute(stmt):
        for item in study_params(config_id, toml).questions:
            kind = "int" if item.kind == "number" and item.integer else _ITEM_KINDS[item.kind]
            columns.setdefault(item.id, kind)
    return list(columns.items())


def answers_csv_lines(session: Session, study_id: int | None = None,
                      include_test: bool = False) -> list[str]:
    """``questionnaire.csv`` as CSV lines (header first), all studies or one; test participants
    only with ``include_test``."""
    from server.experimenter.export import format_cell

    items = item_columns(session, study_id)
    stmt = select(Study.slug, Participant.id, Participant.external_id, Participant.questionnaire
                  ).join(Participant, Participant.study_id == Study.id).order_by(Study.id,
                                                                                 Participant.id)
    if study_id is not None:
        stmt = stmt.where(Study.id == study_id)
    if not include_test:
        stmt = stmt.where(Participant.is_test.is_(False))

    def line(cells: list[str]) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\r\n").writerow(cells)
        return buf.getvalue()

    lines = [line([*LEADING_COLUMNS, *(f"q_{item}" for item, _ in items)])]
    for slug, participant_id, external_id, answers in session.execute(stmt):
        given: dict[str, Any] = answers or {}
        lines.append(line([format_cell("text", slug), format_cell("int", participant_id),
                           format_cell("text", external_id),
                           *(format_cell(kind, given.get(item)) for item, kind in items)]))
    return lines


def export_answers(session: Session, out_dir: Path, study_slug: str | None = None,
                   include_test: bool = False) -> int:
    """Write ``questionnaire.csv`` into ``out_dir`` (one study or all; test participants only
    with ``include_test``) like the other files; returns its number of data rows."""
    from server.experimenter.export import study_id_for

    with session.begin():
        study_id = study_id_for(session, study_slug) if study_slug is not None else None
        lines = answers_csv_lines(session, study_id, include_test)

    def write(fh: BinaryIO) -> None:
        os.fchmod(fh.fileno(), 0o600)  # participants' data: readable by its owner only
        fh.write("".join(lines).encode("utf-8"))

    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out_dir / ANSWERS_FILE, write)
    return len(lines) - 1
