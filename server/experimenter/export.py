"""CSV export of a study's data: ``participants.csv``, ``runs.csv``, ``throws.csv`` (the throws
shown and rated), ``proposals.csv`` (the proposals rejected before one was shown), ``events.csv``
(``throwlab export`` adds ``questionnaire.csv``, one column per item: :mod:`.answers_export`).

Used by ``throwlab export --out DIR`` and by the dashboard's download buttons; both write the
same bytes. Every column is described in ``docs/data-dictionary.md`` (a test checks that the
dictionary names exactly the columns below, in order).

Format
    UTF-8 without a byte-order mark, RFC 4180 (comma separated, ``"``-quoted when needed, CRLF
    line ends), a header row, columns always in the order of :data:`TABLES`. Rows are ordered by
    study, then participant, run, iteration and attempt (or event id).

Cells
    - ``int`` and ``float`` columns are written as numbers: integers in decimal, floats with
      Python's shortest round-trip repr (``-0.123``, ``1e-07``), so reading them back gives the
      stored value exactly. A negative number is left as it is: it is a number to a spreadsheet,
      not a formula, and prefixing it would turn it into text.
    - ``bool``: ``1`` or ``0``.
    - ``datetime``: ISO 8601 in UTC with the offset, ``2025-05-01T09:30:12.123456+00:00``.
    - ``text`` and ``json`` (the JSON text as stored) are text. A text cell that begins with
      ``=``, ``+``, ``-``, ``@``, a tab, a carriage return or an apostrophe gets one leading
      apostrophe ``'``, so a spreadsheet shows it as text and never runs it as a formula (OWASP's
      "CSV injection" advice). To recover the stored text, drop one leading apostrophe from a text
      cell that has one (:func:`unneutralise`).
    - Missing values (SQL NULL) are empty cells.

Not exported: participant tokens. A token is a credential that opens a participant's session
(and their recordings), not data; a shared export must not let its readers act as participants.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from sqlalchemy import ColumnElement, Text, case, cast, literal, null, select
from sqlalchemy.orm import Session

from server.core.models import (
    SHOWN_KINDS,
    Event,
    Participant,
    RobotThrow,
    Run,
    Study,
    StudyConfigVersion,
    Throw,
)
from study.atomicfile import atomic_write_bytes

FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r", "'")
"""A text cell starting with one of these gets a leading apostrophe (the last one keeps the rule
reversible: a stored text that starts with an apostrophe gets a second one)."""

KINDS = ("int", "float", "bool", "text", "json", "datetime")


@dataclass(frozen=True)
class Column:
    """One CSV column: its name, its kind (see :data:`KINDS`) and the SQL expression it reads."""

    name: str
    kind: str
    expr: Any


def neutralise(text: str) -> str:
    """Text safe to open in a spreadsheet: a leading ``'`` if it could start a formula."""
    return "'" + text if text.startswith(FORMULA_PREFIXES) else text


def unneutralise(cell: str) -> str:
    """The stored text of a text cell (inverse of :func:`neutralise`)."""
    return cell[1:] if cell.startswith("'") else cell


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=True)


def _format_json(value: Any) -> str:
    if isinstance(value, str):  # JSON text as stored (see ``_raw``); JSON null is no value
        return "" if value == "null" else neutralise(value)
    return neutralise(_json(value))


_FORMATTERS: dict[str, Any] = {
    "int": lambda v: str(int(v)),
    "float": lambda v: repr(float(v)),
    "bool": lambda v: "1" if v else "0",
    "datetime": lambda v: v.astimezone(dt.UTC).isoformat(),
    "json": _format_json,
    "text": lambda v: neutralise(str(v)),
}


def format_cell(kind: str, value: Any) -> str:
    """The CSV text of one value of a column of ``kind``.

    ``json`` takes a Python value (written as compact JSON, keys sorted) or JSON text as the
    database stores it (written as it is).
    """
    if value is None:
        return ""
    try:
        fmt = _FORMATTERS[kind]
    except KeyError:
        raise ValueError(f"unknown column kind {kind!r}") from None
    return str(fmt(value))


def parse_cell(kind: str, cell: str) -> Any:
    """The value of a CSV cell of a column of ``kind`` (inverse of :func:`format_cell`)."""
    if cell == "":
        return None
    if kind == "int":
        return int(cell)
    if kind == "float":
        return float(cell)
    if kind == "bool":
        return cell == "1"
    if kind == "datetime":
        return dt.datetime.fromisoformat(cell)
    if kind == "json":
        return json.loads(unneutralise(cell))
    return unneutralise(cell)


