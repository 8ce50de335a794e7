"""The run lifecycle's rules (state.RUN_TRANSITIONS) and manual jogs' checks."""

from __future__ import annotations

import pytest

from harvestbot.config import load_config
from harvestbot.control.manual import jog_target
from harvestbot.core.errors import PlanningError, SafetyError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId, ArmStatus, DeviceHealth
from harvestbot.state import (
    ACTIVE_STATES,
    RUN_TRANSITIONS,
    IllegalTransition,
    RunState,
    check_transition,
)


def test_every_state_has_rules_and_the_emergency_stop_and_faults_come_from_anywhere():
    assert set(RUN_TRANSITIONS) == set(RunState)
    for state in RunState:
        check_transition(state, RunState.ESTOPPED)
        check_transition(state, RunState.FAULTED)
        check_transition(state, state)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        (RunState.IDLE, RunState.RUNNING),  # a run always starts by starting
        (RunState.ESTOPPED, RunState.STARTING),  # a reset is due first
        (RunState.FAULTED, RunState.RUNNING),
        (RunState.COMPLETED, RunState.RUNNING),
        (RunState.STOPPING, RunState.RUNNING),
        (RunState.MANUAL, RunState.STARTING),
    ],
)
def test_illegal_transitions_are_refused(old, new):
    with pytest.raises(IllegalTransition, match=f"{old.value} -> {new.value}"):
        check_transition(old, new)


def test_a_finished_run_can_be_followed_by_another_and_an_active_one_can_be_stopped():
    for done in (RunState.STOPPED, RunState.COMPLETED):
        check_transition(done, RunState.STARTING)
    for active in ACTIVE_STATES - {RunState.STOPPING}:
        check_transition(active, RunState.STOPPING)


class _Arm:
    def __init__(self, arm: ArmId, x: float) -> None:
        self._status = ArmStatus(arm, Vec3(x, 100.0, 100.0), 0.0, True, True, DeviceHealth.NORMAL)

    def status(self) -> ArmStatus:
        return self._status


def test_a_jog_into_the_other_arms_safety_distance_is_refused():
    config = load_config(None)
    arms = {ArmId.ARM1: _Arm(ArmId.ARM1, 560.0), ArmId.ARM2: _Arm(ArmId.ARM2, 900.0)}
    assert jog_target(config, arms, ArmId.ARM1, (30.0, 0.0, 0.0)) == Vec3(590.0, 100.0, 100.0)
    with pytest.raises(SafetyError, match="290 mm from arm 2"):
        jog_target(config, arms, ArmId.ARM1, (50.0, 0.0, 0.0))
    with pytest.raises(PlanningError, match="finite"):
        jog_target(config, arms, ArmId.ARM2, (float("inf"), 0.0, 0.0))
