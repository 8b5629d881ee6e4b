"""The thrower: the DMP of the demonstration, its rollout, the scene, and the re-proposal policy.

Both the web engine (one participant's run, :mod:`server.participants.engine`) and the batch
runner (many simulated trials in lockstep, :mod:`study.batch.runner`) throw through one
:class:`Thrower`, so a participant's run and the dashboard's simulated-rater baseline of the
same configuration see exactly the same throws for the same learner.

A throw is θ → DMP rollout q(t), q̇(t) at the configuration's ``dt`` (:meth:`study.dmp.DMP.operator`)
→ the joint-limit check → the scene (kinematic or dynamic, :class:`sim.ThrowScene`) → the landing.

Re-proposals (:meth:`Thrower.select`). A learner's exploration (PoWER's) can leave the PA-10's
joint or speed limits; such a throw is never executed, never rated, and never enters the
learner's history (the paper warns that large exploration makes trajectories that could damage
a robot). For a
real robot (``[throw] executor = "external"``) the limits are stricter: the ``[robot]`` margin on
positions and speeds, and accelerations too (:attr:`ThrowerSettings.robot_limits`). A throw
whose ball never comes down through the target plane is treated alike. The learner then
proposes again, up to :data:`MAX_PROPOSALS` times per iteration; if every proposal is rejected
the iteration throws the current mean θ_m; only if that too is rejected can nothing be thrown.
Upcoming proposals are peeked a few at a time (:data:`PROPOSAL_ROUNDS`,
:meth:`study.learners.Learner.peek`), rolled out and limit-checked together, and only the first
within limits is executed; the generator then skips past the proposals used, so every learner
sees exactly the proposals it would have drawn one at a time. In kinematic mode the rounds only
check the limits (:mod:`study.kinematic_throws`) and every learner's pick is thrown in one
flight at the end; a pick whose ball does not come down sends that learner on one proposal at
a time, so the throw is still the one of proposing one at a time.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from sim import PhysicsMode, ThrowResult, ThrowScene
    from sim.limits import JointLimits
    from study.config import StudyConfig
    from study.dmp import DMP, RolloutOperator
    from study.kinematic_throws import KinematicThrows
    from study.learners import BatchLearners

MAX_PROPOSALS = 20
"""Proposals per iteration before the thrower falls back to the learner's mean θ_m."""

PROPOSAL_ROUNDS = (1, 1, 2, 4, 12)
"""Proposals peeked per learner in each round of :meth:`Thrower.select` (they add up to
:data:`MAX_PROPOSALS`).

Speed only, never results: a learner takes the first proposal of a round that lands, exactly as
proposing one at a time would. Most iterations need one proposal, some two or three; doubling
rounds waste few rollouts and need few rounds; the last covers the rare mean that sits at a
speed limit."""

NO_LANDING = "the ball never comes down through the target plane"
"""Why a throw within the limits is rejected when its ball does not come down to the target."""

Kind = Literal["explore", "mean"]
"""What a thrown θ is: a learner's proposal, or the fallback to the mean θ_m."""
RejectedKind = Literal["infeasible", "no_landing"]
"""Why a proposal was not thrown: outside the limits, or no landing on the target plane."""


@dataclass(frozen=True)
class ThrowerSettings:
    """What a thrower is built from (the ``[dmp]``, ``[throw]`` and ``[targets]`` sections).

    Lengths in metres, times in seconds.
    """

    n_kernels: int
    alpha_z: float
    alpha_x: float
    dt: float
    """Sample interval of the DMP rollout sent to the robot."""
    scene_preset: str
    """``"sim"`` or ``"real"`` (:data:`sim.PRESETS`)."""
    target_radius: float
    ball_radius: float | None
    release_time: float | None
    """When the hand lets go; ``None``: the demonstration's release time."""
    mode: PhysicsMode
    demonstration: str = "centre"
    """``"centre"``, ``"short"`` or a recorded demonstration's path
    (:func:`sim.demonstration.choose_demonstration`)."""
    demonstration_landing: float | None = None
    """Where a ``"centre"`` demonstration lands (m): the centre of the target range."""
    robot_limits: JointLimits | None = None
    """With the ``external`` executor, the limits a throw for the real robot must keep
    (``[robot]``: the data-sheet limits times the margin, and accelerations); a proposal that
    leaves them is rejected like one outside the scene's limits. ``None``: the scene's limits."""

    @classmethod
    def from_config(cls, config: StudyConfig, mode: PhysicsMode | None = None) -> ThrowerSettings:
        """The thrower of a study configuration (its ``[throw] mode`` unless ``mode`` is given)."""
        targets, dmp, throw = config.targets, config.dmp, config.throw
        return cls(
            n_kernels=int(dmp.n_kernels),
            alpha_z=float(dmp.alpha_z),
            alpha_x=float(dmp.alpha_x),
            dt=float(throw.dt),
            scene_preset="real" if targets.preset == "real" else "sim",
            target_radius=float(targets.radius),
            ball_radius=float(targets.ball_diameter) / 2,
            release_time=None if throw.release_time is None else float(throw.release_time),
            mode=throw.mode if mode is None else mode,
            demonstration=throw.demonstration,
            demonstration_landing=(min(targets.distances) + max(targets.distances)) / 2,
            robot_limits=config.robot.limits() if throw.executor == "external" else None,
        )


