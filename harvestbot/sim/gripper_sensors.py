"""The gripper's sensors computed from the world's geometry (paper section 7).

- The three internal IR sensors sit on the mouth's rim in the cutter plane and look radially
  inwards; each reads the distance to the first thing its ray meets: the horizontal section, at
  the gripper's height, of every berry over the mouth (``berry_radius_at`` along the fruit's tilted
  axis, so an inclined berry's sections drift sideways as the gripper climbs, Figure 10) and a
  leaf lying across the mouth. The forward model per circle is ``core.ir_section``'s, the one the
  controller inverts. Gaussian noise ``ir_noise_mm``.
- The two berry-amount sensors on the bottom of the fingers look down into the punnet: the floor
  is ``fill_empty_mm`` away and berries piled to the rim ``fill_full_mm`` away (config). The
  punnet's floor area is such that ``punnet_capacity_g`` of berries at ``packing_fraction`` fill it
  to the rim, so the reading falls linearly with the mass swallowed.
- The sunlight reading (emitters off) is the scene's light level with a relative and an absolute
  noise term.
Sources of the noise figures: docs/simulation.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from harvestbot.core.ir_section import Distances3, MouthGeometry, circle_distances_mm
from harvestbot.sim.scene import BerrySpec, berry_radius_at

#: Reading of a berry-amount sensor with no punnet under it: the far floor, beyond the punnet.
NO_PUNNET_FILL_MM = 200.0


@dataclass(frozen=True, slots=True)
class SensorParams:
    """Noise and geometry of the simulated gripper sensors (sources in docs/simulation.md)."""

    ir_noise_mm: float = 0.5
    ir_min_radius_mm: float = 2.0
    sunlight_rel_noise: float = 0.02
    sunlight_abs_noise: float = 1.0
    fill_noise_mm: float = 1.0
    packing_fraction: float = 0.6


@dataclass(frozen=True, slots=True)
class Capsule:
    """A leaf's centre line in the sensor plane (gripper frame, mm) with a half-thickness."""

    ax: float
    ay: float
    bx: float
    by: float
    radius_mm: float


def berry_section(
    spec: BerrySpec, centre_mm: tuple[float, float, float], plane_z_mm: float
) -> tuple[float, float, float] | None:
    """(x, y, radius) of the berry's horizontal section at ``plane_z_mm``, or None above or below
    the fruit. The cut through the tilted fruit is taken as the circle of the axial section."""
    tilt = math.radians(spec.tilt_deg)
    dz = plane_z_mm - centre_mm[2]
    axial = dz / math.cos(tilt)
    r = berry_radius_at(spec, axial)
    if r <= 0.0:
        return None
    az = math.radians(spec.tilt_azimuth_deg)
    shift = axial * math.sin(tilt)
    return (centre_mm[0] + shift * math.cos(az), centre_mm[1] + shift * math.sin(az), r)


def _capsule_distance(c: Capsule, geometry: MouthGeometry, i: int) -> float | None:
    """Distance along sensor i's ray to a capsule (None if the ray misses it)."""
    ux, uy = geometry.direction(i)
    px, py = geometry.radius_mm * ux, geometry.radius_mm * uy
    best: float | None = None
    # March along the ray: leaves are few and the range is short, so 0.5 mm steps are plenty.
    steps = int(geometry.ir_range_mm / 0.5) + 1
    dx, dy = c.bx - c.ax, c.by - c.ay
    ll = dx * dx + dy * dy
    for k in range(steps):
        s = k * 0.5
        qx, qy = px - s * ux, py - s * uy
        t = 0.0 if ll == 0 else max(0.0, min(1.0, ((qx - c.ax) * dx + (qy - c.ay) * dy) / ll))
        if math.hypot(c.ax + t * dx - qx, c.ay + t * dy - qy) <= c.radius_mm:
            best = s
            break
    return best


def ir_clean_distances(
    sections: Sequence[tuple[float, float, float]],
    leaves: Sequence[Capsule],
    geometry: MouthGeometry,
    min_radius_mm: float = 0.0,
) -> Distances3:
    """The noise-free distance each sensor's ray travels to the nearest section (gripper frame:
    x, y, radius) or leaf, None where it meets nothing; ``ir_noisy`` makes a reading of it.

    Sections narrower than ``min_radius_mm`` (the IR spot) are not seen: the tip's first
    millimetres, the calyx's last, and the peduncle.
    """
    best: list[float | None] = [None, None, None]
    for cx, cy, r in sections:
        if r < min_radius_mm:
            continue
        for i, d in enumerate(circle_distances_mm((cx, cy), 2.0 * r, geometry)):
            current = best[i]
            if d is not None and (current is None or d < current):
                best[i] = d
    for cap in leaves:
        for i in range(3):
            d = _capsule_distance(cap, geometry, i)
            current = best[i]
            if d is not None and (current is None or d < current):
                best[i] = d
    return (best[0], best[1], best[2])


def ir_noisy(
    clean: Distances3, geometry: MouthGeometry, rng: np.random.Generator, noise_mm: float
) -> Distances3:
    """A reading of the noise-free distances ``clean``: one normal draw per distance, in sensor
    order (none without noise), then clipped to the sensor's range."""
    out: list[float | None] = []
    for d in clean:
        if d is None:
            out.append(None)
            continue
        noisy = d + float(rng.normal(0.0, noise_mm)) if noise_mm > 0 else d
        out.append(None if noisy > geometry.ir_range_mm else max(0.0, noisy))
    return (out[0], out[1], out[2])


def ir_distances(
    sections: Sequence[tuple[float, float, float]],
    leaves: Sequence[Capsule],
    geometry: MouthGeometry,
    rng: np.random.Generator,
    noise_mm: float,
    min_radius_mm: float = 0.0,
) -> Distances3:
    """What the three sensors read for these sections (gripper frame: x, y, radius) and leaves.

    Sections narrower than ``min_radius_mm`` (the IR spot) are not seen: the tip's first
    millimetres, the calyx's last, and the peduncle.
    """
    clean = ir_clean_distances(sections, leaves, geometry, min_radius_mm)
    return ir_noisy(clean, geometry, rng, noise_mm)


def punnet_area_mm2(
    capacity_g: float, depth_mm: float, density_g_mm3: float, packing_fraction: float
) -> float:
    """Floor area of a punnet that ``capacity_g`` of berries fill to ``depth_mm``."""
    return capacity_g / density_g_mm3 / packing_fraction / depth_mm


def fill_distances(
    fill_g: float,
    *,
    attached: bool,
    empty_mm: float,
    full_mm: float,
    capacity_g: float,
    rng: np.random.Generator,
    noise_mm: float,
) -> tuple[float, float]:
    """The two berry-amount readings for ``fill_g`` grams of berries in the held punnet."""
    if not attached:
        return (NO_PUNNET_FILL_MM, NO_PUNNET_FILL_MM)
    height = (empty_mm - full_mm) * fill_g / capacity_g
    base = max(0.0, empty_mm - height)
    a = base + float(rng.normal(0.0, noise_mm)) if noise_mm > 0 else base
    b = base + float(rng.normal(0.0, noise_mm)) if noise_mm > 0 else base
    return (max(0.0, a), max(0.0, b))


def sunlight_reading(level: float, rng: np.random.Generator, params: SensorParams) -> float:
    """The ambient IR reading for the scene's light ``level``."""
    sd = params.sunlight_rel_noise * level + params.sunlight_abs_noise
    return max(0.0, level + float(rng.normal(0.0, sd)))
