"""The simulation's referee: names the berry each attempt was at and classifies failures into the
paper's Table 3 categories from what really happened in the world (ground truth), never from
dice. The controller alone knows only what it observed (the gripper did not sense the berry, the
cut was not verified); the referee refines that with the world's records:

- at every perception it remembers, for each perceived target, the nearest ripe berry and where it
  hung then, and whether two ripe berries lay under one detection (a touching pair merged);
- at each attempt's end it reads the cut records of that arm within the attempt's time.

Rules, in order (docs/simulation.md):
1. skipped as out of reach -> unreachable;
2. the world's mechanisms for each cut of the attempt (``World.mechanism_causes``): severed
   alone -> picked; severed with an unripe berry -> unripe swallowed (a failure, as in Table 3
   C(2), although the target is in the punnet); too big, tangled, not cut;
3. the detection covered two ripe berries -> touching pair not segmented;
4. the berry moved more than SWING_MM since it was perceived (a neighbour's pick) -> swinging;
5. the gripper never sensed it, or no ripe berry is near the perceived point -> localisation;
6. otherwise (sensed, cut fired, nothing severed) -> peduncle not cut.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from harvestbot.control.area import Verdict
from harvestbot.control.picker import PickResult
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import FailureCause, PickOutcome, Target
from harvestbot.sim.world import CutRecord, World

#: A perceived target is about a berry whose centre lies within this distance (mm).
MATCH_MM = 40.0
#: A berry that moved this far since it was perceived is swinging or was pushed (mm).
SWING_MM = 12.0
#: Two ripe berries this close to one detection (beyond touching) were merged by segmentation.
MERGE_MARGIN_MM = 8.0
#: Two ripe berries this much beyond touching still count as a touching pair (mm).
MERGE_TOUCH_MM = 6.0
#: A detection this much wider than either berry of a touching pair covered both.
MERGE_WIDTH_RATIO = 1.15


def merged_pair(
    gap_mm: float, reach_mm: float, aimed_mm: float, other_mm: float, detected_mm: float
) -> bool:
    """True when one detection (diameter ``detected_mm``) covered two touching ripe berries: the
    one it was aimed at and another, of diameters ``aimed_mm`` and ``other_mm``, whose centres are
    ``gap_mm`` apart, the other's centre ``reach_mm`` from the detection's (Table 3 B(2))."""
    touching = gap_mm < (aimed_mm + other_mm) / 2 + MERGE_TOUCH_MM
    within = reach_mm < other_mm / 2 + MERGE_MARGIN_MM + detected_mm / 2
    return touching and within and detected_mm > MERGE_WIDTH_RATIO * max(aimed_mm, other_mm)


@dataclass(frozen=True, slots=True)
class _Seen:
    berry_id: str | None
    position_row: Vec3 | None
    merged_with: str | None


class SimReferee:
    """An AttemptJudge with the world's ground truth."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._seen: dict[str, _Seen] = {}

    def perceived(self, targets: list[Target]) -> None:
        """Remember which berry each target is and where it hangs now."""
        hanging = self.world.snapshot_positions()
        ripe = {b: p for b, p in hanging.items() if self.world.ground_truth_berry(b).ripe}
        for t in targets:
            p = self.world.arm_to_row(t.position)
            near = sorted(ripe.items(), key=lambda kv: kv[1].distance_to(p))
            if not near or near[0][1].distance_to(p) > MATCH_MM:
                self._seen.setdefault(t.target_id, _Seen(None, None, None))
                continue
            bid, pos = near[0]
            merged = None
            if len(near) > 1:
                other, opos = near[1]
                a, b = self.world.ground_truth_berry(bid), self.world.ground_truth_berry(other)
                if merged_pair(
                    pos.distance_to(opos),
                    opos.distance_to(p),
                    a.diameter_mm,
                    b.diameter_mm,
                    t.diameter_mm,
                ):
                    merged = other
            # The first sighting of a target is the one its first attempt was planned from.
            if t.target_id not in self._seen or self._seen[t.target_id].berry_id is None:
                self._seen[t.target_id] = _Seen(bid, pos, merged)

    def _cuts(self, result: PickResult) -> list[CutRecord]:
        return [
            c
            for c in self.world.cuts
            if c.arm == result.arm and result.started_s - 1e-6 <= c.time_s <= result.ended_s + 1e-6
        ]

    def judge(self, target: Target, result: PickResult) -> Verdict:
        """The verdict on one attempt (see the module docstring for the rules), with the other
        berries its cuts severed."""
        verdict = self._verdict(target, result)
        taken = tuple(b for c in self._cuts(result) for b in c.severed if b != verdict.berry_id)
        return replace(verdict, swallowed=taken) if taken else verdict

    def _verdict(self, target: Target, result: PickResult) -> Verdict:
        seen = self._seen.get(target.target_id, _Seen(None, None, None))
        berry = seen.berry_id
        if result.outcome is PickOutcome.SKIPPED:
            return Verdict(berry, PickOutcome.SKIPPED, FailureCause.UNREACHABLE)
        if result.cause is FailureCause.DEVICE_FAULT:
            return Verdict(berry, PickOutcome.FAILED, FailureCause.DEVICE_FAULT)
        if result.cause is FailureCause.NOT_DETECTED and not result.detected:
            # The camera did not find it again for its second attempt: nothing moved the arm.
            return Verdict(berry, PickOutcome.FAILED, FailureCause.NOT_DETECTED)
        for cut in self._cuts(result):
            aimed = berry if berry is not None else (cut.ripe_swallowed or (None,))[0]
            if aimed is None:
                continue
            causes = self.world.mechanism_causes(cut, aimed)
            if aimed in cut.severed:
                if cut.fingers_open:  # cut loose but not held (a reset opened the fingers)
                    return Verdict(aimed, PickOutcome.FAILED, FailureCause.DEVICE_FAULT)
                if causes:  # e.g. an unripe berry swallowed with it
                    return Verdict(aimed, PickOutcome.FAILED, causes[0])
                return Verdict(aimed, PickOutcome.PICKED, None)
            mechanical = [c for c in causes if c is not FailureCause.LOCALISATION]
            if mechanical:
                return Verdict(aimed, PickOutcome.FAILED, mechanical[0])
        if seen.merged_with is not None:
            return Verdict(berry, PickOutcome.FAILED, FailureCause.NOT_SEGMENTED)
        if berry is not None and seen.position_row is not None:
            truth = self.world.ground_truth_berry(berry)
            if truth.too_big and not result.detected:
                return Verdict(berry, PickOutcome.FAILED, FailureCause.TOO_BIG)
            if truth.center_mm.distance_to(seen.position_row) > SWING_MM:
                return Verdict(berry, PickOutcome.FAILED, FailureCause.SWINGING)
        if berry is None or not result.detected:
            return Verdict(berry, PickOutcome.FAILED, FailureCause.LOCALISATION)
        return Verdict(berry, PickOutcome.FAILED, FailureCause.NOT_CUT)