@dataclass(frozen=True)
class Rejected:
    """A proposal that was not thrown, and why."""

    kind: RejectedKind
    theta: NDArray[np.float64]
    violation: str
    """The first limit it leaves (:class:`sim.Violation` as text), or :data:`NO_LANDING`."""


@dataclass
class Selection:
    """What became of B learners' proposals in one iteration (row ``i``: learner ``i``).

    A row with ``kind == ""`` threw nothing: every proposal and the mean were rejected; its
    ``theta`` is then the mean and its landing fields are NaN.
    """

    theta: NDArray[np.float64]
    """(B, n_params) the thrown θ."""
    kind: NDArray[np.str_]
    """(B,) ``"explore"``, ``"mean"`` (:data:`Kind`) or ``""``."""
    proposals: NDArray[np.int64]
    """(B,) proposals the iteration took (``MAX_PROPOSALS + 1`` when it fell back to the mean)."""
    landing: NDArray[np.float64]
    """(B, 2) where the ball came down (m)."""
    signed_error: NDArray[np.float64]
    """(B,) along base → target (m, positive = long)."""
    lateral_error: NDArray[np.float64]
    """(B,) across it (m)."""
    mean_landing: NDArray[np.float64] | None = None
    """(B, 2) where the asked-for learners' means θ_m land (:meth:`Thrower.mean_landings`; NaN
    in the other rows), or ``None`` when none were asked for."""
    rejected: list[list[Rejected]] = field(default_factory=list)
    """Per learner, the rejected proposals in order (only when asked for)."""
    results: list[ThrowResult | None] = field(default_factory=list)
    """Per learner, the scene's full result of the thrown θ with its frames (only when asked)."""

    @property
    def landed(self) -> NDArray[np.bool_]:
        """(B,) whether something was thrown and came down."""
        return np.asarray(self.kind != "")

    @classmethod
    def empty(cls, b: int, n_params: int) -> Selection:
        """B rows of nothing thrown yet."""
        return cls(theta=np.zeros((b, n_params)), kind=np.full(b, "", dtype="<U7"),
                   proposals=np.zeros(b, dtype=np.int64), landing=np.full((b, 2), np.nan),
                   signed_error=np.full(b, np.nan), lateral_error=np.full(b, np.nan))


def _add_ms(timings: dict[str, float] | None, name: str, t0: float) -> None:
    if timings is not None:
        timings[name] = timings.get(name, 0.0) + (time.perf_counter() - t0) * 1000.0


