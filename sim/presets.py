"""Scene presets: the simulated study's setup and the paper's real one.

The paper (Lončarević et al., §4.1) tests ten target positions between 2.4 m and 4.0 m from a
PA-10 on a 1 m stand, with a target 10 cm in diameter in simulation, and a basket 20 cm in
diameter with a 13 cm ball on the real robot.

``python -m sim.presets`` (re)writes the shipped URDF of each preset (``sim/assets``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Final

import numpy as np

from sim.robot import SHIPPED_URDF_DIR, UrdfGeometry, pa10_urdf


def _default_distances() -> tuple[float, ...]:
    return tuple(float(d) for d in np.linspace(2.4, 4.0, 10))


@dataclass(frozen=True)
class ScenePreset:
    """Every number of a throwing scene.

    Attributes:
        name: preset name (``"sim"`` or ``"real"`` for the shipped ones).
        ball_radius: ball radius (m).
        ball_mass: ball mass (kg); it is the arm's payload while held.
        target_radius: radius (m) of the target disc or basket opening.
        target_distances: horizontal distances (m) of the targets from the robot base, all on
            the +x axis.
        target_height: height (m) of the target plane above the floor. The landing point is
            where the ball's centre crosses this plane on its way down. 0 = the floor plane,
            where the flat target disc lies (``"sim"``); for a basket set it to the rim height.
        stand_height: height (m) of the robot base (top of the stand) above the floor.
        gravity: gravitational acceleration (m/s²), along −z.
        drag_coefficient: quadratic air-drag coefficient C_d of the ball; 0 (the default) means
            a drag-free flight. When > 0 the ball feels F = −½ ρ C_d π r² |v| v in both modes.
        air_density: air density ρ (kg/m³) for the drag model.
        urdf_name: file name of the shipped URDF drawn for this preset (in ``sim/assets``).
    """

    name: str = "sim"
    ball_radius: float = 0.0335
    ball_mass: float = 0.057
    target_radius: float = 0.05
    target_distances: tuple[float, ...] = field(default_factory=_default_distances)
    target_height: float = 0.0
    stand_height: float = 1.0
    gravity: float = 9.81
    drag_coefficient: float = 0.0
    air_density: float = 1.2
    urdf_name: str = "pa10.urdf"

    def urdf_geometry(self) -> UrdfGeometry:
        """The part of the preset that shapes the URDF."""
        return UrdfGeometry(stand_height=self.stand_height, ball_radius=self.ball_radius,
                            ball_mass=self.ball_mass)

    def targets(self) -> np.ndarray:
        """Target centres as an (N, 2) array of (x, y) on the +x axis."""
        d = np.asarray(self.target_distances, dtype=float)
        return np.stack([d, np.zeros_like(d)], axis=1)

    def with_(self, **changes: object) -> ScenePreset:
        """A copy with some fields changed (``preset.with_(ball_radius=0.04)``)."""
        return replace(self, **changes)  # type: ignore[arg-type]


SIM: Final = ScenePreset()
"""Simulated study: tennis-ball-sized ball (6.7 cm, 57 g), target 10 cm in diameter."""

REAL: Final = ScenePreset(name="real", ball_radius=0.065, ball_mass=0.10, target_radius=0.10,
                          urdf_name="pa10_real.urdf")
"""The paper's real set-up: basket 20 cm in diameter, ball 13 cm (its mass, not given in the
paper, is taken as 100 g, a light foam ball)."""

PRESETS: Final = {"sim": SIM, "real": REAL}


def write_shipped_urdfs(directory: Path = SHIPPED_URDF_DIR) -> list[Path]:
    """(Re)write the URDFs of the presets into ``directory``; returns their paths."""
    out = []
    for preset in PRESETS.values():
        path = directory / preset.urdf_name
        path.write_text(pa10_urdf(preset.urdf_geometry()))
        out.append(path)
    return out


if __name__ == "__main__":  # pragma: no cover - thin CLI
    for p in write_shipped_urdfs():
        sys.stdout.write(f"wrote {p}\n")
