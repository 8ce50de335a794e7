"""Emulated CiA 402 drives on python-can's virtual bus (the device side of docs/protocols/can.md).

``EmulatedCanHardware.start(config, clock, hooks)`` runs every drive of the robot; ``hw.faults``
injects wire faults; ``hw.axis_position_mm`` / ``hw.gripper_position`` tell the world where the
carriages are.
"""

from harvestbot.sim.can_emulator.drive import DriveEmulator, DriveParams
from harvestbot.sim.can_emulator.faults import FaultInjector
from harvestbot.sim.can_emulator.hardware import EmulatedCanHardware, WorldHooks

__all__ = ["DriveEmulator", "DriveParams", "EmulatedCanHardware", "FaultInjector", "WorldHooks"]
