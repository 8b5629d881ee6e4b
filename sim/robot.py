"""The Mitsubishi PA-10-7C model: kinematic chain, limits, masses, the throwing tool, the URDF.

Everything about the robot lives here as data, and :func:`pa10_urdf` writes the URDF that both
PyBullet (``sim.scene``) and the 3D view (viser's ``ViserUrdf``) load. The shipped files
``sim/assets/pa10.urdf`` and ``sim/assets/pa10_real.urdf`` are its output for the two scene
presets; regenerate them with ``python -m sim.presets`` (the presets know which URDFs ship, so
the script lives there and this module imports nothing of the scene's).

Frames and conventions
----------------------
World: z up, floor at z = 0, origin on the floor directly below the robot base. The URDF's root
link ``world`` is that origin (it carries the floor slab and the stand); the PA-10 base frame
``base_link`` sits on top of the stand at (0, 0, stand_height). In the zero configuration the arm
points straight up and every joint frame is aligned with the world axes. Positive pitch (S2, E1,
W1 about +y) tips the arm towards +x, where the targets are.

Kinematic chain (PA-10-7C, joint order S1 S2 S3 E1 E2 W1 W2)::

    base_link --S1(z) @0.200-- S1_link --S2(y) @0.117-- S2_link --S3(z) @0.280-- S3_link
      --E1(y) @0.170-- E1_link --E2(z) @0.240-- E2_link --W1(y) @0.240-- W1_link
      --W2(z) @0.070-- W2_link (= flange frame) --fixed-- tool --fixed @SEAT-- ball_seat

so base→shoulder (S2 axis) 0.317 m, upper arm S2→E1 0.45 m, forearm E1→W1 0.48 m and
wrist→flange W1→flange 0.07 m, the lengths of the PA-10-7C data sheet. (Where a roll joint sits
along its own axis does not change the kinematics; the split points follow Choreonoid's PA10
model.)

Sources
-------
* Joint ranges: Mitsubishi Heavy Industries PA-10-7C data sheet, ±177, ±94, ±174, ±137, ±255,
  ±165, ±255 degrees (also in Choreonoid's ``share/model/PA10/PA10.body``).
* Joint speed limits: S1/S2 57 °/s (1 rad/s), S3/E1 114 °/s (2 rad/s), E2/W1/W2 360 °/s
  (2π rad/s), the PA-10-7C data-sheet values, and peak joint torques 158, 158, 68, 68, 17, 17,
  17 N·m, both as used by a public Scilab PA-10 dynamic model (its limit check ``pa10Spy``:
  ``qdotmax``, ``tormax``; found by code search, no repository name attached). That model also
  adds link-referenced motor (rotor) inertias of 0.75, 0.75, 0.2125, 0.2125, 0.00575, 0.00575,
  0.00575 kg·m², which PyBullet's URDF cannot express (see "Not modelled").
* Link masses: Choreonoid's PA10 model (``PA10.body``, from the OpenHRP sample model): base
  3.04 kg, S1 9.78, S2 8.41, S3 3.52, E1 4.31, E2 3.45, W1 1.46, W2 0.24 kg, 34.2 kg in all
  (the data sheet gives about 35 kg for the arm). Centre-of-mass heights follow that model; its
  inertia tensors are placeholders (identity matrices), so the inertias here are those of solid
  cylinders of each link's collision shape with the link's mass.
* Not modelled: the harmonic drives' reflected rotor inertia and friction (PyBullet's URDF has no
  armature); torques are link-side.

The throwing tool
-----------------
A bare PA-10 flange ends 0.07 m past the last pitch axis: at data-sheet joint speeds the hand of a
fully stretched arm moves at most 1.0·1.0 + 2.0·0.55 + 6.28·0.07 ≈ 2.5 m/s (S2, E1 and W1 all
at their limits at once), which throws a ball from a 1 m stand barely 1.5 m; a 4.0 m throw needs
about 5 m/s. Like a person with a ball-thrower stick, the robot therefore carries a light
throwing stick on its flange: an adapter plate (0.10 kg), a 25 mm aluminium tube with a 2 mm wall
and 0.41 m long (0.16 kg), and at its end a shallow cup (0.06 kg) with a latch that holds the
ball until the release time; the cup's back faces the throwing direction's rear (−x of the
flange frame), the side that pushes the ball in an overarm throw. The ball's centre
(``ball_seat``) sits TOOL_SEAT = 0.40 m along the flange axis, 0.47 m past W1. Tool and ball
weigh 0.38 kg, far inside the PA-10's 10 kg payload, and hold statically with about 1 N·m at
W1 (limit 17 N·m). With the stick the stretched arm's hand can reach
1.0·1.40 + 2.0·0.95 + 6.28·0.47 ≈ 6.2 m/s; the 4.0 m throw of ``sim.demonstration`` uses 80 %
of the speed limits and at most 49 % of any joint's peak torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

JOINT_NAMES: Final = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
"""The seven revolute joints, base to flange."""

JOINT_AXES: Final = ("z", "y", "z", "y", "z", "y", "z")
"""Rotation axis of each joint in its own frame (all frames are world-aligned at q = 0)."""

JOINT_OFFSETS: Final = (0.200, 0.117, 0.280, 0.170, 0.240, 0.240, 0.070)
"""Offset (m) along the parent's z axis from the previous joint (or ``base_link``) to each joint."""