class Thrower:
    """The demonstration's DMP thrown in one scene, with the one re-proposal policy.

    Args:
        settings: the DMP, rollout, scene and physics mode.
    """

    def __init__(self, settings: ThrowerSettings) -> None:
        from sim import ThrowScene, choose_demonstration
        from study.dmp import DMP

        self.settings = settings
        demo = choose_demonstration(settings.demonstration,
                                    centre=settings.demonstration_landing,
                                    preset=settings.scene_preset)
        self.dmp: DMP = DMP.fit(demo.t, demo.q, n_kernels=settings.n_kernels,
                                alpha_z=settings.alpha_z, alpha_x=settings.alpha_x)
        """The DMP fitted to the demonstration; its θ is every learner's start."""
        self.operator: RolloutOperator = self.dmp.operator(settings.dt)
        """θ → rollout at ``settings.dt``, one matrix product per rollout."""
        self.release_time = float(demo.release_time if settings.release_time is None
                                  else settings.release_time)
        self.scene: ThrowScene = ThrowScene(settings.scene_preset,
                                            target_radius=settings.target_radius,
                                            ball_radius=settings.ball_radius)

    @property
    def mode(self) -> PhysicsMode:
        """How throws are executed: ``"kinematic"`` or ``"dynamic"``."""
        return self.settings.mode

    def select(self, learners: BatchLearners, targets: NDArray[np.float64], *,
               keep_rejected: bool = False, with_frames: bool = False,
               timings: dict[str, float] | None = None,
               mean_landings: NDArray[np.intp] | None = None) -> Selection:
        """Each learner's throw of this iteration, under the re-proposal policy (module doc).

        Args:
            learners: B learners; each one's generator ends past the proposals it used.
            targets: (B, 2) target centres (m).
            keep_rejected: also list each learner's rejected proposals with the reason.
            with_frames: execute one throw at a time with frames (what a 3D view records);
                otherwise as one batch (vectorised in kinematic mode).
            timings: if given, milliseconds spent are added under ``learner``, ``rollout``
                and ``sim``.
            mean_landings: learners whose means θ_m also land (:meth:`mean_landings`, into
                :attr:`Selection.mean_landing`); in kinematic mode in the proposals' first
                limit check and their flight (the same landings, fewer calls).
        """
        if self.mode == "kinematic" and not (keep_rejected or with_frames) \
                and self.settings.robot_limits is None:
            return self._select_kinematic(learners, targets, timings, mean_landings)
        b = targets.shape[0]
        selection = Selection.empty(b, self.dmp.theta.size)
        if mean_landings is not None:
            selection.mean_landing = np.full((b, 2), np.nan)
            if mean_landings.size:
                selection.mean_landing[mean_landings] = \
                    self.mean_landings(learners.means[mean_landings])
        if keep_rejected:
            selection.rejected = [[] for _ in range(b)]
        if with_frames:
            selection.results = [None] * b
        pending = np.arange(b)
        for size in PROPOSAL_ROUNDS:
            if pending.size == 0:
                break
            t0 = time.perf_counter()
            candidates = learners.peek(size, pending).reshape(pending.size * size, -1)
            _add_ms(timings, "learner", t0)
            used = self._first_landing(candidates, targets, pending, size, "explore", selection,
                                       keep_rejected, with_frames, timings)
            t0 = time.perf_counter()
            learners.skip(used, pending)
            _add_ms(timings, "learner", t0)
            selection.proposals[pending] += used
            pending = pending[selection.kind[pending] == ""]
        if pending.size:
            means = learners.means[pending]
            selection.theta[pending] = means
            self._first_landing(means, targets, pending, 1, "mean", selection, keep_rejected,
                                with_frames, timings)
            selection.proposals[pending] += 1
        return selection

    def _select_kinematic(self, learners: BatchLearners, targets: NDArray[np.float64],
                          timings: dict[str, float] | None,
                          mean_rows: NDArray[np.intp] | None) -> Selection:
        """:meth:`select` when a throw is closed-form ballistics (:attr:`kinematic`): the
        rounds check the limits only, and each learner's first proposal within them (or its
        mean) is then thrown, all in one flight. A ball released within the limits that does
        not come down through the target plane (it would have to be released below it) sends
        its learner on, one proposal at a time: the same throw as proposing one at a time.
        The means of ``mean_rows`` are checked with the first round and fly with the picks."""
        b, kinematic = targets.shape[0], self.kinematic
        selection = Selection.empty(b, self.dmp.theta.size)
        means = learners.means
        asked = np.zeros(0, dtype=np.intp) if mean_rows is None else mean_rows
        mean_thetas, mean_within = means[asked], np.zeros(asked.size, dtype=bool)
        pending = np.arange(b)
        for size in PROPOSAL_ROUNDS:
            if pending.size == 0:
                break
            t0 = time.perf_counter()
            candidates = learners.peek(size, pending)
            _add_ms(timings, "learner", t0)
            t0 = time.perf_counter()
            flat = candidates.reshape(pending.size * size, -1)
            if size == PROPOSAL_ROUNDS[0] and asked.size:  # the means along with the first round
                ok = kinematic.within_limits(np.concatenate([flat, mean_thetas]))
                mean_within, ok = ok[flat.shape[0]:], ok[:flat.shape[0]]
            else:
                ok = kinematic.within_limits(flat)
            _add_ms(timings, "rollout", t0)
            ok = ok.reshape(pending.size, size)
            found, first = ok.any(axis=1), ok.argmax(axis=1)
            used = np.where(found, first + 1, size)
            t0 = time.perf_counter()
            learners.skip(used, pending)
            _add_ms(timings, "learner", t0)
            selection.proposals[pending] += used
            rows = np.flatnonzero(found)
            selection.theta[pending[rows]] = candidates[rows, first[rows]]
            selection.kind[pending[rows]] = "explore"
            pending = pending[~found]
        if pending.size:
            selection.theta[pending] = means[pending]
            selection.proposals[pending] += 1
            within = kinematic.within_limits(selection.theta[pending])
            selection.kind[pending[within]] = "mean"
        thrown = np.flatnonzero(selection.landed)
        if mean_rows is not None:
            selection.mean_landing = np.full((b, 2), np.nan)
        flying = asked[mean_within]
        t0 = time.perf_counter()
        landed, mean_landing = self._land(selection, thrown, targets, also=means[flying])
        _add_ms(timings, "sim", t0)
        if selection.mean_landing is not None:
            selection.mean_landing[flying] = mean_landing
        for trial in thrown[~landed].tolist():
            self._go_on_one_at_a_time(learners, targets, trial, selection)
        return selection

    def _land(self, selection: Selection, trials: NDArray[np.intp],
              targets: NDArray[np.float64], also: NDArray[np.float64] | None = None
              ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Throw these trials' θ (within the limits) and write where they land into
        ``selection``; which came down (the others' kind is cleared), and where the θ of
        ``also`` (within the limits too) land, in the same flight (NaN: not coming down)."""
        from sim.kinematics import errors

        thetas = selection.theta[trials]
        if also is not None and also.size:
            thetas = np.concatenate([thetas, also])
        landing, extra = np.split(self.kinematic.land(thetas), [trials.size])
        signed, lateral = errors(landing, targets[trials])
        landed = np.isfinite(signed)
        selection.landing[trials] = landing
        selection.signed_error[trials] = signed
        selection.lateral_error[trials] = lateral
        selection.kind[trials[~landed]] = ""
        return landed, extra

    def _go_on_one_at_a_time(self, learners: BatchLearners, targets: NDArray[np.float64],
                             trial: int, selection: Selection) -> None:
        """Trial ``trial``'s throw within the limits did not come down: its next proposals one
        at a time, then its mean, as :meth:`select` would go on (rare)."""
        row = np.array([trial])
        while selection.proposals[trial] < MAX_PROPOSALS:
            selection.theta[trial] = learners.peek(1, row)[0, 0]
            learners.skip(np.ones(1, dtype=np.int64), row)
            selection.proposals[trial] += 1
            if self.kinematic.within_limits(selection.theta[row])[0]:
                selection.kind[trial] = "explore"
                if self._land(selection, row, targets)[0][0]:
                    return
        if selection.proposals[trial] == MAX_PROPOSALS:  # the mean was not tried yet
            selection.theta[trial] = learners.means[trial]
            selection.proposals[trial] += 1
            if self.kinematic.within_limits(selection.theta[row])[0]:
                selection.kind[trial] = "mean"
                if self._land(selection, row, targets)[0][0]:
                    return
        selection.theta[trial] = learners.means[trial]
        selection.kind[trial] = ""
        selection.landing[trial] = np.nan
        selection.signed_error[trial] = np.nan
        selection.lateral_error[trial] = np.nan

    def within_limits(self, thetas: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(B,) which of B θ (B, n_params) keep the limits this thrower holds a throw to (the
        scene's, or with the ``external`` executor the robot's), as :meth:`select` decides:
        what a learner may ask to keep its proposals within the limits."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        robot_limits = self.settings.robot_limits
        if robot_limits is None:
            return self.kinematic.within_limits(thetas)
        traj = self.operator(thetas, accelerations=True)
        return np.array([v is None for v in robot_limits.violations(traj.t, traj.q, traj.qd,
                                                                    traj.qdd)], dtype=bool)

    def mean_landings(self, means: NDArray[np.float64]) -> NDArray[np.float64]:
        """Where the noise-free rollouts of B means θ_m land (B, 2), NaN where outside the limits
        or not coming down: the policy a learner has learnt, without its exploration.

        Always kinematic (forward kinematics at the release and closed-form ballistics, which
        agree with the dynamic scene to well under a millimetre): cheap enough for every
        iteration of every trial.
        """
        return self.kinematic.landings(np.atleast_2d(np.asarray(means, dtype=float)))

    @functools.cached_property
    def kinematic(self) -> KinematicThrows:
        """Kinematic throws of many θ at once that reuse the joints they share
        (:mod:`study.kinematic_throws`): bit for bit the rollout thrown by the scene."""
        from study.kinematic_throws import KinematicThrows

        return KinematicThrows(self.operator, self.scene, self.release_time)

    def _first_landing(self, candidates: NDArray[np.float64], targets: NDArray[np.float64],
                       trials: NDArray[np.intp], size: int, kind: Kind, selection: Selection,
                       keep_rejected: bool, with_frames: bool,
                       timings: dict[str, float] | None) -> NDArray[np.int64]:
        """For ``n`` learners with ``size`` candidate θ each (rows learner-major): throw the
        first that lands, as throwing them one after the other would find it, executing as few
        as possible, and write it into ``selection``; the candidates used per learner.

        All candidates are rolled out and limit-checked at once (cheap); then only the first
        within-limits candidate of each learner is thrown, and the next only where that one did
        not come down (rare): a dynamic throw costs milliseconds.
        """
        n = trials.size
        robot_limits = self.settings.robot_limits
        t0 = time.perf_counter()
        traj = self.operator(candidates, accelerations=robot_limits is not None)
        if robot_limits is not None:  # within the margins, so within the scene's limits too
            violations = robot_limits.violations(traj.t, traj.q, traj.qd, traj.qdd)
            ok = np.array([v is None for v in violations]).reshape(n, size)
        elif keep_rejected:
            violations = self.scene.violations(traj.t, traj.q, traj.qd)
            ok = np.array([v is None for v in violations]).reshape(n, size)
        else:
            ok = self.scene.within_limits(traj.t, traj.q, traj.qd).reshape(n, size)
        _add_ms(timings, "rollout", t0)
        picked = np.full(n, -1)
        nxt = np.zeros(n, dtype=np.int64)  # next candidate to consider per learner
        while True:
            rows, cols = [], []
            for i in np.flatnonzero(picked < 0).tolist():
                rest = np.flatnonzero(ok[i, nxt[i]:])
                if rest.size:
                    rows.append(i)
                    cols.append(int(nxt[i] + rest[0]))
            if not rows:
                break
            flat = np.array(rows) * size + np.array(cols)
            t0 = time.perf_counter()
            landed, landing, signed, lateral, results = self._execute(
                traj.t, traj.q[flat], traj.qd[flat], targets[trials[rows]], with_frames)
            _add_ms(timings, "sim", t0)
            for k, (i, j) in enumerate(zip(rows, cols, strict=True)):
                nxt[i] = j + 1
                if not landed[k]:
                    continue
                picked[i] = j
                trial = trials[i]
                selection.theta[trial] = candidates[flat[k]]
                selection.kind[trial] = kind
                selection.landing[trial] = landing[k]
                selection.signed_error[trial] = signed[k]
                selection.lateral_error[trial] = lateral[k]
                if with_frames:
                    selection.results[trial] = results[k]
        used = np.where(picked >= 0, picked + 1, size)
        if keep_rejected:
            for i, trial in enumerate(trials.tolist()):
                for j in range(int(used[i])):
                    theta = candidates[i * size + j]
                    if not ok[i, j]:
                        selection.rejected[trial].append(
                            Rejected("infeasible", theta, str(violations[i * size + j])))
                    elif j != picked[i]:
                        selection.rejected[trial].append(Rejected("no_landing", theta, NO_LANDING))
        return used

    def _execute(self, t: NDArray[np.float64], q: NDArray[np.float64], qd: NDArray[np.float64],
                 targets: NDArray[np.float64], with_frames: bool
                 ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64],
                            NDArray[np.float64], list[ThrowResult]]:
        """Throw B rolled-out trajectories within the limits: whether each came down, the
        landing (B, 2), signed and lateral errors (B,) and, with frames, the full results."""
        if with_frames:
            results = [self.scene.throw(t, q[i], qd=qd[i], release_time=self.release_time,
                                        target=targets[i], mode=self.mode)
                       for i in range(q.shape[0])]
            landed = np.array([r.feasible and r.landing is not None for r in results])
            nan2 = (np.nan, np.nan)
            landing = np.array([nan2 if r.landing is None else r.landing for r in results],
                               dtype=float).reshape(-1, 2)
            signed = np.array([np.nan if r.signed_error is None else r.signed_error
                               for r in results], dtype=float)
            lateral = np.array([np.nan if r.lateral_error is None else r.lateral_error
                                for r in results], dtype=float)
            return landed, landing, signed, lateral, results
        res = self.scene.throw_batch(t, q, release_time=self.release_time, targets=targets,
                                     mode=self.mode, qd=qd)
        signed = np.asarray(res.signed_error, dtype=float)
        landed = np.asarray(res.feasible, dtype=bool) & np.isfinite(signed)
        return (landed, np.asarray(res.landing, dtype=float).reshape(-1, 2), signed,
                np.asarray(res.lateral_error, dtype=float), [])

    def close(self) -> None:
        """Release the scene."""
        self.scene.close()
