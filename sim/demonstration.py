"""The demonstration throw: a human-like overarm throw in joint space, its generator, its files.

Two demonstrations ship in ``sim/assets`` (``python -m sim.demonstration`` regenerates both):

* ``demonstration_centre.csv`` ("centre"): lands at 3.2 m, the centre of the default target
  range 2.4–4.0 m, so the targets lie on both sides of it. Peak joint speeds 67.5 % of the
  PA-10's limits (S2 67.48 %, E1 67.48 %, W1 67.47 % as sampled), released at 4.19 m/s.
* ``demonstration_short.csv`` ("short"): the project's first demonstration, kept for
  comparison: lands at 1.99 m, short of every target. Peak joint speeds 47 % of the limits
  (47.00 %, 47.00 %, 46.99 % as sampled), released at 2.91 m/s.

:func:`choose_demonstration` picks one by name ("centre", "short") or reads a lab's own recording
(a path; the CSV and NPZ formats are below). "centre" with another ``centre`` distance generates
a throw landing there (a closed form, no simulation; cached per process).
:func:`load_demonstration` reads one file and, called without a path, still gives the short
throw.

The throw
---------
1.5 s sampled at 240 Hz (361 samples, t = 0 ... 1.5 s). It moves the three pitch joints, the way a
person throws overarm: a smooth backswing, then a forward swing whose durations T_j shrink from
the shoulder to the wrist (S2 0.9 s, E1 0.7 s, W1 0.5 s), all centred on the release at 0.975 s,
so that every joint passes its peak speed, and the hand its peak speed, at the release. Each
segment is a minimum-jerk (quintic) blend, so the motion starts and ends at rest and is smooth to
the acceleration: exactly what a DMP with 25 kernels represents well. S1, S3, E2 and W2 stay at 0
(the learner explores them).

One number sets how hard it throws, the peak speed fraction ``s`` of the forward swing: joint j
swings through the amplitude ``A_j = s · v_max,j · T_j / 1.875`` (a minimum-jerk blend of
amplitude A over T peaks at 1.875 A / T), centred on its release angle. The backswing and the
release pose do not depend on ``s``, and at the release the joint velocities are
``s · v_max`` (pitch joints), so the ball leaves from a fixed point p with the velocity
``s · u`` (u = the hand's velocity per unit fraction, from the forward kinematics). The
drag-free flight down to the target plane (height z_t) lands at the horizontal distance D with
``D = p_x + s u_x T_f`` and ``p_z − z_t + s u_z T_f − g T_f² / 2 = 0``; eliminating the flight
time T_f gives the fraction for a landing distance D in closed form::

    s = R / u_x · sqrt(g / (2 (h + R u_z / u_x))),     R = D − p_x,  h = p_z − z_t.

p and u are taken exactly as the kinematic mode takes them (central differences at the release
sample, which are linear in s), so the generated throw lands at D in the kinematic mode to
round-off; the dynamic mode agrees to well under a millimetre. (With air drag switched on the
fraction is found by bracketing instead.) Every throw is thereby a throw of the same family,
fitted by the DMP as well as the first one, and one fraction stands for the joints' peak speeds.
A demonstration may use at most 75 % of any joint's speed limit (:data:`MAX_SPEED_FRACTION`),
which caps generated landings at about 3.68 m in the default scene.

:meth:`Demonstration.scaled` scales a whole motion about its release pose instead (backswing
included). For a DMP (τ²ÿ = α(β(g − y) − τẏ) + f) scaling ``y0 − q_r``, ``g − q_r`` and the
weights ``w`` by the same factor scales the rollout exactly the same way, so every scaled throw is
a point θ of the DMP's parameter space. The short throw scaled by 1.153 lands at 2.4 m (peak
speeds 54 % of the limits) and by 1.700 at 4.0 m (80 %, release speed 4.95 m/s, at most 49 % of
any joint's peak torque), so the whole range of targets is reachable within the limits
(:func:`scale_for_distance`).

A recorded demonstration
------------------------
A lab may record its own throw (S1 ... W2 joint angles of the PA-10, or of a person mapped onto
it) and pass its path. Two formats, both in seconds and radians:

* CSV (``.csv``): comment lines start with ``#``; one of them, before the header, carries the
  release time as ``release_time=<seconds>`` (e.g. ``# release_time=0.975``). Then the header
  ``t,S1,S2,S3,E1,E2,W1,W2`` and one row of eight numbers per sample. This is what
  :func:`save_demonstration` writes.
* NPZ (``.npz``, ``numpy.savez``): arrays ``t`` (T,), ``q`` (T, 7) in the joint order above and
  ``release_time`` (a scalar).

What the loader checks (a :class:`DemonstrationError`, a ``ValueError``, says what is wrong and
where: the file, the line, joint, sample or time):

* the file is a demonstration: readable, the header (CSV) or the arrays (NPZ) above, seven
  joints, numbers that are finite;
* at least :data:`MIN_SAMPLES` samples at strictly increasing times. Uniform sampling is not
  needed: the DMP fit (``study.dmp.DMP.fit``) takes its derivatives on the given times and the
  learner rolls the DMP out on its own 240 Hz clock. Times may start anywhere; the loader shifts
  them (and the release time) to start at 0;
* the release time lies inside the recording, at least :data:`RELEASE_MARGIN` from either end
  (the scene simulates a few steps around it);
* every joint inside the PA-10's position limits and below its velocity limits (velocities by
  the central differences the scene's own limit check uses);
* at rest at the start: every joint slower than :data:`REST_SPEED` over the first
  :data:`REST_WINDOW` (the DMP starts at rest; a moving start would jump in velocity).
"""

