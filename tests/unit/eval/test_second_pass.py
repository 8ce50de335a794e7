"""The second pass of an image area in real trials: a berry hidden behind its partner is picked
once the partner is gone (harvestbot's sweep), and is left on the plant by the paper's robot,
which takes a second frame only after a failed attempt."""

import pytest

from harvestbot.config import load_config
from harvestbot.eval.protocol import SEED_STRIDE, TrialSpec
from harvestbot.eval.trial import run_trial

#: Type B scene 5 of seed 1: a front-rear pair whose rear berry the first frame does not show.
HIDDEN_REAR = TrialSpec("harvestbot", "type", "B", 5, SEED_STRIDE + 5, 2)


@pytest.fixture(scope="module")
def robot():
    return load_config(None)


def test_a_berry_revealed_by_its_partners_pick_is_picked_in_the_sweep(robot):
    result = run_trial(HIDDEN_REAR, robot)
    front, rear = result.targets
    assert front.first_ok
    # Never seen in the first frame: its first attempt is the camera's failure, the sweep's frame
    # after the front berry's pick shows it and it is picked then, as its second attempt.
    assert [a.outcome for a in rear.attempts] == ["failed", "picked"]
    assert rear.attempts[0].cause == "not_detected"
    assert rear.two_ok and not rear.first_ok


def test_the_papers_robot_leaves_it_when_nothing_failed(robot):
    result = run_trial(TrialSpec("paper", "type", "B", 5, HIDDEN_REAR.scene_seed, 2), robot)
    front, rear = result.targets
    assert front.first_ok
    assert [a.cause for a in rear.attempts] == ["not_detected", "not_detected"]
