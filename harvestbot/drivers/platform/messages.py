"""rosbridge v2 protocol frames and the ROS messages we exchange, as plain JSON-ready dicts.

rosbridge v2 (RobotWebTools/rosbridge_suite, ROSBRIDGE_PROTOCOL.md): every frame is a JSON object
with an ``op``: ``advertise`` {topic, type}, ``unadvertise``, ``publish`` {topic, msg},
``subscribe`` {topic, type, throttle_rate, queue_length}, ``unsubscribe``, and from the server
``publish`` for subscribed topics and ``status`` {level, msg} for problems. Message field layouts
are the ROS ones: geometry_msgs/Twist, geometry_msgs/PoseStamped, nav_msgs/Odometry, std_msgs/Bool
(the ROS 2 type names ``pkg/msg/Type`` work the same; stamps are written both ways).
"""

from __future__ import annotations

import json
import math
from typing import Any

from harvestbot.core.errors import DeviceError
from harvestbot.core.types import BasePose


def encode(frame: dict[str, Any]) -> str:
    """A frame as JSON text."""
    return json.dumps(frame, separators=(",", ":"))


def decode(text: str | bytes) -> dict[str, Any]:
    """A frame from JSON text; DeviceError for anything that is not a JSON object with an op."""
    try:
        frame = json.loads(text)
    except (ValueError, UnicodeDecodeError) as e:
        raise DeviceError("base", f"rosbridge sent a frame that is not JSON: {e}") from None
    if not isinstance(frame, dict) or not isinstance(frame.get("op"), str):
        raise DeviceError("base", f"rosbridge frame without an op: {str(frame)[:80]}")
    return frame


def advertise(topic: str, msg_type: str) -> dict[str, Any]:
    """``advertise`` frame."""
    return {"op": "advertise", "id": f"advertise:{topic}", "topic": topic, "type": msg_type}


def subscribe(topic: str, msg_type: str) -> dict[str, Any]:
    """``subscribe`` frame (every message, no throttling)."""
    return {
        "op": "subscribe",
        "id": f"subscribe:{topic}",
        "topic": topic,
        "type": msg_type,
        "throttle_rate": 0,
        "queue_length": 1,
    }


def unsubscribe(topic: str) -> dict[str, Any]:
    """``unsubscribe`` frame."""
    return {"op": "unsubscribe", "id": f"subscribe:{topic}", "topic": topic}


def unadvertise(topic: str) -> dict[str, Any]:
    """``unadvertise`` frame."""
    return {"op": "unadvertise", "id": f"advertise:{topic}", "topic": topic}


def publish(topic: str, msg: dict[str, Any]) -> dict[str, Any]:
    """``publish`` frame."""
    return {"op": "publish", "topic": topic, "msg": msg}


def status(level: str, message: str, frame_id: str | None = None) -> dict[str, Any]:
    """``status`` frame (server to client)."""
    out: dict[str, Any] = {"op": "status", "level": level, "msg": message}
    if frame_id is not None:
        out["id"] = frame_id
    return out


def _vec(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def stamp(t_s: float) -> dict[str, int]:
    """A header stamp in both the ROS 1 (secs/nsecs) and ROS 2 (sec/nanosec) spellings."""
    secs = math.floor(t_s)
    nsecs = int((t_s - secs) * 1e9)
    return {"secs": secs, "nsecs": nsecs, "sec": secs, "nanosec": nsecs}


def twist(vx_m_s: float, vy_m_s: float, wz_rad_s: float) -> dict[str, Any]:
    """geometry_msgs/Twist in the base frame."""
    return {"linear": _vec(vx_m_s, vy_m_s), "angular": _vec(0.0, 0.0, wz_rad_s)}


def _quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _yaw(q: dict[str, Any]) -> float:
    w, x, y, z = (float(q.get(k, 0.0)) for k in ("w", "x", "y", "z"))
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_stamped(pose: BasePose, t_s: float, frame_id: str = "map") -> dict[str, Any]:
    """geometry_msgs/PoseStamped of a base pose."""
    return {
        "header": {"stamp": stamp(t_s), "frame_id": frame_id},
        "pose": {"position": _vec(pose.x_m, pose.y_m), "orientation": _quaternion(pose.yaw_rad)},
    }


def odometry(
    pose: BasePose, vx_m_s: float, vy_m_s: float, wz_rad_s: float, t_s: float
) -> dict[str, Any]:
    """nav_msgs/Odometry (pose in ``odom``, twist in ``base_link``)."""
    return {
        "header": {"stamp": stamp(t_s), "frame_id": "odom"},
        "child_frame_id": "base_link",
        "pose": {
            "pose": {
                "position": _vec(pose.x_m, pose.y_m),
                "orientation": _quaternion(pose.yaw_rad),
            },
            "covariance": [0.0] * 36,
        },
        "twist": {"twist": twist(vx_m_s, vy_m_s, wz_rad_s), "covariance": [0.0] * 36},
    }


def parse_pose(msg: dict[str, Any]) -> BasePose:
    """The pose of a nav_msgs/Odometry or geometry_msgs/PoseStamped message."""
    try:
        pose = msg["pose"]
        if "pose" in pose:  # Odometry: PoseWithCovariance
            pose = pose["pose"]
        p, q = pose["position"], pose["orientation"]
        return BasePose(float(p["x"]), float(p["y"]), _yaw(q))
    except (KeyError, TypeError, ValueError):
        raise DeviceError("base", f"malformed pose message: {str(msg)[:80]}") from None


def parse_twist(msg: dict[str, Any]) -> tuple[float, float, float]:
    """(vx, vy, wz) of a geometry_msgs/Twist."""
    try:
        lin, ang = msg["linear"], msg["angular"]
        return float(lin.get("x", 0.0)), float(lin.get("y", 0.0)), float(ang.get("z", 0.0))
    except (KeyError, TypeError, AttributeError, ValueError):
        raise DeviceError("base", f"malformed Twist message: {str(msg)[:80]}") from None


def parse_bool(msg: dict[str, Any]) -> bool:
    """The value of a std_msgs/Bool."""
    value = msg.get("data") if isinstance(msg, dict) else None
    if not isinstance(value, bool):
        raise DeviceError("base", f"malformed Bool message: {str(msg)[:80]}")
    return value
