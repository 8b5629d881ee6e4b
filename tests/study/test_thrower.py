"""study.thrower: the configured demonstration, and one re-proposal policy for web and batch."""

from __future__ import annotations

import numpy as np
import pytest

from study.config import parse_config
from study.learners import LearnerList
from study.learners.power import PoWER
from study.thrower import (
    MAX_PROPOSALS,
    PROPOSAL_ROUNDS,
    Thrower,
    ThrowerSettings,
)


def _thrower(toml: str = "") -> Thrower:
    return Thrower(ThrowerSettings.from_config(parse_config(toml), mode="kinematic"))


@pytest.mark.parametrize(("toml", "landing"), [("", 3.2), ('[throw]\ndemonstration = "short"\n',
                                                            1.9887),
                                                ("[targets]\ndistances = [2.0, 3.0]\n", 2.5)])
def test_the_dmp_reproduces_the_chosen_demonstration(toml: str, landing: float) -> None:
    """The learner starts at the DMP of the configured demonstration: its noise-free rollout
    lands where the demonstration does (centre of the target range by default) to 3 mm: the
    fit of 25 kernels per joint moves the landing by 2.3 mm (centre) and 1.4 mm (short)."""
    thrower = _thrower(toml)
    traj = thrower.operator(thrower.dmp.theta[None], accelerations=False)
    result = thrower.scene.throw_batch(traj.t, traj.q, qd=traj.qd, mode="kinematic",
                                       release_time=thrower.release_time, targets=(landing, 0.0))
    assert abs(result.signed_error[0]) < 0.003
    thrower.close()


def test_the_proposal_rounds_spend_exactly_the_limit() -> None:
    assert sum(PROPOSAL_ROUNDS) == MAX_PROPOSALS


def test_select_rejects_and_reports_in_order_then_falls_back_to_the_mean() -> None:
    """A learner whose every proposal leaves the speed limits: MAX_PROPOSALS rejected
    proposals, each with its violation, then the mean is thrown (MAX_PROPOSALS + 1 proposals)."""
    thrower = _thrower()
    dmp = thrower.dmp
    wild = PoWER(dmp.theta, dmp.slices, sigma_w=5000.0, sigma_g=0.0, sigma_y0=0.0, seed=3)
    twin = PoWER.from_json(wild.to_json())
    sel = thrower.select(LearnerList([wild]), np.array([[3.2, 0.0]]), keep_rejected=True)
    assert sel.kind.tolist() == ["mean"] and sel.proposals.tolist() == [MAX_PROPOSALS + 1]
    assert len(sel.rejected[0]) == MAX_PROPOSALS
    assert all(r.kind == "infeasible" and " beyond ±" in r.violation for r in sel.rejected[0])
    assert np.array_equal(np.stack([r.theta for r in sel.rejected[0]]),
                          twin.propose(MAX_PROPOSALS))  # in the order they were drawn
    assert np.array_equal(sel.theta[0], wild.mean)
    # the generator moved past exactly the proposals used
    assert np.array_equal(wild.propose(), twin.propose())
    thrower.close()


def test_mean_landings_are_the_noise_free_rollouts_of_the_means() -> None:
    thrower = _thrower()
    dmp = thrower.dmp
    learner = PoWER(dmp.theta, dmp.slices, sigma_w=30.0, sigma_g=0.0, sigma_y0=0.0, seed=1)
    wild = PoWER(dmp.theta, dmp.slices, sigma_w=5000.0, sigma_g=0.0, sigma_y0=0.0, seed=3)
    means = np.stack([dmp.theta, learner.propose(), wild.propose()])
    landing = thrower.mean_landings(means)
    for i in range(2):
        traj = thrower.operator(means[i][None], accelerations=False)
        one = thrower.scene.throw(traj.t, traj.q[0], qd=traj.qd[0], mode="kinematic",
                                  release_time=thrower.release_time)
        assert np.array_equal(landing[i], one.landing)
    assert abs(landing[0, 0] - 3.2) < 0.003
    assert np.isnan(landing[2]).all()  # outside the speed limits: no landing
    thrower.close()
