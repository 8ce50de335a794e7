"""The seam between the simulated world and the simulated gripper (docs/protocols/gripper.md).

The firmware emulator (``sim.gripper_fw``) and the direct simulated gripper
(``sim.direct_gripper``) read every sensor value from a ``GripperWorld`` and tell it about every
actuator move, so the same world drives both. The simulated polytunnel implements it from the
gripper mouth's position and the berries; ``StaticGripperWorld`` is a small fixed scene for tests
and for ``harvestbot hw gripper --sim``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from harvestbot.core.ir_section import Distances3, MouthGeometry, circle_distances_mm


@runtime_checkable
class GripperWorld(Protocol):
    """What one gripper senses and moves in the simulated world. Calls never block."""

    def sunlight(self) -> float:
        """Ambient IR the sensors read with the emitters off (0 to about 400 in daylight)."""
        ...

    def ir_distances_mm(self) -> Distances3:
        """What the three internal IR sensors see now (mm from each sensor, None = nothing within
        range), from the mouth's position and the berries, in ``ir_angles_deg`` order."""
        ...

    def punnet_attached(self) -> bool:
        """True while a punnet is held under the fingers (the sensor under the front clamps)."""
        ...

    def fill_distances_mm(self) -> tuple[float, float]:
        """The two berry-amount sensors: distance down to the berries (or the punnet floor)."""
        ...

    def on_fingers(self, open_: bool) -> None:
        """The fingers finished opening (True) or closing (False)."""
        ...

    def on_clamps(self, open_: bool) -> None:
        """The four punnet clamps finished opening (True) or closing (False)."""
        ...

    def on_cut(self) -> bool:
        """The cutter closed: the world decides whether the peduncle was cut and the berry dropped
        (into the punnet if one is attached); returns whether it was. The gripper verifies the cut
        only by what the IR sensors see afterwards."""
        ...


@dataclass
class StaticGripperWorld:
    """A fixed scene: one berry section in the mouth (or none), a punnet under the gripper.

    - ``berry_centre_mm``/``berry_diameter_mm``: the section in the gripper frame; the IR distances
      follow from ``geometry`` (``circle_distances_mm``). ``berry_diameter_mm = None``: empty mouth.
    - ``cut_succeeds``: whether ``on_cut`` severs the peduncle (then the berry drops: the mouth is
      empty and, with a punnet attached, the fill distances shrink by ``fill_step_mm``).
    - Closing the clamps attaches a punnet when ``punnet_available``; opening them releases it.
    """

    geometry: MouthGeometry = field(
        default_factory=lambda: MouthGeometry(45.0, (90.0, 210.0, 330.0), 45.0)
    )
    sunlight_level: float = 120.0
    berry_centre_mm: tuple[float, float] = (0.0, 0.0)
    berry_diameter_mm: float | None = 30.0
    cut_succeeds: bool = True
    punnet_available: bool = True
    attached: bool = False
    fill_mm: tuple[float, float] = (90.0, 90.0)
    fill_step_mm: float = 6.0
    fingers_open: bool = True
    clamps_open: bool = False
    cuts: int = 0
    events: list[str] = field(default_factory=list)

    def sunlight(self) -> float:
        """The fixed ambient level."""
        return self.sunlight_level

    def ir_distances_mm(self) -> Distances3:
        """Distances to the berry section, if any."""
        if self.berry_diameter_mm is None:
            return (None, None, None)
        return circle_distances_mm(self.berry_centre_mm, self.berry_diameter_mm, self.geometry)

    def punnet_attached(self) -> bool:
        """Whether a punnet is held."""
        return self.attached

    def fill_distances_mm(self) -> tuple[float, float]:
        """The berry-amount distances."""
        return self.fill_mm

    def on_fingers(self, open_: bool) -> None:
        """Record the finger state."""
        self.fingers_open = open_
        self.events.append("fingers_open" if open_ else "fingers_closed")

    def on_clamps(self, open_: bool) -> None:
        """Opening releases the punnet; closing grips one if available."""
        self.clamps_open = open_
        self.events.append("clamps_open" if open_ else "clamps_closed")
        if open_:
            self.attached = False
        elif self.punnet_available:
            self.attached = True

    def on_cut(self) -> bool:
        """Cut the peduncle if ``cut_succeeds`` and a berry is in the mouth."""
        self.cuts += 1
        self.events.append("cut")
        if not self.cut_succeeds or self.berry_diameter_mm is None:
            return False
        self.berry_diameter_mm = None
        if self.attached:
            a, b = self.fill_mm
            self.fill_mm = (max(0.0, a - self.fill_step_mm), max(0.0, b - self.fill_step_mm))
        return True
