"""Manual mode: the joystick fallback of the operator console (docs/console.md). One arm is jogged
a few millimetres at a time, the base driven one edge at a time; nothing moves unless the operator
asks, and every jog is checked against the arm's axis limits and the rail's safety distance first.
"""

from __future__ import annotations

import math

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import PlanningError, SafetyError
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import ArmId
from harvestbot.devices import Arm

#: Jog speed: slow enough that the operator can stop it by eye (a tenth of the rated speed).
JOG_SPEED_MM_S = 60.0
#: The longest single jog the controller accepts (the console offers 1-50 mm).
JOG_MAX_MM = 50.0


def jog_target(
    config: RobotConfig,
    arms: dict[ArmId, Arm],
    arm_id: ArmId,
    delta_mm: tuple[float, float, float],
) -> Vec3:
    """Where a jog of ``arm_id`` by ``delta_mm`` ends, or an error saying why it may not go.

    Raises PlanningError for a step that is not finite, too long or outside the axis limits, and
    SafetyError for one that would bring the carriages closer than the safety distance.
    """
    if arm_id not in arms:
        raise PlanningError(f"no arm {int(arm_id)}")
    if len(delta_mm) != 3 or not all(math.isfinite(d) for d in delta_mm):
        raise PlanningError(f"the step must be three finite numbers (mm), got {delta_mm!r}")
    if math.hypot(*delta_mm) > JOG_MAX_MM:
        raise PlanningError(f"a step may be at most {JOG_MAX_MM:.0f} mm long")
    here = arms[arm_id].status().position
    target = Vec3(here.x + delta_mm[0], here.y + delta_mm[1], here.z + delta_mm[2])
    cfg = config.arm(arm_id)
    for name, value, axis in (
        ("x", target.x, cfg.x),
        ("y", target.y, cfg.y),
        ("z", target.z, cfg.z),
    ):
        if not axis.min_mm <= value <= axis.max_mm:
            raise PlanningError(
                f"arm {int(arm_id)} {name} = {value:.1f} mm is outside "
                f"[{axis.min_mm:.0f}, {axis.max_mm:.0f}] mm"
            )
    safety = config.rail.safety_distance_mm
    for other_id, other in arms.items():
        if other_id == arm_id:
            continue
        gap = abs(target.x - other.status().position.x)
        if gap < safety:
            raise SafetyError(
                f"arm {int(arm_id)} would come {gap:.0f} mm from arm {int(other_id)} "
                f"(safety distance {safety:.0f} mm)"
            )
    return target
