"""The cut model: does the cutter sever a peduncle when it fires?

The cutter's blade closes across the mouth at the top of the fingers (the cutter plane, at the
gripper's z). A berry's peduncle runs from its calyx (the top of the fruit, along the fruit's
tilted axis) to its anchor on the plant: the fruit's weight makes it leave the calyx vertically
and it bends over towards the anchor (a quadratic Bezier whose control point lies above the calyx
at the anchor's height). A tangled peduncle is pulled taut to the point it is tangled with: a
straight line from the calyx through that point to the anchor. When the cut fires
(docs/simulation.md):

- the calyx is above the cutter plane: the blade closes on the fruit, nothing is severed
  (the scanning control stopped too low, or the fruit rides on the rim);
- the peduncle crosses the plane farther than ``mouth_radius - edge_margin`` from the mouth's
  centre: the stalk lies against (or outside) the fingers where the blade does not reach;
- otherwise it is severed, except for a small physical failure rate (a tough or slipping stalk)
  drawn from a generator seeded by (world seed, berry id, cut number), so the outcome does not
  depend on the order in which arms or workers run.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from harvestbot.sim.scene import BerrySpec

Point3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class CutParams:
    """Parameters of the cut model (sources in docs/simulation.md)."""

    mouth_radius_mm: float = 22.5
    edge_margin_mm: float = 2.0
    failure_rate: float = 0.01


class CutVerdict(StrEnum):
    """Why a peduncle was or was not severed."""

    SEVERED = "severed"
    CALYX_ABOVE_CUTTER = "calyx_above_cutter"
    PEDUNCLE_OUTSIDE_BLADE = "peduncle_outside_blade"
    PHYSICAL_FAILURE = "physical_failure"


def calyx_position(spec: BerrySpec, centre: Point3) -> Point3:
    """Where the peduncle leaves the fruit: 0.4 of its length above the centre along its axis."""
    tilt = math.radians(spec.tilt_deg)
    az = math.radians(spec.tilt_azimuth_deg)
    up = 0.4 * spec.length_mm
    return (
        centre[0] + up * math.sin(tilt) * math.cos(az),
        centre[1] + up * math.sin(tilt) * math.sin(az),
        centre[2] + up * math.cos(tilt),
    )


#: Points of the sampled Bezier peduncle (enough for sub-millimetre crossing points).
_PEDUNCLE_SAMPLES = 32


def peduncle_path(calyx: Point3, anchor: Point3, ties: Sequence[Point3] = ()) -> list[Point3]:
    """The peduncle as a polyline from the calyx to the anchor (see the module docstring)."""
    if ties:
        return [calyx, *ties, anchor]
    cx, cy, cz = calyx
    ax, ay, az = anchor
    out: list[Point3] = []
    for i in range(_PEDUNCLE_SAMPLES + 1):
        t = i / _PEDUNCLE_SAMPLES
        # B(t) = (1-t)^2 C + 2t(1-t) P + t^2 A with P = (C.x, C.y, A.z).
        h = t * t
        out.append((cx + h * (ax - cx), cy + h * (ay - cy), cz + (2 * t - t * t) * (az - cz)))
    return out


def crossing_point(path: Sequence[Point3], z_mm: float) -> tuple[float, float] | None:
    """Where a polyline first climbs through height ``z_mm`` (x, y), or None if it never does."""
    for a, b in itertools.pairwise(path):
        if a[2] <= z_mm <= b[2] and b[2] > a[2]:
            t = (z_mm - a[2]) / (b[2] - a[2])
            return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
    return None


def cut_draw(seed: int, berry_id: str, cut_index: int) -> float:
    """A uniform number in [0, 1) for one cut of one berry, independent of every other draw."""
    rng = np.random.default_rng([seed, zlib.crc32(berry_id.encode()), cut_index])
    return float(rng.random())


def judge_cut(
    path: Sequence[Point3],
    mouth_xy_mm: tuple[float, float],
    cutter_z_mm: float,
    draw: float,
    params: CutParams,
) -> tuple[CutVerdict, float | None]:
    """Verdict for one peduncle ``path`` (calyx first) and the distance of its crossing point from
    the mouth's centre (None when the blade closed on the fruit)."""
    if path[0][2] > cutter_z_mm:
        return CutVerdict.CALYX_ABOVE_CUTTER, None
    cross = crossing_point(path, cutter_z_mm)
    if cross is None:  # the whole stalk lies below the plane: the cutter is above the anchor
        return CutVerdict.PEDUNCLE_OUTSIDE_BLADE, None
    off = math.hypot(cross[0] - mouth_xy_mm[0], cross[1] - mouth_xy_mm[1])
    if off > params.mouth_radius_mm - params.edge_margin_mm:
        return CutVerdict.PEDUNCLE_OUTSIDE_BLADE, off
    if draw < params.failure_rate:
        return CutVerdict.PHYSICAL_FAILURE, off
    return CutVerdict.SEVERED, off
