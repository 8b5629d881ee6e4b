"""ThrowLab physics: the PA-10 throwing scene in headless PyBullet (numpy and pybullet only).

Public API::

    from sim import ThrowScene, ThrowResult, PA10_URDF_PATH, choose_demonstration
    scene = ThrowScene()                       # or ThrowScene("real"), ThrowScene(ball_radius=...)
    demo = choose_demonstration("centre")      # or ("centre", 3.4), "short", a CSV/NPZ path
    demo.t, demo.q, demo.release_time          # (T,), (T, 7), s
    r = scene.throw(demo.t, demo.q, release_time=demo.release_time, target=(2.4, 0.0))
    r.feasible, r.violation, r.landing, r.signed_error, r.frames
    batch = scene.throw_batch(demo.t, Q, release_time=demo.release_time, targets=(2.4, 0.0))

``load_demonstration()`` reads one demonstration file (default: the short throw); ``PhysicsMode``
and ``PHYSICS_MODES`` name the two ways a throw is executed (``"kinematic"``, ``"dynamic"``).

``PA10_URDF_PATH`` is the URDF of the default ("sim") scene: the PA-10-7C, its stand, a floor
slab and the throwing tool, primitive shapes only. Names are imported lazily, so that
``python -m sim.demonstration`` and friends run without importing themselves twice.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from sim.demonstration import (
        Demonstration,
        DemonstrationError,
        choose_demonstration,
        load_demonstration,
    )
    from sim.modes import PHYSICS_MODES, PhysicsMode
    from sim.presets import PRESETS, REAL, SIM, ScenePreset
    from sim.results import BatchResult, Frames, ThrowResult, Violation
    from sim.robot import JOINT_NAMES, POSITION_LIMITS, TORQUE_LIMITS, VELOCITY_LIMITS
    from sim.scene import ControlGains, ThrowScene

    PA10_URDF_PATH: Path

_WHERE = {
    "Demonstration": "sim.demonstration",
    "DemonstrationError": "sim.demonstration",
    "choose_demonstration": "sim.demonstration",
    "load_demonstration": "sim.demonstration",
    "PHYSICS_MODES": "sim.modes",
    "PhysicsMode": "sim.modes",
    "PRESETS": "sim.presets",
    "REAL": "sim.presets",
    "SIM": "sim.presets",
    "ScenePreset": "sim.presets",
    "BatchResult": "sim.results",
    "Frames": "sim.results",
    "ThrowResult": "sim.results",
    "Violation": "sim.results",
    "JOINT_NAMES": "sim.robot",
    "POSITION_LIMITS": "sim.robot",
    "TORQUE_LIMITS": "sim.robot",
    "VELOCITY_LIMITS": "sim.robot",
    "ControlGains": "sim.scene",
    "ThrowScene": "sim.scene",
}

__all__ = [
    "JOINT_NAMES",
    "PA10_URDF_PATH",
    "PHYSICS_MODES",
    "POSITION_LIMITS",
    "PRESETS",
    "REAL",
    "SIM",
    "TORQUE_LIMITS",
    "VELOCITY_LIMITS",
    "BatchResult",
    "ControlGains",
    "Demonstration",
    "DemonstrationError",
    "Frames",
    "PhysicsMode",
    "ScenePreset",
    "ThrowResult",
    "ThrowScene",
    "Violation",
    "choose_demonstration",
    "load_demonstration",
]


def __getattr__(name: str) -> Any:
    if name == "PA10_URDF_PATH":
        from sim.robot import SHIPPED_URDF_DIR

        return SHIPPED_URDF_DIR / "pa10.urdf"
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
