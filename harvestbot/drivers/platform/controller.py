"""The velocity controller that drives one edge from odometry (paper section 9.1: the base is
steered by a proportional controller on encoder feedback).

Three phases: turn in place to the action's heading, drive straight to the goal with the
acceleration limit (braking to stop on it, holding the heading proportionally), and for free and
dock edges turn to the goal's heading. Output is a body Twist (vx, vy, wz); a four-wheel-steering
base follows any (vx, vy), which is how sideways edges are driven.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from harvestbot.config.models import PlatformConfig
from harvestbot.core.types import BasePose
from harvestbot.navigation.kinematics import heading_for, wrap_angle

#: Heading error that ends the turn-in-place phase.
HEADING_TOLERANCE_RAD = math.radians(3.0)
#: Proportional gain on heading error (1/s).
HEADING_GAIN = 2.0
#: Slowest useful turn rate, so the last degrees do not take forever against the P law.
MIN_TURN_RATE_RAD_S = math.radians(3.0)
#: Braking for an obstacle, in multiples of the normal acceleration.
EMERGENCY_DECEL_FACTOR = 3.0


@dataclass
class EdgeController:
    """Drives to ``goal`` with ``action`` at up to ``speed_m_s``; call ``step`` each period."""

    config: PlatformConfig
    goal: BasePose
    action: str
    speed_m_s: float
    phase: str = "start"
    _speed: float = 0.0
    _heading: float = 0.0

    def _turn(self, err: float) -> float:
        rate = math.radians(self.config.turn_rate_deg_s)
        w = max(-rate, min(rate, HEADING_GAIN * err))
        return math.copysign(max(abs(w), MIN_TURN_RATE_RAD_S), err)

    def step(self, pose: BasePose, dt_s: float, blocked: bool) -> tuple[float, float, float] | None:
        """The Twist for this period, or None when the edge is done."""
        tol = self.config.goal_tolerance_m
        dx, dy = self.goal.x_m - pose.x_m, self.goal.y_m - pose.y_m
        remaining = math.hypot(dx, dy)
        if self.phase == "start":
            self._heading, _ = heading_for(
                self.action, pose.x_m, pose.y_m, pose.yaw_rad, self.goal.x_m, self.goal.y_m
            )
            self.phase = "turn" if remaining > tol else "final"
        if self.phase == "turn":
            err = wrap_angle(self._heading - pose.yaw_rad)
            if abs(err) > HEADING_TOLERANCE_RAD:
                return 0.0, 0.0, self._turn(err)
            self.phase = "drive"
        if self.phase == "drive":
            if remaining <= tol:
                self._speed = 0.0
                self.phase = "final"
            else:
                accel = self.config.acceleration_m_s2
                if blocked:
                    self._speed = max(0.0, self._speed - EMERGENCY_DECEL_FACTOR * accel * dt_s)
                else:
                    wanted = min(
                        self.speed_m_s, math.sqrt(2 * accel * max(0.0, remaining - tol / 2))
                    )
                    self._speed = min(wanted, self._speed + accel * dt_s)
                    # Never overshoot within one period.
                    self._speed = min(self._speed, remaining / dt_s)
                direction = math.atan2(dy, dx) - pose.yaw_rad
                err = wrap_angle(self._heading - pose.yaw_rad)
                wz = max(-1.0, min(1.0, HEADING_GAIN * err)) * math.radians(
                    self.config.turn_rate_deg_s
                )
                return (
                    self._speed * math.cos(direction),
                    self._speed * math.sin(direction),
                    wz if abs(err) > 1e-3 else 0.0,
                )
        if self.phase == "final":
            if self.action in ("free", "dock"):
                err = wrap_angle(self.goal.yaw_rad - pose.yaw_rad)
                if abs(err) > HEADING_TOLERANCE_RAD:
                    return 0.0, 0.0, self._turn(err)
            self.phase = "done"
        return None
