"""The robot's limits (sim/limits.py) and the thrower holding external-executor throws to them."""

from __future__ import annotations

import numpy as np
import pytest

from sim.limits import JointLimits
from sim.robot import ACCELERATION_LIMITS, POSITION_LIMITS, VELOCITY_LIMITS
from study.config import parse_config
from study.learners import LearnerList
from study.thrower import Thrower, ThrowerSettings
from study.trajectory import TrajectoryPlanner, UnsafeTrajectoryError

EXTERNAL = '[throw]\nexecutor = "external"\nmode = "kinematic"\n'


def test_margin_scales_every_limit_and_names_the_first_one_left() -> None:
    limits = JointLimits.pa10(0.9)
    assert limits.position == pytest.approx([0.9 * v for v in POSITION_LIMITS])
    assert limits.velocity == pytest.approx([0.9 * v for v in VELOCITY_LIMITS])
    assert limits.acceleration == pytest.approx([0.9 * v for v in ACCELERATION_LIMITS])
    t = np.linspace(0.0, 1.0, 11)
    q, qd, qdd = np.zeros((11, 7)), np.zeros((11, 7)), np.zeros((11, 7))
    assert limits.first_violation(t, q, qd, qdd) is None
    qdd[4, 5] = 0.95 * ACCELERATION_LIMITS[5]  # within the data sheet, beyond the margin
    qd[6, 1] = 1.0  # later
    v = limits.first_violation(t, q, qd, qdd)
    assert v is not None and (v.joint, v.kind, v.time) == ("W1", "acceleration", 0.4)
    assert "rad/s²" in str(v)
    q[4, 6] = 5.0  # a position at the same sample comes first
    v = limits.first_violation(t, q, qd, qdd)
    assert v is not None and (v.joint, v.kind) == ("W2", "position")
    qd[0, 0] = np.nan  # NaN is never within a limit
    v = limits.first_violation(t, q, qd, qdd)
    assert v is not None and (v.joint, v.kind, v.time) == ("S1", "velocity", 0.0)
    with pytest.raises(ValueError, match="margin"):
        JointLimits.pa10(1.5)


def test_config_keys() -> None:
    config = parse_config(EXTERNAL + '[robot]\nspeed_margin = 0.8\n'
                          'acceleration_limits = [1, 2, 3, 4, 5, 6, 7]\nlease_seconds = 5\n')
    assert config.throw.executor == "external"
    assert config.robot.limits().acceleration == pytest.approx([0.8 * k for k in range(1, 8)])
    assert parse_config("").throw.executor == "pybullet"
    assert parse_config("").robot.speed_margin == 0.9
    with pytest.raises(ValueError, match="speed_margin"):
        parse_config("[robot]\nspeed_margin = 1.2\n")
    with pytest.raises(ValueError, match="executor"):
        parse_config('[throw]\nexecutor = "ros"\n')


def test_the_thrower_rejects_external_proposals_beyond_the_margin() -> None:
    """Large exploration: some proposals leave the margin limits (but not the data sheet's);
    the thrower rejects those too, so every throw it keeps is one the robot may execute."""
    config = parse_config(EXTERNAL + "[power]\nsigma_w = 120.0\nsigma_g = 0.05\nseed = 3\n")
    thrower = Thrower(ThrowerSettings.from_config(config))
    planner = TrajectoryPlanner(config)
    pybullet = Thrower(ThrowerSettings.from_config(parse_config(
        '[throw]\nmode = "kinematic"\n[power]\nsigma_w = 120.0\nsigma_g = 0.05\n')))
    thrown, rejected_only_by_margin = 0, 0
    for seed in range(12):
        learner = config.power.learner(thrower.dmp.theta, thrower.dmp.slices, seed)
        selection = thrower.select(LearnerList([learner]), np.array([[3.2, 0.0]]),
                                   keep_rejected=True)
        for r in selection.rejected[0]:
            if r.kind == "infeasible":
                traj = pybullet.operator(r.theta[None])
                if pybullet.scene.within_limits(traj.t, traj.q, traj.qd)[0]:
                    rejected_only_by_margin += 1
        if selection.kind[0]:
            thrown += 1
            planner.safe(selection.theta[0])  # raises if outside the limits
    assert thrown == 12
    assert rejected_only_by_margin > 0


def test_the_planner_refuses_an_unsafe_theta() -> None:
    planner = TrajectoryPlanner(parse_config(EXTERNAL))
    theta = np.array(planner.dmp.theta)
    theta[planner.dmp.slices.g] *= 3.0
    with pytest.raises(UnsafeTrajectoryError, match="outside the robot's limits: joint"):
        planner.safe(theta)
    safe = planner.safe(planner.dmp.theta, rate=500)
    assert np.allclose(np.diff(safe.t), 0.002) and safe.t[0] == 0.0
