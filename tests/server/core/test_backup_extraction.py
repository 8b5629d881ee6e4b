"""``throwlab restore`` refuses archives that would write outside the data directory, on both of
its code paths: tarfile's ``"data"`` extraction filter (Python 3.11.4+) and the checks
``server.core.backup`` does itself where tarfile has none (Debian 12's Python 3.11.2). The
fallback is forced by removing ``tarfile.data_filter``, which is what the code looks for."""

from __future__ import annotations

import io
import json
import os
import stat
import tarfile
from collections.abc import Callable
from pathlib import Path

import pytest

from server.core.backup import MANIFEST_MEMBER, BackupError, restore

PATHS = ["filter", "fallback"]


@pytest.fixture(params=PATHS)
def extraction(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    if request.param == "filter":
        if not hasattr(tarfile, "data_filter"):
            pytest.skip(f"this Python ({os.sys.version.split()[0]}) has no extraction filters")
    else:
        monkeypatch.delattr(tarfile, "data_filter", raising=False)
    return str(request.param)


def _archive(path: Path, *members: tuple[tarfile.TarInfo, bytes | None]) -> Path:
    with tarfile.open(path, "w:gz") as tar:
        for info, data in members:
            if data is not None:
                info.size = len(data)
            tar.addfile(info, io.BytesIO(data) if data is not None else None)
        manifest = json.dumps({"format": 1}).encode()
        info = tarfile.TarInfo(MANIFEST_MEMBER)
        info.size = len(manifest)
        tar.addfile(info, io.BytesIO(manifest))
    return path


def _file(name: str, mode: int = 0o644) -> tuple[tarfile.TarInfo, bytes]:
    info = tarfile.TarInfo(name)
    info.mode = mode
    info.uid, info.gid, info.uname, info.gname = 4242, 4242, "someone", "someone"
    return info, b"recording"


def _link(name: str, target: str, kind: bytes = tarfile.SYMTYPE) -> tuple[tarfile.TarInfo, None]:
    info = tarfile.TarInfo(name)
    info.type, info.linkname = kind, target
    return info, None


def _special(name: str, kind: bytes) -> tuple[tarfile.TarInfo, None]:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.devmajor, info.devminor = 1, 3  # /dev/null's numbers
    return info, None


HOSTILE: dict[str, Callable[[], list[tuple[tarfile.TarInfo, bytes | None]]]] = {
    "dot-dot": lambda: [_file("recordings/../../escaped.viser")],
    "absolute": lambda: [_file("/recordings/p1/x.viser")],
    "symlink out": lambda: [_link("recordings/p1", "../../..")],
    "absolute symlink": lambda: [_link("recordings/passwd", "/etc/passwd")],
    "hard link out": lambda: [_link("recordings/h", "../outside", tarfile.LNKTYPE)],
    "through a link": lambda: [_link("recordings/up", ".."), _file("recordings/up/../x")],
    "character device": lambda: [_special("recordings/null", tarfile.CHRTYPE)],
    "block device": lambda: [_special("recordings/sda", tarfile.BLKTYPE)],
    "fifo": lambda: [_special("recordings/fifo", tarfile.FIFOTYPE)],
}


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_restore_refuses_what_would_leave_the_data_directory(
        extraction: str, kind: str, tmp_path: Path) -> None:
    archive = _archive(tmp_path / "hostile.tar.gz", *HOSTILE[kind]())
    target = tmp_path / "restored" / "data"
    target.parent.mkdir()
    with pytest.raises(BackupError, match="not a ThrowLab backup|unexpected member"):
        restore(archive, target)
    assert not target.exists()  # the directory it made is gone again
    outside = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert outside == ["hostile.tar.gz", "restored"], outside  # nothing written beside it


def test_restore_extracts_a_backup_with_safe_modes_on_both_paths(
        extraction: str, tmp_path: Path) -> None:
    archive = _archive(
        tmp_path / "b.tar.gz",
        _file("recordings/p1/r0.viser", 0o4777),  # set-uid, world-writable, executable
        _file("recordings/p1/r1.viser", 0o400),  # owner cannot write
        _link("recordings/p1/latest.viser", "r1.viser"),  # a link inside is fine
    )
    result = restore(archive, tmp_path / "data")
    rec = tmp_path / "data" / "recordings" / "p1"
    assert result.recordings == 3 and not result.database
    assert (rec / "r0.viser").read_bytes() == (rec / "latest.viser").read_bytes() == b"recording"
    assert stat.S_IMODE((rec / "r0.viser").stat().st_mode) == 0o755  # no set-uid, go-w
    assert stat.S_IMODE((rec / "r1.viser").stat().st_mode) == 0o600  # owner read/write
    assert (rec / "r0.viser").stat().st_uid == os.getuid()  # the archive's owner is ignored
    assert os.readlink(rec / "latest.viser") == "r1.viser"
