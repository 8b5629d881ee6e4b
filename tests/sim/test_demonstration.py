"""The demonstration throws: shipped data, human-like shape, where they land, DMP reproduction.

"short" (1.99 m, the first demonstration) and "centre" (3.2 m, the middle of the default target
range). The DMP tests use the learning core's ``study.dmp``, the DMP the studies run. The
loader's checks of a recorded demonstration are in ``test_demonstration_files.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim import Demonstration, ThrowScene
from sim import kinematics as kin
from sim.demonstration import (
    DEMO_PATH,
    MAX_SPEED_FRACTION,
    SHORT_PATH,
    SHORT_SPEED_FRACTION,
    landing_distance,
    load_demonstration,
    main,
    make_demonstration,
    scale_for_distance,
    speed_fraction_for,
)
from sim.robot import POSITION_LIMITS
from study.dmp import DMP

BOTH = ["short", "centre"]


@pytest.fixture(params=BOTH)
def either(request: pytest.FixtureRequest, demo: Demonstration,
           centre: Demonstration) -> Demonstration:
    return demo if request.param == "short" else centre


def test_shipped_files_are_the_generator_output(demo: Demonstration,
                                                centre: Demonstration) -> None:
    assert DEMO_PATH == SHORT_PATH  # load_demonstration() still gives the short throw
    # numpy's SIMD sin/exp differ by an ulp between CPUs (AVX-512 and AVX2 kernels: 21-26 of
    # the 2,527 values 1 ulp apart on an AMD EPYC without AVX-512), so the files are the
    # generator's output to a few ulp, not bit for bit; a stale file differs by far more
    for shipped, made in ((demo, make_demonstration(speed_fraction=SHORT_SPEED_FRACTION)),
                          (centre, make_demonstration()), (centre, make_demonstration(3.2))):
        assert np.array_equal(shipped.t, made.t)
        stale = np.abs(shipped.q - made.q).max()
        assert stale <= 4 * np.finfo(float).eps, (
            f"a demonstration in sim/assets is stale ({stale:.3g} rad from the generator's): "
            "run python -m sim.demonstration")
        assert shipped.release_time == made.release_time == 0.975


def test_the_short_file_is_the_first_demonstration_bit_for_bit() -> None:
    """demonstration_short.csv is the former demonstration.csv, unchanged (its first rows)."""
    lines = SHORT_PATH.read_text().splitlines()
    assert lines[0] == ("# ThrowLab demonstration throw (python -m sim.demonstration); "
                        "release_time=0.975")
    assert lines[1] == "t,S1,S2,S3,E1,E2,W1,W2"
    assert lines[2] == "0,0,-0.012217689586227418,0,-0.22456085046746488,0,0.40625372075007926,0"
    assert len(lines) == 363


def test_demonstration_is_a_human_like_throw(either: Demonstration) -> None:
    demo = either
    assert demo.t.shape == (361,) and demo.q.shape == (361, 7)
    assert demo.t[0] == 0.0 and demo.t[-1] == pytest.approx(1.5)
    np.testing.assert_allclose(np.diff(demo.t), 1 / 240)
    qd = np.gradient(demo.q, demo.t, axis=0)
    # starts and ends at rest
    assert np.abs(qd[:5]).max() < 1e-6 and np.abs(qd[-5:]).max() < 1e-6
    # mostly the pitch joints S2, E1, W1
    pitch = [1, 3, 5]
    assert np.ptp(demo.q[:, pitch], axis=0).min() > 0.1
    assert np.ptp(demo.q[:, [0, 2, 4, 6]]) == 0.0
    # a backswing (every pitch joint first moves backwards), then the forward swing
    for j in pitch:
        first_move = qd[np.argmax(np.abs(qd[:, j]) > 1e-3), j]
        assert first_move < 0
        assert qd[int(demo.release_time * 240), j] > 0
    # released near the hand's peak speed
    _, v = kin.seat_state(demo.q, qd, 1.0)
    speed = np.linalg.norm(v, axis=1)
    k = int(round(demo.release_time * 240))
    assert speed[k] >= 0.99 * speed.max()


def test_peak_speeds_within_75_percent_of_the_limits(demo: Demonstration,
                                                     centre: Demonstration) -> None:
    """S2, E1, W1 peak at the generator's fraction (as sampled); the rest stay still."""
    for d, fraction in ((demo, 0.4700), (centre, 0.6748)):
        use = d.speed_fractions
        assert use[[0, 2, 4, 6]].max() == 0.0
        np.testing.assert_allclose(use[[1, 3, 5]], fraction, atol=1e-4)
        assert use.max() <= MAX_SPEED_FRACTION == 0.75
        assert (np.abs(d.q).max(axis=0) < np.asarray(POSITION_LIMITS)).all()


