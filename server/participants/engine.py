"""The learning engine: one learner iteration of a run, through the PyBullet scene.

The server keeps no learner state in memory between requests. For every rating,
:mod:`server.participants.throws` loads the run's learner state (the learner's ``to_json()``,
:mod:`study.learners`) from the database and hands it with the rating
(:class:`study.learners.Rating`: θ, reward, label) to :meth:`LearningEngine.step`, which
restores the learner of the study's ``[learner] kind`` (PoWER by default), updates it,
proposes the next θ, rolls the DMP out, simulates the throw in the scene (dynamic mode) and records
it for the 3D view (:class:`server.participants.recording.ThrowRecorder`). With the throw to show
it also reports where the noise-free kinematic rollout of the learner's mean θ_m lands (the mean
the throw was drawn around: :attr:`Attempt.mean_landing`, :attr:`Attempt.mean_distance`), the
policy learnt so far without its exploration. The result goes back to
the database in one transaction by the caller. This module touches no database.

Rejected proposals. The engine throws through :class:`study.thrower.Thrower`, the one
re-proposal policy it shares with the batch runner (so the dashboard's simulated-rater baseline
sees the throws a participant would): a proposal outside the PA-10's joint or velocity limits is
never executed, nor one whose ball never comes down through the target plane (kind
``"no_landing"``); the learner proposes again, up to :data:`study.thrower.MAX_PROPOSALS` times
per iteration, and then throws the current mean θ_m (kind ``"mean"``); only if that too is
rejected does the run end (``end_reason = "infeasible"``). With ``[throw] executor = "external"``
the limits are the real robot's (``[robot]``: position, speed and acceleration, times the margin;
:class:`sim.limits.JointLimits`), and the shown throw is queued for the robot bridge by the caller
(:mod:`server.participants.robot`). Every rejected proposal is kept
(returned as an :class:`Attempt` of kind ``"infeasible"`` or ``"no_landing"`` and stored, never
shown and never given a reward, so it does not enter the learner's update). The learner
advances past every proposal, so the sequence stays a pure function of the learner state.

The scene and the recorder are built once per process (the URDF is loaded once) and reused; the
PyBullet scene is not thread-safe, so all simulation and recording happens under one lock.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from study.learners import Learner, LearnerList, LearnerSetup, Rating, learner_from_json
from study.thrower import Thrower, ThrowerSettings

if TYPE_CHECKING:
    from server.participants.recording import ThrowRecorder
    from study.config import StudyConfig

@dataclass
class Attempt:
    """One proposed θ and what became of it."""

    kind: str  # "explore" (learner's proposal), "mean" (fallback: θ_m), "infeasible", "no_landing"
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
    # Only on the shown throw: where the noise-free (kinematic) rollout of the learner's mean θ_m
    # lands, the mean this throw was drawn around (after the previous rating's update), and its
    # distance from the target centre (as ``distance``); ``None`` if θ_m is outside the limits or
    # its ball never comes down through the target plane.
    mean_landing: tuple[float, float] | None = None
    mean_distance: float | None = None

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

    def start(self, config: StudyConfig, target: tuple[float, float], seed: int, *,
              condition: str | None = None) -> Iteration:
        """A fresh learner for a run (of ``condition``), and its first throw."""
        ...

    def step(
        self,
        config: StudyConfig,
        target: tuple[float, float],
        learner_state: str,
        rating: Rating,
        *,
        propose: bool = True,
    ) -> Iteration:
        """Update with the rated throw; unless ``propose`` is false, the next throw."""
        ...


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1000.0


def _mean_policy(thrower: Thrower, learner: Learner, target: tuple[float, float]
                 ) -> tuple[tuple[float, float] | None, float | None]:
    """Where the noise-free (kinematic) rollout of the learner's current mean θ_m lands, and its
    distance from the target centre; ``(None, None)`` where it is outside the limits or does not
    come down (:meth:`study.thrower.Thrower.mean_landings` gives NaN)."""
    xy = thrower.mean_landings(np.asarray(learner.mean, dtype=float)[None, :])[0]
    if not np.all(np.isfinite(xy)):
        return None, None
    landing = (float(xy[0]), float(xy[1]))
    return landing, float(np.hypot(landing[0] - target[0], landing[1] - target[1]))


@dataclass
class _ThrowerSetup:
    """What one thrower configuration needs, built once per process."""

    thrower: Thrower
    recorder: ThrowRecorder


class LearningEngine:
    """The real engine: the study's learner (PoWER by default) over the DMP of the
    demonstration, thrown in PyBullet.

    The settings come from the study configuration (``[dmp]``, ``[learner]`` and its section,
    ``[throw]``, ``[targets]``), exactly as the batch runner (:mod:`study.batch`) reads them; the
    throw mode is the configuration's (``dynamic`` by default).

    One instance per process (the app builds it on first use). Scenes, recorders and fitted DMPs
    are cached per scene configuration (in practice one); every simulation and recording runs
    under :attr:`lock`, since a PyBullet client and the recorder's scene are not thread-safe.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self._setups: dict[ThrowerSettings, _ThrowerSetup] = {}
        self._closed = False

    def _setup(self, config: StudyConfig) -> _ThrowerSetup:
        if self._closed:
            raise RuntimeError("the learning engine is closed")
        settings = ThrowerSettings.from_config(config)
        setup = self._setups.get(settings)
        if setup is None:
            from server.participants.recording import ThrowRecorder

            thrower = Thrower(settings)
            recorder = ThrowRecorder(urdf_path=thrower.scene.urdf_path,
                                     target_height=thrower.scene.preset.target_height)
            setup = self._setups[settings] = _ThrowerSetup(thrower=thrower, recorder=recorder)
        return setup

    def warm_up(self, config: StudyConfig) -> None:
        """Build the thrower and recorder for ``config`` now (not at the first rating)."""
        with self.lock:
            if not self._closed:
                self._setup(config)

    def _next_throw(self, setup: _ThrowerSetup, config: StudyConfig, learner: Learner,
                    target: tuple[float, float], timings: dict[str, float]) -> list[Attempt]:
        """The rejected proposals of this iteration and, last, the throw to show (recorded)."""
        thrower = setup.thrower
        t0 = time.perf_counter()  # the mean policy's kinematic rollout counts as "rollout"
        mean_landing, mean_distance = _mean_policy(thrower, learner, target)
        timings["rollout"] = timings.get("rollout", 0.0) + _ms(t0)
        selection = thrower.select(LearnerList([learner]), np.array([target], dtype=float),
                                   keep_rejected=True, with_frames=True, timings=timings)
        attempts = [Attempt(kind=r.kind, theta=[float(v) for v in r.theta],
                            feasible=r.kind == "no_landing", violation=r.violation)
                    for r in selection.rejected[0]]
        result = selection.results[0]
        if result is None:
            return attempts
        t0 = time.perf_counter()
        settings = thrower.settings
        recording = setup.recorder.record(result, target, settings.target_radius,
                                          float(settings.ball_radius or 0.0),
                                          camera_mode=config.view.camera)
        timings["record"] = _ms(t0)
        attempts.append(Attempt(
            kind=str(selection.kind[0]),
            theta=[float(v) for v in selection.theta[0]],
            feasible=True,
            landing=(float(result.landing[0]), float(result.landing[1])),  # type: ignore[index]
            signed_error=float(result.signed_error),  # type: ignore[arg-type]
            lateral_error=float(result.lateral_error),  # type: ignore[arg-type]
            distance=float(result.distance),  # type: ignore[arg-type]
            flight_time=float(result.flight_time),  # type: ignore[arg-type]
            recording=recording,
            timings={k: timings[k] for k in ("sim", "record") if k in timings},
            mean_landing=mean_landing,
            mean_distance=mean_distance,
        ))
        return attempts

    def start(self, config: StudyConfig, target: tuple[float, float], seed: int, *,
              condition: str | None = None) -> Iteration:
        """A fresh learner of the study's kind at the demonstration's DMP, and its first
        throw."""
        with self.lock:
            setup = self._setup(config)
            timings: dict[str, float] = {}
            t0 = time.perf_counter()
            thrower = setup.thrower
            learner = config.make_learner(LearnerSetup(
                theta=thrower.dmp.theta, layout=thrower.dmp.slices, seed=seed,
                condition=condition, target=target, thrower=thrower))
            timings["learner"] = _ms(t0)
            attempts = self._next_throw(setup, config, learner, target, timings)
            t1 = time.perf_counter()
            state = learner.to_json()
            timings["learner"] += _ms(t1)
        return Iteration(learner_state=state, attempts=attempts, timings=timings)

    def step(
        self,
        config: StudyConfig,
        target: tuple[float, float],
        learner_state: str,
        rating: Rating,
        *,
        propose: bool = True,
    ) -> Iteration:
        """Restore the learner, update it with the rated throw, propose and throw the next one."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        learner = learner_from_json(learner_state)
        learner.update(rating)
        timings["learner"] = _ms(t0)
        attempts: list[Attempt] = []
        if propose:
            with self.lock:
                setup = self._setup(config)
                attempts = self._next_throw(setup, config, learner, target, timings)
        t1 = time.perf_counter()
        state = learner.to_json()
        timings["learner"] += _ms(t1)
        return Iteration(learner_state=state, attempts=attempts, timings=timings)

    def close(self) -> None:
        """Release the scenes and recorders."""
        with self.lock:
            self._closed = True
            for setup in self._setups.values():
                setup.thrower.close()
                setup.recorder.close()
            self._setups.clear()
