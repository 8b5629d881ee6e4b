"""``THROWLAB_RECORDINGS_STORE=database``: recordings kept in ``recording_blobs`` with their
throws, none in the data folder, served to the participant and the experimenter, erased at a
withdrawal (:mod:`server.core.recordings_store`); on SQLite and PostgreSQL."""

from __future__ import annotations

from sqlalchemy import func, select

from server.core.db import make_engine, make_sessionmaker
from server.core.models import Participant, RecordingBlob, Throw
from server.core.settings import Settings
from tests.utils.admin import BEARER, admin_client, create_study, run_participant


def _blobs(settings: Settings) -> dict[str, tuple[int, int]]:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return {b.path: (b.participant_id, len(b.data))
                    for b in s.scalars(select(RecordingBlob))}
    finally:
        engine.dispose()


def test_recordings_live_in_the_database_and_go_with_a_withdrawal(settings: Settings) -> None:
    settings = settings.model_copy(update={"recordings_store": "database"})
    with admin_client(settings) as c:
        create_study(c)
        token = run_participant(c, "small", stop_after=3)
        kept = run_participant(c, "small", stop_after=1)
        state = c.get(f"/api/participants/{token}").json()
        tid = state["throw"]["id"]
        r = c.get(f"/api/participants/{token}/throws/{tid}/recording")
        assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
        assert r.headers["cache-control"] == "private, max-age=31536000, immutable"
        replay = c.get(f"/api/admin/throws/{tid}/recording", headers=BEARER)
        assert replay.status_code == 200 and replay.content == r.content
        assert replay.headers["cache-control"] == "private, no-store"
        engine = make_engine(settings.database_url)
        try:
            with make_sessionmaker(engine)() as s:
                pid = s.scalars(select(Participant.id).where(Participant.token == token)).one()
                paths = dict(s.execute(select(Throw.recording_path, Throw.recording_bytes)
                                       .where(Throw.recording_path.is_not(None))).all())
                shown = s.scalar(select(Throw.recording_path).where(Throw.id == tid))
        finally:
            engine.dispose()
        blobs = _blobs(settings)
        # every recording a throw names is in the database, with its size; no file anywhere
        assert {p: size for p, (_, size) in blobs.items()} == paths
        assert len([p for p, (owner, _) in blobs.items() if owner == pid]) == 4  # 3 rated + 1
        assert not [f for f in settings.recordings_dir.rglob("*") if f.is_file()]
        assert shown is not None and r.content == _bytes(settings, shown)
        # a throw whose recording row is missing is a clear 404
        missing = c.get(f"/api/participants/{token}/throws/999999/recording")
        assert missing.status_code == 404
        out = c.delete(f"/api/admin/participants/{pid}", headers=BEARER)
        assert out.status_code == 200 and out.json()["recordings"] == 4
        left = _blobs(settings)
        assert not [p for p, (owner, _) in left.items() if owner == pid]
        assert len(left) == len(blobs) - 4 >= 1  # the other participant's stay
        assert c.get(f"/api/participants/{kept}").status_code == 200


def _bytes(settings: Settings, path: str) -> bytes:
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            return bytes(s.scalar(select(RecordingBlob.data).where(RecordingBlob.path == path))
                         or b"")
    finally:
        engine.dispose()


def test_the_folder_stays_the_default(settings: Settings) -> None:
    assert settings.recordings_store == "folder"
    with admin_client(settings) as c:
        create_study(c)
        run_participant(c, "small", stop_after=1)
    engine = make_engine(settings.database_url)
    try:
        with make_sessionmaker(engine)() as s:
            assert s.scalar(select(func.count()).select_from(RecordingBlob)) == 0
    finally:
        engine.dispose()
    assert len([f for f in settings.recordings_dir.rglob("*.viser")]) == 2
