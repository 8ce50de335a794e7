"""How a four-wheel-steering base holds its body for each edge action (shared by the simulated
base and the real base's velocity controller)."""

from __future__ import annotations

import math


def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def heading_for(
    action: str, x_m: float, y_m: float, yaw_rad: float, goal_x_m: float, goal_y_m: float
) -> tuple[float, float]:
    """(heading to hold, travel direction in the base frame) for driving straight to the goal.

    forward/free/dock face the goal and drive ahead (travel 0); reverse faces away and backs up
    (travel pi); sideways holds the body across the line and crabs (travel +-pi/2), on whichever
    side keeps the heading nearer the current one.
    """
    bearing = math.atan2(goal_y_m - y_m, goal_x_m - x_m)
    if action == "reverse":
        return wrap_angle(bearing + math.pi), math.pi
    if action == "sideways":
        left = wrap_angle(bearing - math.pi / 2)
        right = wrap_angle(bearing + math.pi / 2)
        if abs(wrap_angle(left - yaw_rad)) <= abs(wrap_angle(right - yaw_rad)):
            return left, math.pi / 2
        return right, -math.pi / 2
    return bearing, 0.0