# ------------------------------------------------------------------------------ the tables
# Each column reads one SQL expression; a table's rows are one SELECT of its columns (no ORM
# objects: an export of tens of thousands of throws stays fast).

S, P, R, T, E, C, RT = Study, Participant, Run, Throw, Event, StudyConfigVersion, RobotThrow

TARGET_RADIUS = literal("target_radius")
"""Stands for the hit radius of the participant's configuration version: a value of the TOML
text, put into the query as a CASE over the configuration ids when it is run."""


def _raw(column: Any) -> Any:
    """A JSON column read as the JSON text it is stored as (no decoding and re-encoding)."""
    return cast(column, Text)


FLAG_COLUMNS: tuple[Column, ...] = (
    Column("test", "bool", P.is_test),
    Column("excluded", "bool", P.excluded_at.is_not(None)),
    Column("exclusion_reason", "text", P.exclusion_reason),
    Column("dropped", "bool", P.dropped_at.is_not(None)),
    Column("withdrawn", "bool", P.withdrawn_at.is_not(None)),
)
"""The experimenter's flags of a participant (:mod:`server.experimenter.participants`): the
last columns of ``participants.csv``; ``runs.csv`` and ``throws.csv`` end with them too (without
the reason), so an analysis can filter any file on its own."""

ROW_FLAG_COLUMNS = tuple(c for c in FLAG_COLUMNS if c.name != "exclusion_reason")

PARTICIPANT_COLUMNS: tuple[Column, ...] = (
    Column("study_id", "int", S.id),
    Column("study_slug", "text", S.slug),
    Column("participant_id", "int", P.id),
    Column("seq", "int", P.seq),
    Column("external_id", "text", P.external_id),
    Column("config_version", "int", C.version),
    Column("condition_order", "text", P.order_key),  # the order joined by commas
    Column("target_index", "int", P.target_index),
    Column("phase", "text", P.phase),
    Column("current_run", "int", P.current_run),
    Column("created_at", "datetime", P.created_at),
    Column("consent_at", "datetime", P.consent_at),
    Column("completed_at", "datetime", P.completed_at),
    Column("completion_code", "text", P.completion_code),
    Column("last_activity_at", "datetime", P.last_activity_at),
    Column("questionnaire", "json", _raw(P.questionnaire)),
    Column("external_ids", "json", _raw(P.external_ids)),
    Column("user_agent", "text", P.user_agent),
    Column("viewport_width", "int", P.viewport_width),
    Column("viewport_height", "int", P.viewport_height),
    Column("device_pixel_ratio", "float", P.device_pixel_ratio),
    Column("webgl_renderer", "text", P.webgl_renderer),
    *FLAG_COLUMNS,
)

RUN_KEY_COLUMNS: tuple[Column, ...] = (
    Column("study_slug", "text", S.slug),
    Column("participant_id", "int", P.id),
    Column("external_id", "text", P.external_id),
    Column("run_id", "int", R.id),
    Column("condition_index", "int", R.condition_index),
    Column("condition", "text", R.condition),
)
"""Which participant's which run a row belongs to: the first columns of ``runs.csv``,
``throws.csv`` and ``proposals.csv``."""

ATTEMPT_COLUMNS: tuple[Column, ...] = (
    Column("throw_id", "int", T.id),
    Column("iteration", "int", T.iteration),
    Column("attempt", "int", T.attempt),
    Column("kind", "text", T.kind),
    Column("feasible", "bool", T.feasible),
    Column("violation", "text", T.violation),
    Column("landing_x", "float", T.landing_x),
    Column("landing_y", "float", T.landing_y),
    Column("signed_error", "float", T.signed_error),
    Column("lateral_error", "float", T.lateral_error),
    Column("distance", "float", T.distance),
    Column("flight_time", "float", T.flight_time),
)
"""One attempt of an iteration and its simulated outcome: in ``throws.csv`` (the attempt shown)
and ``proposals.csv`` (the attempts rejected before it)."""

ATTEMPT_DATA_COLUMNS: tuple[Column, ...] = (
    Column("timings", "json", _raw(T.timings)),
    Column("theta", "json", _raw(T.theta)),
)
"""The engine's timings and the attempt's parameters θ, in both throw tables too."""

