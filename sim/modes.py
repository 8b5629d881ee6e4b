"""The vocabulary of how a throw is executed, defined once for sim, study and server.

``"kinematic"``: forward kinematics at the release and closed-form ballistics (numpy, batched);
``"dynamic"``: PyBullet motors track the trajectory and PyBullet flies the ball. The two agree
on the landing point (``tests/sim``).
"""

from __future__ import annotations

from typing import Final, Literal, get_args

PhysicsMode = Literal["kinematic", "dynamic"]
"""How :meth:`sim.ThrowScene.throw` executes a throw."""

PHYSICS_MODES: Final[tuple[PhysicsMode, ...]] = get_args(PhysicsMode)
"""Every :data:`PhysicsMode`, in this order: ``("kinematic", "dynamic")``."""


def physics_mode(value: str) -> PhysicsMode:
    """``value`` as a :data:`PhysicsMode`; ValueError naming the choices if it is none."""
    for mode in PHYSICS_MODES:
        if value == mode:
            return mode
    raise ValueError(f"physics mode must be one of {', '.join(PHYSICS_MODES)}, not {value!r}")
