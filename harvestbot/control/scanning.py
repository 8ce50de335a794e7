"""The gripper-in-the-loop phases of a pick (paper section 7.2, Figure 10c):

1. the search lift: lift slowly until the IR sensors first see the berry; the arm cannot stop
   at once (overshoot), so it returns to the first detection point;
2. scanning control: lift through the berry while a PI loop on the IR section centroid moves the
   gripper sideways to keep the berry centred, estimating each section's diameter; the scan ends
   when the sensors lose the berry above its widest part (the calyx and peduncle are too thin) or
   after the berry's height.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass, field

from harvestbot.core.geometry import Vec3
from harvestbot.core.types import IrReading
from harvestbot.devices import Arm, Gripper

#: IR stream rate during the search lift (the gripper streams at >= 100 Hz, section 7.2).
SEARCH_STREAM_HZ = 200.0
#: Height of one scanning step: short enough for the PI loop to follow an inclined berry.
SCAN_STEP_MM = 4.0
#: Proportional and integral gains of the centring loop (per step, on the centroid in mm).
SCAN_KP = 0.6
SCAN_KI = 0.1
#: A single correction is capped so one bad reading cannot throw the gripper sideways.
SCAN_MAX_CORRECTION_MM = 6.0
#: The scan ends after this many consecutive steps in which the sensors see nothing.
SCAN_LOST_STEPS = 2


@dataclass(frozen=True, slots=True)
class SearchResult:
    """Where the sensors first saw the berry (None: they never did) and how far the arm overshot."""

    detected_at: Vec3 | None
    overshoot_mm: float


@dataclass
class ScanResult:
    """What the scan learnt: the widest section, the last centre seen (where the peduncle is)."""

    end: Vec3
    max_diameter_mm: float | None = None
    sections: int = 0
    centre_xy_mm: tuple[float, float] | None = None
    path: list[Vec3] = field(default_factory=list)


async def search_lift(arm: Arm, gripper: Gripper, top: Vec3, speed_mm_s: float) -> SearchResult:
    """Lift towards ``top`` until the IR sensors see something; halt, return to that point."""
    move = asyncio.create_task(arm.move_to(top, speed_mm_s), name=f"{arm.arm_id.label}-search")
    detected: Vec3 | None = None
    try:
        async with contextlib.aclosing(gripper.stream_ir(SEARCH_STREAM_HZ)) as stream:
            async for reading in stream:
                if reading.sees_object:
                    detected = arm.status().position
                    break
                if move.done():
                    break
    finally:
        if not move.done():
            move.cancel()  # cancelling a move halts the axes (devices.py)
        with contextlib.suppress(asyncio.CancelledError):
            await move
    if detected is None:
        return SearchResult(None, 0.0)
    stopped = arm.status().position
    overshoot = max(0.0, stopped.z - detected.z)
    if overshoot > 0.1:
        await arm.move_to(detected, speed_mm_s)
    return SearchResult(detected, overshoot)


async def scan(
    arm: Arm,
    gripper: Gripper,
    start: Vec3,
    height_mm: float,
    speed_mm_s: float,
    *,
    max_offset_mm: float | None = None,
    max_z_mm: float | None = None,
    min_end_z_mm: float | None = None,
) -> ScanResult:
    """Scanning control from ``start`` up through ``height_mm`` of berry, centring on the IR
    centroid with a PI loop; returns where it ended and the section estimates.

    ``max_offset_mm`` bounds the horizontal distance from ``start`` the corrections may take the
    gripper (``planning.scan_correction_mm``, which the rail model reserves): a gripper that
    follows a centroid biased by several sections in the mouth, or by a berry its wall pushes,
    would otherwise carry the cluster sideways step after step. At the bound the integral stops
    accumulating (anti-windup). ``max_z_mm`` is the top of the arm's workspace: the scan ends
    there (a move above it would be refused and fault the run). Below ``min_end_z_mm`` losing the
    sensors' view does not end the scan (what they saw there was not the target: a leaf or a lower
    neighbour); the lift goes on until the berry itself has passed.
    """
    here = start
    result = ScanResult(end=start, path=[start])
    integral_x = integral_y = 0.0
    lost = 0
    steps = max(1, int(height_mm / SCAN_STEP_MM) + 1)
    for _ in range(steps):
        reading: IrReading = await gripper.read_ir()
        if reading.centroid_mm is not None:
            lost = 0
            cx, cy = reading.centroid_mm
            integral_x += cx
            integral_y += cy
            dx = _clip(SCAN_KP * cx + SCAN_KI * integral_x)
            dy = _clip(SCAN_KP * cy + SCAN_KI * integral_y)
            if max_offset_mm is not None:
                ox, oy = here.x + dx - start.x, here.y + dy - start.y
                off = math.hypot(ox, oy)
                if off > max_offset_mm:
                    scale = max_offset_mm / off
                    dx = start.x + ox * scale - here.x
                    dy = start.y + oy * scale - here.y
                    integral_x -= cx
                    integral_y -= cy
            result.sections += 1
            result.centre_xy_mm = (here.x + cx, here.y + cy)
            if reading.diameter_mm is not None:
                result.max_diameter_mm = max(result.max_diameter_mm or 0.0, reading.diameter_mm)
        else:
            dx = dy = 0.0
            lost += 0 if reading.sees_object else 1
            low = min_end_z_mm is not None and here.z < min_end_z_mm
            if lost >= SCAN_LOST_STEPS and result.sections > 0 and not low:
                break
        if max_z_mm is not None and here.z + SCAN_STEP_MM > max_z_mm:
            break
        here = Vec3(here.x + dx, here.y + dy, here.z + SCAN_STEP_MM)
        await arm.move_to(here, speed_mm_s)
        result.path.append(here)
    result.end = here
    return result


def _clip(v: float) -> float:
    return max(-SCAN_MAX_CORRECTION_MM, min(SCAN_MAX_CORRECTION_MM, v))