RUN_COLUMNS: tuple[Column, ...] = (
    *RUN_KEY_COLUMNS,
    Column("target_index", "int", R.target_index),
    Column("target_x", "float", R.target_x),
    Column("target_y", "float", R.target_y),
    Column("seed", "int", R.seed),
    Column("learner", "text", R.learner),
    Column("max_iterations", "int", R.max_iterations),
    Column("status", "text", R.status),
    Column("end_reason", "text", R.end_reason),
    Column("iterations", "int", R.iterations),
    Column("first_success_iteration", "int", R.first_success_iteration),
    Column("current_throw_id", "int", R.current_throw_id),
    Column("version", "int", R.version),
    Column("started_at", "datetime", R.started_at),
    Column("finished_at", "datetime", R.finished_at),
    Column("learner_state", "text", R.learner_state),
    *ROW_FLAG_COLUMNS,
)

THROW_COLUMNS: tuple[Column, ...] = (
    *RUN_KEY_COLUMNS,
    Column("target_x", "float", R.target_x),
    Column("target_y", "float", R.target_y),
    *ATTEMPT_COLUMNS,
    Column("mean_landing_x", "float", T.mean_landing_x),
    Column("mean_landing_y", "float", T.mean_landing_y),
    Column("mean_distance", "float", T.mean_distance),
    Column("label", "text", T.label),
    Column("reward", "float", T.reward),
    Column("created_at", "datetime", T.created_at),
    Column("shown_at", "datetime", T.shown_at),
    Column("replays", "int", T.replays),
    Column("rated_at", "datetime", T.rated_at),
    Column("response_time_ms", "float", T.response_time_ms),
    Column("server_response_ms", "float", T.server_response_ms),
    Column("recording_path", "text", T.recording_path),
    Column("recording_bytes", "int", T.recording_bytes),
    *ATTEMPT_DATA_COLUMNS,
    Column("target_radius", "float", TARGET_RADIUS),
    Column("hit", "bool", TARGET_RADIUS),  # distance <= target_radius, made in _select
    # executor = "external" only (empty otherwise): the robot bridge's side of the throw
    Column("robot_status", "text", RT.status),
    Column("robot_handed_out", "int", RT.handed_out),
    Column("robot_executed_at", "datetime", RT.executed_at),
    Column("measured_landing_x", "float", RT.measured_landing_x),
    Column("measured_landing_y", "float", RT.measured_landing_y),
    Column("robot_abort_reason", "text", RT.abort_reason),
    *ROW_FLAG_COLUMNS,
)

PROPOSAL_COLUMNS: tuple[Column, ...] = (
    *RUN_KEY_COLUMNS,
    *ATTEMPT_COLUMNS,
    Column("created_at", "datetime", T.created_at),
    *ATTEMPT_DATA_COLUMNS,
    *ROW_FLAG_COLUMNS,
)

EVENT_COLUMNS: tuple[Column, ...] = (
    Column("study_slug", "text", S.slug),
    Column("participant_id", "int", P.id),
    Column("external_id", "text", P.external_id),
    Column("event_id", "int", E.id),
    Column("server_time", "datetime", E.server_time),
    Column("kind", "text", E.kind),
    Column("run_id", "int", E.run_id),
    Column("throw_id", "int", E.throw_id),
    Column("data", "json", _raw(E.data)),
)

TABLES: dict[str, tuple[Column, ...]] = {
    "participants": PARTICIPANT_COLUMNS,
    "runs": RUN_COLUMNS,
    "throws": THROW_COLUMNS,
    "proposals": PROPOSAL_COLUMNS,
    "events": EVENT_COLUMNS,
}
"""The exported files (``<name>.csv``) and their columns, in order."""


def target_radius(session: Session) -> ColumnElement[Any]:
    """The hit radius (m) of each participant's configuration version, as an SQL expression."""
    from server.core.studyconfig import study_params

    radii = {cid: float(study_params(cid, text).target_radius)
             for cid, text in session.execute(select(C.id, C.toml))}
    if not radii:
        return null()
    return case(radii, value=P.config_id)


def _select(table: str, radius: ColumnElement[Any]) -> list[Any]:
    exprs = []
    for c in TABLES[table]:
        if c.expr is TARGET_RADIUS:
            exprs.append(radius if c.name == "target_radius" else T.distance <= radius)
        else:
            exprs.append(c.expr)
    return exprs


