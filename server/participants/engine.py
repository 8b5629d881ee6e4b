"""The learning engine: one PoWER iteration of a run, through the PyBullet scene.

The server keeps no learner state in memory between requests. For every rating,
:mod:`server.participants.throws` loads the run's learner state (``PoWER.to_json()``) from the
database and hands it to :meth:`LearningEngine.step`, which updates PoWER with the rated throw,
proposes the next θ, rolls the DMP out, simulates the throw in the scene (dynamic mode) and records
it for the 3D view (:class:`server.participants.recording.ThrowRecorder`). The result goes back to
the database in one transaction by the caller. This module touches no database.

Infeasible proposals. PoWER's exploration can leave the PA-10's joint or velocity limits; the
scene reports such a throw as infeasible and never executes it beyond the limits (a throw whose
ball never comes down through the target plane is treated alike, kind ``"no_landing"``). The
engine then
re-proposes, up to :data:`MAX_PROPOSALS` times per iteration; every infeasible proposal is kept
(returned as an :class:`Attempt` of kind ``"infeasible"`` and stored, never shown and never given
a reward, so it does not enter PoWER's update). If all of them are infeasible the engine throws
the current mean θ_m (kind ``"mean"``); only if that too is infeasible does the run end
(``end_reason = "infeasible"``). The PoWER generator advances with every proposal, so the
sequence stays a pure function of the learner state.

The scene and the recorder are built once per process (the URDF is loaded once) and reused; the
PyBullet scene is not thread-safe, so all simulation and recording happens under one lock.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from server.participants.recording import ThrowRecorder
    from study.config import StudyConfig
    from study.dmp import DMP, RolloutOperator
    from study.power import PoWER

MAX_PROPOSALS = 20
"""Proposals per iteration before falling back to the mean θ_m."""
LOOKAHEAD = 5
"""Upcoming proposals rolled out and limit-checked at once (most iterations need 1–3)."""


@dataclass
class Attempt:
    """One proposed θ and what became of it."""

    kind: str  # "explore" (PoWER proposal), "mean" (fallback: θ_m), "infeasible", "no_landing"
    theta: list[float]
    feasible: bool
    violation: str | None = None
    landing: tuple[float, float] | None = None
    signed_error: float | None = None
    lateral_error: float | None = None
    distance: float | None = None
    flight_time: float | None = None
    recording: bytes | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def showable(self) -> bool:
        """A throw a participant can be shown and rate: executed, and it came down."""
        return self.kind in ("explore", "mean")


@dataclass
class Iteration:
    """What one engine call produced: the new learner state and the proposals it tried.

    ``attempts`` holds the infeasible proposals first and, unless the run cannot go on, the
    feasible throw to show last (:attr:`shown`).
    """

    learner_state: str
    attempts: list[Attempt]
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def shown(self) -> Attempt | None:
        """The throw to show, or ``None`` when no feasible throw could be found."""
        if self.attempts and self.attempts[-1].showable:
            return self.attempts[-1]
        return None


class LearningEngineProtocol(Protocol):
    """What :mod:`server.participants.protocol` and :mod:`server.participants.throws` need from
    a learning engine."""

    def start(self, config: StudyConfig, target: tuple[float, float], seed: int) -> Iteration:
        """A fresh learner for a run, and its first throw."""
        ...

    def step(
        self,
        config: StudyConfig,
        target: tuple[float, float],
        learner_state: str,
        theta: list[float],
        reward: float,
        *,
        propose: bool = True,
    ) -> Iteration:
        """Update with the rated ``theta``; unless ``propose`` is false, the next throw."""
        ...


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


@dataclass
class _SceneSetup:
    """What one scene configuration needs, built once per process."""

    dmp: DMP  # fitted to the demonstration
    operator: RolloutOperator  # of that DMP at dt
    release_time: float
    mode: str
    # sim.ThrowScene; Any, since its results' optional fields are set whenever the ball lands,
    # which the engine checks and the type checker cannot see
    scene: Any
    recorder: ThrowRecorder
    target_radius: float
    ball_radius: float


class LearningEngine:
    """The real engine: PoWER over the DMP of the demonstration, thrown in PyBullet.

    The settings come from the study configuration (``[dmp]``, ``[power]``, ``[throw]``,
    ``[targets]``), exactly as the batch runner (:mod:`study.experiment`) reads them; the throw
    mode is the configuration's (``dynamic`` by default).

    One instance per process (the app builds it on first use). Scenes, recorders and fitted DMPs
    are cached per scene configuration (in practice one); every simulation and recording runs
    under :attr:`lock`, since a PyBullet client and the recorder's scene are not thread-safe.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self._setups: dict[str, _SceneSetup] = {}
        self._closed = False

    def _setup(self, config: StudyConfig) -> _SceneSetup:
        from server.core.studyconfig import engine_settings

        if self._closed:
            raise RuntimeError("the learning engine is closed")
        es = engine_settings(config)
        setup = self._setups.get(es.key)
        if setup is None:
            from server.participants.recording import ThrowRecorder
            from sim import ThrowScene, load_demonstration
            from study.dmp import DMP

            demo = load_demonstration()
            dmp = DMP.fit(demo.t, demo.q, n_kernels=es.n_kernels, alpha_z=es.alpha_z,
                          alpha_x=es.alpha_x)
            scene = ThrowScene(es.scene_preset, ball_radius=es.ball_radius,
                               target_radius=es.target_radius)
            recorder = ThrowRecorder(urdf_path=scene.urdf_path,
                                     target_height=scene.preset.target_height)
            setup = _SceneSetup(
                dmp=dmp,
                operator=dmp.operator(es.dt),
                release_time=float(es.release_time or demo.release_time),
                mode=es.mode,
                scene=scene,
                recorder=recorder,
                target_radius=es.target_radius,
                ball_radius=es.ball_radius,
            )
            self._setups[es.key] = setup
        return setup

    def warm_up(self, config: StudyConfig) -> None:
        """Build the scene, recorder and DMP for ``config`` now (not at the first rating)."""
        with self.lock:
            if not self._closed:
                self._setup(config)

    def _throw(self, setup: _SceneSetup, theta: np.ndarray, q: np.ndarray, qd: np.ndarray,
               target: tuple[float, float], kind: str) -> Attempt:
        """Simulate and record one rolled-out θ that is within the limits."""
        timings: dict[str, float] = {}
        t1 = time.perf_counter()
        result = setup.scene.throw(setup.operator.t, q, qd=qd, release_time=setup.release_time,
                                   target=target, mode=setup.mode)
        timings["sim"] = _ms(t1)
        values = [float(v) for v in theta]
        if not result.feasible:  # pragma: no cover - the rollout was checked before
            return Attempt(kind="infeasible", theta=values, feasible=False,
                           violation=str(result.violation), timings=timings)
        if result.landing is None:
            return Attempt(kind="no_landing", theta=values, feasible=True,
                           violation="the ball never comes down through the target plane",
                           timings=timings)
        t2 = time.perf_counter()
        recording = setup.recorder.record(result, target, setup.target_radius, setup.ball_radius)
        timings["record"] = _ms(t2)
        landing = (float(result.landing[0]), float(result.landing[1]))
        return Attempt(
            kind=kind,
            theta=values,
            feasible=True,
            landing=landing,
            signed_error=float(result.signed_error),
            lateral_error=float(result.lateral_error),
            distance=float(result.distance),
            flight_time=float(result.flight_time),
            recording=recording,
            timings=timings,
        )

    def _try(self, setup: _SceneSetup, thetas: np.ndarray, target: tuple[float, float], kind: str,
             timings: dict[str, float]) -> list[Attempt]:
        """Roll out and limit-check ``thetas`` (n, n_params) at once, then throw them in order
        up to the first showable one; the attempts made, in order."""
        t0 = time.perf_counter()
        traj = setup.operator(thetas, accelerations=False)
        violations = setup.scene.violations(traj.t, traj.q, traj.qd)
        timings["rollout"] = timings.get("rollout", 0.0) + _ms(t0)
        attempts: list[Attempt] = []
        for i, violation in enumerate(violations):
            if violation is not None:
                attempts.append(Attempt(kind="infeasible", theta=[float(v) for v in thetas[i]],
                                        feasible=False, violation=str(violation)))
                continue
            attempt = self._throw(setup, thetas[i], traj.q[i], traj.qd[i], target, kind)
            for k, v in attempt.timings.items():
                timings[k] = timings.get(k, 0.0) + v
            attempts.append(attempt)
            if attempt.showable:
                break
        return attempts

    def _next_throw(self, setup: _SceneSetup, learner: PoWER, target: tuple[float, float],
                    timings: dict[str, float]) -> list[Attempt]:
        # The upcoming proposals are peeked a few at a time and the generator skipped past the
        # ones used, so the learner sees exactly the proposals it would have drawn one by one.
        attempts: list[Attempt] = []
        while len(attempts) < MAX_PROPOSALS:
            t0 = time.perf_counter()
            thetas = learner.peek(min(LOOKAHEAD, MAX_PROPOSALS - len(attempts)))
            timings["learner"] = timings.get("learner", 0.0) + _ms(t0)
            tried = self._try(setup, thetas, target, "explore", timings)
            learner.skip(len(tried))
            attempts.extend(tried)
            if attempts[-1].showable:
                return attempts
        return attempts + self._try(setup, learner.mean[None], target, "mean", timings)

    def start(self, config: StudyConfig, target: tuple[float, float], seed: int) -> Iteration:
        """A fresh PoWER learner at the demonstration's DMP, and its first throw."""
        with self.lock:
            setup = self._setup(config)
            timings: dict[str, float] = {}
            t0 = time.perf_counter()
            learner = config.power.learner(setup.dmp.theta, setup.dmp.slices, seed)
            timings["learner"] = _ms(t0)
            attempts = self._next_throw(setup, learner, target, timings)
            t1 = time.perf_counter()
            state = learner.to_json()
            timings["learner"] += _ms(t1)
        return Iteration(learner_state=state, attempts=attempts, timings=timings)

    def step(
        self,
        config: StudyConfig,
        target: tuple[float, float],
        learner_state: str,
        theta: list[float],
        reward: float,
        *,
        propose: bool = True,
    ) -> Iteration:
        """Restore the learner, update it with the rated throw, propose and throw the next one."""
        from study.power import PoWER

        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        learner = PoWER.from_json(learner_state)
        learner.update(np.asarray(theta, dtype=float), reward)
        timings["learner"] = _ms(t0)
        attempts: list[Attempt] = []
        if propose:
            with self.lock:
                setup = self._setup(config)
                attempts = self._next_throw(setup, learner, target, timings)
        t1 = time.perf_counter()
        state = learner.to_json()
        timings["learner"] += _ms(t1)
        return Iteration(learner_state=state, attempts=attempts, timings=timings)

    def close(self) -> None:
        """Release the scenes and recorders."""
        with self.lock:
            self._closed = True
            for setup in self._setups.values():
                setup.scene.close()
                setup.recorder.close()
            self._setups.clear()
