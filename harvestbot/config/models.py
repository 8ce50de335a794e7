"""The robot configuration: one TOML file validated by these pydantic models.

Every model forbids unknown keys and checks ranges, so a typo or an impossible value stops start-up
with the key path and what is allowed (see ``harvestbot config check``). Units are in the key
names. Defaults describe the paper's robot (Table 1) in the simulated polytunnel.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from harvestbot.core.types import ArmId, CameraIntrinsics

if TYPE_CHECKING:
    from harvestbot.core.geometry import RigidTransform

Mm = Annotated[float, Field(ge=-10_000.0, le=10_000.0)]
PositiveMm = Annotated[float, Field(gt=0.0, le=10_000.0)]
Seconds = Annotated[float, Field(gt=0.0, le=3600.0)]


class Section(BaseModel):
    """Base of every config section: frozen, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ExtrinsicConfig(Section):
    """Camera pose in the arm frame: ``arm_from_camera`` as translation (mm) and roll/pitch/yaw.

    The rotation is R = Rz(yaw) Ry(pitch) Rx(roll). The default (roll -90 deg) turns the OpenCV
    camera frame (x right, y down, z forward) into the arm frame (x right, y to the plants, z up).
    """

    translation_mm: tuple[Mm, Mm, Mm] = (600.0, -566.0, 300.0)
    rpy_deg: tuple[
        Annotated[float, Field(ge=-360, le=360)],
        Annotated[float, Field(ge=-360, le=360)],
        Annotated[float, Field(ge=-360, le=360)],
    ] = (-90.0, 0.0, 0.0)

    def arm_from_camera(self) -> RigidTransform:
        """The rigid transform from camera coordinates to arm coordinates."""
        # numpy only here: ``config check`` and the CLI's start do not need it.
        import numpy as np

        from harvestbot.core.geometry import RigidTransform, rotation_from_rpy

        r, p, y = (math.radians(a) for a in self.rpy_deg)
        return RigidTransform(rotation_from_rpy(r, p, y), np.asarray(self.translation_mm, float))


class CameraDriver(StrEnum):
    """Where frames come from."""

    SIM = "sim"
    REPLAY = "replay"
    REALSENSE = "realsense"


class CameraConfig(Section):
    """The RGB-D camera (the paper's Intel R200; a D400 on a new robot).

    The default intrinsics give a 69.4 deg horizontal field of view at 640x480; at the default
    working distance (866 mm to the berry plane) one image spans about 1200 mm of the x stroke.
    """

    driver: CameraDriver = CameraDriver.SIM
    width: Annotated[int, Field(ge=64, le=4096)] = 640
    height: Annotated[int, Field(ge=48, le=4096)] = 480
    fx: Annotated[float, Field(gt=10, le=20_000)] = 462.0
    fy: Annotated[float, Field(gt=10, le=20_000)] = 462.0
    cx: Annotated[float, Field(ge=0, le=4096)] = 320.0
    cy: Annotated[float, Field(ge=0, le=4096)] = 240.0
    depth_min_mm: PositiveMm = 200.0
    depth_max_mm: PositiveMm = 3000.0
    extrinsic: ExtrinsicConfig = ExtrinsicConfig()
    replay_dir: str | None = None
    serial_number: str | None = None
    frame_timeout_s: Seconds = 2.0
    # A camera that fails is retried with back-off for this long before the run faults (a USB
    # reset or a driver hiccup takes 1-3 s); 0 faults at the first failed capture.
    outage_timeout_s: Annotated[float, Field(ge=0, le=600)] = 30.0

    @model_validator(mode="after")
    def _check(self) -> CameraConfig:
        if not (0 <= self.cx < self.width and 0 <= self.cy < self.height):
            raise ValueError("principal point (cx, cy) must lie inside the image")
        if self.depth_min_mm >= self.depth_max_mm:
            raise ValueError("depth_min_mm must be below depth_max_mm")
        return self

    def intrinsics(self) -> CameraIntrinsics:
        """The pinhole intrinsics as a core type."""
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def view_width_mm(self, distance_mm: float) -> float:
        """Width in mm of what the image shows at ``distance_mm`` from the camera."""
        return self.width * distance_mm / self.fx