def _query(table: str, study_id: int | None, include_test: bool = False,
           radius: ColumnElement[Any] | None = None) -> Any:
    """The SELECT of ``table``'s columns, joined and ordered (one study or all; test
    participants only with ``include_test``); ``radius`` from :func:`target_radius`."""
    if table not in TABLES:
        raise KeyError(f"unknown table {table!r}; tables: {', '.join(TABLES)}")
    exprs = _select(table, radius if radius is not None else null())
    stmt = select(*exprs).select_from(S).join(P, P.study_id == S.id)
    if table == "participants":
        stmt = stmt.join(C, C.id == P.config_id).order_by(S.id, P.id)
    elif table == "runs":
        stmt = stmt.join(R, R.participant_id == P.id).order_by(S.id, P.id, R.condition_index)
    elif table in ("throws", "proposals"):
        stmt = stmt.join(R, R.participant_id == P.id).join(T, T.run_id == R.id)
        if table == "throws":
            stmt = stmt.outerjoin(RT, RT.throw_id == T.id)
        stmt = stmt.order_by(
            S.id, P.id, R.condition_index, T.iteration, T.attempt, T.id)
        stmt = (stmt.where(T.kind.in_(SHOWN_KINDS), T.rated_at.is_not(None))
                if table == "throws" else stmt.where(T.kind.not_in(SHOWN_KINDS)))
    else:
        stmt = stmt.join(E, E.participant_id == P.id).order_by(S.id, P.id, E.id)
    if not include_test:
        stmt = stmt.where(P.is_test.is_(False))
    return stmt if study_id is None else stmt.where(S.id == study_id)


def _rows(session: Session, table: str, study_id: int | None, include_test: bool
          ) -> Iterator[Sequence[Any]]:
    radius = target_radius(session) if table == "throws" else None
    result = session.execute(_query(table, study_id, include_test, radius)
                             .execution_options(yield_per=1000))
    yield from result


def _csv_line(cells: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\r\n").writerow(cells)
    return buf.getvalue()


def header(table: str) -> list[str]:
    """The column names of ``table``, in order."""
    return [c.name for c in TABLES[table]]


def iter_csv(session: Session, table: str, study_id: int | None = None,
             chunk_rows: int = 200, counter: list[int] | None = None,
             include_test: bool = False) -> Iterator[str]:
    """``<table>.csv`` as text chunks (header first), all studies or one study; test
    participants only with ``include_test``.

    ``counter`` (if given) gets the number of data rows appended once the last chunk is out.
    """
    columns = TABLES[table]
    yield _csv_line([c.name for c in columns])
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\r\n")
    n = 0
    fmts = [_FORMATTERS[c.kind] for c in columns]
    for row in _rows(session, table, study_id, include_test):
        writer.writerow(["" if v is None else f(v) for f, v in zip(fmts, row, strict=True)])
        n += 1
        if n % chunk_rows == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    if buf.tell():
        yield buf.getvalue()
    if counter is not None:
        counter.append(n)


def csv_text(session: Session, table: str, study_id: int | None = None,
             include_test: bool = False) -> str:
    """``<table>.csv`` as one string."""
    return "".join(iter_csv(session, table, study_id, include_test=include_test))


def _write_atomic(path: Path, chunks: Iterable[str]) -> None:
    """Write text chunks (UTF-8) to ``path`` atomically; readable by its owner only (the files
    hold the participants' data)."""

    def write(fh: BinaryIO) -> None:
        os.fchmod(fh.fileno(), 0o600)
        for chunk in chunks:
            fh.write(chunk.encode("utf-8"))

    atomic_write_bytes(path, write)


@dataclass(frozen=True)
class ExportResult:
    """One written file and its number of data rows."""

    table: str
    path: Path
    rows: int


def study_id_for(session: Session, slug: str) -> int:
    """The id of study ``slug``; ``KeyError`` naming the known studies if there is none."""
    study_id = session.scalar(select(Study.id).where(Study.slug == slug))
    if study_id is None:
        known = session.scalars(select(Study.slug).order_by(Study.slug)).all()
        raise KeyError(f"no study '{slug}'; studies: {', '.join(known) or '(none)'}")
    return study_id


def export_all(session: Session, out_dir: Path, study_slug: str | None = None,
               include_test: bool = False) -> list[ExportResult]:
    """Write the CSV files into ``out_dir`` (created if missing); one study or all; test
    participants only with ``include_test``.

    Everything is read in one transaction, so the files agree with each other.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    with session.begin():
        study_id = study_id_for(session, study_slug) if study_slug is not None else None
        results = []
        for table in TABLES:
            path = out_dir / f"{table}.csv"
            counter: list[int] = []
            _write_atomic(path, iter_csv(session, table, study_id, counter=counter,
                                         include_test=include_test))
            results.append(ExportResult(table, path, counter[0]))
    return results


__all__ = [
    "TABLES",
    "Column",
    "ExportResult",
    "csv_text",
    "export_all",
    "format_cell",
    "header",
    "iter_csv",
    "neutralise",
    "parse_cell",
    "study_id_for",
    "unneutralise",
]
