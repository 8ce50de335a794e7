"""Shared constants and helpers of the gripper driver tests (imported by conftest and tests)."""

from __future__ import annotations

from harvestbot.drivers.gripper import GripperTimeouts
from harvestbot.sim.gripper_fw import FirmwareTiming

TIMING = FirmwareTiming.fast()
#: Short so every fault resolves in well under a second; the bounds in the tests derive from them.
TIMEOUTS = GripperTimeouts(
    reply_s=0.05, retries=2, banner_s=0.3, reconnect_s=0.6, fingers_s=0.2, cut_s=0.2, clamps_s=0.2
)


async def take(stream, n):
    """The next ``n`` readings of an open stream."""
    out = []
    async for r in stream:
        out.append(r)
        if len(out) == n:
            return out
    return out