class AxisConfig(Section):
    """One CiA 402 axis: its CAN node, scale, limits in the arm frame and homing."""

    node_id: Annotated[int, Field(ge=1, le=127)]
    counts_per_mm: Annotated[float, Field(gt=0, le=1e6)] = 100.0
    min_mm: Mm = 0.0
    max_mm: Mm
    home_mm: Mm = 0.0
    homing_method: Annotated[int, Field(ge=-128, le=127)] = 17
    homing_speed_mm_s: Annotated[float, Field(gt=0, le=600)] = 50.0
    following_error_mm: Annotated[float, Field(gt=0, le=100)] = 5.0
    # The end-stop triggers this far beyond home_mm (outside the workspace); homing reads it as
    # -home_switch_offset_mm, so a move to home_mm never re-trips the sensor (commissioning value).
    home_switch_offset_mm: Annotated[float, Field(ge=0, le=50)] = 1.0

    @model_validator(mode="after")
    def _check(self) -> AxisConfig:
        if self.min_mm >= self.max_mm:
            raise ValueError("min_mm must be below max_mm")
        if not self.min_mm <= self.home_mm <= self.max_mm:
            raise ValueError("home_mm must lie within [min_mm, max_mm]")
        return self


class ArmConfig(Section):
    """One 3-axis Cartesian arm on the shared rail (Table 1: strokes 1200 x 500 x 500 mm)."""

    id: ArmId
    x: AxisConfig
    y: AxisConfig
    z: AxisConfig
    gripper_port: str
    park_x_mm: Mm


def _default_arms() -> tuple[ArmConfig, ...]:
    # Node ids: arm1 1-3, arm2 4-6, station 7. Arm 1 homes to the left rail end, arm 2 to the right.
    return (
        ArmConfig(
            id=ArmId.ARM1,
            x=AxisConfig(node_id=1, min_mm=0.0, max_mm=900.0, home_mm=0.0),
            y=AxisConfig(node_id=2, min_mm=0.0, max_mm=500.0),
            z=AxisConfig(node_id=3, min_mm=0.0, max_mm=500.0),
            gripper_port="sim://gripper1",
            park_x_mm=0.0,
        ),
        ArmConfig(
            id=ArmId.ARM2,
            x=AxisConfig(node_id=4, min_mm=300.0, max_mm=1200.0, home_mm=1200.0),
            y=AxisConfig(node_id=5, min_mm=0.0, max_mm=500.0),
            z=AxisConfig(node_id=6, min_mm=0.0, max_mm=500.0),
            gripper_port="sim://gripper2",
            park_x_mm=1200.0,
        ),
    )


class MotionConfig(Section):
    """Arm motion limits and the timing of the slow phases of a pick (section 7.2)."""

    max_velocity_mm_s: Annotated[float, Field(gt=0, le=600)] = 600.0
    # Not given in the paper: 2000 mm/s^2 is a stated assumption for belt/ball-screw steppers.
    acceleration_mm_s2: Annotated[float, Field(gt=0, le=20_000)] = 2000.0
    search_lift_speed_mm_s: Annotated[float, Field(gt=0, le=600)] = 60.0
    scan_speed_mm_s: Annotated[float, Field(gt=0, le=600)] = 40.0
    peduncle_compensation_mm: Annotated[float, Field(ge=0, le=100)] = 15.0
    # Not given in the paper: the push P -> O is slower than a free move so obstacles are moved
    # aside, not knocked (assumption, compare in the field evaluation).
    push_speed_mm_s: Annotated[float, Field(gt=0, le=600)] = 150.0
    cut_time_s: Seconds = 0.6
    fingers_time_s: Seconds = 0.3
    punnet_swap_time_s: Seconds = 8.0


