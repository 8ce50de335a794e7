"""Core: units, frames and rigid transforms, domain types, errors and the Clock.

Everything here is pure (numpy only) and imported by every other layer. The names below are
imported on first use, so ``import harvestbot.core.errors`` (the CLI's start) loads neither
numpy nor asyncio.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from harvestbot.core.clock import Clock, ScaledClock, SystemClock, VirtualClock, run_free
    from harvestbot.core.errors import (
        ConfigurationError,
        DeviceError,
        DeviceTimeout,
        HarvestbotError,
        PlanningError,
        SafetyError,
    )
    from harvestbot.core.geometry import RigidTransform, Vec3
    from harvestbot.core.types import (
        ArmId,
        ArmStatus,
        Axis,
        BasePose,
        BlockCounts,
        BlockName,
        CameraIntrinsics,
        Detection,
        DeviceHealth,
        FailureCause,
        GrowthType,
        IrReading,
        ObstacleBlocks,
        PickOutcome,
        PunnetReading,
        RgbdFrame,
        RipenessStage,
        Target,
        Waypoint,
        WaypointKind,
    )

_EXPORTS = {
    "ArmId": "harvestbot.core.types",
    "ArmStatus": "harvestbot.core.types",
    "Axis": "harvestbot.core.types",
    "BasePose": "harvestbot.core.types",
    "BlockCounts": "harvestbot.core.types",
    "BlockName": "harvestbot.core.types",
    "CameraIntrinsics": "harvestbot.core.types",
    "Clock": "harvestbot.core.clock",
    "ConfigurationError": "harvestbot.core.errors",
    "Detection": "harvestbot.core.types",
    "DeviceError": "harvestbot.core.errors",
    "DeviceHealth": "harvestbot.core.types",
    "DeviceTimeout": "harvestbot.core.errors",
    "FailureCause": "harvestbot.core.types",
    "GrowthType": "harvestbot.core.types",
    "HarvestbotError": "harvestbot.core.errors",
    "IrReading": "harvestbot.core.types",
    "ObstacleBlocks": "harvestbot.core.types",
    "PickOutcome": "harvestbot.core.types",
    "PlanningError": "harvestbot.core.errors",
    "PunnetReading": "harvestbot.core.types",
    "RgbdFrame": "harvestbot.core.types",
    "RigidTransform": "harvestbot.core.geometry",
    "RipenessStage": "harvestbot.core.types",
    "SafetyError": "harvestbot.core.errors",
    "ScaledClock": "harvestbot.core.clock",
    "SystemClock": "harvestbot.core.clock",
    "Target": "harvestbot.core.types",
    "Vec3": "harvestbot.core.geometry",
    "VirtualClock": "harvestbot.core.clock",
    "Waypoint": "harvestbot.core.types",
    "WaypointKind": "harvestbot.core.types",
    "run_free": "harvestbot.core.clock",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'harvestbot.core' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "ArmId",
    "ArmStatus",
    "Axis",
    "BasePose",
    "BlockCounts",
    "BlockName",
    "CameraIntrinsics",
    "Clock",
    "ConfigurationError",
    "Detection",
    "DeviceError",
    "DeviceHealth",
    "DeviceTimeout",
    "FailureCause",
    "GrowthType",
    "HarvestbotError",
    "IrReading",
    "ObstacleBlocks",
    "PickOutcome",
    "PlanningError",
    "PunnetReading",
    "RgbdFrame",
    "RigidTransform",
    "RipenessStage",
    "SafetyError",
    "ScaledClock",
    "SystemClock",
    "Target",
    "Vec3",
    "VirtualClock",
    "Waypoint",
    "WaypointKind",
    "run_free",
]
