"""DMP fit and rollout (study/dmp.py, paper eqs. 1–4).

The demonstration used throughout: 7 joints, T = 1.5 s sampled at 240 Hz, each joint a
minimum-jerk reach from y0_j to g_j (amplitudes −0.9 … 1.2 rad) plus a rest-to-rest swing
b_j sin²(πs) sin(2πs), s = t/T (b_j from 0.4 to −0.3 rad). It starts and ends at rest.
"""

from __future__ import annotations

import numpy as np
import pytest

from study.dmp import (
    ALPHA_X,
    ALPHA_Z,
    DMP,
    ParameterLayout,
    forcing_basis,
    kernel_centres,
    kernel_widths,
    phase,
)

DURATION = 1.5
RATE = 240.0
N_JOINTS = 7


def demonstration() -> tuple[np.ndarray, np.ndarray]:
    """The smooth 7-joint demonstration described in the module docstring: t (T,), Y (T, 7)."""
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    s = (t / DURATION)[:, None]
    start = np.linspace(-0.5, 0.8, N_JOINTS)
    goal = start + np.linspace(1.2, -0.9, N_JOINTS)
    swing = np.linspace(0.4, -0.3, N_JOINTS)
    min_jerk = 10 * s**3 - 15 * s**4 + 6 * s**5
    Y = start + (goal - start) * min_jerk + swing * np.sin(np.pi * s) ** 2 * np.sin(2 * np.pi * s)
    return t, Y


@pytest.fixture(scope="module")
def dmp() -> DMP:
    t, Y = demonstration()
    return DMP.fit(t, Y, n_kernels=25)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def test_fit_reproduces_the_demonstration(dmp: DMP) -> None:
    t, Y = demonstration()
    traj = dmp.rollout(dt=1 / RATE)
    np.testing.assert_allclose(traj.t, t, rtol=0, atol=1e-12)
    assert traj.q.shape == traj.qd.shape == traj.qdd.shape == (len(t), N_JOINTS)
    assert rms(traj.q - Y) <= 1e-3
    # The velocity follows too (against the demonstration's finite differences).
    Yd = np.gradient(Y, t, axis=0, edge_order=2)
    assert rms(traj.qd - Yd) <= 1e-2 * np.abs(Yd).max()


def test_fit_with_given_derivatives_matches_finite_differences(dmp: DMP) -> None:
    t, Y = demonstration()
    Yd = np.gradient(Y, t, axis=0, edge_order=2)
    Ydd = np.gradient(Yd, t, axis=0, edge_order=2)
    same = DMP.fit(t, Y, Yd=Yd, Ydd=Ydd)
    np.testing.assert_allclose(same.weights, dmp.weights, rtol=1e-12, atol=1e-9)


def test_rollout_starts_at_rest_at_y0(dmp: DMP) -> None:
    theta = dmp.theta.copy()
    theta[dmp.slices.y0] += 0.1
    traj = dmp.rollout(theta=theta)
    np.testing.assert_array_equal(traj.q[0], theta[dmp.slices.y0])
    np.testing.assert_array_equal(traj.qd[0], 0.0)


def test_goal_change_moves_the_resting_point_to_g(dmp: DMP) -> None:
    theta = dmp.theta.copy()
    theta[dmp.slices.g] += np.linspace(-0.4, 0.4, N_JOINTS)
    traj = dmp.rollout(theta=theta, duration=5 * dmp.tau)
    assert traj.t[-1] == pytest.approx(5 * dmp.tau)
    assert np.abs(traj.qd[-1]).max() <= 1e-4  # settled
    assert np.abs(traj.q[-1] - theta[dmp.slices.g]).max() <= 1e-3
    # …and the demonstration's goal is no longer where it rests.
    assert np.abs(traj.q[-1] - dmp.goal).max() >= 0.3