class RailConfig(Section):
    """The shared x rail."""

    length_mm: PositiveMm = 1200.0
    safety_distance_mm: Annotated[float, Field(ge=50, le=1200)] = 300.0
    # The collision frame on arm 2 trips arm 1's end-stop when the carriages are closer than this.
    collision_frame_mm: Annotated[float, Field(ge=10, le=1200)] = 150.0

    @model_validator(mode="after")
    def _check(self) -> RailConfig:
        if self.collision_frame_mm >= self.safety_distance_mm:
            raise ValueError("collision_frame_mm must be below safety_distance_mm")
        return self


class CanConfig(Section):
    """The CAN bus of the arms and the punnet station (CiA 402 servos)."""

    interface: Literal["virtual", "socketcan", "slcan", "pcan"] = "virtual"
    channel: str = "harvestbot"
    bitrate: Annotated[int, Field(ge=10_000, le=1_000_000)] = 1_000_000
    controller_node_id: Annotated[int, Field(ge=1, le=127)] = 127
    sync_period_s: Annotated[float, Field(gt=0.001, le=1.0)] = 0.025
    heartbeat_period_s: Annotated[float, Field(gt=0.01, le=10.0)] = 0.1
    # A drive that misses its heartbeat for this long is reported offline.
    heartbeat_timeout_s: Annotated[float, Field(gt=0.01, le=30.0)] = 0.5
    sdo_timeout_s: Annotated[float, Field(gt=0.001, le=10.0)] = 0.3
    sdo_retries: Annotated[int, Field(ge=0, le=10)] = 2


class PunnetStationConfig(Section):
    """The one-axis punnet station, driven like an arm axis."""

    axis: AxisConfig = AxisConfig(node_id=7, min_mm=0.0, max_mm=200.0)
    up_mm: Mm = 180.0
    down_mm: Mm = 0.0
    position_x_mm: Mm = -150.0
    capacity_punnets: Annotated[int, Field(ge=1, le=100)] = 8
    # Before an image area, with fewer empty punnets left than active arms, drive back to the
    # station node and wait there for a restock (false: wait wherever the punnets run out).
    return_to_restock: bool = True

    @model_validator(mode="after")
    def _check(self) -> PunnetStationConfig:
        for key in ("up_mm", "down_mm"):
            v = getattr(self, key)
            if not self.axis.min_mm <= v <= self.axis.max_mm:
                raise ValueError(f"{key} must lie within the station axis limits")
        return self


class GripperConfig(Section):
    """The cable-driven gripper and its Arduino (section 7)."""

    baud: Literal[9600, 19200, 38400, 57600, 115200, 230400, 250000, 500000, 1000000] = 115200
    mouth_diameter_mm: Annotated[float, Field(gt=10, le=120)] = 45.0
    # Three internal IR sensors on the mouth's rim, at these angles (deg) in the gripper frame.
    ir_angles_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    ir_range_mm: Annotated[float, Field(gt=1, le=200)] = 45.0
    ir_stream_hz: Annotated[float, Field(ge=100, le=1000)] = 200.0
    punnet_capacity_g: Annotated[float, Field(gt=0, le=2000)] = 250.0
    reply_timeout_s: Annotated[float, Field(gt=0.001, le=10)] = 0.2
    retries: Annotated[int, Field(ge=0, le=10)] = 2
    reset_banner_timeout_s: Annotated[float, Field(gt=0.01, le=30)] = 3.0
    # The clamp servo's travel; fingers and cutter times are motion.fingers_time_s / cut_time_s.
    clamps_time_s: Annotated[float, Field(gt=0, le=10)] = 0.4
    # Berry-amount sensors (section 7.1): distance to the empty punnet's floor and to a full one.
    fill_empty_mm: Annotated[float, Field(gt=0, le=500)] = 90.0
    fill_full_mm: Annotated[float, Field(gt=0, le=500)] = 30.0
    # How long a request waits for a vanished port to come back (USB re-enumeration ~1 s).
    reconnect_timeout_s: Annotated[float, Field(gt=0.01, le=60)] = 5.0

    @model_validator(mode="after")
    def _check(self) -> GripperConfig:
        if self.fill_full_mm >= self.fill_empty_mm:
            raise ValueError("fill_full_mm must be below fill_empty_mm")
        return self


