"""The headless PyBullet throwing scene: execute a joint trajectory, release, flight, landing.

One :class:`ThrowScene` owns two PyBullet ``DIRECT`` clients, built once and reset between throws
(``restoreState`` / ``resetJointState``), never reloaded: the arm's world (robot, ball) and the
flight world (the free ball alone, see step 4).

Dynamic mode, step by step (fixed time step ``dt``, 1/240 s by default):

1. The commanded trajectory ``q(t)`` (and ``qd``, ``qdd``, finite differences of ``q`` unless
   ``qd`` is given) is sampled on the simulation clock ``t0 + k·dt``.
2. Computed-torque control with PD feedback: ``τ = ID(q, qd, qdd_cmd + Kp·e + Kd·ė)`` with
   PyBullet's inverse dynamics of the same model, ``Kp = ω²`` and ``Kd = 2ζω`` (ω = 25 rad/s, a
   4 Hz position bandwidth, ζ = 1, by default), each torque clipped to the joint's peak torque.
   Bullet integrates with symplectic Euler, so the velocity it stores after a step belongs to the
   middle of that step; the controller compares it with the commanded velocity half a step
   earlier, which keeps the tracking error of a smooth throw below 0.1 mrad (unless a motor
   saturates, which the result reports).
3. The ball is held in the cup (a latch, so it is rigidly part of the hand: the ``ball_seat``
   link carries its mass as the arm's payload) until the release time. At the release the
   ball's state is the hand's state interpolated to that instant from the simulated link states
   (position: cubic through four steps; velocity: quadratic through three mid-step chord
   velocities), and the free ball body takes over.
4. PyBullet then integrates the free flight (gravity only, PyBullet's default linear and angular
   damping set to zero; quadratic drag only when ``drag_coefficient > 0``). The ball's starting
   velocity is staggered by half a step (v − g·dt/2), which makes symplectic Euler's positions
   fall exactly on the continuous parabola at every step. The arm no longer matters to the ball
   (nothing collides), so the flight is stepped in a second world that holds only the ball: the
   same integrator, time step and gravity give the same flight bit for bit as stepping the arm
   along (checked when this was introduced), at a fraction of the cost per step. The
   landing is where the ball's centre crosses the target plane going down (linear
   interpolation between the two steps around the crossing).

Kinematic mode: forward kinematics of the commanded ``q``, ``qd`` at the release time (linear
interpolation between samples) and closed-form ballistics (or RK4 with drag).

Nothing in the scene collides: the ball's and the robot's collision filters are off. The ball
leaves the latched cup without touching it, the landing is found at the target plane so no
floor contact is needed, and arm–stand or self-collisions are not simulated (an overarm throw
and the exploration around it stay far from the stand; the joint limits are checked).
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from operator import truediv
from pathlib import Path
from typing import Final

import numpy as np
import pybullet as pb

from sim import kinematics as kin
from sim import trajectory_checks as checks
from sim.modes import PhysicsMode, physics_mode
from sim.presets import PRESETS, ScenePreset
from sim.results import BatchResult, Frames, ThrowResult, Violation
from sim.robot import (
    JOINT_NAMES,
    SHIPPED_URDF_DIR,
    TORQUE_LIMITS,
    pa10_urdf,
)

_TAU_LIM: Final = np.asarray(TORQUE_LIMITS)
_MAX_FLIGHT: Final = 10.0


@dataclass(frozen=True)
class ControlGains:
    """Gains of the dynamic mode's computed-torque tracking controller.

    Attributes:
        natural_frequency: ω (rad/s) of the closed-loop error dynamics ë + 2ζωė + ω²e = 0.
            25 rad/s (≈ 4 Hz) is a typical position bandwidth of an industrial arm; for the
            PA-10's shoulder (≈ 7 kg·m² about S2 when stretched) it is a stiffness of about
            4.4 kN·m/rad.
        damping_ratio: ζ.
    """

    natural_frequency: float = 25.0
    damping_ratio: float = 1.0


def _as_preset(preset: str | ScenePreset) -> ScenePreset:
    if isinstance(preset, ScenePreset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}") from None


def _lagrange(xs: np.ndarray, ys: np.ndarray, x: float) -> np.ndarray:
    out = np.zeros_like(ys[0])
    for i, xi in enumerate(xs):
        w = 1.0
        for j, xj in enumerate(xs):
            if j != i:
                w *= (x - xj) / (xi - xj)
        out = out + w * ys[i]
    return out


def _interp_rows(t: np.ndarray, y: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Linear interpolation of the rows of y (T, J) at times ts (clamped to the ends)."""
    ts = np.clip(ts, t[0], t[-1])
    i = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, len(t) - 2)
    w = ((ts - t[i]) / (t[i + 1] - t[i]))[:, None]
    return (1.0 - w) * y[i] + w * y[i + 1]


