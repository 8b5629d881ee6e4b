"""``throwlab backup`` / ``restore``: a backup made while bots rate on a real ``throwlab serve``
(SQLite) restores into a fresh data directory with every rating acknowledged before the backup
began, and with the recording of every throw the restored database names."""

from __future__ import annotations

import asyncio
import tarfile
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from server.cli import app as cli_app
from server.core.backup import BackupError, backup, restore
from server.core.db import make_engine, make_sessionmaker
from server.core.models import Event, Throw
from server.core.studyconfig import rater_factory
from server.loadtest.bots import Bot, RatingAck
from tests.utils.durability import STUDY, make_study
from tests.utils.live import LiveServer
from tests.utils.server import prepare

pytestmark = pytest.mark.slow


async def _rate_and_back_up(url: str, database_url: str, recordings: Path, out_dir: Path
                            ) -> tuple[list[tuple[Path, list[RatingAck]]], list[Bot]]:
    """Bots rate (no think time, so requests are always in flight); from their 8th
    acknowledged rating on, backups are made one after another (in a thread) until they are
    done. Returns each backup with the ratings acknowledged before it began, and the bots."""
    made: list[tuple[Path, list[RatingAck]]] = []
    async with httpx.AsyncClient(base_url=url, timeout=30) as client:
        bots = [Bot(client, STUDY, i, 0.0, rater_factory(None), 700 + i,
                    fetch_recordings=False) for i in range(4)]
        tasks = [asyncio.create_task(b.run()) for b in bots]
        while sum(len(b.result.acknowledged) for b in bots) < 8:
            assert not all(t.done() for t in tasks), [b.result.errors for b in bots]
            await asyncio.sleep(0.01)
        while not all(t.done() for t in tasks):
            started = time.time()
            before = [a for b in bots for a in b.result.acknowledged if a.acked_at < started]
            out = out_dir / f"backup-{len(made)}.tar.gz"
            await asyncio.to_thread(backup, database_url, recordings, out)
            made.append((out, before))
            await asyncio.sleep(0.2)
        await asyncio.gather(*tasks)
    return made, bots


def test_backups_under_load_restore_every_acknowledged_rating(data_dir: Path,
                                                              tmp_path: Path) -> None:
    database_url = f"sqlite:///{data_dir / 'throwlab.sqlite3'}"
    prepare(database_url, data_dir)
    make_study(database_url, max_iterations=6)
    with LiveServer(data_dir, database_url) as server:
        made, bots = asyncio.run(_rate_and_back_up(
            server.url, database_url, data_dir / "recordings", tmp_path / "backups"))
    assert all(b.result.completed and not b.result.errors for b in bots)
    total = sum(len(b.result.acknowledged) for b in bots)
    assert len(made) >= 3 and len(made[0][1]) >= 8
    assert len(made[-1][1]) > len(made[0][1])  # the bots rated on between the backups
    for i, (out, before) in enumerate(made):
        assert out.stat().st_mode & 0o777 == 0o600
        fresh = tmp_path / f"restored-{i}"
        result = restore(out, fresh)
        assert result.database and result.recordings > 0
        engine = make_engine(f"sqlite:///{fresh / 'throwlab.sqlite3'}")
        try:
            with make_sessionmaker(engine)() as s:
                for a in before:  # every rating acknowledged before the backup began
                    t = s.get(Throw, a.throw_id)
                    assert t is not None and t.rated_at is not None and t.label == a.label, a
                    assert s.scalar(select(func.count()).select_from(Event).where(
                        Event.kind == "rated", Event.throw_id == a.throw_id)) == 1
                named = s.scalars(select(Throw.recording_path)
                                  .where(Throw.recording_path.is_not(None))).all()
                n_rated = s.scalar(select(func.count()).select_from(Throw)
                                   .where(Throw.rated_at.is_not(None)))
        finally:
            engine.dispose()
        assert named and all((fresh / "recordings" / p).is_file() for p in named)
        assert len(before) <= (n_rated or 0) <= total  # a snapshot of one moment
        print(f"backup {i}: {len(before)} acknowledged before it, {n_rated} in it, "
              f"{result.recordings} recordings, {out.stat().st_size} bytes")


def test_the_cli_backs_up_and_restores_and_refuses_what_it_cannot_do(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    database_url = f"sqlite:///{data_dir / 'throwlab.sqlite3'}"
    prepare(database_url, data_dir)
    (data_dir / "recordings" / "p1").mkdir(parents=True)
    (data_dir / "recordings" / "p1" / "r0-i001-x.viser").write_bytes(b"recording")
    monkeypatch.setenv("THROWLAB_DATABASE_URL", database_url)
    monkeypatch.setenv("THROWLAB_DATA_DIR", str(data_dir))
    cli = CliRunner()
    out = tmp_path / "b.tar.gz"
    r = cli.invoke(cli_app, ["backup", "--out", str(out)])
    assert r.exit_code == 0 and "database and 1 recordings" in r.output, r.output
    with tarfile.open(out) as tar:
        assert sorted(tar.getnames()) == ["manifest.json", "recordings/p1/r0-i001-x.viser",
                                          "throwlab.sqlite3"]
    r = cli.invoke(cli_app, ["restore", str(out), "--data-dir", str(tmp_path / "new")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "new" / "recordings" / "p1" / "r0-i001-x.viser").read_bytes() == \
        b"recording"
    # nothing is overwritten; a file that is no backup is refused; PostgreSQL: pg_dump
    r = cli.invoke(cli_app, ["restore", str(out), "--data-dir", str(tmp_path / "new")])
    assert r.exit_code == 2 and "fresh data directory" in r.output
    junk = tmp_path / "junk.tar.gz"
    junk.write_bytes(b"not a backup")
    r = cli.invoke(cli_app, ["restore", str(junk), "--data-dir", str(tmp_path / "other")])
    assert r.exit_code == 2 and "not a ThrowLab backup" in r.output
    assert not (tmp_path / "other").exists()
    with pytest.raises(BackupError, match="pg_dump"):
        backup("postgresql+psycopg://u:p@localhost/db", data_dir / "recordings", out)
    only = backup("postgresql+psycopg://u:p@localhost/db", data_dir / "recordings",
                  tmp_path / "rec.tar.gz", recordings_only=True)
    assert (only.database, only.recordings) == (False, 1)


