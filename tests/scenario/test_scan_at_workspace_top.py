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


class _LeafThenBerry:
    """A leaf across the mouth for the first readings, then nothing, then the berry."""

    def __init__(self, arm: _Arm, z0: float, berry_from_z: float, berry_to_z: float) -> None:
        self.arm = arm
        self.z0 = z0  # where the scan starts: the leaf is in the mouth there
        self.berry = (berry_from_z, berry_to_z)

    async def read_ir(self) -> IrReading:
        z = self.arm.moves[-1].z if self.arm.moves else self.z0
        if z < self.z0 + 2 * SCAN_STEP_MM:
            return IrReading((5.0, 40.0, 6.0), (0.0, -18.0), 150.0, 0.0)  # the leaf
        if self.berry[0] <= z <= self.berry[1]:
            return IrReading((20.0, 20.0, 20.0), (0.0, 0.0), 30.0, 0.0)
        return IrReading((None, None, None), None, None, 0.0)


async def test_a_scan_that_loses_a_leaf_below_the_target_goes_on_to_the_berry():
    start = Vec3(300.0, 400.0, 200.0)
    # Without a floor the scan ends once the leaf is lost, 30 mm below the berry.
    arm = _Arm()
    sensors = _LeafThenBerry(arm, start.z, 260.0, 290.0)
    short = await scan(arm, sensors, start, 120.0, 40.0)  # type: ignore[arg-type]
    assert short.end.z < 240.0
    # With the floor at the target's lower half it lifts through the berry and ends above it.
    arm = _Arm()
    sensors = _LeafThenBerry(arm, start.z, 260.0, 290.0)
    full = await scan(arm, sensors, start, 120.0, 40.0, min_end_z_mm=265.0)  # type: ignore[arg-type]
    assert 290.0 < full.end.z < 290.0 + 3 * SCAN_STEP_MM
