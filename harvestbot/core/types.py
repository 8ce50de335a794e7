"""Domain types shared by every layer. Frozen dataclasses and enums; no behaviour beyond small
derived properties. Positions are millimetres in the arm frame unless a name says otherwise
(docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import IntEnum, StrEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    # Annotations only (this module is imported by the config, which must load without numpy).
    import numpy as np
    import numpy.typing as npt

    from harvestbot.core.geometry import Vec3


class ArmId(IntEnum):
    """The arms on the shared x rail. ARM1 is the primary (left), ARM2 the secondary (right)."""

    ARM1 = 1
    ARM2 = 2

    @property
    def label(self) -> str:
        """Short device name used in logs and errors: ``arm1``, ``arm2``."""
        return f"arm{int(self)}"


class Axis(StrEnum):
    """A linear axis of a Cartesian arm (x on the shared rail, y towards the plants, z up)."""

    X = "x"
    Y = "y"
    Z = "z"


class GrowthType(StrEnum):
    """The paper's five growth situations (section 10, Figure 17)."""

    A = "A"  # one isolated ripe berry
    B = "B"  # two ripe berries touching
    C = "C"  # one ripe berry partly surrounded by unripe ones, with an entrance
    D = "D"  # two ripe berries partly surrounded
    E = "E"  # one ripe berry fully surrounded


class RipenessStage(StrEnum):
    """Ripeness stages; the score thresholds are in :func:`stage_of`."""

    GREEN = "green"
    WHITE = "white"
    TURNING = "turning"
    RIPE = "ripe"


#: A berry with ripeness at or above this score is a picking target.
RIPE_THRESHOLD = 0.8


def stage_of(ripeness: float) -> RipenessStage:
    """The stage of a ripeness score in [0, 1] (0 green, 1 fully red)."""
    if ripeness >= RIPE_THRESHOLD:
        return RipenessStage.RIPE
    if ripeness >= 0.55:
        return RipenessStage.TURNING
    if ripeness >= 0.3:
        return RipenessStage.WHITE
    return RipenessStage.GREEN


class BlockName(StrEnum):
    """The six obstacle blocks around a target (section 8.1.1), seen from above.

    Left/right are -x/+x, front/rear are -y/+y (front is towards the robot).
    """

    LF = "LF"
    LR = "LR"
    F = "F"
    R = "R"
    RF = "RF"
    RR = "RR"


@dataclass(frozen=True, slots=True)
class BlockCounts:
    """Number of point-cloud points found in each of six blocks."""

    LF: int = 0
    LR: int = 0
    F: int = 0
    R: int = 0
    RF: int = 0
    RR: int = 0

    def get(self, name: BlockName) -> int:
        """Count of one block."""
        return int(getattr(self, name.value))

    def as_dict(self) -> dict[str, int]:
        """``{"LF": n, ...}`` in BlockName order."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}

    def occupied(self, threshold: int) -> frozenset[BlockName]:
        """Blocks holding more than ``threshold`` points (the paper uses 50)."""
        return frozenset(b for b in BlockName if self.get(b) > threshold)

    @classmethod
    def from_names(cls, names: frozenset[BlockName] | set[BlockName], count: int) -> BlockCounts:
        """Counts with ``count`` points in every named block and none elsewhere."""
        return cls(**{b.value: (count if b in names else 0) for b in BlockName})


@dataclass(frozen=True, slots=True)
class ObstacleBlocks:
    """The twelve ROI obstacle blocks of one target: six at the target's height, six below.

    ``under`` counts the points (of the bottom blocks' cloud) in the target's own column within
    one target height under its tip: something hanging directly under the berry, in the mouth's
    way whichever side the gripper enters from. The paper's blocks meet at the origin below the
    target, so such an obstacle only shows as a front (and rear) bottom block.
    """

    top: BlockCounts
    bottom: BlockCounts
    threshold: int = 50
    under: int = 0

    @property
    def under_occupied(self) -> bool:
        """True when an obstacle hangs directly under the target. The column's face seen by the
        camera (w x h) is a third of a bottom block's (w x 3h), so it takes a third of the
        block threshold: the same density of points."""
        return self.under > self.threshold / 3

    @property
    def top_occupied(self) -> frozenset[BlockName]:
        """Top blocks that count as obstacles."""
        return self.top.occupied(self.threshold)

    @property
    def bottom_occupied(self) -> frozenset[BlockName]:
        """Bottom blocks that count as obstacles."""
        return self.bottom.occupied(self.threshold)


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height`` (no distortion)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def scaled(self, width: int, height: int) -> CameraIntrinsics:
        """The same camera seen at another resolution."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(
            width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy
        )


@dataclass(frozen=True, slots=True, eq=False)
class RgbdFrame:
    """One colour image with the depth image aligned to it.

    ``color_bgr`` is HxWx3 uint8 in OpenCV's BGR order, ``depth_mm`` HxW uint16 in millimetres
    with 0 meaning "no depth". ``timestamp_s`` is the Clock time of exposure.
    """

    color_bgr: npt.NDArray[np.uint8]
    depth_mm: npt.NDArray[np.uint16]
    intrinsics: CameraIntrinsics
    timestamp_s: float
    frame_id: int


