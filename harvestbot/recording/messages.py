"""The robot's data as Foxglove messages (protobuf, foxglove-schemas-protobuf).

Everything here runs on the recorder's writer thread, never in the control loop: the loop hands
over the objects it already has (a frame, a perception result, a pose) and this module encodes
them. Lengths go out in metres and frames are those of docs/conventions.md.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.duration_pb2 import Duration
from google.protobuf.timestamp_pb2 import Timestamp
from scipy.spatial.transform import Rotation

from harvestbot.core.types import BlockName, CameraIntrinsics, Detection, ObstacleBlocks
from harvestbot.recording import topics

#: PNG settings for colour frames: stored (level 0) and unfiltered, about 1 ms for 640x480
#: against ~20 ms for the fastest deflating setting; the chunk's zstd then compresses it (to about
#: 720 KB against 550 KB deflated for the camera's noisy images). Lossless either way: replay must
#: see exactly the pixels perception saw.
PNG_PARAMS = [
    cv2.IMWRITE_PNG_COMPRESSION,
    0,
    cv2.IMWRITE_PNG_FILTER,
    cv2.IMWRITE_PNG_FILTER_NONE,
]
MM = 0.001  # metres per millimetre
_LOG_LEVELS = {"info": Log.Level.INFO, "warning": Log.Level.WARNING, "error": Log.Level.ERROR}
_RIPE = Color(r=0.9, g=0.1, b=0.1, a=0.9)
_BLOCK = Color(r=0.2, g=0.6, b=1.0, a=0.35)
_TEXT = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_BOX = Color(r=0.1, g=1.0, b=0.2, a=1.0)
#: Where each obstacle block lies from the target, as (x, y) multiples of the berry diameter
#: (section 8.1.1: left/right -x/+x, front/rear -y/+y).
_BLOCK_OFFSETS = {
    BlockName.LF: (-1.0, -1.0),
    BlockName.LR: (-1.0, 1.0),
    BlockName.F: (0.0, -1.0),
    BlockName.R: (0.0, 1.0),
    BlockName.RF: (1.0, -1.0),
    BlockName.RR: (1.0, 1.0),
}


def stamp(time_s: float) -> Timestamp:
    """A protobuf timestamp on the robot's clock."""
    ns = round(time_s * 1e9)
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def color_image(time_s: float, bgr: npt.NDArray[np.uint8]) -> CompressedImage:
    """A colour frame, PNG-encoded (lossless)."""
    ok, png = cv2.imencode(".png", bgr, PNG_PARAMS)
    if not ok:
        raise ValueError("could not PNG-encode a colour frame")
    return CompressedImage(
        timestamp=stamp(time_s), frame_id=topics.CAMERA_FRAME, data=png.tobytes(), format="png"
    )


def depth_image(time_s: float, depth_mm: npt.NDArray[np.uint16]) -> RawImage:
    """A depth frame in millimetres as 16UC1 (the chunk's zstd compresses it)."""
    depth = np.ascontiguousarray(depth_mm, dtype="<u2")
    h, w = depth.shape
    return RawImage(
        timestamp=stamp(time_s),
        frame_id=topics.CAMERA_FRAME,
        width=w,
        height=h,
        encoding="16UC1",
        step=2 * w,
        data=depth.tobytes(),
    )


def calibration(time_s: float, intr: CameraIntrinsics) -> CameraCalibration:
    """The pinhole intrinsics (the frames are rectified: no distortion)."""
    k = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    p = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return CameraCalibration(
        timestamp=stamp(time_s),
        frame_id=topics.CAMERA_FRAME,
        width=intr.width,
        height=intr.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=k,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=p,
    )


def image_annotations(time_s: float, detections: list[Detection]) -> ImageAnnotations:
    """Each detection's box and score on the colour image."""
    ts = stamp(time_s)
    out = ImageAnnotations()
    for i, d in enumerate(detections):
        x0, y0, x1, y1 = d.bbox_px
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        out.points.append(
            PointsAnnotation(
                timestamp=ts,
                type=PointsAnnotation.Type.LINE_LOOP,
                points=[Point2(x=float(x), y=float(y)) for x, y in corners],
                outline_color=_BOX,
                thickness=2.0,
            )
        )
        out.texts.append(
            TextAnnotation(
                timestamp=ts,
                position=Point2(x=float(x0), y=float(max(0, y0 - 4))),
                text=f"t{i} {d.score:.2f}",
                font_size=12.0,
                text_color=_TEXT,
                background_color=Color(r=0.0, g=0.0, b=0.0, a=0.6),
            )
        )
    return out