from __future__ import annotations

import argparse
import functools
import math
import re
import sys
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final, Literal

import numpy as np

from sim.presets import PRESETS, SIM, ScenePreset
from sim.robot import JOINT_NAMES, POSITION_LIMITS, VELOCITY_LIMITS

if TYPE_CHECKING:
    from sim.scene import ThrowScene

ASSETS: Final = Path(__file__).resolve().parent / "assets"
CENTRE_PATH: Final = ASSETS / "demonstration_centre.csv"
SHORT_PATH: Final = ASSETS / "demonstration_short.csv"
DEMO_PATH: Final = SHORT_PATH
"""What :func:`load_demonstration` reads when called without a path (the short throw)."""

DemonstrationChoice = Literal["centre", "short"]
CHOICES: Final[tuple[DemonstrationChoice, ...]] = ("centre", "short")
CENTRE_LANDING: Final = 3.2
"""Landing distance (m) of the shipped "centre" throw: the middle of the default 2.4–4.0 m."""
SHORT_SPEED_FRACTION: Final = 0.47
"""Peak speed fraction of the shipped "short" throw (it lands at 1.99 m)."""
MAX_SPEED_FRACTION: Final = 0.75
"""A generated demonstration uses at most this fraction of any joint's speed limit."""

DURATION: Final = 1.5
RATE: Final = 240.0
RELEASE_TIME: Final = 0.975
_BACKSWING_START: Final = 0.10
# Pitch joints (index: release angle, forward-swing duration, start offset from the top of the
# backswing).
_RELEASE_POSE: Final = {1: 0.0, 3: -0.30, 5: -0.10}
_SWING_TIME: Final = {1: 0.9, 3: 0.7, 5: 0.5}
_START_OFFSET: Final = {1: 0.10, 3: 0.25, 5: 0.90}

MIN_SAMPLES: Final = 25
"""Fewest samples of a recording (the DMP's 25 kernels need at least as many)."""
REST_SPEED: Final = 0.05
"""Joint speed (rad/s, about 2.9 °/s) a recording may not exceed over its first REST_WINDOW."""
REST_WINDOW: Final = 0.05
"""The start (s) over which a recording must be at rest (12 samples at 240 Hz)."""
RELEASE_MARGIN: Final = 3.0 / 240.0
"""Least time (s) between the release and either end of a recording (three 240 Hz steps)."""