class ThrowScene:
    """A PA-10 on its stand that throws a ball at a target, headless in PyBullet.

    Args:
        preset: ``"sim"`` (ball 6.7 cm, target 10 cm), ``"real"`` (the paper's ball 13 cm and
            basket 20 cm) or a :class:`~sim.presets.ScenePreset`.
        ball_radius: overrides the preset's ball radius (m).
        ball_mass: overrides the ball mass (kg).
        target_radius: overrides the target radius (m).
        target_height: overrides the target-plane height (m above the floor).
        stand_height: overrides the stand height (m); the robot base sits on top of it.
        drag_coefficient: overrides the drag coefficient (0 = drag-free flight).
        time_step: the simulation's fixed time step (s).
        fps: display rate (frames per second) of :attr:`ThrowResult.frames`; rounded so that a
            frame falls on every n-th simulation step.
        gains: the dynamic mode's tracking controller.

    A scene owns its PyBullet clients and is not thread-safe: use one scene per thread or
    process. Results depend only on the inputs (bit for bit), never on earlier throws.
    """

    def __init__(
        self,
        preset: str | ScenePreset = "sim",
        *,
        ball_radius: float | None = None,
        ball_mass: float | None = None,
        target_radius: float | None = None,
        target_height: float | None = None,
        stand_height: float | None = None,
        drag_coefficient: float | None = None,
        time_step: float = 1.0 / 240.0,
        fps: float = 60.0,
        gains: ControlGains | None = None,
    ) -> None:
        base = _as_preset(preset)
        overrides = {k: v for k, v in {
            "ball_radius": ball_radius, "ball_mass": ball_mass, "target_radius": target_radius,
            "target_height": target_height, "stand_height": stand_height,
            "drag_coefficient": drag_coefficient}.items() if v is not None}
        self.preset: ScenePreset = base.with_(**overrides) if overrides else base
        if time_step <= 0 or fps <= 0:
            raise ValueError("time_step and fps must be positive")
        self.dt = float(time_step)
        self.frame_stride = max(1, round(1.0 / (fps * self.dt)))
        self.fps = 1.0 / (self.frame_stride * self.dt)
        self.gains = gains or ControlGains()
        p = self.preset
        self._drag_k = (0.5 * p.air_density * p.drag_coefficient * math.pi * p.ball_radius**2
                        / p.ball_mass)
        self.urdf_path = self._urdf_for(p)
        self._build()

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _urdf_for(p: ScenePreset) -> Path:
        geometry = p.urdf_geometry()
        for shipped in PRESETS.values():
            if shipped.urdf_geometry() == geometry:
                return SHIPPED_URDF_DIR / shipped.urdf_name
        directory = Path(tempfile.mkdtemp(prefix="throwlab-urdf-"))
        path = directory / "pa10.urdf"
        path.write_text(pa10_urdf(geometry))
        return path

    def _build(self) -> None:
        c = pb.connect(pb.DIRECT)
        self._client = c
        pb.setGravity(0.0, 0.0, -self.preset.gravity, physicsClientId=c)
        pb.setTimeStep(self.dt, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        robot = pb.loadURDF(str(self.urdf_path), basePosition=(0, 0, 0), useFixedBase=True,
                            flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        self._robot = robot
        names = [pb.getJointInfo(robot, i, physicsClientId=c)[1].decode()
                 for i in range(pb.getNumJoints(robot, physicsClientId=c))]
        self._joints = [names.index(n) for n in JOINT_NAMES]
        self._seat = names.index("ball_seat")
        for link in range(-1, len(names)):
            pb.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0,
                              physicsClientId=c)
            pb.setCollisionFilterGroupMask(robot, link, 0, 0, physicsClientId=c)
        # No default velocity motors: the controller applies torques.
        pb.setJointMotorControlArray(robot, self._joints, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * 7, physicsClientId=c)
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.preset.ball_radius,
                                        physicsClientId=c)
        seat0, _ = kin.seat_state(np.zeros(7), np.zeros(7), self.preset.stand_height)
        self._ball = pb.createMultiBody(self.preset.ball_mass, shape, -1, seat0.tolist(),
                                        physicsClientId=c)
        pb.changeDynamics(self._ball, -1, linearDamping=0.0, angularDamping=0.0,
                          physicsClientId=c)
        pb.setCollisionFilterGroupMask(self._ball, -1, 0, 0, physicsClientId=c)
        self._state = pb.saveState(physicsClientId=c)
        # The flight world: the same physics with only the free ball in it (see _throw_dynamic).
        f = pb.connect(pb.DIRECT)
        self._flight_client = f
        pb.setGravity(0.0, 0.0, -self.preset.gravity, physicsClientId=f)
        pb.setTimeStep(self.dt, physicsClientId=f)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=f)
        flight_shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.preset.ball_radius,
                                               physicsClientId=f)
        self._flight_ball = pb.createMultiBody(self.preset.ball_mass, flight_shape, -1,
                                               seat0.tolist(), physicsClientId=f)
        pb.changeDynamics(self._flight_ball, -1, linearDamping=0.0, angularDamping=0.0,
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                          physicsClientId=f)
        pb.setCollisionFilterGroupMask(self._flight_ball, -1, 0, 0, physicsClientId=f)

    def close(self) -> None:
        """Disconnect the PyBullet clients (the scene is unusable afterwards)."""
        for name in ("_client", "_flight_client"):
            client = getattr(self, name, None)
            if client is not None:
                with contextlib.suppress(pb.error):  # already gone
                    pb.disconnect(physicsClientId=client)
                setattr(self, name, None)

    def __enter__(self) -> ThrowScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        with contextlib.suppress(Exception):
            self.close()

    # ------------------------------------------------------------------ public API
    @property
    def targets(self) -> np.ndarray:
        """The preset's targets, (N, 2) array of (x, y) (m)."""
        return self.preset.targets()

    def throw(
        self,
        t: np.ndarray,
        q: np.ndarray,
        *,
        release_time: float,
        target: tuple[float, float] | np.ndarray | None = None,
        mode: str = "dynamic",
        qd: np.ndarray | None = None,
    ) -> ThrowResult:
        """Execute one throw.

        Args:
            t: (T,) strictly increasing sample times (s) of the trajectory, e.g. a DMP rollout
                at 240 Hz. Any uniform or non-uniform grid works; the simulation resamples it.
            q: (T, 7) commanded joint angles (rad), joints S1 S2 S3 E1 E2 W1 W2.
            release_time: when the hand lets go of the ball (s, on the clock of ``t``); must lie
                at least two simulation steps inside the trajectory.
            target: target centre (x, y) in m; default the preset's nearest target (2.4, 0).
            mode: ``"dynamic"`` (PyBullet motors track ``q``; PyBullet integrates the flight) or
                ``"kinematic"`` (forward kinematics at the release + closed-form ballistics).
            qd: optional (T, 7) joint velocities (rad/s) matching ``q`` (e.g. the DMP's); used
                for the limit check, the release velocity and as the controller's velocity
                feed-forward. Without it, central finite differences of ``q`` are used.

        Returns:
            A :class:`ThrowResult`. A trajectory that leaves the joint position or velocity
            limits is not executed: ``feasible`` is False and ``violation`` names the joint.
        """
        return self._throw_one(t, q, release_time, target, mode, qd, with_frames=True)

    def _throw_one(self, t: np.ndarray, q: np.ndarray, release_time: float,
                   target: tuple[float, float] | np.ndarray | None, mode: str,
                   qd: np.ndarray | None, *, with_frames: bool) -> ThrowResult:
        """:meth:`throw`; without frames (dynamic mode) ``frames`` is empty, which saves the
        frame kinematics that a batch (:meth:`throw_batch`) would throw away."""
        mode = physics_mode(mode)
        t, q, qd = self._validate(t, q, qd)
        self._check_release(t, release_time)
        tgt = self._target(target)
        violation = checks.violations(t, q[None], qd[None])[0]
        if violation is not None:
            return self._infeasible(t, q, release_time, tgt, mode, violation)
        if mode == "kinematic":
            return self._throw_kinematic(t, q, qd, release_time, tgt)
        return self._throw_dynamic(t, q, qd, release_time, tgt, with_frames=with_frames)

    def within_limits(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray | None = None
                      ) -> np.ndarray:
        """Which of B trajectories stay within the joint position and speed limits, (B,) bool.

        The check :meth:`throw` and :meth:`throw_batch` make before executing anything (an
        outside trajectory is never executed), on its own: a caller with several candidate
        trajectories can find the feasible ones without simulating any.

        Args:
            t: (T,) sample times (s).
            q: (B, T, 7) joint angles (rad).
            qd: optional (B, T, 7) joint velocities; finite differences of ``q`` otherwise.
        """
        _, q, qd = checks.candidates(t, q, qd)
        return checks.within(q, qd)

    def violations(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray | None = None
                   ) -> list[Violation | None]:
        """The first limit each of B trajectories leaves (``None``: within limits), exactly the
        :attr:`ThrowResult.violation` :meth:`throw` would report, for all B in one check.

        Args: as :meth:`within_limits`.
        """
        return checks.violations(*checks.candidates(t, q, qd))

    def throw_batch(
        self,
        t: np.ndarray,
        q: np.ndarray,
        *,
        release_time: float | np.ndarray,
        targets: np.ndarray | tuple[float, float] | None = None,
        mode: str = "kinematic",
        qd: np.ndarray | None = None,
    ) -> BatchResult:
        """Execute B throws; vectorised numpy in kinematic mode.

        Args:
            t: (T,) sample times shared by all trajectories (s).
            q: (B, T, 7) commanded joint angles (rad).
            release_time: one release time (s) for all, or (B,).
            targets: (B, 2) target centres, or one (2,) for all; default the nearest preset
                target.
            mode: ``"kinematic"`` (vectorised forward kinematics + closed-form ballistics) or
                ``"dynamic"`` (one PyBullet throw after the other).
            qd: optional (B, T, 7) joint velocities; finite differences of ``q`` otherwise.

        Returns:
            A :class:`BatchResult` of arrays.
        """
        mode = physics_mode(mode)
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float)
        if q.ndim != 3 or q.shape[1:] != (t.shape[0], 7):
            raise ValueError(f"q must have shape (B, {t.shape[0]}, 7), got {q.shape}")
        b = q.shape[0]
        tr = np.broadcast_to(np.asarray(release_time, dtype=float), (b,))
        try:
            tg = np.broadcast_to(self._target(targets), (b, 2)).copy()
        except ValueError as exc:
            raise ValueError(f"targets must be (2,) or ({b}, 2): {exc}") from None
        if mode == "dynamic":
            return self._batch_by_loop(t, q, qd, tr, tg)
        self._validate(t, q[0], None if qd is None else qd[0])
        if not np.all(np.isfinite(q)):
            raise ValueError("q must be finite")
        for r in np.unique(tr):
            self._check_release(t, float(r))
        if qd is None:
            qd = checks.derivative(q, t, axis=1)
        else:
            qd = np.asarray(qd, dtype=float)
            if qd.shape != q.shape:
                raise ValueError(f"qd must have shape {q.shape}, got {qd.shape}")
        joint, kind, vtime, _, _ = checks.first_violation(t, q, qd)
        i = np.clip(np.searchsorted(t, tr, side="right") - 1, 0, len(t) - 2)
        w = ((tr - t[i]) / (t[i + 1] - t[i]))[:, None]
        rows = np.arange(b)
        q_r = (1.0 - w) * q[rows, i] + w * q[rows, i + 1]
        qd_r = (1.0 - w) * qd[rows, i] + w * qd[rows, i + 1]
        pos, vel, landing, ft = self.release_landing(q_r, qd_r)
        signed, lateral = kin.errors(landing, tg)
        bad = joint >= 0
        for arr in (pos, vel, landing, ft, signed, lateral):
            arr[bad] = np.nan
        return BatchResult(mode="kinematic", feasible=~bad, violation_joint=joint,
                           violation_kind=kind.astype(str), violation_time=vtime, targets=tg,
                           release_position=pos, release_velocity=vel, landing=landing,
                           signed_error=signed, lateral_error=lateral, flight_time=ft)

    def release_landing(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, ...]:
        """A kinematic throw from the joint state at the release (angles and speeds, (..., 7)):
        the ball's release position and velocity (..., 3), landing (..., 2) and flight time."""
        pos, vel = kin.seat_state(q, qd, self.preset.stand_height)
        return (pos, vel, *self._landing(pos, vel))

    # ------------------------------------------------------------------ helpers
    def _target(self, target: tuple[float, float] | np.ndarray | None) -> np.ndarray:
        if target is None:
            return self.targets[0].copy()
        tgt = np.asarray(target, dtype=float)
        if tgt.shape[-1] != 2 or not np.all(np.isfinite(tgt)):
            raise ValueError(f"target must be (x, y), got {target!r}")
        if np.any(np.hypot(tgt[..., 0], tgt[..., 1]) == 0):
            raise ValueError("a target cannot be at the robot base (no throw direction)")
        return tgt

    @staticmethod
    def _validate(t: np.ndarray, q: np.ndarray, qd: np.ndarray | None) -> tuple[
            np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float)
        if t.ndim != 1 or t.shape[0] < 3:
            raise ValueError("t must be a 1-D array of at least 3 times")
        if q.shape != (t.shape[0], 7):
            raise ValueError(f"q must have shape ({t.shape[0]}, 7), got {q.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise ValueError("t and q must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("t must be strictly increasing")
        if qd is None:
            qd = checks.derivative(q, t, axis=0)
        else:
            qd = np.asarray(qd, dtype=float)
            if qd.shape != q.shape or not np.all(np.isfinite(qd)):
                raise ValueError(f"qd must be finite with shape {q.shape}")
        return t, q, qd

    def _check_release(self, t: np.ndarray, release_time: float) -> None:
        if not (t[0] + 2 * self.dt <= release_time <= t[-1] - 3 * self.dt):
            raise ValueError(f"release_time {release_time} must lie within [{t[0] + 2 * self.dt}, "
                             f"{t[-1] - 3 * self.dt}] (two steps inside the trajectory)")

    def _landing(self, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.preset
        if self._drag_k > 0:
            return kin.drag_landing(pos, vel, p.target_height, p.gravity, self._drag_k)
        return kin.ballistic_landing(pos, vel, p.target_height, p.gravity)

    def _frame_times(self, t0: float, t_end: float) -> np.ndarray:
        step = self.frame_stride * self.dt
        n = int(math.floor((t_end - t0) / step + 1e-9))
        times = t0 + step * np.arange(n + 1)
        if times[-1] < t_end - 1e-12:
            times = np.append(times, t_end)
        return times

    def _flight_positions(self, pos: np.ndarray, vel: np.ndarray, dts: np.ndarray) -> np.ndarray:
        """Closed-form (or RK4 with drag) ball positions dts seconds after the release."""
        g = np.array([0.0, 0.0, -self.preset.gravity])
        if self._drag_k == 0:
            return pos + vel * dts[:, None] + 0.5 * g * dts[:, None] ** 2
        out = np.empty((len(dts), 3))
        x, v, tc, h = pos.copy(), vel.copy(), 0.0, 1.0 / 960.0
        for n, target_dt in enumerate(dts):
            while tc < target_dt - 1e-12:
                s = min(h, target_dt - tc)
                x, v = _rk4_drag(x, v, g, self._drag_k, s)
                tc += s
            out[n] = x
        return out

    def _infeasible(self, t: np.ndarray, q: np.ndarray, release_time: float, tgt: np.ndarray,
                    mode: PhysicsMode, violation: Violation) -> ThrowResult:
        # Frames of the commanded motion up to the offending sample: the robot stops there.
        times = self._frame_times(float(t[0]), max(float(t[0]), violation.time))
        joints = _interp_rows(t, q, times)
        seat, _ = kin.seat_state(joints, np.zeros_like(joints), self.preset.stand_height)
        frames = Frames(times=times, joint_angles=joints, ball_positions=seat,
                        ball_held=np.ones(len(times), dtype=bool), fps=self.fps)
        return ThrowResult(mode=mode, feasible=False, violation=violation, target=tgt,
                           release_time=float(release_time), release_position=None,
                           release_velocity=None, landing=None, signed_error=None,
                           lateral_error=None, flight_time=None, frames=frames)

    def _result(self, mode: PhysicsMode, tgt: np.ndarray, release_time: float, pos: np.ndarray,
                vel: np.ndarray, landing: np.ndarray, ft: float, frames: Frames,
                tracking_error: float = 0.0, max_torque_ratio: float | None = None,
                steps: int = 0) -> ThrowResult:
        ok = bool(np.all(np.isfinite(landing)))
        signed, lateral = kin.errors(landing, tgt) if ok else (None, None)
        return ThrowResult(
            mode=mode, feasible=True, violation=None, target=tgt,
            release_time=float(release_time), release_position=pos, release_velocity=vel,
            landing=landing if ok else None,
            signed_error=float(signed) if signed is not None else None,
            lateral_error=float(lateral) if lateral is not None else None,
            flight_time=float(ft) if ok else None, frames=frames,
            tracking_error=tracking_error, max_torque_ratio=max_torque_ratio, steps=steps)

    def _after_release_frames(self, t: np.ndarray, q: np.ndarray, release_time: float,
                              times: np.ndarray, flight: np.ndarray | None, pos: np.ndarray,
                              vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        joints = _interp_rows(t, q, times)
        dts = times - release_time
        if flight is None:
            balls = self._flight_positions(pos, vel, dts)
        else:  # linear interpolation of the simulated flight (one row per step)
            x = dts / self.dt
            i = np.clip(np.floor(x).astype(int), 0, len(flight) - 2)
            w = (x - i)[:, None]
            balls = (1.0 - w) * flight[i] + w * flight[i + 1]
        return joints, balls

    # ------------------------------------------------------------------ kinematic
    def _throw_kinematic(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, release_time: float,
                         tgt: np.ndarray) -> ThrowResult:
        h = self.preset.stand_height
        q_r = _interp_rows(t, q, np.array([release_time]))[0]
        qd_r = _interp_rows(t, qd, np.array([release_time]))[0]
        pos, vel, landing, ft = self.release_landing(q_r, qd_r)
        ft_f = float(ft)
        t_end = release_time + (ft_f if np.isfinite(ft_f) else 0.0)
        times = self._frame_times(float(t[0]), t_end)
        held = times <= release_time
        joints = _interp_rows(t, q, times)
        balls, _ = kin.seat_state(joints, np.zeros_like(joints), h)
        if (~held).any():
            _, balls[~held] = self._after_release_frames(t, q, release_time, times[~held], None,
                                                         pos, vel)
        if np.isfinite(ft_f):
            balls[-1] = (landing[0], landing[1], self.preset.target_height)
        frames = Frames(times=times, joint_angles=joints, ball_positions=balls, ball_held=held,
                        fps=self.fps)
        return self._result("kinematic", tgt, release_time, pos, vel, landing, ft_f, frames)

    # ------------------------------------------------------------------ dynamic
    def _throw_dynamic(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, release_time: float,
                       tgt: np.ndarray, with_frames: bool = True) -> ThrowResult:
        c, robot, joints, dt = self._client, self._robot, self._joints, self.dt
        p = self.preset
        t0 = float(t[0])
        k_rel = int(math.floor((release_time - t0) / dt + 1e-9))
        n_steps = k_rel + 2
        ks = np.arange(n_steps + 1)
        ts = t0 + dt * ks
        qdd = checks.derivative(qd, t, axis=0)
        q_cmd = _interp_rows(t, q, ts)
        qd_half = _interp_rows(t, qd, ts - 0.5 * dt)  # what Bullet's velocity at step k means
        qdd_cmd = _interp_rows(t, qdd, ts)
        w = self.gains.natural_frequency
        kp, kd = w * w, 2.0 * self.gains.damping_ratio * w

        pb.restoreState(self._state, physicsClientId=c)
        for j, idx in enumerate(joints):
            pb.resetJointState(robot, idx, q_cmd[0, j], qd_half[0, j], physicsClientId=c)

        stride = self.frame_stride
        seat_steps = {k_rel - 1: 0, k_rel: 1, k_rel + 1: 2, k_rel + 2: 3}
        seat_pos = np.empty((4, 3))
        seat_omega = np.zeros(3)
        get_states, inv_dyn = pb.getJointStates, pb.calculateInverseDynamics
        set_motors, step = pb.setJointMotorControlArray, pb.stepSimulation
        torque = pb.TORQUE_CONTROL
        # acc = qdd_cmd + kp (q_cmd − q) + kd (qd_cmd − qd) = bias − kp q − kd qd
        bias = (qdd_cmd + kp * q_cmd + kd * qd_half).tolist()
        hi = _TAU_LIM.tolist()
        lo = (-_TAU_LIM).tolist()
        all_q: list[tuple[float, ...]] = []
        all_tau: list[Sequence[float]] = []
        if k_rel - 1 == 0:
            seat_pos[0] = pb.getLinkState(robot, self._seat, computeForwardKinematics=1,
                                          physicsClientId=c)[0]
        for k in range(n_steps):
            qk, vk, _, _ = zip(*get_states(robot, joints, physicsClientId=c), strict=True)
            acc = [b - kp * x - kd * v for b, x, v in zip(bias[k], qk, vk, strict=True)]
            tau = inv_dyn(robot, qk, vk, acc, physicsClientId=c)
            all_q.append(qk)
            all_tau.append(tau)  # before clipping: the ratio shows saturation
            if max(map(truediv, map(abs, tau), hi)) > 1.0:  # clip to the peak torques
                tau = [min(max(x, m), n) for x, m, n in zip(tau, lo, hi, strict=True)]
            set_motors(robot, joints, torque, forces=tau, physicsClientId=c)
            step(physicsClientId=c)
            kn = k + 1
            if kn in seat_steps:
                ls = pb.getLinkState(robot, self._seat, computeLinkVelocity=1,
                                     computeForwardKinematics=1, physicsClientId=c)
                seat_pos[seat_steps[kn]] = ls[0]
                if kn == k_rel:
                    seat_omega = np.asarray(ls[7])
        q_sim = np.asarray(all_q)  # state at the start of each step, k = 0 .. n_steps − 1
        max_err = float(np.abs(q_sim[: k_rel + 1] - q_cmd[: k_rel + 1]).max())
        max_ratio = float((np.abs(np.asarray(all_tau[: k_rel + 1])) / _TAU_LIM).max())
        rec_q = q_sim[::stride]
        if k_rel - 1 < 0:  # pragma: no cover - excluded by _check_release
            raise ValueError("release too early")

        # Hand state at the release instant, from the simulated link positions.
        s = (release_time - (t0 + dt * (k_rel - 1))) / dt  # in [1, 2)
        pos = _lagrange(np.arange(4.0), seat_pos, s)
        chords = np.diff(seat_pos, axis=0) / dt  # velocities at s = 0.5, 1.5, 2.5
        vel = _lagrange(np.array([0.5, 1.5, 2.5]), chords, s)

        # The ball takes over, in the flight world: nothing collides, so the arm no longer
        # matters to the ball, and stepping the ball alone is the same flight at a third of the
        # cost of stepping the arm along with it.
        c = self._flight_client
        ball = self._flight_ball
        g = np.array([0.0, 0.0, -p.gravity])
        drag = self._drag_k
        acc0 = g - drag * np.linalg.norm(vel) * vel
        pb.resetBasePositionAndOrientation(ball, pos.tolist(), (0, 0, 0, 1), physicsClientId=c)
        pb.resetBaseVelocity(ball, (vel - 0.5 * dt * acc0).tolist(), seat_omega.tolist(),
                             physicsClientId=c)
        plane = p.target_height
        flight: list[tuple[float, float, float]] = [(pos[0], pos[1], pos[2])]
        ft = float("nan")
        n_cross = 0
        been_above = pos[2] >= plane
        get_pos = pb.getBasePositionAndOrientation
        n_max = int(_MAX_FLIGHT / dt)
        mass = p.ball_mass
        z_prev = float(pos[2])
        for n in range(1, n_max + 1):
            if drag > 0:
                v_now = np.asarray(pb.getBaseVelocity(ball, physicsClientId=c)[0])
                force = -drag * mass * np.linalg.norm(v_now) * v_now
                pb.applyExternalForce(ball, -1, force.tolist(), flight[-1], pb.WORLD_FRAME,
                                      physicsClientId=c)
            step(physicsClientId=c)
            x = get_pos(ball, physicsClientId=c)[0]
            flight.append(x)
            z = x[2]
            if not been_above:
                been_above = z >= plane
            elif z <= plane < z_prev:
                n_cross = n
                break
            z_prev = z
        landing = np.array([np.nan, np.nan])
        if n_cross:
            prev, x_arr = np.asarray(flight[n_cross - 1]), np.asarray(flight[n_cross])
            frac = (prev[2] - plane) / (prev[2] - x_arr[2])
            landing = prev[:2] + frac * (x_arr[:2] - prev[:2])
            ft = (n_cross - 1 + frac) * dt
        path = np.asarray(flight)

        steps = n_steps + len(path) - 1
        if not with_frames:
            none = np.empty((0, 7))
            frames = Frames(times=np.empty(0), joint_angles=none, ball_positions=np.empty((0, 3)),
                            ball_held=np.empty(0, dtype=bool), fps=self.fps)
            return self._result("dynamic", tgt, release_time, pos, vel, landing, ft, frames,
                                tracking_error=max_err, max_torque_ratio=max_ratio, steps=steps)
        t_end = release_time + (ft if np.isfinite(ft) else (len(path) - 1) * dt)
        times = self._frame_times(t0, t_end)
        held = times <= release_time
        joints_f = np.empty((len(times), 7))
        n_held = int(held.sum())
        # frames before the release fall on the recorded simulation steps
        frame_idx = np.rint((times[:n_held] - t0) / (dt * stride)).astype(int)
        joints_f[:n_held] = rec_q[frame_idx]
        balls = np.empty((len(times), 3))
        balls[:n_held], _ = kin.seat_state(joints_f[:n_held], np.zeros((n_held, 7)),
                                           p.stand_height)
        if n_held < len(times):
            joints_f[n_held:], balls[n_held:] = self._after_release_frames(
                t, q, release_time, times[n_held:], path, pos, vel)
        if np.isfinite(ft):
            balls[-1] = (landing[0], landing[1], plane)
        frames = Frames(times=times, joint_angles=joints_f, ball_positions=balls, ball_held=held,
                        fps=self.fps)
        return self._result("dynamic", tgt, release_time, pos, vel, landing, ft, frames,
                            tracking_error=max_err, max_torque_ratio=max_ratio, steps=steps)

    def _batch_by_loop(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray | None,
                       tr: np.ndarray, tg: np.ndarray) -> BatchResult:
        b = q.shape[0]
        nan3, nan2, nan1 = np.full((b, 3), np.nan), np.full((b, 2), np.nan), np.full(b, np.nan)
        out = {"release_position": nan3, "release_velocity": nan3.copy(), "landing": nan2,
               "signed_error": nan1, "lateral_error": nan1.copy(), "flight_time": nan1.copy(),
               "violation_time": nan1.copy()}
        feasible = np.zeros(b, dtype=bool)
        vjoint = np.full(b, -1)
        vkind = np.full(b, "", dtype=object)
        for i in range(b):
            r = self._throw_one(t, q[i], float(tr[i]), tg[i], "dynamic",
                                None if qd is None else qd[i], with_frames=False)
            feasible[i] = r.feasible
            if r.violation is not None:
                vjoint[i] = r.violation.joint_index
                vkind[i] = r.violation.kind
                out["violation_time"][i] = r.violation.time
                continue
            assert r.release_position is not None and r.release_velocity is not None
            out["release_position"][i] = r.release_position
            out["release_velocity"][i] = r.release_velocity
            if r.landing is not None:
                out["landing"][i] = r.landing
                out["signed_error"][i] = r.signed_error
                out["lateral_error"][i] = r.lateral_error
                out["flight_time"][i] = r.flight_time
        return BatchResult(mode="dynamic", feasible=feasible, violation_joint=vjoint,
                           violation_kind=vkind.astype(str), targets=tg, **out)


def _rk4_drag(x: np.ndarray, v: np.ndarray, g: np.ndarray, k: float, h: float) -> tuple[
        np.ndarray, np.ndarray]:
    def acc(vel: np.ndarray) -> np.ndarray:
        return g - k * np.linalg.norm(vel) * vel

    k1v, k1x = acc(v), v
    k2v, k2x = acc(v + 0.5 * h * k1v), v + 0.5 * h * k1v
    k3v, k3x = acc(v + 0.5 * h * k2v), v + 0.5 * h * k2v
    k4v, k4x = acc(v + h * k3v), v + h * k3v
    return (x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x),
            v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v))
