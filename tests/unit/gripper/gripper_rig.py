"""Shared constants and helpers of the gripper driver tests (imported by conftest and tests)."""

from __future__ import annotations

from harvestbot.drivers.gripper import GripperTimeouts
from harvestbot.sim.gripper_fw import FirmwareTiming

TIMING = FirmwareTiming.fast()
#: Short so every fault resolves in well under a second (the bounds in the tests derive from
#: them), long enough that a loaded CI machine does not time out a healthy reply.
TIMEOUTS = GripperTimeouts(
    reply_s=0.1, retries=2, banner_s=0.3, reconnect_s=0.6, fingers_s=0.3, cut_s=0.3, clamps_s=0.3
)


async def take(stream, n):
    """The next ``n`` readings of an open stream."""
    out = []
    async for r in stream:
        out.append(r)
        if len(out) == n:
            return out
    return out
