"""The topics of a recording and their message types (docs/recording.md lists them)."""

from __future__ import annotations

COLOR = "/camera/color"  # foxglove.CompressedImage (PNG: lossless, so replay sees the same pixels)
DEPTH = "/camera/depth"  # foxglove.RawImage 16UC1, millimetres
CALIBRATION = "/camera/calibration"  # foxglove.CameraCalibration
DETECTIONS = "/camera/detections"  # foxglove.ImageAnnotations
BERRIES = "/perception/berries"  # foxglove.SceneUpdate: detected berries and obstacle blocks
PERCEPTION = "/perception/result"  # JSON: one per perceived frame (what replay compares)
TF = "/tf"  # foxglove.FrameTransforms
LOG = "/log"  # foxglove.Log: the event log
SUNLIGHT = "/sunlight"  # JSON: each sunlight reading
ATTEMPT = "/records/attempt"  # JSON: one per pick_attempts row, the row itself
AREA = "/records/area"  # JSON: an image_areas row when it starts and when it ends


def arm_status(arm: int) -> str:
    """JSON: an arm's status (position, speed, health) at the sampling rate."""
    return f"/arm{arm}/status"


def gripper_status(arm: int) -> str:
    """JSON: each gripper command (fingers, clamps, cut) and its result."""
    return f"/gripper{arm}/status"


def gripper_ir(arm: int) -> str:
    """JSON: each IR reading of a gripper (three distances, centroid, diameter)."""
    return f"/gripper{arm}/ir"


#: Frame ids (docs/conventions.md): world (metres), base, arm (the rail's frame), camera, grippers.
WORLD_FRAME = "world"
BASE_FRAME = "base"
ARM_FRAME = "arm"
CAMERA_FRAME = "camera"


def gripper_frame(arm: int) -> str:
    """Frame id of a gripper's mouth."""
    return f"gripper{arm}"
