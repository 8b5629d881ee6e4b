"""Choosing a demonstration, and a lab's own recording: formats, round trips, clear errors."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sim import Demonstration, ThrowScene
from sim.demonstration import (
    CENTRE_PATH,
    REST_SPEED,
    DemonstrationError,
    choose_demonstration,
    load_demonstration,
    make_demonstration,
    save_demonstration,
    validate_demonstration,
)

HEADER = "t,S1,S2,S3,E1,E2,W1,W2"


def _same(a: Demonstration, b: Demonstration) -> bool:
    return (np.array_equal(a.t, b.t) and np.array_equal(a.q, b.q)
            and a.release_time == b.release_time)


def _csv(path: Path, rows: np.ndarray, release: str | None = "0.975",
         header: str = HEADER) -> Path:
    lines = [] if release is None else [f"# my lab's throw; release_time={release}"]
    lines.append(header)
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------- choices
def test_choices_give_the_shipped_throws(demo: Demonstration, centre: Demonstration) -> None:
    assert _same(choose_demonstration("short"), demo)
    assert _same(choose_demonstration("short", 3.5), demo)  # centre only matters for "centre"
    assert _same(choose_demonstration("centre"), centre)
    assert _same(choose_demonstration("centre", 3.2), centre)
    assert _same(choose_demonstration("centre", 3.2, preset="real"), centre)  # same stand and plane
    assert _same(choose_demonstration(CENTRE_PATH), centre)
    assert _same(choose_demonstration(str(CENTRE_PATH)), centre)


def test_centre_elsewhere_is_generated_fast_and_cached(scene: ThrowScene) -> None:
    start = time.perf_counter()
    d = choose_demonstration("centre", 2.95)
    elapsed = time.perf_counter() - start
    assert elapsed < 0.25  # the closed form, no simulation (generous for a busy machine)
    assert choose_demonstration("centre", 2.95) is d
    assert not d.q.flags.writeable  # shared by every caller
    r = scene.throw(d.t, d.q, release_time=d.release_time, mode="kinematic")
    assert r.landing is not None and abs(r.landing[0] - 2.95) < 1e-9
    with pytest.raises(ValueError, match="at most 75 %"):
        choose_demonstration("centre", 4.0)


def test_unknown_choice_is_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DemonstrationError, match="'centre' or 'short' or a CSV/NPZ path"):
        choose_demonstration("Centre")
    with pytest.raises(DemonstrationError, match="no such file"):
        choose_demonstration(tmp_path / "nothing.csv")


# ---------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_save_then_load_gives_the_same_arrays(tmp_path: Path, suffix: str) -> None:
    made = make_demonstration(3.1)
    path = tmp_path / f"throw{suffix}"
    save_demonstration(made, path)
    assert _same(load_demonstration(path), made)


def test_npz_as_documented(tmp_path: Path, centre: Demonstration) -> None:
    path = tmp_path / "mine.npz"
    np.savez(path, t=centre.t, q=centre.q, release_time=0.975)
    assert _same(load_demonstration(path), centre)


def test_a_recording_may_start_late_and_be_sampled_unevenly(tmp_path: Path,
                                                            centre: Demonstration) -> None:
    """Times are shifted to start at 0 (the release with them); uneven steps are fine."""
    keep = np.r_[0:200:2, 200:361]  # 120 Hz, then 240 Hz
    rows = np.column_stack([centre.t[keep] + 10.0, centre.q[keep]])
    loaded = load_demonstration(_csv(tmp_path / "late.csv", rows, release="10.975"))
    np.testing.assert_allclose(loaded.t, centre.t[keep], atol=1e-12)
    assert loaded.release_time == pytest.approx(0.975, abs=1e-12)


# ---------------------------------------------------------------------------- errors
@pytest.fixture
def rows(centre: Demonstration) -> np.ndarray:
    return np.column_stack([centre.t, centre.q])


def test_not_a_demonstration_file(tmp_path: Path) -> None:
    binary = tmp_path / "photo.csv"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(DemonstrationError, match=r"photo.csv: not a text \(CSV\) file"):
        load_demonstration(binary)
    other = tmp_path / "prices.csv"
    other.write_text("# release_time=0.5\ndate,price\n2024-01-01,3\n")
    with pytest.raises(DemonstrationError, match=r"prices.csv, line 2: header 'date,price' is "
                                                 r"not a demonstration's; expected t,S1"):
        load_demonstration(other)
    with pytest.raises(DemonstrationError, match="cannot read it"):
        load_demonstration(tmp_path)  # a directory
    fake = tmp_path / "fake.npz"
    fake.write_text("not a zip")
    with pytest.raises(DemonstrationError, match=r"fake.npz: not an .npz archive"):
        load_demonstration(fake)
    partial = tmp_path / "partial.npz"
    np.savez(partial, t=np.arange(30.0), q=np.zeros((30, 7)))
    with pytest.raises(DemonstrationError, match="no array release_time"):
        load_demonstration(partial)


def test_no_release_time(tmp_path: Path, rows: np.ndarray) -> None:
    with pytest.raises(DemonstrationError, match=r"no release time; add .*'# release_time=0.975'"):
        load_demonstration(_csv(tmp_path / "a.csv", rows, release=None))
    with pytest.raises(DemonstrationError, match=r"line 1: release_time 'soon' is not a number"):
        load_demonstration(_csv(tmp_path / "b.csv", rows, release="soon"))


def test_bad_values_name_the_line_and_column(tmp_path: Path, rows: np.ndarray) -> None:
    path = _csv(tmp_path / "a.csv", rows)
    lines = path.read_text().splitlines()
    lines[12] = lines[12].rsplit(",", 1)[0] + ",oops"
    path.write_text("\n".join(lines))
    with pytest.raises(DemonstrationError, match=r"a.csv, line 13, column W2: 'oops' is not a"):
        load_demonstration(path)
    lines[12] = "0.5,1,2"
    path.write_text("\n".join(lines))
    with pytest.raises(DemonstrationError, match=r"line 13: 3 values, expected 8"):
        load_demonstration(path)


def test_wrong_joint_count(tmp_path: Path, rows: np.ndarray) -> None:
    six = _csv(tmp_path / "six.csv", rows[:, :7], header="t,S1,S2,S3,E1,E2,W1")
    with pytest.raises(DemonstrationError, match=r"line 2: 6 joint columns \(S1,S2,S3,E1,E2,W1\);"
                                                 r" the PA-10 has 7"):
        load_demonstration(six)
    path = tmp_path / "six.npz"
    np.savez(path, t=rows[:, 0], q=rows[:, 1:7], release_time=0.975)
    with pytest.raises(DemonstrationError, match="6 joint columns; the PA-10 has 7"):
        load_demonstration(path)


def test_times_must_increase_strictly(rows: np.ndarray) -> None:
    t = rows[:, 0].copy()
    t[100] = t[99]
    with pytest.raises(DemonstrationError, match=r"rec: times must increase strictly; sample "
                                                 r"100 \(t = 0.4125 s\) follows t = 0.4125 s"):
        validate_demonstration(t, rows[:, 1:], 0.975, source="rec")


def test_release_time_outside_the_recording(rows: np.ndarray) -> None:
    for release in (1.6, -0.1, 1.495):
        with pytest.raises(DemonstrationError, match=rf"release time {release} s lies outside "
                                                     r"the recording \(0.0000 to 1.5000 s"):
            validate_demonstration(rows[:, 0], rows[:, 1:], release, source="rec")


def test_not_at_rest_at_the_start(rows: np.ndarray) -> None:
    q = rows[:, 1:].copy()
    q[:, 3] += 0.3 * rows[:, 0]  # E1 drifts at 0.3 rad/s from the first sample
    with pytest.raises(DemonstrationError,
                       match=rf"not at rest at the start: joint E1 moves at \+0.300 rad/s at "
                             rf"sample 0 \(t = 0.0000 s\); .* below {REST_SPEED} rad/s"):
        validate_demonstration(rows[:, 0], q, 0.975, source="rec")
    q = rows[:, 1:].copy()
    q[:, 3] += 0.8 * REST_SPEED * rows[:, 0]  # within the tolerance
    validate_demonstration(rows[:, 0], q, 0.975, source="rec")


def test_outside_the_position_limits(rows: np.ndarray) -> None:
    q = rows[:, 1:].copy()
    q[:, 5] = np.degrees(q[:, 5])  # W1 recorded in degrees by mistake
    with pytest.raises(DemonstrationError, match=r"joint W1 at \+13.4433 rad \(\+770.2°\) is "
                                                 r"beyond its position limit ±2.8798 rad "
                                                 r"\(±165°\) at sample 0 \(t = 0.0000 s\)"):
        validate_demonstration(rows[:, 0], q, 0.975, source="rec")


def test_above_the_velocity_limits(rows: np.ndarray) -> None:
    """The centre throw played 1.6 times as fast: 108 % of the limits at the release."""
    t = rows[:, 0] / 1.6
    with pytest.raises(DemonstrationError, match=r"rec: joint S2 moves at \+1.002 rad/s, beyond "
                                                 r"its velocity limit ±0.995 rad/s \(±57°/s\), "
                                                 r"at sample 214 \(t = 0.5573 s\)"):
        validate_demonstration(t, rows[:, 1:], 0.975 / 1.6, source="rec")


def test_not_finite_and_too_few(rows: np.ndarray) -> None:
    q = rows[:, 1:].copy()
    q[7, 2] = np.nan
    with pytest.raises(DemonstrationError, match=r"joint S3 at sample 7 \(t = 0.0292 s\) is nan"):
        validate_demonstration(rows[:, 0], q, 0.975, source="rec")
    with pytest.raises(DemonstrationError, match="10 samples; at least 25 needed"):
        validate_demonstration(rows[:10, 0], rows[:10, 1:], 0.02, source="rec")
