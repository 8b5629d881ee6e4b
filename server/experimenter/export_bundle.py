"""Every export file at once: the five tables of :mod:`.export`, ``questionnaire.csv``
(:mod:`.answers_export`) and the configuration version(s) the exported participants were run
under (``configs/<slug>-v<version>.toml``, the TOML text as stored; ``participants.csv``'s
``config_version`` names the file), read in one transaction so the files agree with each other.

``throwlab export`` writes them into a folder; the dashboard's "All files (zip)" download is the
same files in one zip (:func:`export_zip`). One rule for test participants in every file: left
out unless ``include_test``.
"""

from __future__ import annotations

import datetime as dt
import io
import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.models import Study, StudyConfigVersion
from server.experimenter.answers_export import ANSWERS_FILE, answers_csv_lines
from server.experimenter.export import TABLES, ExportResult, _write_atomic, iter_csv, study_id_for

CONFIG_FOLDER = "configs"
"""The folder (inside the export folder or zip) of the configuration versions."""

FILES = (*(f"{table}.csv" for table in TABLES), ANSWERS_FILE)
"""The CSV files of an export, in order."""


def config_versions(session: Session, study_id: int | None) -> list[tuple[str, str]]:
    """``(file name, TOML text)`` of every configuration version of the exported studies."""
    stmt = (select(Study.slug, StudyConfigVersion.version, StudyConfigVersion.toml)
            .join(StudyConfigVersion, StudyConfigVersion.study_id == Study.id)
            .order_by(Study.id, StudyConfigVersion.version))
    if study_id is not None:
        stmt = stmt.where(Study.id == study_id)
    return [(f"{CONFIG_FOLDER}/{slug}-v{version}.toml", toml)
            for slug, version, toml in session.execute(stmt)]


def _files(session: Session, study_id: int | None, include_test: bool,
           counters: dict[str, list[int]]) -> Iterator[tuple[str, Iterable[str]]]:
    for table in TABLES:
        counters[table] = []
        yield f"{table}.csv", iter_csv(session, table, study_id, counter=counters[table],
                                       include_test=include_test)
    lines = answers_csv_lines(session, study_id, include_test)
    counters[ANSWERS_FILE] = [len(lines) - 1]
    yield ANSWERS_FILE, lines
    for name, toml in config_versions(session, study_id):
        yield name, [toml]


def export_folder(session: Session, out_dir: Path, study_slug: str | None = None,
                  include_test: bool = False) -> list[ExportResult]:
    """Write every file into ``out_dir`` (created if missing; one study or all); the CSV files'
    data rows and each configuration file (rows: its number of lines). ``KeyError`` for an
    unknown study, before anything is created."""
    written: list[ExportResult] = []
    with session.begin():
        study_id = study_id_for(session, study_slug) if study_slug is not None else None
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / CONFIG_FOLDER).mkdir(exist_ok=True)
        counters: dict[str, list[int]] = {}
        for name, chunks in _files(session, study_id, include_test, counters):
            path = out_dir / name
            _write_atomic(path, chunks)
            key = name.removesuffix(".csv") if name.removesuffix(".csv") in TABLES else name
            rows = counters[key][0] if key in counters else path.read_text("utf-8").count("\n")
            written.append(ExportResult(key, path, rows))
    return written


def export_zip(session: Session, study_id: int | None, include_test: bool = False) -> bytes:
    """Every file of an export in one zip (deflated), the same bytes as :func:`export_folder`
    writes; the session's transaction is the caller's."""
    buf = io.BytesIO()
    stamp = dt.datetime.now(dt.UTC).timetuple()[:6]
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, chunks in _files(session, study_id, include_test, {}):
            info = zipfile.ZipInfo(name, date_time=stamp)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o600 << 16  # participants' data: readable by its owner only
            zf.writestr(info, "".join(chunks).encode("utf-8"))
    return buf.getvalue()


__all__ = ["CONFIG_FOLDER", "FILES", "config_versions", "export_folder", "export_zip"]