_HEADER: Final = ("t", *JOINT_NAMES)
_POS_LIM: Final = np.asarray(POSITION_LIMITS)
_VEL_LIM: Final = np.asarray(VELOCITY_LIMITS)


class DemonstrationError(ValueError):
    """A file or arrays that are not a usable demonstration; the message says what and where."""


@dataclass(frozen=True)
class Demonstration:
    """A joint-space throw.

    Attributes:
        t: (T,) sample times (s), starting at 0.
        q: (T, 7) joint angles (rad), joints S1 S2 S3 E1 E2 W1 W2.
        release_time: when the hand lets go of the ball (s).
    """

    t: np.ndarray
    q: np.ndarray
    release_time: float

    @property
    def release_pose(self) -> np.ndarray:
        """(7,) joint angles at the release time (linear interpolation)."""
        return np.array([np.interp(self.release_time, self.t, self.q[:, j]) for j in range(7)])

    @property
    def speed_fractions(self) -> np.ndarray:
        """(7,) each joint's peak speed as a fraction of its limit (the scene's differences)."""
        from sim.trajectory_checks import derivative

        return np.abs(derivative(self.q, self.t, axis=0)).max(axis=0) / _VEL_LIM

    def scaled(self, factor: float) -> Demonstration:
        """The same throw with its motion scaled about the release pose.

        ``q'(t) = q_r + factor · (q(t) − q_r)``: the release pose is unchanged and every joint
        velocity, so the release velocity, is multiplied by ``factor``.

        Args:
            factor: scale (> 0); > 1 throws farther.
        """
        qr = self.release_pose
        return Demonstration(t=self.t.copy(), q=qr + factor * (self.q - qr),
                             release_time=self.release_time)


def explore(demo: Demonstration, n: int, *, amplitude: float = 0.02, harmonics: int = 3,
            seed: int = 0) -> list[Demonstration]:
    """Throws around a demonstration: smooth random offsets added to every joint.

    Joint j of throw i gets ``Σ_m a_ijm · sin(m π (t − t0) / T)``, m = 1..``harmonics``, with
    ``a ~ N(0, amplitude²)``: the offsets vanish at both ends, change every joint (so the throws
    also go sideways) and stay smooth, like a DMP's exploration of its weights.

    Args:
        demo: the throw to explore around.
        n: how many throws.
        amplitude: standard deviation (rad) of each harmonic's amplitude.
        harmonics: number of sine harmonics per joint.
        seed: seed of the numpy generator (same seed, same throws).
    """
    rng = np.random.default_rng(seed)
    t = demo.t
    s = (t - t[0]) / (t[-1] - t[0])
    basis = np.stack([np.sin(np.pi * m * s) for m in range(1, harmonics + 1)])  # (M, T)
    out = []
    for _ in range(n):
        a = rng.normal(0.0, amplitude, size=(harmonics, 7))
        out.append(Demonstration(t=t.copy(), q=demo.q + basis.T @ a,
                                 release_time=demo.release_time))
    return out


def scale_for_distance(demo: Demonstration, distance: float, *, scene: ThrowScene | None = None,
                       tolerance: float = 1e-4) -> float:
    """The :meth:`Demonstration.scaled` factor for a kinematic landing ``distance`` away.

    Args:
        demo: the throw to scale.
        distance: wanted horizontal distance (m) of the landing point from the robot base.
        scene: the scene to throw in (a default ``ThrowScene()`` if omitted).
        tolerance: stop when the factor is known to this precision.

    Returns:
        The factor (bisection between 0.2 and 3 on the kinematic model).
    """
    from sim.scene import ThrowScene

    own = scene is None
    sc = ThrowScene() if scene is None else scene
    try:
        def reach(f: float) -> float:
            d = demo.scaled(f)
            b = sc.throw_batch(d.t, d.q[None], release_time=d.release_time, targets=(1.0, 0.0))
            return float(np.hypot(*b.landing[0]))

        lo, hi = 0.2, 3.0
        while hi - lo > tolerance:
            mid = 0.5 * (lo + hi)
            r = reach(mid)
            if np.isfinite(r) and r >= distance:
                hi = mid
            elif np.isfinite(r):
                lo = mid
            else:  # beyond the limits: treat as too far
                hi = mid
        return 0.5 * (lo + hi)
    finally:
        if own:
            sc.close()


