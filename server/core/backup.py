"""Backups of a ThrowLab data directory while the server runs: the SQLite database and the 3D
recordings in one ``.tar.gz`` (``throwlab backup``), and their restore into a fresh data
directory (``throwlab restore``).

Consistency. The database is copied with SQLite's online backup API
(:meth:`sqlite3.Connection.backup`) in one step: a snapshot of one moment, taken without stopping
the server (in WAL mode readers do not block the writers, nor they it). The recordings are copied
*after* it: a throw's recording is written before the transaction that stores the throw commits,
and never changed, so every recording the copied database names is on disk by then. Files of
throws made during the copy come along too; they do no harm (nothing names them).

PostgreSQL. The database is not ours to copy: back it up with ``pg_dump`` (the README's
"Backups" section gives the command) and keep the recordings with ``throwlab backup
--recordings-only``.
"""

from __future__ import annotations

import copy
import datetime as dt
import gzip
import io
import json
import os
import shutil
import sqlite3
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.engine import make_url

DATABASE_MEMBER = "throwlab.sqlite3"
RECORDINGS_MEMBER = "recordings"
MANIFEST_MEMBER = "manifest.json"
FORMAT = 1


class BackupError(RuntimeError):
    """A backup or restore that cannot be done, with the reason."""


@dataclass(frozen=True)
class BackupResult:
    """What a backup holds."""

    path: Path
    database: bool
    recordings: int
    bytes: int


def sqlite_path(database_url: str) -> Path | None:
    """The file of an SQLite URL; None for any other database."""
    url = make_url(database_url)
    if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
        return None
    return Path(url.database)


def _copy_database(source: Path, target: Path) -> None:
    if not source.is_file():
        raise BackupError(f"no database at {source}")
    src = sqlite3.connect(source, timeout=30)  # only read (backup reads the source)
    dst = sqlite3.connect(target)
    try:
        src.backup(dst)  # all pages in one step: one consistent snapshot
        check = dst.execute("PRAGMA integrity_check").fetchone()[0]
        if check != "ok":
            raise BackupError(f"the copied database fails its integrity check: {check}")
        dst.execute("PRAGMA journal_mode=DELETE")  # one self-contained file, no -wal beside it
    finally:
        dst.close()
        src.close()


def backup(database_url: str, recordings_dir: Path, out: Path, *,
           recordings_only: bool = False) -> BackupResult:
    """Write the database (SQLite) and the recordings into ``out`` (a ``.tar.gz``), atomically."""
    db = sqlite_path(database_url)
    if db is None and not recordings_only:
        raise BackupError("the database is not SQLite: back it up with pg_dump (README, "
                          "'Backups') and the recordings with --recordings-only")
    out = out.expanduser().resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    n_files = 0
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".backup-") as tmp:
        work = Path(tmp)
        if db is not None and not recordings_only:
            _copy_database(db, work / DATABASE_MEMBER)
        partial = work / "backup.tar.gz"
        with tarfile.open(partial, "w:gz") as tar:
            if (work / DATABASE_MEMBER).exists():
                tar.add(work / DATABASE_MEMBER, arcname=DATABASE_MEMBER)
            if recordings_dir.is_dir():
                for path in sorted(recordings_dir.rglob("*")):
                    if path.is_file() and not path.name.startswith("."):
                        try:
                            tar.add(path, arcname=f"{RECORDINGS_MEMBER}/"
                                    f"{path.relative_to(recordings_dir).as_posix()}")
                        except FileNotFoundError:  # withdrawn meanwhile: not backed up
                            continue
                        n_files += 1
            manifest = json.dumps({
                "format": FORMAT, "made_at": dt.datetime.now(dt.UTC).isoformat(),
                "database": (work / DATABASE_MEMBER).exists(), "recordings": n_files,
            }, indent=2).encode()
            info = tarfile.TarInfo(MANIFEST_MEMBER)
            info.size = len(manifest)
            tar.addfile(info, io.BytesIO(manifest))
        os.chmod(partial, 0o600)  # participants' data
        os.replace(partial, out)
    return BackupResult(out, db is not None and not recordings_only, n_files, out.stat().st_size)