class LightModelConfig(Section):
    """Equations (1) and (2): ripe-berry saturation and value against the IR sunlight reading.

    s(x) = s2 x^2 + s1 x + s0 and v(x) = v1 x + v0, with the fit residual standard deviations.
    """

    s2: float = -0.00069
    s1: float = 0.13
    s0: float = 157.03
    v1: float = -0.049
    v0: float = 137.07
    # R^2 = 0.86 for sunlight uniform over 0-400 gives these residual SDs (docs/perception.md).
    s_residual_sd: Annotated[float, Field(ge=0, le=100)] = 7.6
    v_residual_sd: Annotated[float, Field(ge=0, le=100)] = 2.3
    sunlight_max: Annotated[float, Field(gt=0, le=5000)] = 400.0


class VisionConfig(Section):
    """Colour thresholds, morphology and berry-size limits."""

    light: LightModelConfig = LightModelConfig()
    threshold_mode: Literal["adaptive", "fixed"] = "adaptive"
    hue_center: Annotated[float, Field(ge=0, le=179)] = 0.0
    hue_half_width: Annotated[float, Field(gt=0, le=90)] = 10.0
    # Width of the S/V window in residual standard deviations.
    margin_sd: Annotated[float, Field(gt=0, le=10)] = 3.0
    fixed_light: Annotated[float, Field(ge=0, le=5000)] = 50.0
    morph_kernel_px: Annotated[int, Field(ge=1, le=31)] = 5
    min_berry_diameter_mm: PositiveMm = 12.0
    max_berry_diameter_mm: PositiveMm = 70.0
    min_visible_fraction: Annotated[float, Field(ge=0, le=1)] = 0.3
    # "paper": fixed erosion/dilation only; "improved": hole filling, splitting touching berries.
    segmentation: Literal["paper", "improved"] = "improved"
    # Per-pixel spread of a ripe berry around its mean S/V (shading, highlights), added on top.
    s_pixel_margin: Annotated[float, Field(ge=0, le=255)] = 30.0
    v_pixel_margin: Annotated[float, Field(ge=0, le=255)] = 70.0
    # A berry is ripe when at least this share of its visible fruit is red (USDA grade: 3/4 of the
    # surface; 0.7 leaves room for a neighbour's pale pixels that join the measurement).
    min_red_fraction: Annotated[float, Field(ge=0, le=1)] = 0.7
    # Points farther than this behind a target's centre are the gutter or background, not obstacles.
    table_screen_mm: Annotated[float, Field(gt=0, le=1000)] = 60.0
    # Blobs farther from the camera than this are out of the arms' reach (the next row, say).
    max_range_mm: PositiveMm = 1500.0

    @model_validator(mode="after")
    def _check(self) -> VisionConfig:
        if self.min_berry_diameter_mm >= self.max_berry_diameter_mm:
            raise ValueError("min_berry_diameter_mm must be below max_berry_diameter_mm")
        return self


class PlanningConfig(Section):
    """Obstacle separation (section 8) and harvest order (section 6.3)."""

    push_radius_mm: Annotated[float, Field(gt=0, le=200)] = 50.0  # r in eq (6)
    offset_mm: Annotated[float, Field(ge=0, le=50)] = 3.0  # R in eq (8)
    point_threshold: Annotated[int, Field(ge=1, le=100_000)] = 50
    order: Literal["paper", "optimal"] = "paper"
    arms: Literal[1, 2] = 2
    approach_clearance_mm: Annotated[float, Field(ge=0, le=300)] = 60.0
    exact_order_max_berries: Annotated[int, Field(ge=1, le=16)] = 12
    separation_rule: Literal["paper", "improved"] = "paper"
    # Closed-loop improvements over the paper's open-loop top level (docs/evaluation.md measures
    # them): a fresh frame before every pick; a second frame after every pass that picked
    # something (berries hidden behind picked ones); a scan that does not end below the target.
    reperceive_each_pick: bool = False
    sweep_after_pass: bool = False
    scan_to_target: bool = False
    # Reserve on the rail what each pick's planned path covers plus the scanning correction,
    # instead of a blanket margin around its ends (two arms wait for each other less).
    plan_reservations: bool = False
    # An arm that has finished its queue retries its own failures and picks berries newly seen on
    # its side from a new frame at once, instead of waiting for the other arm's queue to end.
    follow_up_without_waiting: bool = False
    # Horizontal correction the scanning control may make around the planned lift (about the
    # mouth radius); the rail model reserves it on both sides of the gripper.
    scan_correction_mm: Annotated[float, Field(ge=0, le=100)] = 20.0
    # How far under the target's tip the improved separation rule pushes when the vision sees
    # an obstacle directly under the target (docs/separation.md; swept in docs/evaluation.md).
    under_push_mm: Annotated[float, Field(ge=0, le=60)] = 5.0


