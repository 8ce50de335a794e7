"""The error hierarchy. Every error the robot reports to a user derives from HarvestbotError.

The CLI turns any HarvestbotError into one line on stderr and exit status 2; anything else is a bug
and keeps its traceback.
"""

from __future__ import annotations


class HarvestbotError(Exception):
    """Base of every error that is reported to a user as one clear line."""


class ConfigurationError(HarvestbotError):
    """A configuration or data file (config, scene, map, image, CSV) is missing or invalid.

    ``source`` names the file, ``key`` the dotted key path inside it (or the row or frame), so the
    message can point the user at exactly what to fix.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None) -> None:
        self.source = source
        self.key = key
        prefix = ""
        if source is not None:
            prefix = f"{source}: "
        if key is not None:
            prefix += f"{key}: "
        super().__init__(prefix + message)


class DeviceError(HarvestbotError):
    """A device reported a fault or sent something we cannot accept.

    ``device`` names the device ("arm1", "gripper2", "station", "camera", "base"), ``axis`` the axis
    when there is one ("x", "y", "z").
    """

    def __init__(self, device: str, reason: str, *, axis: str | None = None) -> None:
        self.device = device
        self.axis = axis
        self.reason = reason
        where = device if axis is None else f"{device}.{axis}"
        super().__init__(f"{where}: {reason}")


class DeviceTimeout(DeviceError, TimeoutError):
    """A device did not answer or finish within its named timeout."""


class ResetNotRestored(DeviceError):
    """After a firmware reset the gripper could not be put back in the state the running action
    needs (or its sensors disagree): the request was not sent. The attempt it interrupts fails;
    the next request tries the restore again."""


class SafetyError(HarvestbotError):
    """A safety rule was (or would be) violated: workspace limit, rail distance, e-stop."""


class PlanningError(HarvestbotError):
    """A planner was given input it cannot plan for (e.g. a target outside the workspace)."""
