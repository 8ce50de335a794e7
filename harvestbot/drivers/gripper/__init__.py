"""The gripper over serial: pure framing (``codec``, ``messages``) and the asyncio driver
(``driver.SerialGripper``). Protocol: docs/protocols/gripper.md."""

from harvestbot.drivers.gripper.driver import (
    GripperTimeouts,
    LinkState,
    LinkStats,
    SerialGripper,
)

__all__ = ["GripperTimeouts", "LinkState", "LinkStats", "SerialGripper"]