class PlatformConfig(Section):
    """The mobile base (Thorvald) and how we reach it."""

    driver: Literal["sim", "rosbridge"] = "sim"
    rosbridge_url: str = "ws://127.0.0.1:9090"
    cmd_vel_topic: str = "/nav_vel"
    goal_topic: str = "/topological_navigation/goal"
    odom_topic: str = "/odometry/base_raw"
    obstacle_topic: str = "/harvestbot/obstacle"
    robot_type: str = "robot_short"
    forward_speed_m_s: Annotated[float, Field(gt=0, le=3)] = 0.5
    sideways_speed_m_s: Annotated[float, Field(gt=0, le=3)] = 0.3
    reverse_speed_m_s: Annotated[float, Field(gt=0, le=3)] = 0.2
    watchdog_s: Annotated[float, Field(gt=0.05, le=10)] = 0.5
    edge_timeout_s: Annotated[float, Field(gt=1, le=3600)] = 120.0
    # Added for navigation (issue 6); every one has a default so existing files stay valid.
    free_speed_m_s: Annotated[float, Field(gt=0, le=3)] = 0.5
    dock_speed_m_s: Annotated[float, Field(gt=0, le=3)] = 0.1
    acceleration_m_s2: Annotated[float, Field(gt=0, le=10)] = 0.5
    turn_rate_deg_s: Annotated[float, Field(gt=0, le=360)] = 45.0
    # Four-wheel steering: how fast a wheel module turns (sideways needs a 90 deg swing first).
    steer_rate_deg_s: Annotated[float, Field(gt=0, le=720)] = 90.0
    wheelbase_m: Annotated[float, Field(gt=0.1, le=5)] = 1.2
    track_m: Annotated[float, Field(gt=0.1, le=5)] = 0.75
    goal_tolerance_m: Annotated[float, Field(gt=0.001, le=1)] = 0.05
    # Someone moving a trolley out of the row; after this the navigator gives up with an error.
    obstacle_wait_timeout_s: Annotated[float, Field(gt=0.1, le=7200)] = 300.0
    control_period_s: Annotated[float, Field(gt=0.001, le=1)] = 0.05
    drive_mode: Literal["cmd_vel", "goal"] = "cmd_vel"
    cmd_vel_type: str = "geometry_msgs/Twist"
    goal_type: str = "geometry_msgs/PoseStamped"
    odom_type: str = "nav_msgs/Odometry"
    obstacle_type: str = "std_msgs/Bool"
    connect_timeout_s: Annotated[float, Field(gt=0.01, le=60)] = 5.0
    # A drive whose rosbridge link drops reconnects with back-off and drives on for this long
    # before it fails (a Wi-Fi hand-over takes a few seconds); 0 fails at once.
    link_outage_s: Annotated[float, Field(ge=0, le=300)] = 10.0


class NavigationConfig(Section):
    """The topological map and how image areas are spaced along a row."""

    map_file: str = "fixtures/maps/paper_tunnel.yaml"
    image_area_overlap_mm: Annotated[float, Field(ge=0, le=1000)] = 0.0
    # Arm-frame y of the plane the berries hang in: camera distance = this - extrinsic y.
    berry_plane_y_mm: Mm = 300.0