def test_doubling_tau_plays_the_same_path_in_twice_the_time(dmp: DMP) -> None:
    normal = dmp.rollout(dt=1 / RATE)
    slow = dmp.rollout(dt=1 / RATE, tau=2 * dmp.tau)
    assert len(slow.t) == 2 * len(normal.t) - 1
    assert slow.t[-1] == pytest.approx(2 * normal.t[-1])
    # Sample 2k of the slow rollout is at time 2·t_k.
    assert np.abs(slow.q[::2] - normal.q).max() <= 5e-5
    assert np.abs(2 * slow.qd[::2] - normal.qd).max() <= 5e-4
    assert np.abs(4 * slow.qdd[::2] - normal.qdd).max() <= 1e-2


def test_batch_rollout_equals_one_by_one_exactly(dmp: DMP) -> None:
    rng = np.random.default_rng(7)
    scale = dmp.slices.broadcast(w=20.0, g=0.05, y0=0.02)
    thetas = dmp.theta + scale * rng.standard_normal((300, dmp.slices.size))
    batch = dmp.rollout(theta=thetas)
    assert batch.q.shape == (300, len(batch.t), N_JOINTS)
    for i, theta in enumerate(thetas):
        single = dmp.rollout(theta=theta)
        np.testing.assert_array_equal(batch.q[i], single.q)
        np.testing.assert_array_equal(batch.qd[i], single.qd)
        np.testing.assert_array_equal(batch.qdd[i], single.qdd)
    # Any sub-batch gives the same rows too.
    part = dmp.rollout(theta=thetas[5:12])
    np.testing.assert_array_equal(part.q, batch.q[5:12])


def test_default_rollout_is_the_dmps_own_theta(dmp: DMP) -> None:
    np.testing.assert_array_equal(dmp.rollout().q, dmp.rollout(theta=dmp.theta).q)
    moved = dmp.theta + 0.01
    np.testing.assert_array_equal(dmp.with_theta(moved).rollout().q, dmp.rollout(theta=moved).q)


def test_rollout_duration_rounds_to_whole_steps(dmp: DMP) -> None:
    traj = dmp.rollout(dt=0.01, duration=0.5)
    assert len(traj.t) == 51
    assert traj.t[-1] == pytest.approx(0.5)


def test_layout_names_the_parts_and_round_trips() -> None:
    layout = ParameterLayout(n_joints=3, n_kernels=4)
    assert layout.size == 18
    assert (layout.w, layout.g, layout.y0) == (slice(0, 12), slice(12, 15), slice(15, 18))
    rng = np.random.default_rng(0)
    w, g, y0 = rng.random((2, 3, 4)), rng.random((2, 3)), rng.random((2, 3))
    theta = layout.pack(w, g, y0)
    assert theta.shape == (2, 18)
    np.testing.assert_array_equal(theta[1, layout.w], w[1].ravel())
    back = layout.unpack(theta)
    for part, original in zip(back, (w, g, y0), strict=True):
        np.testing.assert_array_equal(part, original)


def test_layout_broadcasts_per_part_and_per_joint_values() -> None:
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    vector = layout.broadcast(w=[1.0, 2.0], g=0.5, y0=0.25)
    np.testing.assert_array_equal(vector, [1, 1, 1, 2, 2, 2, 0.5, 0.5, 0.25, 0.25])
    with pytest.raises(ValueError, match="one per joint"):
        layout.broadcast(w=[1.0, 2.0, 3.0], g=0.5, y0=0.25)


def test_wrong_shapes_are_rejected_with_the_expected_size(dmp: DMP) -> None:
    with pytest.raises(ValueError, match="189 values"):
        dmp.rollout(theta=np.zeros(10))
    with pytest.raises(ValueError, match=r"Y \(T, J\)"):
        DMP.fit(np.arange(50.0), np.zeros(50))
    with pytest.raises(ValueError, match="strictly increasing"):
        DMP.fit(np.zeros(50), np.zeros((50, 2)))


