"""A berry hanging near the top of the arm's reach: the scanning lift ends at the workspace top
instead of asking the arm for a point above it (the refused move faulted a wire run of the paper's
tunnel: "arm1: target z=501.9 mm is outside the workspace [0, 500] mm")."""

from __future__ import annotations

from harvestbot.control.scanning import SCAN_STEP_MM, scan
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, IrReading

TOP_MM = 500.0


class _Arm:
    """Records the moves; refuses a point above the workspace as the real drivers do."""

    arm_id = ArmId.ARM1

    def __init__(self) -> None:
        self.moves: list[Vec3] = []

    async def move_to(self, target: Vec3, speed_mm_s: float) -> None:
        assert target.z <= TOP_MM, f"move to z = {target.z} mm above the workspace"
        self.moves.append(target)


class _Gripper:
    """Sees a section of berry in the middle of the mouth at every reading."""

    async def read_ir(self) -> IrReading:
        return IrReading((20.0, 20.0, 20.0), (0.0, 0.0), 30.0, 0.0)


async def test_scan_stops_at_the_top_of_the_workspace():
    arm = _Arm()
    start = Vec3(300.0, 400.0, TOP_MM - 10.0)
    result = await scan(arm, _Gripper(), start, 80.0, 40.0, max_z_mm=TOP_MM)  # type: ignore[arg-type]
    assert arm.moves, "the scan did not lift at all"
    assert max(m.z for m in arm.moves) <= TOP_MM
    assert result.end.z > TOP_MM - SCAN_STEP_MM
    assert result.sections >= 1
