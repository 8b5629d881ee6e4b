"""study.kinematic_throws: the thrower's fast kinematic path is, bit for bit, the operator's
rollout thrown by ``ThrowScene.throw_batch``; and the thrower's kinematic select is the general
re-proposal policy."""

from __future__ import annotations

import numpy as np
import pytest

import study.kinematic_throws as kt
from sim.robot import POSITION_LIMITS, VELOCITY_LIMITS
from study.config import parse_config
from study.learners import LearnerList, Rating
from study.learners.power import PoWER
from study.thrower import Thrower, ThrowerSettings


def _thrower() -> Thrower:
    return Thrower(ThrowerSettings.from_config(parse_config(""), mode="kinematic"))


def _reference(thrower: Thrower, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which θ keep the limits and where they land: the operator's rollout, the scene's batch."""
    traj = thrower.operator(thetas, accelerations=False)
    res = thrower.scene.throw_batch(traj.t, traj.q, qd=traj.qd, mode="kinematic",
                                    release_time=thrower.release_time)
    return np.asarray(res.feasible), np.asarray(res.landing)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True)
                and np.array_equal(np.signbit(a), np.signbit(b)))


def _proposals(thrower: Thrower, sigma_w: float | tuple[float, ...], n: int,
               seed: int) -> np.ndarray:
    dmp = thrower.dmp
    return PoWER(dmp.theta, dmp.slices, sigma_w=sigma_w, sigma_g=0.0, sigma_y0=0.0,
                 seed=seed).propose(n)


def _assert_decided_by_the_exact_check(
        monkeypatch: pytest.MonkeyPatch, thrower: Thrower, thetas: np.ndarray, ok: np.ndarray,
        landing: np.ndarray) -> None:
    """The fast check gives the reference's decisions and landings on ``thetas``, and needed the
    operator's exact product (``_exact_check``) for some of them."""
    exact_checks = []
    check = kt.KinematicThrows._exact_check

    def spy(self: kt.KinematicThrows, rows: np.ndarray, joints: np.ndarray) -> np.ndarray:
        exact_checks.append(len(rows))
        return check(self, rows, joints)

    monkeypatch.setattr(kt.KinematicThrows, "_exact_check", spy)
    assert np.array_equal(thrower.kinematic.within_limits(thetas), ok)
    assert _same_bits(thrower.kinematic.landings(thetas), landing)
    assert exact_checks


@pytest.mark.parametrize("sigma_w", [(0.0, 60.0, 0.0, 120.0, 0.0, 400.0, 0.0), 80.0])
def test_limits_and_landings_are_the_scenes_of_the_operators_rollout(
        sigma_w: float | tuple[float, ...]) -> None:
    """Three explored joints (the shipped pattern) and all seven: batches of many sizes, one
    row alone, and batches where the unexplored joints repeat (remembered) and then vary."""
    thrower = _thrower()
    fast = thrower.kinematic
    rng = np.random.default_rng(1)
    thetas = _proposals(thrower, sigma_w, 400, seed=2)
    want_ok, want_landing = _reference(thrower, thetas)
    assert 0.2 < want_ok.mean() < 0.95  # both outcomes occur
    for size in (1, 2, 7, 75, 400):
        for start in range(0, 400, size * 3):
            rows = slice(start, start + size)
            assert np.array_equal(fast.within_limits(thetas[rows]), want_ok[rows])
            assert _same_bits(fast.landings(thetas[rows]), want_landing[rows])
    # a joint that repeated in every batch so far now differs in one row
    moved = thetas[:20].copy()
    moved[3, thrower.dmp.slices.w][:25] += rng.normal(0.0, 50.0, 25)  # joint S1's weights
    ok, landing = _reference(thrower, moved)
    assert np.array_equal(fast.within_limits(moved), ok)
    assert _same_bits(fast.landings(moved), landing)
    thrower.close()


def test_a_peak_at_the_limit_is_decided_on_the_operators_product(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """θ scaled so that E1's peak speed lies within a few units in the last place of its limit:
    the cheap product cannot decide them, the operator's product does, as the scene would."""
    thrower = _thrower()
    layout = thrower.dmp.slices
    theta = thrower.dmp.theta
    traj = thrower.operator(theta, accelerations=False)
    joint = 3  # E1
    scale = VELOCITY_LIMITS[joint] / np.abs(traj.qd[:, joint]).max()
    thetas = np.repeat(theta[None], 40, axis=0)
    w = thetas[:, layout.w].reshape(40, layout.n_joints, layout.n_kernels)
    steps = (1.0 + np.arange(-20, 20) * 2.0**-52)[:, None]
    w[:, joint] *= scale * steps
    g, y0 = thetas[:, layout.g], thetas[:, layout.y0]
    g[:, joint] *= scale * steps[:, 0]
    y0[:, joint] *= scale * steps[:, 0]
    thetas = layout.pack(w, g, y0)
    ok, landing = _reference(thrower, thetas)
    assert 0 < ok.sum() < len(ok)  # the limit falls among them
    # the cheap product cannot decide them
    _assert_decided_by_the_exact_check(monkeypatch, thrower, thetas, ok, landing)
    thrower.close()


def test_a_position_peak_at_the_limit_is_decided_on_the_operators_product(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """W1's goal and start shifted together (the DMP then moves the same way, shifted) so that
    its position peak lies within a few units in the last place of the limit: the positions
    checked on every POSITION_STRIDE-th sample cannot decide them, the operator's product does."""
    thrower = _thrower()
    layout = thrower.dmp.slices
    theta = thrower.dmp.theta
    joint = 5  # W1
    q = thrower.operator(theta, accelerations=False).q[:, joint]
    peak = q[np.abs(q).argmax()]
    shift = np.sign(peak) * POSITION_LIMITS[joint] - peak
    steps = shift * (1.0 + np.arange(-20, 20) * 2.0**-52)
    thetas = np.repeat(theta[None], 40, axis=0)
    thetas[:, layout.g.start + joint] += steps
    thetas[:, layout.y0.start + joint] += steps
    ok, landing = _reference(thrower, thetas)
    assert 0 < ok.sum() < len(ok)  # the limit falls among them
    speeds = thrower.operator(thetas, accelerations=False).qd[:, :, joint]
    assert np.abs(speeds).max() < 0.9 * VELOCITY_LIMITS[joint]  # decided by the position alone
    # the checked samples cannot decide them
    _assert_decided_by_the_exact_check(monkeypatch, thrower, thetas, ok, landing)
    thrower.close()


def test_without_exact_windows_every_theta_takes_the_operators_product(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the BLAS would not give the full product's bits on column windows, the release
    samples and the limit check come from the operator's full product: the same throws."""
    monkeypatch.setattr(kt, "_windows_exact", lambda *args: False)
    thrower = _thrower()
    assert not thrower.kinematic._windows_exact
    thetas = _proposals(thrower, (0.0, 60.0, 0.0, 120.0, 0.0, 400.0, 0.0), 150, seed=4)
    ok, landing = _reference(thrower, thetas)
    assert np.array_equal(thrower.kinematic.within_limits(thetas), ok)
    assert _same_bits(thrower.kinematic.landings(thetas), landing)
    thrower.close()


def test_windows_are_exact_on_this_machine() -> None:
    """The fast release samples are in use here (otherwise the speed figures do not apply)."""
    thrower = _thrower()
    assert thrower.kinematic._windows_exact
    thrower.close()


def test_a_rollout_that_overflows_is_an_error_as_in_the_scene() -> None:
    """A θ whose rollout is not finite is refused with the scene's error, not thrown."""
    thrower = _thrower()
    with np.errstate(all="ignore"):
        theta = thrower.dmp.theta * 1e306
        with pytest.raises(ValueError, match="finite"):
            _reference(thrower, theta[None])
        with pytest.raises(ValueError, match="finite"):
            thrower.kinematic.within_limits(theta[None])
    thrower.close()


@pytest.mark.parametrize("plane", [0.0, 2.76])
def test_kinematic_select_is_the_general_policy(plane: float) -> None:
    """The kinematic select (limit checks in rounds, one flight for the picks) against the
    general path (every candidate thrown in turn, rejections listed), the means' landings
    checked and thrown along with the proposals as on their own, also with a target plane
    so high that many throws within the limits never come down to it (then the learner goes on
    one proposal at a time, and some fall back to the mean or throw nothing)."""
    thrower = _thrower()
    if plane:
        thrower.scene.preset = thrower.scene.preset.with_(target_height=plane)
    dmp = thrower.dmp
    targets = np.tile([3.2, 0.0], (12, 1))
    fast = [PoWER(dmp.theta, dmp.slices, sigma_w=(0.0, 60.0, 0.0, 120.0, 0.0, 400.0, 0.0),
                  sigma_g=0.0, sigma_y0=0.0, seed=s) for s in range(12)]
    general = [PoWER.from_json(learner.to_json()) for learner in fast]
    kinds: list[str] = []
    no_landing = 0
    for _ in range(8):
        asked = np.arange(12)[::2]  # the means of some learners land along
        got = thrower.select(LearnerList(fast), targets, mean_landings=asked)
        want = thrower.select(LearnerList(general), targets, keep_rejected=True,
                              mean_landings=asked)
        for name in ("theta", "kind", "proposals", "landing", "signed_error", "lateral_error",
                     "mean_landing"):
            assert _same_bits(getattr(got, name), getattr(want, name)) if name != "kind" \
                else np.array_equal(got.kind, want.kind), name
        means = np.stack([learner.mean for learner in fast])
        assert _same_bits(got.mean_landing[asked], thrower.mean_landings(means[asked]))
        assert np.isnan(got.mean_landing[1::2]).all()
        kinds.extend(got.kind.tolist())
        no_landing += sum(r.kind == "no_landing" for rejected in want.rejected for r in rejected)
        for learner, twin, i in zip(fast, general, range(12), strict=True):
            if got.landed[i]:
                learner.update(Rating(got.theta[i], float(np.exp(-abs(got.signed_error[i])))))
                twin.update(Rating(want.theta[i], float(np.exp(-abs(want.signed_error[i])))))
    assert np.array_equal(fast[0].propose(), general[0].propose())
    if plane:  # throws within the limits that do not come down were passed over
        assert no_landing > 0
    thrower.close()
