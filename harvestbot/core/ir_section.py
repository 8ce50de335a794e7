"""What the gripper's IR sensors say, as pure geometry (paper section 7; docs/protocols/gripper.md).

Three IR distance sensors sit on the rim of the circular mouth at angles ``ir_angles_deg`` in the
gripper frame (docs/conventions.md: origin at the mouth centre, axes parallel to the arm frame)
and look radially inwards. Sensor i at ``p_i = R (cos a_i, sin a_i)`` looking along
``-p_i / R`` that reports distance ``d_i`` has seen the object's surface at
``s_i = (R - d_i)(cos a_i, sin a_i)``.
A horizontal section of a berry is modelled as a circle:

- three hits: the circle through the three surface points (exact for a circular section; in the
  degenerate case of two coinciding points, where the section touches a crossing of two rays, the
  two-hit rule on the farthest pair, an approximation);
- two hits: the smallest circle through both points that both rays enter from outside (a lower
  bound of the diameter; the centre lies on the chord's perpendicular bisector);
- fewer: no estimate.

The forward model :func:`circle_distances_mm` (what the sensors read for a given circle) is the
inverse used by the simulator and by the tests.

The berry-amount sensors of section 7.1 look down into the punnet: :func:`fill_fraction` maps their
mean distance linearly between the empty and the full punnet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Distances3 = tuple[float | None, float | None, float | None]


@dataclass(frozen=True, slots=True)
class MouthGeometry:
    """The mouth and its three IR sensors (values from ``GripperConfig``)."""

    mouth_diameter_mm: float
    ir_angles_deg: tuple[float, float, float]
    ir_range_mm: float

    @property
    def radius_mm(self) -> float:
        """Radius of the mouth, where the sensors sit."""
        return self.mouth_diameter_mm / 2.0

    def direction(self, i: int) -> tuple[float, float]:
        """Unit vector from the mouth centre to sensor ``i``."""
        a = math.radians(self.ir_angles_deg[i])
        return (math.cos(a), math.sin(a))


@dataclass(frozen=True, slots=True)
class SectionEstimate:
    """A circular section in the gripper frame: centre (x, y) and diameter in mm."""

    centroid_mm: tuple[float, float]
    diameter_mm: float
    sensors_used: int


def surface_points_mm(
    distances_mm: Distances3, geometry: MouthGeometry
) -> list[tuple[int, tuple[float, float]]]:
    """(sensor index, surface point) for each sensor that sees something within range."""
    out: list[tuple[int, tuple[float, float]]] = []
    for i, d in enumerate(distances_mm):
        if d is None or d > geometry.ir_range_mm or d < 0:
            continue
        ux, uy = geometry.direction(i)
        k = geometry.radius_mm - d
        out.append((i, (k * ux, k * uy)))
    return out


def estimate_section(distances_mm: Distances3, geometry: MouthGeometry) -> SectionEstimate | None:
    """Centroid and diameter of the section the sensors see; None with fewer than two hits.
    Three hits that define no circle (two coincide, or collinear) fall back to the two farthest."""
    points = surface_points_mm(distances_mm, geometry)
    if len(points) == 3:
        circle = _circumcircle([p for _, p in points])
        if circle is not None:
            return circle
        # Two hits coincide (the section touches the point where two rays cross) or the points
        # are collinear: the two farthest apart carry the information.
        pairs = [(points[0], points[1]), (points[0], points[2]), (points[1], points[2])]
        a, b = max(pairs, key=lambda ab: math.dist(ab[0][1], ab[1][1]))
        return _two_point_circle([a, b], geometry)
    if len(points) == 2:
        return _two_point_circle(points, geometry)
    return None


# Points closer to collinear than this (twice the triangle area, mm^2) give no circle.
_COLLINEAR_MM2 = 1e-6


def _circumcircle(pts: list[tuple[float, float]]) -> SectionEstimate | None:
    (ax, ay), (bx, by), (cx, cy) = pts
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < _COLLINEAR_MM2:
        return None
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    r = math.hypot(ax - ux, ay - uy)
    return SectionEstimate((ux, uy), 2.0 * r, 3)


def _two_point_circle(
    points: list[tuple[int, tuple[float, float]]], geometry: MouthGeometry
) -> SectionEstimate:
    (i, (ax, ay)), (j, (bx, by)) = points
    mx, my = (ax + bx) / 2.0, (ay + by) / 2.0
    half = math.hypot(bx - ax, by - ay) / 2.0
    if half == 0.0:
        return SectionEstimate((mx, my), 0.0, 2)
    nx, ny = -(by - ay) / (2.0 * half), (bx - ax) / (2.0 * half)
    # Each ray must enter the circle at its point: (c - s_k) . v_k >= 0 with v_k = -direction(k),
    # and c = m + t n. That is linear in t: alpha_k + t beta_k >= 0.
    lo, hi = -math.inf, math.inf
    for k, (sx, sy) in ((i, (ax, ay)), (j, (bx, by))):
        ux, uy = geometry.direction(k)
        alpha = -((mx - sx) * ux + (my - sy) * uy)
        beta = -(nx * ux + ny * uy)
        if abs(beta) < 1e-12:
            continue
        bound = -alpha / beta
        if beta > 0:
            lo = max(lo, bound)
        else:
            hi = min(hi, bound)
    t = 0.0 if lo <= 0.0 <= hi else (lo if lo > 0.0 else hi)
    if not math.isfinite(t):
        t = 0.0
    cx, cy = mx + t * nx, my + t * ny
    return SectionEstimate((cx, cy), 2.0 * math.hypot(half, t), 2)


def circle_distances_mm(
    centre_mm: tuple[float, float], diameter_mm: float, geometry: MouthGeometry
) -> Distances3:
    """What each sensor reads for a circular section (None where its ray misses it or the hit is
    beyond range). A sensor inside the circle reads 0."""
    r = diameter_mm / 2.0
    out: list[float | None] = []
    for i in range(3):
        ux, uy = geometry.direction(i)
        px, py = geometry.radius_mm * ux, geometry.radius_mm * uy
        # Ray p - s u; solve |w - s u|^2 = r^2 (w = p - c) for the smallest s >= 0.
        wx, wy = px - centre_mm[0], py - centre_mm[1]
        b = wx * ux + wy * uy
        c = wx * wx + wy * wy - r * r
        if c <= 0:
            out.append(0.0)
            continue
        disc = b * b - c
        if disc < 0 or b <= 0:
            out.append(None)
            continue
        s = b - math.sqrt(disc)
        out.append(s if s <= geometry.ir_range_mm else None)
    return (out[0], out[1], out[2])


def fill_fraction(fill_distances_mm: tuple[float, float], empty_mm: float, full_mm: float) -> float:
    """How full the punnet is, 0 (empty) to 1 (full), from the two berry-amount distances.

    The sensors look down into the punnet: the mean distance falls from ``empty_mm`` (the punnet
    floor) to ``full_mm`` (berries up to the rim); readings beyond either end are clipped.
    """
    if empty_mm <= full_mm:
        raise ValueError(f"empty_mm ({empty_mm}) must exceed full_mm ({full_mm})")
    mean = (fill_distances_mm[0] + fill_distances_mm[1]) / 2.0
    return min(1.0, max(0.0, (empty_mm - mean) / (empty_mm - full_mm)))
