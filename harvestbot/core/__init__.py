"""Core: units, frames and rigid transforms, domain types, errors and the Clock.

Everything here is pure (numpy only) and imported by every other layer.
"""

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