def test_kernels_are_evenly_spaced_in_time_and_overlap_at_one_over_e() -> None:
    centres = kernel_centres(25, alpha_x=2.0)
    times = -np.log(centres) / 2.0  # the phase inverted, in units of τ
    np.testing.assert_allclose(np.diff(times), 1 / 24)
    widths = kernel_widths(centres)
    np.testing.assert_allclose(np.exp(-widths[:-1] * np.diff(centres) ** 2), np.exp(-1))
    assert widths[-1] == widths[-2]
    basis = forcing_basis(phase(np.linspace(0, 1.5, 10), 1.5, 2.0), 25, 2.0)
    np.testing.assert_allclose(basis.sum(axis=1), phase(np.linspace(0, 1.5, 10), 1.5, 2.0))


def test_operator_equals_the_rollout_and_is_batch_independent(dmp: DMP) -> None:
    rng = np.random.default_rng(4)
    thetas = dmp.theta + rng.normal(0.0, [5.0] * 175 + [0.05] * 14, (40, dmp.theta.size))
    operator = dmp.operator(dt=1 / RATE)
    fast, slow = operator(thetas), dmp.rollout(dt=1 / RATE, theta=thetas)
    np.testing.assert_array_equal(fast.t, slow.t)
    scale = {name: np.abs(getattr(slow, name)).max() for name in ("q", "qd", "qdd")}
    for name in ("q", "qd", "qdd"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0,
                                   atol=1e-12 * scale[name])
    for i in (0, 17, 39):  # each rollout of a batch equals the same θ alone, bit for bit
        alone = operator(thetas[i])
        assert alone.q.shape == (len(slow.t), N_JOINTS)
        np.testing.assert_array_equal(alone.q, fast.q[i])
        np.testing.assert_array_equal(alone.qd, fast.qd[i])
        np.testing.assert_array_equal(operator(thetas[i: i + 3]).qdd[0], fast.qdd[i])
    lean = operator(thetas[:5], accelerations=False)
    np.testing.assert_array_equal(lean.q, fast.q[:5])
    np.testing.assert_array_equal(lean.qd, fast.qd[:5])
    assert np.isnan(lean.qdd).all()


# ---- found by mutation testing (docs/mutation.md): what the tests above left open


def test_fit_starts_at_the_first_sample_and_ends_at_the_last() -> None:
    t, Y = demonstration()
    fitted = DMP.fit(t, Y)  # not the module's fixture: mutmut credits a fit to its caller
    np.testing.assert_array_equal(fitted.start, Y[0])  # y0 = Y(t_0), g = Y(t_end), exactly
    np.testing.assert_array_equal(fitted.goal, Y[-1])
    assert fitted.tau == DURATION


def test_fit_measures_time_from_the_first_sample(dmp: DMP) -> None:
    t, Y = demonstration()
    late = DMP.fit(t + 2.0, Y)  # the same movement recorded from t = 2 s
    assert late.tau == pytest.approx(DURATION, abs=1e-12)
    # measured: 7e-14 of the largest weight (the shifted times' rounding)
    np.testing.assert_allclose(late.weights, dmp.weights, rtol=0,
                               atol=1e-11 * np.abs(dmp.weights).max())


def test_fit_needs_at_least_as_many_samples_as_kernels() -> None:
    t = np.linspace(0.0, 1.0, 25)
    Y = np.stack([t**3 * (10 - 15 * t + 6 * t**2), 0.5 * t], axis=1)
    fitted = DMP.fit(t, Y, n_kernels=25)  # exactly K samples: a square least-squares problem
    assert fitted.weights.shape == (2, 25)
    with pytest.raises(ValueError) as refused:
        DMP.fit(t[:24], Y[:24], n_kernels=25)
    assert str(refused.value) == "t must be strictly increasing with at least 25 samples"


