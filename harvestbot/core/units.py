"""Units. Inside the robot: millimetres, seconds, mm/s, mm/s^2, radians (docs/conventions.md).

Conversions live here so a stray factor of 1000 has one place to hide. Names carry their unit
(``distance_mm``, ``speed_mm_s``) wherever a bare float would be ambiguous.
"""

from __future__ import annotations

import math

MM_PER_M = 1000.0


def m_to_mm(metres: float) -> float:
    """Metres (navigation boundary) to millimetres."""
    return metres * MM_PER_M


def mm_to_m(millimetres: float) -> float:
    """Millimetres to metres (navigation boundary)."""
    return millimetres / MM_PER_M


def deg_to_rad(degrees: float) -> float:
    """Degrees (console, config) to radians."""
    return math.radians(degrees)


def rad_to_deg(radians: float) -> float:
    """Radians to degrees (console, config)."""
    return math.degrees(radians)


def mm_to_counts(distance_mm: float, counts_per_mm: float) -> int:
    """Millimetres to drive encoder counts, rounded to the nearest count."""
    return round(distance_mm * counts_per_mm)


def counts_to_mm(counts: int, counts_per_mm: float) -> float:
    """Drive encoder counts to millimetres."""
    return counts / counts_per_mm
