"""The PA-10-7C URDF: chain, lengths, limits, primitive shapes, and FK that matches PyBullet."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as pb
import pytest

from sim import PA10_URDF_PATH, PRESETS
from sim import kinematics as kin
from sim.robot import (
    JOINT_NAMES,
    POSITION_LIMITS,
    SHIPPED_URDF_DIR,
    TORQUE_LIMITS,
    VELOCITY_LIMITS,
    pa10_urdf,
)

DATASHEET_DEG = (177, 94, 174, 137, 255, 165, 255)


def _root() -> ET.Element:
    return ET.parse(PA10_URDF_PATH).getroot()


def test_seven_revolute_joints_in_pa10_order_with_axes_and_limits() -> None:
    joints = [j for j in _root().iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in joints] == list(JOINT_NAMES)
    axes = [j.find("axis").get("xyz") for j in joints]  # type: ignore[union-attr]
    assert axes == ["0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1", "0 1 0", "0 0 1"]
    for j, deg, vel, eff in zip(joints, DATASHEET_DEG, VELOCITY_LIMITS, TORQUE_LIMITS,
                                strict=True):
        lim = j.find("limit")
        assert lim is not None
        assert float(lim.get("lower", "nan")) == pytest.approx(-math.radians(deg), abs=1e-5)
        assert float(lim.get("upper", "nan")) == pytest.approx(math.radians(deg), abs=1e-5)
        assert float(lim.get("velocity", "nan")) == pytest.approx(vel, rel=1e-5)
        assert float(lim.get("effort", "nan")) == pytest.approx(eff, rel=1e-5)
    # data-sheet speeds: 57, 57, 114, 114, 360, 360, 360 deg/s
    assert np.degrees(VELOCITY_LIMITS) == pytest.approx([57, 57, 114, 114, 360, 360, 360])
    assert np.degrees(POSITION_LIMITS) == pytest.approx(DATASHEET_DEG)


def test_chain_has_the_four_pa10_lengths() -> None:
    """base→shoulder 0.317, upper arm 0.45, forearm 0.48, wrist→flange 0.07 (URDF and PyBullet)."""
    offsets = {}
    for j in _root().iter("joint"):
        origin = j.find("origin")
        assert origin is not None
        offsets[j.get("name")] = np.array([float(v) for v in origin.get("xyz", "").split()])
    z = {n: offsets[n][2] for n in JOINT_NAMES}
    assert all(np.allclose(offsets[n][:2], 0) for n in JOINT_NAMES)
    assert z["S1"] + z["S2"] == pytest.approx(0.317, abs=1e-6)
    assert z["S3"] + z["E1"] == pytest.approx(0.45)
    assert z["E2"] + z["W1"] == pytest.approx(0.48)
    assert z["W2"] == pytest.approx(0.07)  # W2_link's frame is the flange

    # The same lengths between the pitch axes in PyBullet, in any configuration.
    c = pb.connect(pb.DIRECT)
    try:
        rob = pb.loadURDF(str(PA10_URDF_PATH), useFixedBase=True, physicsClientId=c)
        names = [pb.getJointInfo(rob, i, physicsClientId=c)[1].decode()
                 for i in range(pb.getNumJoints(rob, physicsClientId=c))]
        idx = {n: names.index(n) for n in JOINT_NAMES}
        rng = np.random.default_rng(1)
        for q in [np.zeros(7), *rng.uniform(-1.5, 1.5, (3, 7))]:
            for n, qi in zip(JOINT_NAMES, q, strict=True):
                pb.resetJointState(rob, idx[n], qi, physicsClientId=c)

            def frame(name: str) -> np.ndarray:
                state = pb.getLinkState(rob, idx[name], computeForwardKinematics=1,
                                        physicsClientId=c)
                return np.asarray(state[4])

            base = np.array([0.0, 0.0, 1.0])
            assert np.linalg.norm(frame("S2") - base) == pytest.approx(0.317, abs=1e-6)
            assert np.linalg.norm(frame("E1") - frame("S2")) == pytest.approx(0.45, abs=1e-6)
            assert np.linalg.norm(frame("W1") - frame("E1")) == pytest.approx(0.48, abs=1e-6)
            assert np.linalg.norm(frame("W2") - frame("W1")) == pytest.approx(0.07, abs=1e-6)
    finally:
        pb.disconnect(physicsClientId=c)


def test_urdf_is_primitive_shapes_with_colours_and_masses() -> None:
    root = _root()
    assert not list(root.iter("mesh"))
    geoms = {child.tag for g in root.iter("geometry") for child in g}
    assert geoms <= {"box", "cylinder", "sphere"}
    for visual in root.iter("visual"):
        material = visual.find("material")
        assert material is not None and material.get("name")
    named = {m.get("name") for m in root.findall("material")}
    assert all(m.find("color") is not None for m in root.findall("material"))
    assert {v.find("material").get("name") for v in root.iter("visual")} <= named  # type: ignore[union-attr]
    masses = {link.get("name"): float(link.find("inertial/mass").get("value", "0"))  # type: ignore[union-attr]
              for link in root.iter("link") if link.find("inertial") is not None}
    arm = sum(masses[f"{n}_link"] for n in JOINT_NAMES) + masses["base_link"]
    assert arm == pytest.approx(34.21, abs=0.01)  # Choreonoid / OpenHRP PA10 model
    assert masses["tool"] < 0.5 and masses["ball_seat"] == pytest.approx(0.057)


def test_shipped_urdfs_are_the_generator_output() -> None:
    for preset in PRESETS.values():
        shipped = (SHIPPED_URDF_DIR / preset.urdf_name).read_text()
        assert shipped == pa10_urdf(preset.urdf_geometry()), (
            f"{preset.urdf_name} is stale: run python -m sim.presets")


def test_numpy_forward_kinematics_matches_pybullet() -> None:
    c = pb.connect(pb.DIRECT)
    try:
        rob = pb.loadURDF(str(PA10_URDF_PATH), useFixedBase=True, physicsClientId=c)
        names = [pb.getJointInfo(rob, i, physicsClientId=c)[1].decode()
                 for i in range(pb.getNumJoints(rob, physicsClientId=c))]
        rng = np.random.default_rng(7)
        for _ in range(5):
            q, qd = rng.uniform(-2, 2, 7), rng.uniform(-3, 3, 7)
            for n, qi, vi in zip(JOINT_NAMES, q, qd, strict=True):
                pb.resetJointState(rob, names.index(n), qi, vi, physicsClientId=c)
            ls = pb.getLinkState(rob, names.index("ball_seat"), computeLinkVelocity=1,
                                 computeForwardKinematics=1, physicsClientId=c)
            pos, vel = kin.seat_state(q, qd, 1.0)
            np.testing.assert_allclose(pos, ls[4], atol=1e-9)
            np.testing.assert_allclose(vel, ls[6], atol=1e-9)
    finally:
        pb.disconnect(physicsClientId=c)


def test_viser_urdf_loader_reads_it_with_colours() -> None:
    """The 3D view loads the same file with yourdfpy (what viser's ViserUrdf uses)."""
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(PA10_URDF_PATH), build_collision_scene_graph=False)
    assert list(urdf.actuated_joint_names) == list(JOINT_NAMES)
    colours = {tuple(g.visual.face_colors[0]) for g in urdf.scene.geometry.values()}
    assert len(colours) >= 5  # floor, stand, arm, joints, tool, cup
