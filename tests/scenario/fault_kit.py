"""Shared by the fault scenarios: the wire config for runs that inject faults on a loaded
machine."""

from __future__ import annotations

from scenario_kit import wire_config

from harvestbot.config.models import RobotConfig

#: Gripper reply timeout (real s) for the fault scenarios, against the default 0.2 s: a loaded
#: test machine's loop stalls must not look like lost replies in tests about other faults.
LOADED_REPLY_TIMEOUT_S = 1.0


def loaded_machine_config() -> RobotConfig:
    """``wire_config`` (a wide heartbeat timeout) with a wide gripper reply timeout."""
    config = wire_config()
    gripper = config.gripper.model_copy(update={"reply_timeout_s": LOADED_REPLY_TIMEOUT_S})
    return config.model_copy(update={"gripper": gripper})