BASE_TO_SHOULDER: Final = 0.317
UPPER_ARM: Final = 0.45
FOREARM: Final = 0.48
WRIST_TO_FLANGE: Final = 0.07

_DEG = math.pi / 180.0
POSITION_LIMITS: Final = tuple(d * _DEG for d in (177.0, 94.0, 174.0, 137.0, 255.0, 165.0, 255.0))
"""Symmetric joint range ±limit (rad), PA-10-7C data sheet."""

VELOCITY_LIMITS: Final = tuple(d * _DEG for d in (57.0, 57.0, 114.0, 114.0, 360.0, 360.0, 360.0))
"""Maximum joint speed (rad/s), PA-10-7C data sheet."""

TORQUE_LIMITS: Final = (158.0, 158.0, 68.0, 68.0, 17.0, 17.0, 17.0)
"""Peak joint torque (N·m) used as the motors' torque limit."""

FLOOR_SLAB: Final = (6.0, 3.0)
"""Floor slab (m): its length along the throw (x, centred 2 m in front of the base) and its width
across it (y, centred on the base); the 3D view's camera keeps part of it in view."""

ACCELERATION_LIMITS: Final = tuple(10.0 * v for v in VELOCITY_LIMITS)
"""Maximum joint acceleration (rad/s²) handed to a real robot: not on the PA-10-7C data sheet,
so an assumption, stated: each joint reaches its top speed from rest in 0.1 s (ten times its
speed limit per second; the centred demonstration peaks at 54 % of it, on W1). A lab that knows
its controller's values sets ``[robot] acceleration_limits``."""

BASE_MASS: Final = 3.04
LINK_MASSES: Final = (9.78, 8.41, 3.52, 4.31, 3.45, 1.46, 0.24)
"""Mass (kg) of the link each joint moves (Choreonoid / OpenHRP PA10 model)."""

LINK_COM_Z: Final = (-0.052, 0.0618, 0.077, 0.0446, 0.0838, -0.0315, -0.035)
"""Centre of mass of each moving link along its frame's z axis (m)."""

# Primitive shapes per moving link: (radius, length, z of the centre in the link frame) of the main
# cylinder along the link's z axis; the pitch links also get a cross cylinder along y (the motor).
_LINK_CYLINDERS: Final = (
    (0.100, 0.117, 0.0585),  # S1: shoulder column between the S1 and S2 axes
    (0.070, 0.280, 0.140),  # S2: upper arm, lower part
    (0.065, 0.170, 0.085),  # S3: upper arm, upper part
    (0.060, 0.240, 0.120),  # E1: forearm, lower part
    (0.055, 0.240, 0.120),  # E2: forearm, upper part
    (0.045, 0.070, 0.035),  # W1: wrist
    (0.040, 0.020, -0.010),  # W2: flange plate (its frame is the flange)
)
_PITCH_MOTOR: Final = {1: (0.080, 0.20), 3: (0.065, 0.16), 5: (0.050, 0.12)}  # index: (r, length)

# The throwing tool (see the module docstring).
TOOL_TUBE_RADIUS: Final = 0.0125
TOOL_TUBE_LENGTH: Final = 0.41
TOOL_PLATE_MASS: Final = 0.10
TOOL_TUBE_MASS: Final = 0.160  # 2700 kg/m³ · π(0.0125² − 0.0105²) · 0.41 m
TOOL_CUP_MASS: Final = 0.060
TOOL_SEAT: Final = 0.40
"""Distance (m) from the flange to the held ball's centre along the flange z axis."""

SHIPPED_URDF_DIR: Final = Path(__file__).resolve().parent / "assets"