@dataclass(frozen=True, slots=True, eq=False)
class Detection:
    """A ripe berry found in one image.

    ``bbox_px`` is (x0, y0, x1, y1), exclusive upper bounds; ``xyz_mm`` and ``diameter_mm`` are in
    the arm frame and None when depth was unusable (``depth_ok`` False).
    """

    bbox_px: tuple[int, int, int, int]
    centroid_px: tuple[float, float]
    diameter_px: float
    score: float
    ripeness: float
    mask: npt.NDArray[np.bool_] | None = None
    xyz_mm: Vec3 | None = None
    diameter_mm: float | None = None
    depth_ok: bool = False
    blocks: ObstacleBlocks | None = None


@dataclass(frozen=True, slots=True)
class Target:
    """A berry chosen for picking, localised in the arm frame."""

    target_id: str
    position: Vec3
    diameter_mm: float
    blocks: ObstacleBlocks = field(
        default_factory=lambda: ObstacleBlocks(top=BlockCounts(), bottom=BlockCounts())
    )


class WaypointKind(StrEnum):
    """What a gripper waypoint is for (Figures 10 and 12)."""

    APPROACH = "approach"  # fast move to below the target or to P
    PUSH = "push"  # P -> O (or P -> M): push bottom obstacles aside
    OFFSET = "offset"  # O -> M: the top-block offset before the lift
    SEARCH_LIFT = "search_lift"  # slow lift until the IR sensors see the berry
    SCAN = "scan"  # scanning-control lift
    PEDUNCLE = "peduncle"  # lift by the peduncle-length compensation before the cut
    RETREAT = "retreat"  # back down and out after the cut
    PUNNET = "punnet"  # to/from the punnet station
    PARK = "park"  # a safe position on the rail


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A gripper target in the arm frame with the speed to reach it."""

    position: Vec3
    speed_mm_s: float
    kind: WaypointKind


class PickOutcome(StrEnum):
    """How one pick attempt ended."""

    PICKED = "picked"
    FAILED = "failed"
    SKIPPED = "skipped"  # not attempted (unreachable, out of time, mode)
    # An operator's stop or emergency stop cut it short: neither a success nor a failure of the
    # method, so it is kept out of Tables 2-3 (records show it apart).
    INTERRUPTED = "interrupted"


class FailureCause(StrEnum):
    """Failure causes in the categories of the paper's Table 3."""

    LOCALISATION = "localisation_error"
    NOT_DETECTED = "not_detected"
    TOO_BIG = "too_big_for_gripper"
    NOT_CUT = "peduncle_not_cut"
    UNREACHABLE = "unreachable"
    NOT_SEGMENTED = "touching_pair_not_segmented"
    SWINGING = "swinging_after_neighbour_pick"
    UNRIPE_SWALLOWED = "unripe_swallowed_with_target"
    TANGLED = "peduncle_tangled_with_obstacle"
    DEVICE_FAULT = "device_fault"


class DeviceHealth(StrEnum):
    """Health of one device as the console shows it."""

    NORMAL = "normal"
    PAUSED = "paused"
    FAULTED = "faulted"
    OFFLINE = "offline"
    #: Some axis value is older than one status period plus the jitter allowance: the position
    #: is where the axis was, not where it is (docs/protocols/can.md "Freshness").
    STALE = "stale"


@dataclass(frozen=True, slots=True)
class ArmStatus:
    """An arm's status as published at 40 Hz (section 6.2)."""

    arm: ArmId
    position: Vec3
    speed_mm_s: float
    target_reached: bool
    homed: bool
    health: DeviceHealth
    fault_reason: str | None = None
    timestamp_s: float = 0.0
    #: Age (s, clock time) of each axis value (x, y, z) when the status was published: how long
    #: ago the drive sampled it. Zero for a simulated arm that reads its state directly.
    axis_age_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The x set-point the drive is executing (None: unknown). A drive in profile position never
    #: passes its set-point, so a stale x can be anywhere between its last value and this.
    x_setpoint_mm: float | None = None

    def axis_age_at(self, now_s: float) -> tuple[float, float, float]:
        """Each axis value's age at clock time ``now_s`` (it keeps ageing after publication)."""
        late = max(0.0, now_s - self.timestamp_s)
        x, y, z = self.axis_age_s
        return (x + late, y + late, z + late)


@dataclass(frozen=True, slots=True)
class IrReading:
    """The gripper's three internal IR sensors, each a distance to whatever is in the mouth.

    ``distances_mm`` is None for a sensor that sees nothing within range. ``centroid_mm`` is the
    estimated centre of the section in the gripper frame (x, y) and ``diameter_mm`` its diameter,
    both None when fewer than two sensors see something.
    """

    distances_mm: tuple[float | None, float | None, float | None]
    centroid_mm: tuple[float, float] | None
    diameter_mm: float | None
    timestamp_s: float

    @property
    def sees_object(self) -> bool:
        """True when at least one sensor reports something in the mouth."""
        return any(d is not None for d in self.distances_mm)


@dataclass(frozen=True, slots=True)
class PunnetReading:
    """The punnet-attached sensor and the two berry-amount sensors (section 7.1)."""

    attached: bool
    fill_distances_mm: tuple[float, float]
    fill_fraction: float


@dataclass(frozen=True, slots=True)
class BasePose:
    """The mobile base's pose in the world frame (metres and radians, navigation boundary)."""

    x_m: float
    y_m: float
    yaw_rad: float
