"""An arm that has finished its queue follows up at once (``follow_up_without_waiting``): its own
failed targets from a new frame, and berries the frame shows for the first time on its side."""

from types import SimpleNamespace

import pytest

from harvestbot.config.models import RobotConfig
from harvestbot.control.area import (
    AreaHarvester,
    AreaResult,
    AttemptReport,
    HarvestSettings,
    ObservedJudge,
)
from harvestbot.control.events import EventLog
from harvestbot.control.picker import PickResult
from harvestbot.core.clock import VirtualClock
from harvestbot.core.errors import DeviceError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, FailureCause, PickOutcome, Target


def worker(x: float, reach: tuple[float, float]) -> SimpleNamespace:
    status = SimpleNamespace(position=Vec3(x, 0.0, 150.0))
    return SimpleNamespace(
        arm=SimpleNamespace(status=lambda: status),
        arm_id=ArmId.ARM1,
        reaches=lambda t: reach[0] <= t.position.x <= reach[1],
    )


def berry(key: str, x: float) -> Target:
    return Target(key, Vec3(x, 300.0, 250.0), 30.0)


def failed(arm: ArmId, target: Target) -> AttemptReport:
    result = PickResult(
        arm, target.target_id, 1, PickOutcome.FAILED, FailureCause.NOT_CUT, 0.0, 5.0, Vec3(0, 0, 0)
    )
    return AttemptReport(result, target, None, PickOutcome.FAILED, FailureCause.NOT_CUT)


def harvester(
    workers: dict[ArmId, SimpleNamespace], reported: list[AttemptReport]
) -> AreaHarvester:
    """An area harvester with these fake workers, no camera (frames are given), following up."""
    clock = VirtualClock()

    async def sink(report: AttemptReport) -> None:
        reported.append(report)

    return AreaHarvester(
        RobotConfig(),
        None,  # type: ignore[arg-type]
        workers,  # type: ignore[arg-type]
        clock,
        EventLog(clock),
        ObservedJudge(),
        sink,
        HarvestSettings(follow_up_without_waiting=True),
    )


async def test_an_arm_follows_up_its_own_failures_and_new_berries_on_its_side():
    reported: list[AttemptReport] = []
    h = harvester(
        {ArmId.ARM1: worker(300.0, (0, 500)), ArmId.ARM2: worker(900.0, (300, 1200))}, reported
    )
    area = AreaResult()
    mine, lost, theirs, queued = (
        berry("a1-t0", 250.0),
        berry("a1-t1", 400.0),
        berry("a1-t2", 800.0),
        berry("a1-t3", 700.0),
    )
    area.targets = {t.target_id: t for t in (mine, lost, theirs, queued)}
    area.reports = [failed(ArmId.ARM1, mine), failed(ArmId.ARM1, lost), failed(ArmId.ARM2, theirs)]
    frame = [
        berry("f-t0", 254.0),  # my failure, moved 4 mm
        berry("f-t1", 802.0),  # arm 2's failure: not mine to retry
        berry("f-t2", 700.0),  # arm 2's queued target, not new
        berry("f-t3", 480.0),  # new, nearer to me (300) than to arm 2 (900)
        berry("f-t4", 650.0),  # new, nearer to arm 2
        berry("f-t5", 590.0),  # new, nearer to me but out of my reach
    ]
    work = h._follow_up_targets(area, ArmId.ARM1, frame)
    assert [(t.target_id, t.position.x) for t in work] == [("a1-t0", 254.0), ("f-t3", 480.0)]
    # The failure the new frame lost is left to the final frame: not reported, not followed up.
    assert reported == [] and area.followed_up == set()


async def test_an_attempt_a_device_fault_interrupts_is_reported_before_the_fault_goes_on():
    """Follow-up and queue attempts share ``_attempt``: the interrupted attempt is recorded
    (cause device_fault), then the fault stops the area."""
    target = berry("a1-t0", 250.0)
    interrupted = PickResult(
        ArmId.ARM1, "a1-t0", 2, PickOutcome.FAILED, FailureCause.DEVICE_FAULT, 0, 1, Vec3(0, 0, 0)
    )

    async def pick(t: Target, attempt: int) -> PickResult:
        e = DeviceError("arm1", "motor blocked", axis="y")
        e.pick_result = interrupted  # type: ignore[attr-defined]
        raise e

    arm = worker(300.0, (0, 500))
    arm.pick = pick
    reported: list[AttemptReport] = []
    h = harvester({ArmId.ARM1: arm}, reported)
    area = AreaResult()
    with pytest.raises(DeviceError, match="motor blocked"):
        await h._attempt(area, ArmId.ARM1, target, 2)
    assert [r.result for r in reported] == [interrupted]
    assert [r.result for r in area.reports] == [interrupted]
