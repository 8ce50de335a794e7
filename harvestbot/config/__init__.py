"""Robot configuration: pydantic models (``models``) and the TOML loader (``loader``)."""

from harvestbot.config.loader import DEFAULT_CONFIG, load_config, read_toml, validate_mapping
from harvestbot.config.models import (
    ArmConfig,
    AxisConfig,
    CameraConfig,
    CanConfig,
    ConsoleConfig,
    GripperConfig,
    LightModelConfig,
    MotionConfig,
    NavigationConfig,
    PlanningConfig,
    PlatformConfig,
    PunnetStationConfig,
    RailConfig,
    RecordsConfig,
    RobotConfig,
    VisionConfig,
)

__all__ = [
    "DEFAULT_CONFIG",
    "ArmConfig",
    "AxisConfig",
    "CameraConfig",
    "CanConfig",
    "ConsoleConfig",
    "GripperConfig",
    "LightModelConfig",
    "MotionConfig",
    "NavigationConfig",
    "PlanningConfig",
    "PlatformConfig",
    "PunnetStationConfig",
    "RailConfig",
    "RecordsConfig",
    "RobotConfig",
    "VisionConfig",
    "load_config",
    "read_toml",
    "validate_mapping",
]