@dataclass(frozen=True)
class UrdfGeometry:
    """The scene parameters that change the URDF.

    Attributes:
        stand_height: height (m) of the stand top, i.e. of the robot base above the floor.
        ball_radius: radius (m) of the ball the cup is sized for.
        ball_mass: mass (kg) of the held ball; carried by the ``ball_seat`` link as payload.
    """

    stand_height: float = 1.0
    ball_radius: float = 0.0335
    ball_mass: float = 0.057


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _cyl_inertia(m: float, r: float, length: float) -> tuple[float, float, float]:
    ixx = m * (3 * r * r + length * length) / 12.0
    return ixx, ixx, 0.5 * m * r * r


def _inertial(m: float, xyz: tuple[float, float, float], i: tuple[float, float, float]) -> str:
    return (
        f'    <inertial>\n      <origin xyz="{" ".join(_fmt(v) for v in xyz)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_fmt(m)}"/>\n'
        f'      <inertia ixx="{_fmt(i[0])}" ixy="0" ixz="0" iyy="{_fmt(i[1])}" iyz="0"'
        f' izz="{_fmt(i[2])}"/>\n    </inertial>\n'
    )


def _shape(geom: str, xyz: tuple[float, float, float], rpy: str, material: str,
           collision: bool = True) -> str:
    origin = f'<origin xyz="{" ".join(_fmt(v) for v in xyz)}" rpy="{rpy}"/>'
    out = (f"    <visual>\n      {origin}\n      <geometry>{geom}</geometry>\n"
           f'      <material name="{material}"/>\n    </visual>\n')
    if collision:
        out += (f"    <collision>\n      {origin}\n      <geometry>{geom}</geometry>\n"
                "    </collision>\n")
    return out


def _cyl(r: float, length: float) -> str:
    return f'<cylinder radius="{_fmt(r)}" length="{_fmt(length)}"/>'


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{_fmt(x)} {_fmt(y)} {_fmt(z)}"/>'


_MATERIALS: Final = {
    "floor": "0.82 0.82 0.80 1",
    "stand": "0.35 0.36 0.40 1",
    "base": "0.25 0.27 0.30 1",
    "arm": "0.93 0.93 0.90 1",
    "joint": "0.20 0.35 0.70 1",
    "tool": "0.70 0.72 0.75 1",
    "cup": "0.90 0.45 0.10 1",
}