class ConsoleConfig(Section):
    """The operator console (viser)."""

    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8080
    token_file: str | None = None
    token_env: str = "HARVESTBOT_TOKEN"
    #: Refuse to start without an operator token, even on 127.0.0.1 (reverse proxies, ssh -L).
    require_token: bool = False
    #: Extra page origins allowed besides the console's own, e.g. "https://robot.example.org"
    #: for a reverse proxy; their host names are accepted in the Host header too.
    allowed_origins: tuple[Annotated[str, Field(pattern=r"^https?://[^/?#\s]+$")], ...] = ()
    #: Open websockets at most; a new one evicts the oldest viewer (never an operator).
    max_connections: Annotated[int, Field(ge=1, le=1000)] = 16
    #: Largest message a browser may send (bytes); larger ones close that connection.
    max_message_bytes: Annotated[int, Field(ge=1024, le=16 * 1024 * 1024)] = 64 * 1024
    #: Messages per second per browser (token bucket of ``message_burst``); the e-stop is exempt.
    messages_per_s: Annotated[float, Field(gt=0.0, le=10_000.0)] = 40.0
    message_burst: Annotated[int, Field(ge=1, le=100_000)] = 80
    #: Send EMERGENCY_STOP when an operator's browser disconnects without having stopped.
    estop_on_link_loss: bool = False


class FaultsConfig(Section):
    """What the controller does after a device fault (a drive, the station, a gripper, the
    camera, the base) has ended a run with an operator at the console."""

    #: "stop": the run ends faulted; Reset, then Start (which resumes it) or Start a new run.
    #: "wait_for_reset": the same, but the operator's Reset itself resumes the run at the
    #: interrupted image area. Never after an emergency stop, the rail check or a bug; a headless
    #: run has no operator and always ends.
    after_device_fault: Literal["stop", "wait_for_reset"] = "stop"


class RecordsConfig(Section):
    """Where harvest records go."""

    db_path: str = "harvest.sqlite"


class RobotConfig(Section):
    """The whole robot."""

    name: str = "harvestbot-sim"
    camera: CameraConfig = CameraConfig()
    arms: tuple[ArmConfig, ...] = Field(default_factory=_default_arms, min_length=1, max_length=2)
    motion: MotionConfig = MotionConfig()
    rail: RailConfig = RailConfig()
    can: CanConfig = CanConfig()
    punnet_station: PunnetStationConfig = PunnetStationConfig()
    gripper: GripperConfig = GripperConfig()
    vision: VisionConfig = VisionConfig()
    planning: PlanningConfig = PlanningConfig()
    platform: PlatformConfig = PlatformConfig()
    navigation: NavigationConfig = NavigationConfig()
    console: ConsoleConfig = ConsoleConfig()
    faults: FaultsConfig = FaultsConfig()
    records: RecordsConfig = RecordsConfig()

    @model_validator(mode="after")
    def _check(self) -> RobotConfig:
        ids = [a.id for a in self.arms]
        if len(set(ids)) != len(ids):
            raise ValueError("arms: each arm id may appear once")
        nodes: list[int] = [self.punnet_station.axis.node_id]
        for arm in self.arms:
            nodes += [arm.x.node_id, arm.y.node_id, arm.z.node_id]
            if arm.x.max_mm > self.rail.length_mm:
                raise ValueError(f"arms: arm {int(arm.id)} x.max_mm exceeds rail.length_mm")
        if self.can.controller_node_id in nodes:
            raise ValueError("can.controller_node_id clashes with a drive's node_id")
        if len(set(nodes)) != len(nodes):
            raise ValueError("every axis needs its own CAN node_id")
        return self

    def arm(self, arm_id: ArmId) -> ArmConfig:
        """The config of one arm (ConfigurationError-free: raises KeyError if absent)."""
        for a in self.arms:
            if a.id == arm_id:
                return a
        raise KeyError(f"no arm {int(arm_id)} configured")