def test_centre_lands_at_3_2_m_in_both_modes(scene: ThrowScene, centre: Demonstration) -> None:
    """Kinematic: 3.2 m to round-off (the closed form); dynamic: within 1 mm (measured 0.007 mm;
    the motors track a smooth throw to below 0.1 mrad)."""
    landings = {}
    for mode in ("kinematic", "dynamic"):
        r = scene.throw(centre.t, centre.q, release_time=centre.release_time, mode=mode,
                        target=(3.2, 0.0))
        assert r.feasible and r.landing is not None and r.signed_error is not None
        assert r.lateral_error is not None and abs(r.lateral_error) < 1e-9
        assert r.max_torque_ratio is None or r.max_torque_ratio < 0.5
        landings[mode] = r.landing
    assert abs(landings["kinematic"][0] - 3.2) < 1e-9
    assert abs(landings["dynamic"][0] - 3.2) < 1e-3
    assert np.linalg.norm(landings["dynamic"] - landings["kinematic"]) < 1e-3


@pytest.mark.parametrize("landing", [2.4, 3.0, 3.6])
def test_make_demonstration_lands_where_asked(scene: ThrowScene, landing: float) -> None:
    d = make_demonstration(landing)
    assert d.speed_fractions.max() <= 0.75
    r = scene.throw(d.t, d.q, release_time=d.release_time, mode="kinematic")
    assert r.landing is not None and abs(r.landing[0] - landing) < 1e-9


def test_75_percent_reach_3_68_m() -> None:
    """The farthest a generated demonstration lands in the default scene."""
    assert float(landing_distance(0.75)[0]) == pytest.approx(3.678, abs=0.001)
    assert speed_fraction_for(3.2) == pytest.approx(0.67486, abs=1e-5)


def test_the_command_line_writes_and_reports(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mine.npz"
    main(["--landing", "3.0", "--out", str(out)])
    text = capsys.readouterr().out
    assert "kinematic: lands at x = 3.000000 m" in text and "dynamic  : lands at x = 3.000" in text
    assert "W1 64.24 %" in text and f"wrote {out}" in text
    made = load_demonstration(out)
    assert np.array_equal(made.q, make_demonstration(3.0).q)
    with pytest.raises(SystemExit):
        main(["--landing", "4.0"])
    assert "at most 75 %" in capsys.readouterr().err


def test_make_demonstration_refuses_more_than_75_percent() -> None:
    with pytest.raises(ValueError, match=r"4.0 m needs 79.9 % .* at most 75 %"):
        make_demonstration(4.0)
    with pytest.raises(ValueError, match="at most 75 %"):
        make_demonstration(speed_fraction=0.8)
    with pytest.raises(ValueError, match="not both"):
        make_demonstration(3.0, speed_fraction=0.5)
    with pytest.raises(ValueError, match="no demonstration throw lands"):
        make_demonstration(-1.0)


def test_demonstration_lands_short_of_the_nearest_target(scene: ThrowScene,
                                                         demo: Demonstration) -> None:
    for mode in ("dynamic", "kinematic"):
        r = scene.throw(demo.t, demo.q, release_time=demo.release_time, mode=mode,
                        target=(2.4, 0.0))
        assert r.feasible and r.landing is not None and r.signed_error is not None
        assert r.landing[0] == pytest.approx(2.0, abs=0.05)
        assert r.signed_error < -0.3


@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
def test_dmp_fitted_to_the_demonstration_reproduces_its_landing(
        scene: ThrowScene, either: Demonstration, mode: str) -> None:
    demo = either
    dmp = DMP.fit(demo.t, demo.q, n_kernels=25)
    traj = dmp.rollout(dt=1 / 240)
    assert traj.q.shape == demo.q.shape
    ref = scene.throw(demo.t, demo.q, release_time=demo.release_time, mode=mode)
    for qd in (None, traj.qd):  # from q alone, and with the DMP's own velocities
        rep = scene.throw(traj.t, traj.q, release_time=demo.release_time, mode=mode, qd=qd)
        assert ref.landing is not None and rep.landing is not None
        assert np.linalg.norm(rep.landing - ref.landing) < 0.01


def test_dmp_theta_for_both_ends_of_the_target_range(scene: ThrowScene,
                                                     demo: Demonstration) -> None:
    """θ = [s·w, q_r + s(g − q_r), q_r + s(y0 − q_r)] lands at 2.4 m and at 4.0 m, in limits."""
    dmp = DMP.fit(demo.t, demo.q, n_kernels=25)
    w, g, y0 = dmp.slices.unpack(dmp.theta)
    base = dmp.rollout(dt=1 / 240)
    q_r = np.array([np.interp(demo.release_time, base.t, base.q[:, j]) for j in range(7)])
    for distance, expected in ((2.4, 1.153), (4.0, 1.700)):
        s = scale_for_distance(demo, distance, scene=scene)
        assert s == pytest.approx(expected, abs=0.002)
        theta = dmp.slices.pack(s * w, q_r + s * (g - q_r), q_r + s * (y0 - q_r))
        traj = dmp.rollout(dt=1 / 240, theta=theta)
        r = scene.throw(traj.t, traj.q, release_time=demo.release_time, mode="dynamic",
                        target=(distance, 0.0), qd=traj.qd)
        assert r.feasible, r.violation
        assert r.signed_error is not None and abs(r.signed_error) < 0.01
        assert r.max_torque_ratio is not None and r.max_torque_ratio < 1.0