def pa10_urdf(geometry: UrdfGeometry | None = None) -> str:
    """The PA-10-7C with its stand, floor slab and throwing tool, as URDF text.

    Args:
        geometry: stand height and ball size; the default is the ``"sim"`` preset.

    Returns:
        URDF XML. Only boxes and cylinders with RGBA materials, so any URDF viewer draws it
        without mesh files.
    """
    g = geometry or UrdfGeometry()
    parts = ['<?xml version="1.0"?>\n<!-- Generated by sim/robot.py (python -m sim.presets);'
             ' do not edit by hand. -->\n<robot name="pa10_7c_thrower">\n']
    for name, rgba in _MATERIALS.items():
        parts.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>\n')

    # world: floor slab (top at z = 0) and the stand (a square column under the base).
    h = g.stand_height
    parts.append('  <link name="world">\n')
    parts.append(_shape(_box(*FLOOR_SLAB, 0.02), (2.0, 0.0, -0.01), "0 0 0", "floor",
                        collision=False))
    parts.append(_shape(_box(0.30, 0.30, h), (0.0, 0.0, h / 2), "0 0 0", "stand"))
    parts.append(_shape(_box(0.50, 0.50, 0.03), (0.0, 0.0, 0.015), "0 0 0", "stand",
                        collision=False))
    parts.append("  </link>\n")
    parts.append('  <joint name="stand" type="fixed">\n    <parent link="world"/>\n'
                 f'    <child link="base_link"/>\n    <origin xyz="0 0 {_fmt(h)}" rpy="0 0 0"/>\n'
                 "  </joint>\n")
    parts.append('  <link name="base_link">\n')
    parts.append(_inertial(BASE_MASS, (0, 0, 0.075), _cyl_inertia(BASE_MASS, 0.115, 0.2)))
    parts.append(_shape(_cyl(0.115, 0.20), (0, 0, 0.10), "0 0 0", "base"))
    parts.append("  </link>\n")

    parents = ["base_link"] + [f"{n}_link" for n in JOINT_NAMES[:-1]]
    for i, name in enumerate(JOINT_NAMES):
        axis = "0 0 1" if JOINT_AXES[i] == "z" else "0 1 0"
        parts.append(
            f'  <joint name="{name}" type="revolute">\n    <parent link="{parents[i]}"/>\n'
            f'    <child link="{name}_link"/>\n'
            f'    <origin xyz="0 0 {_fmt(JOINT_OFFSETS[i])}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{axis}"/>\n'
            f'    <limit lower="{_fmt(-POSITION_LIMITS[i])}" upper="{_fmt(POSITION_LIMITS[i])}"'
            f' velocity="{_fmt(VELOCITY_LIMITS[i])}" effort="{_fmt(TORQUE_LIMITS[i])}"/>\n'
            "  </joint>\n")
        r, length, zc = _LINK_CYLINDERS[i]
        m = LINK_MASSES[i]
        parts.append(f'  <link name="{name}_link">\n')
        parts.append(_inertial(m, (0, 0, LINK_COM_Z[i]), _cyl_inertia(m, r, length)))
        parts.append(_shape(_cyl(r, length), (0, 0, zc), "0 0 0",
                            "joint" if i in (0, 6) else "arm"))
        if i in _PITCH_MOTOR:
            mr, ml = _PITCH_MOTOR[i]
            parts.append(_shape(_cyl(mr, ml), (0, 0, 0), "1.5707963 0 0", "joint"))
        parts.append("  </link>\n")

    # The throwing tool on the flange (W2_link frame = flange frame).
    tube_c = TOOL_TUBE_LENGTH / 2
    tool_mass = TOOL_PLATE_MASS + TOOL_TUBE_MASS + TOOL_CUP_MASS
    com = (TOOL_PLATE_MASS * 0.006 + TOOL_TUBE_MASS * tube_c
           + TOOL_CUP_MASS * TOOL_SEAT) / tool_mass
    i_tube = _cyl_inertia(TOOL_TUBE_MASS, TOOL_TUBE_RADIUS, TOOL_TUBE_LENGTH)
    lever = TOOL_PLATE_MASS * (com - 0.006) ** 2 + TOOL_TUBE_MASS * (tube_c - com) ** 2 \
        + TOOL_CUP_MASS * (TOOL_SEAT - com) ** 2
    i_tool = (i_tube[0] + lever, i_tube[1] + lever, i_tube[2] + 0.5 * TOOL_PLATE_MASS * 0.05**2)
    cup_r = g.ball_radius + 0.008
    parts.append('  <joint name="tool_mount" type="fixed">\n    <parent link="W2_link"/>\n'
                 '    <child link="tool"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    parts.append('  <link name="tool">\n')
    parts.append(_inertial(tool_mass, (0, 0, com), i_tool))
    parts.append(_shape(_cyl(0.05, 0.012), (0, 0, 0.006), "0 0 0", "tool"))
    parts.append(_shape(_cyl(TOOL_TUBE_RADIUS, TOOL_TUBE_LENGTH), (0, 0, tube_c), "0 0 0",
                        "tool"))
    # The cup: a shallow dish behind the ball (its back towards −x of the flange frame, the side
    # that pushes the ball during an overarm throw) and a ring around the ball's equator.
    parts.append(_shape(_cyl(cup_r, 0.008), (-(g.ball_radius + 0.004), 0, TOOL_SEAT),
                        "0 1.5707963 0", "cup"))
    parts.append(_shape(_cyl(cup_r, 0.012), (0, 0, TOOL_SEAT - g.ball_radius * 0.6),
                        "0 0 0", "cup"))
    parts.append("  </link>\n")
    parts.append('  <joint name="ball_seat" type="fixed">\n    <parent link="tool"/>\n'
                 '    <child link="ball_seat"/>\n'
                 f'    <origin xyz="0 0 {_fmt(TOOL_SEAT)}" rpy="0 0 0"/>\n  </joint>\n')
    bi = 0.4 * g.ball_mass * g.ball_radius**2
    parts.append('  <link name="ball_seat">\n')
    parts.append(_inertial(g.ball_mass, (0, 0, 0), (bi, bi, bi)))
    parts.append("  </link>\n</robot>\n")
    return "".join(parts)


def joint_index(name: str) -> int:
    """Index (0..6) of a joint given its name (``"S1"`` ... ``"W2"``)."""
    return JOINT_NAMES.index(name)


def limits_arrays() -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity limits as (7,) arrays (rad, rad/s)."""
    return np.asarray(POSITION_LIMITS), np.asarray(VELOCITY_LIMITS)
