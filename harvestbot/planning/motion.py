"""Motion timing: trapezoidal velocity profiles per axis, axes moving together.

This is the single motion model of the project: the planners predict with it, the emulated CiA 402
drives move with it (profile-position mode), and the simulator replays it.
Nothing else keeps a copy.

A move of distance d with velocity limit v and acceleration a takes
    t = d / v + v / a          when d >= v^2 / a (it reaches cruise speed), else
    t = 2 sqrt(d / a)          (a triangle profile).
For a Cartesian move all axes start together and arrive together: the slowest axis sets the
duration and the others are slowed to match (same acceleration-time shape, scaled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from harvestbot.core.geometry import Vec3


@dataclass(frozen=True, slots=True)
class Trapezoid:
    """A one-axis move from ``start`` to ``end`` (mm) with peak speed and acceleration limits.

    The profile accelerates at ``accel`` to ``v_peak`` (which may be below the limit for short or
    synchronised moves), cruises, and decelerates symmetrically.
    """

    start: float
    end: float
    v_peak: float
    accel: float

    @classmethod
    def plan(cls, start: float, end: float, v_max: float, accel: float) -> Trapezoid:
        """The fastest profile within ``v_max`` (mm/s) and ``accel`` (mm/s^2)."""
        if v_max <= 0 or accel <= 0:
            raise ValueError("v_max and accel must be positive")
        d = abs(end - start)
        v_peak = min(v_max, math.sqrt(d * accel)) if d > 0 else 0.0
        return cls(start, end, v_peak, accel)

    @classmethod
    def with_duration(cls, start: float, end: float, duration: float, accel: float) -> Trapezoid:
        """A profile covering the move in exactly ``duration`` s (>= the fastest), same accel."""
        d = abs(end - start)
        if d == 0 or duration <= 0:
            return cls(start, end, 0.0, accel)
        # With T the duration: d = v T - v^2 / a, so v = (a T - sqrt(a^2 T^2 - 4 a d)) / 2,
        # written in the form that does not cancel for short moves: 2 d / (T + sqrt(T^2 - 4 d / a)).
        disc = duration * duration - 4 * d / accel
        v = 2 * d / (duration + math.sqrt(max(0.0, disc)))
        return cls(start, end, v, accel)

    @property
    def distance(self) -> float:
        """Absolute length of the move (mm)."""
        return abs(self.end - self.start)

    @property
    def duration(self) -> float:
        """Total time of the move (s)."""
        if self.v_peak <= 0:
            return 0.0
        return self.distance / self.v_peak + self.v_peak / self.accel

    def position(self, t: float) -> float:
        """Position (mm) ``t`` seconds after the start."""
        return self.start + math.copysign(self._travelled(t), self.end - self.start)

    def velocity(self, t: float) -> float:
        """Signed velocity (mm/s) ``t`` seconds after the start."""
        if self.v_peak <= 0 or t <= 0 or t >= self.duration:
            return 0.0
        ta = self.v_peak / self.accel
        total = self.duration
        speed = self.v_peak
        if t < ta:
            speed = self.accel * t
        elif t > total - ta:
            speed = self.accel * (total - t)
        return math.copysign(speed, self.end - self.start)

    def _travelled(self, t: float) -> float:
        if self.v_peak <= 0 or t <= 0:
            return 0.0
        total = self.duration
        if t >= total:
            return self.distance
        ta = self.v_peak / self.accel
        if t < ta:
            return 0.5 * self.accel * t * t
        if t <= total - ta:
            return 0.5 * self.v_peak * ta + self.v_peak * (t - ta)
        rest = total - t
        return self.distance - 0.5 * self.accel * rest * rest


@dataclass(frozen=True, slots=True)
class CartesianMove:
    """A straight-line-in-time move of a 3-axis arm: all axes start and stop together."""

    x: Trapezoid
    y: Trapezoid
    z: Trapezoid

    @property
    def duration(self) -> float:
        """Time of the whole move (s)."""
        return max(self.x.duration, self.y.duration, self.z.duration)

    def position(self, t: float) -> Vec3:
        """Where the tool is ``t`` s after the start."""
        return Vec3(self.x.position(t), self.y.position(t), self.z.position(t))

    def speed(self, t: float) -> float:
        """Tool speed (mm/s) at ``t``."""
        return math.sqrt(
            self.x.velocity(t) ** 2 + self.y.velocity(t) ** 2 + self.z.velocity(t) ** 2
        )


def plan_move(start: Vec3, end: Vec3, v_max: float, accel: float) -> CartesianMove:
    """A synchronised Cartesian move: each axis limited by ``v_max`` and ``accel``, all arriving
    together (the slowest axis sets the time)."""
    fastest = [
        Trapezoid.plan(a, b, v_max, accel)
        for a, b in ((start.x, end.x), (start.y, end.y), (start.z, end.z))
    ]
    duration = max(p.duration for p in fastest)
    synced = [
        p if p.duration == duration else Trapezoid.with_duration(p.start, p.end, duration, accel)
        for p in fastest
    ]
    return CartesianMove(*synced)


def move_time(start: Vec3, end: Vec3, v_max: float, accel: float) -> float:
    """Seconds for a synchronised Cartesian move from ``start`` to ``end``."""
    return max(
        Trapezoid.plan(a, b, v_max, accel).duration
        for a, b in ((start.x, end.x), (start.y, end.y), (start.z, end.z))
    )


def axis_time(distance_mm: float, v_max: float, accel: float) -> float:
    """Seconds of the fastest one-axis profile over ``distance_mm`` (the same closed form as
    ``Trapezoid.plan(...).duration``, without building the profile; planners call it often)."""
    if v_max <= 0 or accel <= 0:
        raise ValueError("v_max and accel must be positive")
    d = abs(distance_mm)
    if d == 0:
        return 0.0
    v_peak = min(v_max, math.sqrt(d * accel))
    return d / v_peak + v_peak / accel


def fast_move_time(start: Vec3, end: Vec3, v_max: float, accel: float) -> float:
    """:func:`move_time` computed with :func:`axis_time` (equal results, a few times faster)."""
    return max(
        axis_time(end.x - start.x, v_max, accel),
        axis_time(end.y - start.y, v_max, accel),
        axis_time(end.z - start.z, v_max, accel),
    )