# ---------------------------------------------------------------------------- the generator
def _min_jerk(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _throw(speed_fraction: float) -> Demonstration:
    """The throw whose forward swing peaks at ``speed_fraction`` of every pitch joint's limit."""
    t = np.arange(int(round(DURATION * RATE)) + 1) / RATE
    q = np.zeros((t.shape[0], 7))
    for j, q_rel in _RELEASE_POSE.items():
        swing = _SWING_TIME[j]
        amplitude = speed_fraction * VELOCITY_LIMITS[j] * swing / 1.875  # peak = 1.875·A/T
        top = q_rel - amplitude / 2.0  # top of the backswing
        end = q_rel + amplitude / 2.0  # follow-through
        start = top + _START_OFFSET[j]
        f0, f1 = RELEASE_TIME - swing / 2.0, RELEASE_TIME + swing / 2.0
        q[:, j] = (start + (top - start) * _min_jerk(t, _BACKSWING_START, f0)
                   + (end - top) * _min_jerk(t, f0, f1))
    return Demonstration(t=t, q=q, release_time=RELEASE_TIME)


def _as_preset(preset: str | ScenePreset) -> ScenePreset:
    if isinstance(preset, ScenePreset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}") from None


def _flight(preset: ScenePreset) -> tuple[float, float, float, float]:
    """What the landing of a throw depends on in a preset: stand, target plane, g, drag k."""
    k = (0.5 * preset.air_density * preset.drag_coefficient * math.pi * preset.ball_radius**2
         / preset.ball_mass)
    return preset.stand_height, preset.target_height, preset.gravity, k


def _release_state(demo: Demonstration, stand_height: float) -> tuple[np.ndarray, np.ndarray]:
    """Ball position and velocity at the release, exactly as the kinematic mode computes them."""
    from sim import kinematics as kin
    from sim.trajectory_checks import derivative

    qd = derivative(demo.q, demo.t, axis=0)
    q_r = np.array([np.interp(demo.release_time, demo.t, demo.q[:, j]) for j in range(7)])
    qd_r = np.array([np.interp(demo.release_time, demo.t, qd[:, j]) for j in range(7)])
    return kin.seat_state(q_r, qd_r, stand_height)


def landing_distance(speed_fraction: float | np.ndarray, preset: str | ScenePreset = "sim"
                     ) -> np.ndarray:
    """Kinematic landing distance (m) of the generated throw at each peak speed fraction."""
    from sim import kinematics as kin

    stand, plane, g, k = _flight(_as_preset(preset))
    p, u = _release_state(_throw(1.0), stand)
    s = np.atleast_1d(np.asarray(speed_fraction, dtype=float))
    v = s[:, None] * u
    pos = np.broadcast_to(p, v.shape)
    xy = (kin.ballistic_landing(pos, v, plane, g)[0] if k == 0
          else kin.drag_landing(pos, v, plane, g, k)[0])
    return np.asarray(np.hypot(xy[:, 0], xy[:, 1]))


def speed_fraction_for(landing: float, preset: str | ScenePreset = "sim") -> float:
    """The peak speed fraction s whose throw lands ``landing`` m from the base (kinematic).

    Drag-free: the closed form of the module docstring. With drag: bracketing on a grid of
    fractions, refined until the fraction is known to 1e-9.

    Raises:
        ValueError: no throw of the family lands there (the ball would come down before it).
    """
    p_ = _as_preset(preset)
    stand, plane, g, k = _flight(p_)
    p, u = _release_state(_throw(1.0), stand)
    r = landing - p[0]  # the throw stays in the x-z plane: p_y = u_y = 0
    h = p[2] - plane
    if not (math.isfinite(landing) and r > 0 and h + r * u[2] / u[0] > 0):
        raise ValueError(f"no demonstration throw lands at {landing} m (the ball leaves the hand "
                         f"at x = {p[0]:.3f} m)")
    if k == 0:
        return float(r / u[0] * math.sqrt(g / (2.0 * (h + r * u[2] / u[0]))))
    lo, hi = 1e-3, 2.0
    while hi - lo > 1e-9:
        grid = np.linspace(lo, hi, 33)
        d = landing_distance(grid, p_)
        i = int(np.searchsorted(d, landing))
        if i == 0 or i == grid.size:
            raise ValueError(f"no demonstration throw lands at {landing} m with drag")
        lo, hi = float(grid[i - 1]), float(grid[i])
    return 0.5 * (lo + hi)


def make_demonstration(landing: float | None = None, *, speed_fraction: float | None = None,
                       preset: str | ScenePreset = "sim") -> Demonstration:
    """Generate the demonstration throw (see the module docstring for its shape and equation).

    Args:
        landing: where it lands (m from the base, kinematic mode, in ``preset``); default
            :data:`CENTRE_LANDING` (3.2 m) unless ``speed_fraction`` is given.
        speed_fraction: instead of ``landing``, the forward swing's peak speed as a fraction of
            every pitch joint's limit (:data:`SHORT_SPEED_FRACTION` gives the short throw).
        preset: the scene whose stand, target plane, gravity and drag ``landing`` refers to.

    Raises:
        ValueError: both or an impossible ``landing``; a fraction outside
            (0, :data:`MAX_SPEED_FRACTION`].
    """
    if landing is not None and speed_fraction is not None:
        raise ValueError("give landing or speed_fraction, not both")
    if speed_fraction is None:
        target = CENTRE_LANDING if landing is None else float(landing)
        speed_fraction = speed_fraction_for(target, preset)
        what = f"landing at {target} m needs"
    else:
        what = "speed_fraction"
    if not 0.0 < speed_fraction <= MAX_SPEED_FRACTION:
        raise ValueError(f"{what} {100 * speed_fraction:.1f} % of the joint speed limits; a "
                         f"demonstration may use at most {100 * MAX_SPEED_FRACTION:.0f} %")
    return _throw(speed_fraction)


# ---------------------------------------------------------------------------- choosing one
@functools.lru_cache(maxsize=32)
def _generated(centre: float, preset: ScenePreset) -> Demonstration:
    demo = make_demonstration(centre, preset=preset)
    demo.t.flags.writeable = False  # shared by every caller of this process
    demo.q.flags.writeable = False
    return demo


def choose_demonstration(choice: str | Path, centre: float | None = None, *,
                  preset: str | ScenePreset = "sim") -> Demonstration:
    """The demonstration a study configuration chooses.

    Args:
        choice: ``"centre"`` (a throw landing at ``centre``), ``"short"`` (the shipped 1.99 m
            throw) or the path of a recorded demonstration (CSV or NPZ, see the module
            docstring). Any other string is taken as a path.
        centre: for ``"centre"``: the landing distance (m), normally the centre of the study's
            target range; ``None`` or 3.2 give the shipped file, another distance a generated
            throw (cached per process; its arrays are read-only). Ignored for the others.
        preset: the scene ``centre`` refers to. A scene whose stand, target plane, gravity and
            drag are those of ``"sim"`` (``"real"`` is) uses the shipped file.

    Raises:
        DemonstrationError: a path that is not a demonstration (what and where).
        ValueError: a ``centre`` no throw within 75 % of the speed limits reaches.
    """
    if isinstance(choice, str) and choice in CHOICES:
        p = _as_preset(preset)
        if choice == "short":
            return load_demonstration(SHORT_PATH)
        if (centre is None or centre == CENTRE_LANDING) and _flight(p) == _flight(SIM):
            return load_demonstration(CENTRE_PATH)
        return _generated(float(CENTRE_LANDING if centre is None else centre), p)
    path = Path(choice)
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such file (a demonstration is "
                                 f"{' or '.join(repr(c) for c in CHOICES)} or a CSV/NPZ path)")
    return load_demonstration(path)


# ---------------------------------------------------------------------------- files
def save_demonstration(demo: Demonstration, path: Path | str = DEMO_PATH, *,
                       command: str = "python -m sim.demonstration") -> None:
    """Write a demonstration as CSV (or NPZ when ``path`` ends in ``.npz``).

    CSV: a comment line naming ``command`` and carrying ``release_time=``, the header
    ``t,S1,...,W2``, one row per sample (17 significant digits, so it reads back exactly).
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        np.savez(path, t=demo.t, q=demo.q, release_time=np.float64(demo.release_time))
        return
    rows = np.column_stack([demo.t, demo.q])
    with path.open("w") as fh:
        fh.write(f"# ThrowLab demonstration throw ({command}); "
                 f"release_time={demo.release_time!r}\n")
        np.savetxt(fh, rows, delimiter=",", header=",".join(_HEADER), comments="", fmt="%.17g")


def load_demonstration(path: Path | str = DEMO_PATH) -> Demonstration:
    """Read a demonstration file: CSV or NPZ (by the ending), checked (module docstring).

    Args:
        path: the file; default the shipped short throw (``sim/assets/demonstration_short.csv``).

    Returns:
        The :class:`Demonstration`, its times shifted to start at 0.

    Raises:
        DemonstrationError: what is wrong and where.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        t, q, release_time = _read_npz(path)
    else:
        t, q, release_time = _read_csv(path)
    return validate_demonstration(t, q, release_time, source=str(path))


_RELEASE_RE: Final = re.compile(r"release_time\s*=\s*([^\s;,]+)")


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DemonstrationError(f"{path}: not a text (CSV) file; a demonstration is a CSV "
                                 "or an .npz file") from None
    except OSError as e:
        raise DemonstrationError(f"{path}: cannot read it ({e.strerror or e})") from None
    release: float | None = None
    header: list[str] | None = None
    rows: list[list[float]] = []
    for n, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _RELEASE_RE.search(stripped)
            if m is not None:
                if release is not None:
                    raise DemonstrationError(f"{path}, line {n}: a second release_time")
                try:
                    release = float(m.group(1))
                except ValueError:
                    raise DemonstrationError(f"{path}, line {n}: release_time {m.group(1)!r} is "
                                             "not a number") from None
            continue
        fields = [f.strip() for f in stripped.split(",")]
        if header is None:
            header = fields
            _check_header(path, n, header)
            continue
        if len(fields) != len(_HEADER):
            raise DemonstrationError(f"{path}, line {n}: {len(fields)} values, expected "
                                     f"{len(_HEADER)} ({','.join(_HEADER)})")
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            bad = next(i for i, f in enumerate(fields) if not _is_float(f))
            raise DemonstrationError(f"{path}, line {n}, column {_HEADER[bad]}: "
                                     f"{fields[bad]!r} is not a number") from None
    if header is None:
        raise DemonstrationError(f"{path}: no header line; expected {','.join(_HEADER)}")
    if release is None:
        raise DemonstrationError(f"{path}: no release time; add a comment line before the header "
                                 "such as '# release_time=0.975' (seconds)")
    data = np.asarray(rows, dtype=float).reshape(-1, len(_HEADER))
    return data[:, 0].copy(), data[:, 1:].copy(), release


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check_header(path: Path, line: int, header: list[str]) -> None:
    if tuple(header) == _HEADER:
        return
    where = f"{path}, line {line}"
    expected = ",".join(_HEADER)
    if header and header[0] == "t" and all(h in JOINT_NAMES for h in header[1:]):
        raise DemonstrationError(
            f"{where}: {len(header) - 1} joint columns ({','.join(header[1:])}); the PA-10 has "
            f"7, expected the header {expected}")
    raise DemonstrationError(f"{where}: header {','.join(header)!r} is not a demonstration's; "
                             f"expected {expected}")


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: np.asarray(data[name]) for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise DemonstrationError(f"{path}: not an .npz archive numpy can read ({e})") from None
    missing = [k for k in ("t", "q", "release_time") if k not in arrays]
    if missing:
        raise DemonstrationError(f"{path}: no array {', '.join(missing)} (it holds "
                                 f"{', '.join(sorted(arrays)) or 'nothing'}); expected t (T,), "
                                 "q (T, 7) and release_time")
    t, q, rel = arrays["t"], arrays["q"], arrays["release_time"]
    if rel.size != 1:
        raise DemonstrationError(f"{path}: release_time must be one number, got shape "
                                 f"{rel.shape}")
    try:
        return t.astype(float), q.astype(float), float(rel.reshape(()))
    except (TypeError, ValueError):
        raise DemonstrationError(f"{path}: t, q and release_time must be numbers") from None


def validate_demonstration(times: np.ndarray | Sequence[float], q: np.ndarray,
                           release_time: float, *, source: str = "demonstration"
                           ) -> Demonstration:
    """Check a recorded throw (module docstring) and return it with its times starting at 0.

    Args:
        times: (T,) sample times (s), strictly increasing.
        q: (T, 7) joint angles (rad), joints S1 S2 S3 E1 E2 W1 W2.
        release_time: when the ball leaves the hand, on the clock of ``times`` (s).
        source: what to name in the error messages (a file name).

    Raises:
        DemonstrationError: the first thing wrong, with the joint, sample and time.
    """
    t = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1:
        raise DemonstrationError(f"{source}: t must be one row of times, got shape {t.shape}")
    if q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise DemonstrationError(f"{source}: q must be (T, 7) with T = {t.shape[0]} samples "
                                 f"like t, got shape {q.shape}")
    if q.shape[1] != 7:
        raise DemonstrationError(f"{source}: {q.shape[1]} joint columns; the PA-10 has 7 "
                                 f"({' '.join(JOINT_NAMES)})")
    if t.shape[0] < MIN_SAMPLES:
        raise DemonstrationError(f"{source}: {t.shape[0]} samples; at least {MIN_SAMPLES} needed")
    bad_t = np.flatnonzero(~np.isfinite(t))
    if bad_t.size:
        raise DemonstrationError(f"{source}: time of sample {bad_t[0]} is {t[bad_t[0]]}")
    bad_q = np.argwhere(~np.isfinite(q))
    if bad_q.size:
        i, j = bad_q[0]
        raise DemonstrationError(f"{source}: joint {JOINT_NAMES[j]} at sample {i} "
                                 f"(t = {t[i]:.4f} s) is {q[i, j]}")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise DemonstrationError(f"{source}: times must increase strictly; sample {i} "
                                 f"(t = {float(t[i])!r} s) follows t = {float(t[i - 1])!r} s")
    release_time = float(release_time)
    lo, hi = t[0] + RELEASE_MARGIN, t[-1] - RELEASE_MARGIN
    if not lo <= release_time <= hi:
        raise DemonstrationError(f"{source}: release time {release_time} s lies outside the "
                                 f"recording ({t[0]:.4f} to {t[-1]:.4f} s; it must lie within "
                                 f"[{lo:.4f}, {hi:.4f}] s)")
    out = np.abs(q) > _POS_LIM
    if out.any():
        i, j = np.argwhere(out)[0]
        raise DemonstrationError(
            f"{source}: joint {JOINT_NAMES[j]} at {q[i, j]:+.4f} rad "
            f"({math.degrees(q[i, j]):+.1f}°) is beyond its position limit ±{_POS_LIM[j]:.4f} rad "
            f"(±{math.degrees(_POS_LIM[j]):.0f}°) at sample {i} (t = {t[i]:.4f} s)")
    from sim.trajectory_checks import derivative

    qd = derivative(q, t, axis=0)
    fast = np.abs(qd) > _VEL_LIM
    if fast.any():
        i, j = np.argwhere(fast)[0]
        raise DemonstrationError(
            f"{source}: joint {JOINT_NAMES[j]} moves at {qd[i, j]:+.3f} rad/s, beyond its "
            f"velocity limit ±{_VEL_LIM[j]:.3f} rad/s (±{math.degrees(_VEL_LIM[j]):.0f}°/s), at "
            f"sample {i} (t = {t[i]:.4f} s)")
    start = max(2, int(np.searchsorted(t, t[0] + REST_WINDOW, side="right")))
    moving = np.abs(qd[:start]) > REST_SPEED
    if moving.any():
        i, j = np.argwhere(moving)[0]
        raise DemonstrationError(
            f"{source}: not at rest at the start: joint {JOINT_NAMES[j]} moves at "
            f"{qd[i, j]:+.3f} rad/s at sample {i} (t = {t[i]:.4f} s); every joint must stay "
            f"below {REST_SPEED} rad/s over the first {REST_WINDOW} s")
    if t[0] != 0.0:
        t, release_time = t - t[0], release_time - float(t[0])
    return Demonstration(t=t, q=q, release_time=release_time)


# ---------------------------------------------------------------------------- command line
def _report(name: str, demo: Demonstration) -> None:
    from sim.scene import ThrowScene

    fractions = demo.speed_fractions
    with ThrowScene() as scene:
        for mode in ("kinematic", "dynamic"):
            r = scene.throw(demo.t, demo.q, release_time=demo.release_time, mode=mode)
            assert r.landing is not None and r.release_velocity is not None
            torque = ("" if r.max_torque_ratio is None
                      else f", peak torque {100 * r.max_torque_ratio:.0f} % of the limit")
            sys.stdout.write(
                f"{name} {mode:9s}: lands at x = {r.landing[0]:.6f} m, y = {r.landing[1]:+.6f} m;"
                f" release speed {np.linalg.norm(r.release_velocity):.3f} m/s, "
                f"flight {r.flight_time:.3f} s{torque}\n")
    sys.stdout.write(f"{name} peak speed / limit: " + ", ".join(
        f"{n} {100 * f:.2f} %" for n, f in zip(JOINT_NAMES, fractions, strict=True)) + "\n")


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sim.demonstration [--landing D | --speed-fraction S] [--out PATH]``."""
    parser = argparse.ArgumentParser(
        prog="python -m sim.demonstration",
        description="Generate a demonstration throw. Without arguments: regenerate the two "
                    "shipped files (centre, 3.2 m; short, 1.99 m) in sim/assets.")
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--landing", type=float, help="landing distance (m) in the default scene")
    how.add_argument("--speed-fraction", type=float,
                     help="peak joint speed as a fraction of the limits (0.47: the short throw)")
    parser.add_argument("--out", type=Path,
                        help="file to write (.csv or .npz); without it nothing is written")
    args = parser.parse_args(argv)
    if args.landing is None and args.speed_fraction is None:
        if args.out is not None:
            parser.error("--out needs --landing or --speed-fraction")
        for name, path, demo in (
                ("centre", CENTRE_PATH, make_demonstration(CENTRE_LANDING)),
                ("short", SHORT_PATH, make_demonstration(speed_fraction=SHORT_SPEED_FRACTION))):
            save_demonstration(demo, path)
            _report(name, load_demonstration(path))
            sys.stdout.write(f"wrote {path}\n")
        return
    try:
        demo = make_demonstration(args.landing, speed_fraction=args.speed_fraction)
    except ValueError as e:
        parser.exit(2, f"python -m sim.demonstration: {e}\n")
    flag = (f"--landing {args.landing}" if args.landing is not None
            else f"--speed-fraction {args.speed_fraction}")
    if args.out is not None:
        save_demonstration(demo, args.out, command=f"python -m sim.demonstration {flag}")
        demo = load_demonstration(args.out)
    _report(flag, demo)
    sys.stdout.write(f"wrote {args.out}\n" if args.out is not None else "(nothing written)\n")


if __name__ == "__main__":  # pragma: no cover
    main()