def test_given_derivatives_enter_the_forcing_target_of_eq_1(dmp: DMP) -> None:
    """f_target = τ²Ÿ − α_z(β_z(g − Y) − τẎ): a velocity larger by δ adds α_z·τ·δ to the target,
    an acceleration larger by δ adds τ²·δ, and the least-squares weights follow linearly."""
    t, Y = demonstration()
    Yd = np.gradient(Y, t, axis=0, edge_order=2)
    Ydd = np.gradient(Yd, t, axis=0, edge_order=2)
    basis = forcing_basis(phase(t, DURATION, ALPHA_X), 25, ALPHA_X)
    delta = np.sin(np.pi * t / DURATION)[:, None] * np.linspace(0.1, 0.7, N_JOINTS)
    for given, gain in (({"Yd": Yd + delta, "Ydd": Ydd}, ALPHA_Z * DURATION),
                        ({"Yd": Yd, "Ydd": Ydd + delta}, DURATION**2)):
        moved = DMP.fit(t, Y, **given)
        expected = np.linalg.lstsq(basis, gain * delta, rcond=None)[0].T
        # measured: agree to 6e-13 of the change's largest weight (166 and 5.2)
        np.testing.assert_allclose(moved.weights - dmp.weights, expected, rtol=0,
                                   atol=1e-10 * np.abs(expected).max())
        assert np.abs(expected).max() > 1.0  # a change the check can see


def test_non_default_constants_are_kept_by_fit_and_with_theta() -> None:
    t, Y = demonstration()
    slow = DMP.fit(t, Y, alpha_z=30.0, alpha_x=3.0)
    assert (slow.alpha_z, slow.alpha_x, slow.beta_z) == (30.0, 3.0, 7.5)
    assert rms(slow.rollout(dt=1 / RATE).q - Y) <= 1e-4  # its own constants (measured 2.3e-5)
    moved = slow.theta + 0.01
    again = slow.with_theta(moved)
    assert (again.alpha_z, again.alpha_x, again.tau) == (30.0, 3.0, DURATION)
    np.testing.assert_array_equal(again.rollout().q, slow.rollout(theta=moved).q)


def test_rollout_satisfies_eq_1_at_every_sample(dmp: DMP) -> None:
    """τ²q̈ = α_z(β_z(g − q) − τq̇) + f(x), f = forcing_basis·w: the accelerations returned are
    the equation's, with the signs of the spring and the damper."""
    traj = dmp.rollout(dt=1 / RATE)
    f = forcing_basis(phase(traj.t, dmp.tau, dmp.alpha_x), dmp.n_kernels, dmp.alpha_x) \
        @ dmp.weights.T
    rhs = dmp.alpha_z * (dmp.beta_z * (dmp.goal - traj.q) - dmp.tau * traj.qd) + f
    # measured: 1.5e-14 of the largest term
    np.testing.assert_allclose(dmp.tau**2 * traj.qdd, rhs, rtol=0, atol=1e-12 * np.abs(rhs).max())
    # …and they are the derivative of the velocities (measured: 0.66 % of the largest, the
    # finite differences' error)
    np.testing.assert_allclose(traj.qdd, np.gradient(traj.qd, traj.t, axis=0, edge_order=2),
                               rtol=0, atol=0.02 * np.abs(traj.qdd).max())


def test_rollout_refuses_a_bad_time_grid_with_its_message(dmp: DMP) -> None:
    message = "dt and tau must be positive and duration not negative"
    for bad in ({"dt": 0.0}, {"dt": -0.01}, {"tau": 0.0}, {"tau": -1.0}, {"duration": -0.01},
                {"tau": 0.0, "duration": 1.0}):
        with pytest.raises(ValueError) as refused:
            dmp.rollout(**bad)
        assert str(refused.value) == message, bad
    at_once = dmp.rollout(duration=0.0)  # just the start
    assert at_once.q.shape == (1, N_JOINTS)
    np.testing.assert_array_equal(at_once.q[0], dmp.start)
    quick = dmp.rollout(dt=1 / RATE, tau=0.5)  # a τ under 1 s is fine
    # measured: ends 5.4e-5 rad from the goal, as the 1.5 s demonstration does
    assert len(quick.t) == 121 and np.abs(quick.q[-1] - dmp.goal).max() <= 1e-3


