"""The device seams: small Protocols that the controller programs against.

Each has a real driver (``harvestbot.drivers``), an emulator speaking the same wire protocol
(``harvestbot.sim``), and optionally a direct simulated implementation; one contract test suite per
Protocol runs against all of them (``tests/contract``).

Conventions for every device:
- positions in mm in the arm frame, speeds in mm/s, times in seconds on the injected Clock;
- a method that cannot finish within its timeout raises ``DeviceTimeout`` naming the device;
- a device fault raises ``DeviceError`` (device, axis, reason) and leaves the device faulted:
  it accepts no motion command until ``reset()``;
- cancelling a motion coroutine stops the motion (halt) before the cancellation propagates.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Protocol, runtime_checkable

from harvestbot.core.geometry import Vec3
from harvestbot.core.types import (
    ArmId,
    ArmStatus,
    BasePose,
    CameraIntrinsics,
    DeviceHealth,
    IrReading,
    PunnetReading,
    RgbdFrame,
)


@runtime_checkable
class Camera(Protocol):
    """An RGB-D camera with depth aligned to colour."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the colour image (depth is aligned to it)."""
        ...

    async def capture(self) -> RgbdFrame:
        """The newest frame taken after this call started (never a stale one).

        Raises DeviceTimeout if no frame arrives within the camera's frame timeout.
        """
        ...

    async def close(self) -> None:
        """Stop streaming and release the device."""
        ...


@runtime_checkable
class Arm(Protocol):
    """A 3-axis Cartesian arm on the shared rail (section 6.2: home, pause, continue, position
    control, unblock, reset)."""

    @property
    def arm_id(self) -> ArmId:
        """Which arm this is."""
        ...

    def status(self) -> ArmStatus:
        """The latest status (updated at 40 Hz); never blocks."""
        ...

    def subscribe(self) -> AsyncIterator[ArmStatus]:
        """Every status update from now on, as published (40 Hz)."""
        ...

    async def home(self) -> None:
        """Home all axes to their end-stops (z first, so the gripper leaves the plants)."""
        ...

    async def move_to(self, target: Vec3, speed_mm_s: float) -> None:
        """Move to ``target`` with all axes arriving together; returns when target is reached.

        Raises SafetyError for a target outside the workspace (nothing is sent), DeviceError on a
        drive fault or an end-stop trip during the move.
        """
        ...

    async def pause(self) -> None:
        """Halt all axes (they stay enabled); a move in progress waits until ``resume``."""
        ...

    async def resume(self) -> None:
        """Continue after ``pause``."""
        ...

    async def quick_stop(self) -> None:
        """Emergency stop of every axis (CiA 402 quick stop); needs ``reset`` afterwards."""
        ...

    async def unblock(self) -> None:
        """Clear an end-stop trip or stall and back off the obstacle."""
        ...

    async def reset(self) -> None:
        """Fault reset and re-enable; homing is required again afterwards."""
        ...


@runtime_checkable
class PunnetStation(Protocol):
    """The one-axis punnet station (section 3): lifts punnets to the grippers."""

    @property
    def health(self) -> DeviceHealth:
        """Normal, faulted or offline."""
        ...

    async def home(self) -> None:
        """Home the station axis."""
        ...

    async def up(self) -> None:
        """Lift to the pick/release height."""
        ...

    async def down(self) -> None:
        """Return to the lower position."""
        ...

    async def quick_stop(self) -> None:
        """Stop the lift at once (the emergency stop); reset and homing needed afterwards."""
        ...

    async def reset(self) -> None:
        """Clear a fault or a quick stop and re-enable; homing is needed again."""
        ...


@runtime_checkable
class Gripper(Protocol):
    """The cable-driven gripper with IR sensors and punnet clamps (section 7)."""

    async def sunlight(self) -> float:
        """Ambient IR (sunlight) reading with the emitters off and the mouth open."""
        ...

    async def read_ir(self) -> IrReading:
        """One reading of the three internal IR sensors (emitters on)."""
        ...

    def stream_ir(self, rate_hz: float) -> AsyncIterator[IrReading]:
        """IR readings at ``rate_hz`` (>= 100 Hz) until the iterator is closed."""
        ...

    async def set_fingers(self, open_: bool) -> None:
        """Open or close the fingers."""
        ...

    async def cut(self) -> bool:
        """Actuate the cutter; True when the IR sensors verify the berry dropped."""
        ...

    async def set_clamps(self, open_: bool) -> None:
        """Open or close the four punnet clamps."""
        ...

    async def punnet(self) -> PunnetReading:
        """The punnet-attached sensor and the berry-amount sensors."""
        ...

    async def close(self) -> None:
        """Release the serial port."""
        ...


@runtime_checkable
class Platform(Protocol):
    """The mobile base (Thorvald): drives one topological edge at a time."""

    def pose(self) -> BasePose:
        """The latest odometry pose in the world frame (metres)."""
        ...

    @property
    def obstacle(self) -> bool:
        """True while an obstacle blocks the way ahead."""
        ...

    async def drive_to(self, goal: BasePose, action: str, speed_m_s: float) -> None:
        """Drive to ``goal`` with the edge's action (forward, sideways, reverse, free, dock).

        Returns when the goal is reached. On waypoint edges (forward, sideways, reverse, dock)
        the base stops while ``obstacle`` is True and waits; on ``free`` edges it may go round
        the obstacle (the paper's dynamic window approach). Cancellation halts the base; a
        ``stop()`` during the drive ends it with DeviceError.
        """
        ...

    async def stop(self) -> None:
        """Halt the base now."""
        ...
