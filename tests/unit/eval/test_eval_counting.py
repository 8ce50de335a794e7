"""How a trial's attempts become at most two attempts per target (the protocol's counting)."""

from types import SimpleNamespace

from harvestbot.control.area import AttemptReport
from harvestbot.control.picker import PickResult
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, FailureCause, PickOutcome, Target
from harvestbot.eval.trial import _targets
from harvestbot.sim.scenegen import generate_type_scene

SCENE = generate_type_scene("B", 10001)  # a left-right touching pair: p1-b1 and p1-b2
PAIR = [b for p in SCENE.plants for b in p.berries if b.target]


def report(berry, attempt, outcome, cause, t0, t1, *, diameter=None, at=None):
    b = next(x for x in PAIR if x.id == berry)
    pos = Vec3(*(at or b.center_mm))
    result = PickResult(ArmId.ARM1, f"a0-t{berry[-1]}", attempt, outcome, cause, t0, t1, pos)
    target = Target(result.target_id, pos, diameter or b.diameter_mm)
    return AttemptReport(result, target, berry, outcome, cause)


def cut(t, *severed):
    return SimpleNamespace(time_s=t, severed=severed)


def counted(reports, cuts=()):
    return {t.berry_id: t for t in _targets(SCENE, reports, list(cuts))}


def test_a_failure_then_a_pick_are_two_attempts():
    out = counted(
        [
            report("p1-b1", 1, PickOutcome.FAILED, FailureCause.SWINGING, 0, 5),
            report("p1-b1", 2, PickOutcome.PICKED, None, 9, 14),
            report("p1-b2", 1, PickOutcome.PICKED, None, 5, 9),
        ],
        [cut(8, "p1-b2"), cut(13, "p1-b1")],
    )
    b1 = out["p1-b1"]
    assert [a.outcome for a in b1.attempts] == ["failed", "picked"]
    assert not b1.first_ok and b1.two_ok
    assert out["p1-b2"].first_ok and len(out["p1-b2"].attempts) == 1


def test_attempts_after_the_berry_is_gone_do_not_count():
    # The first attempt severed the target with an unripe berry (C(2)): it is in the punnet,
    # so a second detection's attempt and the retry are not attempts at it.
    out = counted(
        [
            report("p1-b1", 1, PickOutcome.FAILED, FailureCause.UNRIPE_SWALLOWED, 0, 5),
            report("p1-b1", 1, PickOutcome.FAILED, FailureCause.SWINGING, 5, 9),
            report("p1-b1", 2, PickOutcome.FAILED, FailureCause.NOT_DETECTED, 10, 10),
        ],
        [cut(4, "p1-b1")],
    )
    b1 = out["p1-b1"]
    assert [a.cause for a in b1.attempts] == ["unripe_swallowed_with_target"]
    assert not b1.two_ok


def test_not_found_again_is_not_detected_and_never_seen_fails_twice():
    out = counted(
        [
            report("p1-b1", 1, PickOutcome.FAILED, FailureCause.LOCALISATION, 0, 4),
            # the referee saw the berry moved; the controller did not find it in the new frame
            report("p1-b1", 2, PickOutcome.FAILED, FailureCause.SWINGING, 6, 6),
        ]
    )
    assert [a.cause for a in out["p1-b1"].attempts] == [
        "localisation_error",
        "swinging_after_neighbour_pick",
    ]
    # p1-b2 was never a target: two failures, the paper's way of counting Table 3.
    assert [a.cause for a in out["p1-b2"].attempts] == ["not_detected", "not_detected"]


def test_not_found_again_by_the_controller_counts_as_not_detected():
    r = report("p1-b1", 2, PickOutcome.FAILED, FailureCause.SWINGING, 6, 6)
    r = AttemptReport(
        PickResult(
            ArmId.ARM1,
            "a0-t1",
            2,
            PickOutcome.FAILED,
            FailureCause.NOT_DETECTED,
            6,
            6,
            r.result.end,
        ),
        r.target,
        "p1-b1",
        PickOutcome.FAILED,
        FailureCause.SWINGING,
    )
    out = counted([report("p1-b1", 1, PickOutcome.FAILED, FailureCause.LOCALISATION, 0, 4), r])
    assert [a.cause for a in out["p1-b1"].attempts] == ["localisation_error", "not_detected"]


def test_one_wide_detection_over_the_pair_is_not_segmented():
    # The robot goes to the centre of the two (section 11.2): one blob as wide as both.
    wide = 1.3 * max(b.diameter_mm for b in PAIR)
    mid = tuple((a + b) / 2 for a, b in zip(PAIR[0].center_mm, PAIR[1].center_mm, strict=True))
    out = counted(
        [report("p1-b1", 1, PickOutcome.PICKED, None, 0, 5, diameter=wide, at=mid)],
        [cut(4, "p1-b1")],
    )
    assert [a.cause for a in out["p1-b2"].attempts] == [
        "touching_pair_not_segmented",
        "not_detected",
    ]
    # A detection of the berry's own size next to it is not a merge.
    alone = counted([report("p1-b1", 1, PickOutcome.PICKED, None, 0, 5)], [cut(4, "p1-b1")])
    assert alone["p1-b2"].attempts[0].cause == "not_detected"


def test_unreachable_counts_twice_and_first_seen_in_the_second_frame_is_a_second_attempt():
    out = counted(
        [
            report("p1-b1", 1, PickOutcome.SKIPPED, FailureCause.UNREACHABLE, 0, 0),
            report("p1-b2", 2, PickOutcome.PICKED, None, 8, 13),
        ],
        [cut(12, "p1-b2")],
    )
    assert [a.cause for a in out["p1-b1"].attempts] == ["unreachable", "unreachable"]
    b2 = out["p1-b2"]
    assert [a.outcome for a in b2.attempts] == ["failed", "picked"]
    assert not b2.first_ok and b2.two_ok