def restore(archive: Path, data_dir: Path) -> BackupResult:
    """Unpack a backup into ``data_dir``, which must not hold a database yet (a directory made
    here is removed again if the restore fails)."""
    data_dir = data_dir.expanduser().resolve()
    existed = data_dir.exists()
    try:
        return _restore(archive, data_dir)
    except BaseException:
        if not existed and data_dir.exists():
            shutil.rmtree(data_dir)
        raise


def _unpack(tar: tarfile.TarFile, archive: Path, data_dir: Path) -> int:
    """Extract the database and the recordings; how many recordings."""
    if MANIFEST_MEMBER not in tar.getnames():
        raise BackupError(f"{archive}: not a ThrowLab backup (no {MANIFEST_MEMBER})")
    data_dir.mkdir(parents=True, exist_ok=True)
    n_files = 0
    for member in tar.getmembers():
        if member.name == MANIFEST_MEMBER:
            continue
        if member.name != DATABASE_MEMBER and not member.name.startswith(
                f"{RECORDINGS_MEMBER}/"):
            raise BackupError(f"{archive}: unexpected member {member.name!r}")
        if hasattr(tarfile, "data_filter"):
            tar.extract(member, data_dir, filter="data")  # no paths outside data_dir
        else:  # Python before 3.11.4 (Debian 12's 3.11.2): the same refusals, done here
            tar.extract(_data_member(member, data_dir, archive), data_dir)
        n_files += member.name != DATABASE_MEMBER
    return n_files


def _data_member(member: tarfile.TarInfo, dest: Path, archive: Path) -> tarfile.TarInfo:
    """``member`` as tarfile's ``"data"`` extraction filter (Python 3.11.4+) lets it through, for
    the Pythons without one: refused are absolute paths, paths that leave ``dest`` (``..``, or
    through a link already extracted), links that point outside it or are absolute, and device
    files and FIFOs; the mode loses its set-id and group/other write bits (a file keeps owner
    read/write), and the files belong to the restoring user."""
    def refuse(why: str) -> BackupError:
        return BackupError(f"{archive}: not a ThrowLab backup ({member.name!r} {why})")

    root = os.path.realpath(dest)

    def inside(path: str) -> bool:
        return os.path.commonpath([os.path.realpath(path), root]) == root

    name = member.name.lstrip("/" + os.sep)  # as the filter does; the name check refused it
    if os.path.isabs(name):
        raise refuse("is an absolute path")
    if not inside(os.path.join(root, name)):
        raise refuse("would be extracted outside the data directory")
    if member.islnk() or member.issym():
        if os.path.isabs(member.linkname):
            raise refuse("is a link to an absolute path")
        base = os.path.join(root, os.path.dirname(name)) if member.issym() else root
        if not inside(os.path.join(base, member.linkname)):
            raise refuse("links outside the data directory")
    elif not (member.isreg() or member.isdir()):
        raise refuse("is a special file (device or FIFO)")
    safe = copy.copy(member)
    safe.name = name
    mode = member.mode & 0o755
    if member.isreg() or member.islnk():
        if not mode & 0o100:
            mode &= ~0o111
        mode |= 0o600
    elif member.isdir():
        mode |= 0o700  # the filter leaves a directory's mode alone; here it stays usable
    safe.mode = mode
    safe.uid, safe.gid, safe.uname, safe.gname = os.getuid(), os.getgid(), "", ""
    return safe


def _restore(archive: Path, data_dir: Path) -> BackupResult:
    target_db = data_dir / DATABASE_MEMBER
    if target_db.exists():
        raise BackupError(f"{target_db} exists: restore into a fresh data directory (nothing is "
                          "overwritten)")
    try:
        with tarfile.open(archive, "r:gz") as tar:
            n_files = _unpack(tar, archive, data_dir)
    except (tarfile.TarError, gzip.BadGzipFile, EOFError) as exc:
        raise BackupError(f"{archive}: not a ThrowLab backup ({exc})") from None
    if target_db.exists():
        conn = sqlite3.connect(target_db)
        try:
            check = conn.execute("PRAGMA integrity_check").fetchone()[0]
        finally:
            conn.close()
        if check != "ok":
            raise BackupError(f"the restored database fails its integrity check: {check}")
    return BackupResult(data_dir, target_db.exists(), n_files,
                        sum(f.stat().st_size for f in data_dir.rglob("*") if f.is_file()))


__all__ = ["BackupError", "BackupResult", "backup", "restore", "sqlite_path"]