def test_operator_takes_the_rollouts_time_grid(dmp: DMP) -> None:
    grid = {"dt": 1 / 120, "tau": 2.0, "duration": 2.5}
    operator = dmp.operator(**grid)
    slow = dmp.rollout(theta=dmp.theta, **grid)
    assert len(operator.t) == 301
    np.testing.assert_array_equal(operator.t, slow.t)
    fast = operator(dmp.theta)
    for name in ("q", "qd", "qdd"):  # measured: 1.3e-14 of the largest
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0,
                                   atol=1e-12 * np.abs(getattr(slow, name)).max())


def test_operator_of_one_theta_returns_its_times_and_accelerations(dmp: DMP) -> None:
    operator = dmp.operator(dt=1 / RATE)
    one, batch = operator(dmp.theta), operator(dmp.theta[None, :])
    assert one.t is operator.t
    np.testing.assert_array_equal(one.qdd, batch.qdd[0])
    for array in (operator.t, operator.matrix):  # documented read-only: shared by all rollouts
        assert not array.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0


def test_any_numeric_input_gives_the_float64_result_of_the_same_values(dmp: DMP) -> None:
    """float32 logs or integer lists are converted first: the DMP, θ and the rollouts are the
    float64 ones of the same values, bit for bit (numpy would otherwise compute in float32)."""
    t, Y = demonstration()
    t32, Y32 = t.astype(np.float32), Y.astype(np.float32)
    Yd = np.gradient(Y, t, axis=0, edge_order=2)
    Ydd = np.gradient(Yd, t, axis=0, edge_order=2)
    for given in ({}, {"Yd": Yd.astype(np.float32), "Ydd": Ydd.astype(np.float32)}):
        low = DMP.fit(t32, Y32, **given)
        same = DMP.fit(t32.astype(float), Y32.astype(float),
                       **{k: v.astype(float) for k, v in given.items()})
        for name in ("weights", "goal", "start"):
            assert getattr(low, name).dtype == np.float64
            np.testing.assert_array_equal(getattr(low, name), getattr(same, name))
        assert low.tau == same.tau
    x = phase(t32, DURATION, ALPHA_X)
    assert x.dtype == np.float64
    np.testing.assert_array_equal(x, phase(t32.astype(float), DURATION, ALPHA_X))
    theta32 = dmp.theta.astype(np.float32)
    parts = dmp.slices.unpack(theta32)
    assert [p.dtype for p in parts] == [np.float64] * 3
    for name in ("q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(dmp.rollout(theta=theta32), name),
                                      getattr(dmp.rollout(theta=theta32.astype(float)), name))
    layout = ParameterLayout(n_joints=2, n_kernels=2)
    for kind in (int, np.float32):  # all parts integer, or all float32
        packed = layout.pack(np.array([[1, 2], [3, 4]], dtype=kind), np.array([5, 6], dtype=kind),
                             np.array([7, 8], dtype=kind))
        assert packed.dtype == np.float64
        np.testing.assert_array_equal(packed, [1, 2, 3, 4, 5, 6, 7, 8])


def test_pack_refuses_each_part_of_the_wrong_shape_with_the_shapes() -> None:
    layout = ParameterLayout(n_joints=3, n_kernels=4)
    w, g, y0 = np.zeros((3, 4)), np.zeros(3), np.zeros(3)
    for bad, got in (((np.zeros((2, 4)), g, y0), "(2, 4), (3,), (3,)"),
                     ((w, np.zeros(2), y0), "(3, 4), (2,), (3,)"),
                     ((w, g, np.zeros(4)), "(3, 4), (3,), (4,)")):
        with pytest.raises(ValueError) as refused:
            layout.pack(*bad)
        assert str(refused.value) == f"expected w (..., 3, 4), g and y0 (..., 3); got {got}"