def _pose(x_m: float, y_m: float, z_m: float) -> Pose:
    return Pose(position=Vector3(x=x_m, y=y_m, z=z_m), orientation=Quaternion(w=1.0))


def _blocks(blocks: ObstacleBlocks, x: float, y: float, z: float, d: float) -> list[CubePrimitive]:
    """The occupied obstacle blocks around a target (top at its height, bottom below it)."""
    cubes = []
    for layer, dz in ((blocks.top_occupied, 0.0), (blocks.bottom_occupied, -d)):
        for name in layer:
            ox, oy = _BLOCK_OFFSETS[name]
            cubes.append(
                CubePrimitive(
                    pose=_pose(x + ox * d, y + oy * d, z + dz),
                    size=Vector3(x=d, y=d, z=d),
                    color=_BLOCK,
                )
            )
    return cubes


def berries(time_s: float, detections: list[Detection], lifetime_s: float) -> SceneUpdate:
    """The localised detections as spheres in the arm frame, with their occupied blocks."""
    ts = stamp(time_s)
    whole, frac = divmod(lifetime_s, 1.0)
    life = Duration(seconds=int(whole), nanos=int(frac * 1e9))
    update = SceneUpdate()
    for i, d in enumerate(detections):
        if d.xyz_mm is None or d.diameter_mm is None:
            continue
        x, y, z = d.xyz_mm.x * MM, d.xyz_mm.y * MM, d.xyz_mm.z * MM
        dia = d.diameter_mm * MM
        entity = SceneEntity(
            timestamp=ts,
            frame_id=topics.ARM_FRAME,
            id=f"berry{i}",
            lifetime=life,
            spheres=[
                SpherePrimitive(pose=_pose(x, y, z), size=Vector3(x=dia, y=dia, z=dia), color=_RIPE)
            ],
            texts=[
                TextPrimitive(
                    pose=_pose(x, y, z + dia),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=_TEXT,
                    text=f"t{i} {d.diameter_mm:.0f} mm",
                )
            ],
        )
        if d.blocks is not None:
            entity.cubes.extend(_blocks(d.blocks, x, y, z, dia))
        update.entities.append(entity)
    return update


def _transform(
    ts: Timestamp, parent: str, child: str, xyz_m: tuple[float, float, float], quat_xyzw: Any
) -> FrameTransform:
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return FrameTransform(
        timestamp=ts,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=xyz_m[0], y=xyz_m[1], z=xyz_m[2]),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def camera_pose(
    arm_from_camera: npt.NDArray[np.float64],
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The camera's translation (m) and rotation quaternion (x, y, z, w) in the arm frame."""
    m = np.asarray(arm_from_camera, dtype=float)
    t = tuple(float(v) for v in m[:3, 3] * MM)
    q = tuple(float(v) for v in Rotation.from_matrix(m[:3, :3]).as_quat())
    return t, q


def transforms(
    time_s: float,
    base_pose: tuple[float, float, float] | None,
    arm_positions_mm: dict[int, tuple[float, float, float]],
    camera: tuple[tuple[float, ...], tuple[float, ...]] | None,
) -> FrameTransforms:
    """The transforms given: world -> base (the base pose, when given), arm -> each gripper in
    ``arm_positions_mm`` (its position) and, with ``camera`` (``camera_pose`` of the extrinsic),
    the fixed ones: base -> arm (the rail's home corner on the base) and arm -> camera. A frame
    left out keeps its last transform."""
    ts = stamp(time_s)
    identity = (0.0, 0.0, 0.0, 1.0)
    out = FrameTransforms()
    if base_pose is not None:
        x, y, yaw = base_pose
        q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        out.transforms.append(_transform(ts, topics.WORLD_FRAME, topics.BASE_FRAME, (x, y, 0), q))
    for arm, (x, y, z) in sorted(arm_positions_mm.items()):
        out.transforms.append(
            _transform(
                ts, topics.ARM_FRAME, topics.gripper_frame(arm), (x * MM, y * MM, z * MM), identity
            )
        )
    if camera is not None:
        out.transforms.append(
            _transform(ts, topics.BASE_FRAME, topics.ARM_FRAME, (0.0, 0.0, 0.0), identity)
        )
        t, q_cam = camera
        out.transforms.append(
            _transform(ts, topics.ARM_FRAME, topics.CAMERA_FRAME, (t[0], t[1], t[2]), q_cam)
        )
    return out


def log(time_s: float, level: str, source: str, message: str) -> Log:
    """One line of the event log."""
    return Log(
        timestamp=stamp(time_s),
        level=_LOG_LEVELS.get(level, Log.Level.UNKNOWN),
        message=message,
        name=source,
    )
