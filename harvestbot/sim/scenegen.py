"""Seeded scene generator for the paper's five growth types (section 10) and tunnel rows.

Parameters describe a long-peduncle table-top variety like "Lusa" (Driscoll's). Sources and
assumptions (docs/scenes.md):
- ripe berry diameter ~ N(34, 6) mm clipped to [20, 56]: mostly 25-45 mm, about 3-4 % above the
  45 mm mouth (the paper's type A and B failures from size: 1 of 34 and 2 of 44);
- berry length (calyx to tip) 1.05-1.35 x diameter (conical fruit);
- unripe berries ~ N(22, 5) mm clipped to [10, 36], ripeness 0-0.75 (green, white, some turning);
- peduncles ~ N(130, 30) mm clipped to [60, 220] ("Lusa" has long peduncles, section 10);
- neighbours in clusters hang on their own peduncles beside the targets, their widest sections
  touching or nearly touching (gap 0-6 mm), at the targets' height or lower (the ROI obstacles of
  section 8.1.1), more often beside the target than in front of or behind it (a partly
  surrounding cluster is half as deep as it is wide along the row: CLUSTER_DEPTH_RATIO, calibrated
  against Table 3 (2) for type C); a target's peduncle is tangled with a
  neighbour with probability 2.7 % in type C, 5 % in D and 22.5 % in E (Table 3 C(3): 2, 4 and 9
  failures over two attempts of 37, 40 and 20 targets);
- a fully surrounded (type E) target has a ring of 7-9 unripe neighbours, one in front of it and,
  in 60 % of clusters, one hanging directly under it (UNDER_BERRY_PROBABILITY, calibrated against
  Table 3 C(2) for type E);
- sunlight uniformly 0-400 (the IR reading range of Figure 5).

Everything is drawn from ``numpy.random.default_rng(seed)`` so a seed always gives the same scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from harvestbot.core.types import GrowthType
from harvestbot.sim.scene import (
    BerrySpec,
    LeafSpec,
    Peduncle,
    PlantSpec,
    Scene,
    TableSpec,
)

#: Row-frame y of the plane the berries hang in (866 mm in front of the default camera).
BERRY_PLANE_Y_MM = 300.0
#: Where a growth-type cluster may sit along x within one 1200 mm image area.
CLUSTER_X_RANGE_MM = (250.0, 950.0)
#: Share of each growth type on a generated row (a "Lusa" tunnel: mostly A and C, few E).
ROW_TYPE_MIX: dict[GrowthType | None, float] = {
    GrowthType.A: 0.30,
    GrowthType.B: 0.14,
    GrowthType.C: 0.24,
    GrowthType.D: 0.12,
    GrowthType.E: 0.05,
    None: 0.15,
}
PLANT_SPACING_MM = (220.0, 320.0)
#: Chance that a cluster target's peduncle is tangled with a neighbour, per growth type: the
#: paper's Table 3 C(3) failures halved (a tangled target fails both of its attempts) over the
#: type's targets: C 2 / 2 / 37, D 4 / 2 / 40, E 9 / 2 / 20.
TANGLE_PROBABILITY: dict[GrowthType, float] = {
    GrowthType.C: 0.027,
    GrowthType.D: 0.05,
    GrowthType.E: 0.225,
}
#: How deep (across the row, towards the camera) a partly surrounding cluster is for its width
#: along the row: a truss's fruit hang over the gutter's front edge side by side more often than
#: one in front of another. Calibrated against Table 3 (2) for type C, whose only occluders are
#: its unripe neighbours (2 of 37 targets not detected): the share of C targets the `paper` robot
#: does not detect on its first frame, seeds 1-3, is 13.5 % round (ratio 1), 7.2 % at 0.6 and
#: 0.9 % at 0.3 (docs/evaluation.md); at 0.5 Table 3 (2) for C, pooled over seeds 1-8, is 4.0
#: failures per 37 targets, the field's 4. Type E's ring stays round: it is fully surrounded.
CLUSTER_DEPTH_RATIO = 0.5
#: Chance that an unripe berry hangs directly under a fully surrounded (type E) target, the
#: bottom of the bunch, so that no side leaves the mouth an entrance (section 12: "unable to pick
#: targets that were fully surrounding by obstacles (leaving no entrance)"). No source gives the
#: share; calibrated against Table 3 C(2) for type E (10 unripe berries swallowed over the two
#: attempts at 20 targets): `paper`'s count pooled over seeds 1-8 is 4.4 per 20 targets with no
#: such berry, 7.1 at 0.45, 8.5 at 0.6, 9.0 at 0.75, 9.4 at 0.9 (it saturates: an undetected
#: target swallows nothing). docs/evaluation.md has the figures.
UNDER_BERRY_PROBABILITY = 0.6


@dataclass
class _PlantBuilder:
    """Collects one plant's berries and leaves while the generator places them."""

    rng: np.random.Generator
    table: TableSpec
    plant_id: str
    crown_x: float
    berries: list[BerrySpec] = field(default_factory=list)
    leaves: list[LeafSpec] = field(default_factory=list)

    def next_berry_id(self) -> str:
        return f"{self.plant_id}-b{len(self.berries) + 1}"

    def add_berry(
        self,
        center: tuple[float, float, float],
        diameter: float,
        ripeness: float,
        *,
        target: bool = False,
        tangled_with: tuple[str, ...] = (),
    ) -> BerrySpec:
        rng = self.rng
        length = diameter * float(rng.uniform(1.05, 1.35))
        # The peduncle leaves the crown over the gutter's front edge and hangs (slightly curved)
        # down to the calyx at the top of the berry.
        anchor = (
            center[0] + float(rng.normal(0, 15)),
            self.table.front_y_mm - float(rng.uniform(0, 15)),
            self.table.top_z_mm - float(rng.uniform(0, 10)),
        )
        calyx = (center[0], center[1], center[2] + 0.4 * length)
        span = math.dist(anchor, calyx)
        berry = BerrySpec(
            id=self.next_berry_id(),
            center_mm=center,
            diameter_mm=diameter,
            length_mm=length,
            ripeness=ripeness,
            tilt_deg=float(min(60.0, abs(rng.normal(0, 12)))),
            tilt_azimuth_deg=float(rng.uniform(-180, 180)),
            peduncle=Peduncle(anchor_mm=anchor, length_mm=span * float(rng.uniform(1.0, 1.12))),
            tangled_with=tangled_with,
            target=target,
        )
        self.berries.append(berry)
        return berry

    def add_leaf(self, center: tuple[float, float, float], width: float, length: float) -> None:
        self.leaves.append(
            LeafSpec(
                id=f"{self.plant_id}-l{len(self.leaves) + 1}",
                center_mm=center,
                size_mm=(width, length),
                yaw_deg=float(self.rng.uniform(-90, 90)),
                pitch_deg=float(self.rng.uniform(-35, 35)),
            )
        )

    def build(self) -> PlantSpec:
        return PlantSpec(
            id=self.plant_id,
            crown_mm=(self.crown_x, self.table.front_y_mm + 40.0, self.table.top_z_mm),
            berries=tuple(self.berries),
            leaves=tuple(self.leaves),
        )


def ripe_diameter(rng: np.random.Generator) -> float:
    """Diameter of a ripe berry in mm."""
    return float(np.clip(rng.normal(34.0, 6.0), 20.0, 56.0))


def unripe_diameter(rng: np.random.Generator) -> float:
    """Diameter of an unripe berry in mm."""
    return float(np.clip(rng.normal(22.0, 5.0), 10.0, 36.0))


def ripe_ripeness(rng: np.random.Generator) -> float:
    """Ripeness score of a ripe berry."""
    return float(rng.uniform(0.82, 1.0))


def unripe_ripeness(rng: np.random.Generator) -> float:
    """Ripeness of an unripe berry: mostly green or white, a few turning."""
    return float(rng.uniform(0.55, 0.75)) if rng.random() < 0.15 else float(rng.uniform(0.0, 0.5))


def hanging_height(rng: np.random.Generator, table: TableSpec) -> float:
    """Height of a berry centre hanging from the gutter on a "Lusa" peduncle."""
    peduncle = float(np.clip(rng.normal(130.0, 30.0), 60.0, 220.0))
    return table.top_z_mm - 10.0 - 0.85 * peduncle - 20.0


def _around(
    center: tuple[float, float, float],
    r_center: float,
    r_other: float,
    azimuth_rad: float,
    dz: float,
    gap: float,
) -> tuple[float, float, float]:
    """A neighbour's centre beside a berry at ``center``: ``gap`` mm between their widest sections.

    Each berry hangs on its own peduncle, so two fruits of a cluster meet at their equators
    (widest sections), whatever their heights: a lower neighbour hangs beside the target's tip,
    not under it. The gripper still reaches the target through the cluster's free side, as the
    paper's types C and D require ("there are spaces through which the gripper can access the
    ripe berry", section 10).
    """
    horizontal = r_center + r_other + gap
    return (
        center[0] + horizontal * math.cos(azimuth_rad),
        center[1] + horizontal * math.sin(azimuth_rad),
        center[2] + dz,
    )


def _surround(
    plant: _PlantBuilder,
    targets: list[BerrySpec],
    azimuths: list[float],
) -> list[BerrySpec]:
    """Unripe berries around the targets at the given azimuths (radians, 0 = +x, pi/2 = +y)."""
    rng = plant.rng
    cx = float(np.mean([t.center_mm[0] for t in targets]))
    cy = float(np.mean([t.center_mm[1] for t in targets]))
    cz = float(np.mean([t.center_mm[2] for t in targets]))
    spread = max(
        math.dist((cx, cy), (t.center_mm[0], t.center_mm[1])) + t.diameter_mm / 2 for t in targets
    )
    placed: list[BerrySpec] = []
    for az in azimuths:
        d = unripe_diameter(rng)
        # ROI obstacles sit at the target's height or below it (section 8.1.1).
        dz = float(rng.uniform(-0.9, 0.25)) * (spread + d / 2)
        center = _around((cx, cy, cz), spread, d / 2, az, dz, float(rng.uniform(0.0, 6.0)))
        if _clashes(center, d, plant.berries):
            continue
        placed.append(plant.add_berry(center, d, unripe_ripeness(rng)))
    return placed


def _clashes(center: tuple[float, float, float], diameter: float, berries: list[BerrySpec]) -> bool:
    return any(
        math.dist(center, b.center_mm) < 0.82 * (diameter + b.diameter_mm) / 2 for b in berries
    )


def _maybe_tangle(
    plant: _PlantBuilder, growth: GrowthType, target: BerrySpec, neighbours: list[BerrySpec]
) -> None:
    """With the growth type's TANGLE_PROBABILITY, tie the target's peduncle to its nearest
    neighbour."""
    if not neighbours or plant.rng.random() >= TANGLE_PROBABILITY[growth]:
        return
    nearest = min(neighbours, key=lambda b: math.dist(b.center_mm, target.center_mm))
    i = plant.berries.index(target)
    plant.berries[i] = target.model_copy(update={"tangled_with": (nearest.id,)})


def _under(plant: _PlantBuilder, target: BerrySpec) -> BerrySpec | None:
    """With UNDER_BERRY_PROBABILITY, an unripe berry hanging directly under ``target``: its calyx
    0-4 mm under the target's tip (the bottom of a fully surrounded bunch)."""
    rng = plant.rng
    if rng.random() >= UNDER_BERRY_PROBABILITY:
        return None
    d = unripe_diameter(rng)
    tip_z = target.center_mm[2] - 0.6 * target.length_mm
    # The calyx sits 0.4 length above the centre and the length is at most 1.35 d (add_berry).
    z = tip_z - float(rng.uniform(0.0, 4.0)) - 0.4 * 1.35 * d
    center = (
        target.center_mm[0] + float(rng.normal(0, 3)),
        target.center_mm[1] + float(rng.normal(0, 3)),
        z,
    )
    if _clashes(center, d, plant.berries):
        return None
    return plant.add_berry(center, d, unripe_ripeness(rng))


def _entrance_azimuths(rng: np.random.Generator, count: int, free_arc: float) -> list[float]:
    """``count`` azimuths spread over the circle minus one free arc (the entrance)."""
    entrance = float(rng.uniform(-math.pi, math.pi))
    start = entrance + free_arc / 2
    occupied = 2 * math.pi - free_arc
    return [start + occupied * (i + 0.5) / count + float(rng.normal(0, 0.1)) for i in range(count)]


def flattened(azimuths: list[float], depth_ratio: float) -> list[float]:
    """Azimuths (radians, 0 = along +x) drawn towards the row's direction: the directions of
    points of a circle squeezed across the row by ``depth_ratio``."""
    return [math.atan2(depth_ratio * math.sin(a), math.cos(a)) for a in azimuths]


def place_cluster(plant: _PlantBuilder, growth: GrowthType, x_mm: float) -> list[BerrySpec]:
    """Place one growth-type cluster centred near ``x_mm``; returns its targets."""
    rng = plant.rng
    z = hanging_height(rng, plant.table)
    y = BERRY_PLANE_Y_MM + float(rng.normal(0, 12))
    first = plant.add_berry((x_mm, y, z), ripe_diameter(rng), ripe_ripeness(rng), target=True)
    targets = [first]
    if growth in (GrowthType.B, GrowthType.D):
        d2 = ripe_diameter(rng)
        relation = rng.choice(["left-right", "front-rear", "top-bottom"])
        r1, r2 = first.diameter_mm / 2, d2 / 2
        gap = float(rng.uniform(0.0, 3.0))
        if relation == "left-right":
            c2 = (x_mm + r1 + r2 + gap, y + float(rng.normal(0, 4)), z + float(rng.normal(0, 6)))
        elif relation == "front-rear":
            c2 = (x_mm + float(rng.normal(0, 5)), y + r1 + r2 + gap, z + float(rng.normal(0, 6)))
        else:
            lift = (first.length_mm + d2 * 1.2) / 2 + gap
            c2 = (x_mm + float(rng.normal(0, 6)), y + float(rng.normal(0, 4)), z + lift)
        targets.append(plant.add_berry(c2, d2, ripe_ripeness(rng), target=True))
    if growth in (GrowthType.C, GrowthType.D):
        count = int(rng.integers(2, 6))
        azimuths = _entrance_azimuths(rng, count, math.radians(150))
        neighbours = _surround(plant, targets, flattened(azimuths, CLUSTER_DEPTH_RATIO))
        for t in targets:
            _maybe_tangle(plant, growth, t, neighbours)
    elif growth is GrowthType.E:
        count = int(rng.integers(7, 10))
        azimuths = [2 * math.pi * i / count + float(rng.normal(0, 0.08)) for i in range(count)]
        neighbours = _surround(plant, targets, azimuths)
        # Fully surrounded includes in front of it and below it, as seen from the camera.
        front = _around(first.center_mm, first.diameter_mm / 2, 11, -math.pi / 2, -5.0, 1.0)
        if not _clashes(front, 22, plant.berries):
            neighbours.append(plant.add_berry(front, 22.0, unripe_ripeness(rng)))
        under = _under(plant, first)
        if under is not None:
            neighbours.append(under)
        _maybe_tangle(plant, growth, first, neighbours)
    # Now and then a big leaf hangs under the cluster (Figure 13c).
    if rng.random() < 0.2:
        low = min(t.center_mm[2] - t.length_mm * 0.6 for t in targets)
        plant.add_leaf(
            (x_mm + float(rng.normal(0, 20)), y + float(rng.normal(0, 10)), low - 25.0),
            float(rng.uniform(50, 90)),
            float(rng.uniform(70, 120)),
        )
    return targets


def _foliage(plant: _PlantBuilder, count: int) -> None:
    """Leaves near the gutter, mostly above and behind the berries."""
    rng = plant.rng
    t = plant.table
    for _ in range(count):
        center = (
            plant.crown_x + float(rng.normal(0, 70)),
            t.front_y_mm + float(rng.uniform(-70, 30)),
            t.top_z_mm + float(rng.uniform(-60, 40)),
        )
        plant.add_leaf(center, float(rng.uniform(50, 100)), float(rng.uniform(70, 130)))


def _loose_berries(plant: _PlantBuilder, count: int, avoid: list[BerrySpec]) -> None:
    """Unripe (and now and then ripe) berries hanging alone, away from any cluster."""
    rng = plant.rng
    for _ in range(count):
        for _try in range(20):
            center = (
                plant.crown_x + float(rng.normal(0, 60)),
                BERRY_PLANE_Y_MM + float(rng.normal(0, 20)),
                hanging_height(rng, plant.table),
            )
            if any(math.dist(center, b.center_mm) < 90 for b in avoid) or _clashes(
                center, 40, plant.berries
            ):
                continue
            ripe = rng.random() < 0.1
            plant.add_berry(
                center,
                ripe_diameter(rng) if ripe else unripe_diameter(rng),
                ripe_ripeness(rng) if ripe else unripe_ripeness(rng),
            )
            break


def _drop_clashes(plant: _PlantBuilder, others: list[BerrySpec]) -> None:
    """Remove the plant's berries that would overlap a neighbouring plant's (and ties to them)."""
    gone = {b.id for b in plant.berries if _clashes(b.center_mm, b.diameter_mm, others)}
    if not gone:
        return
    kept = [b for b in plant.berries if b.id not in gone]
    plant.berries[:] = [
        b.model_copy(update={"tangled_with": tuple(t for t in b.tangled_with if t not in gone)})
        for b in kept
    ]


def generate_type_scene(growth: GrowthType | str, seed: int) -> Scene:
    """One image area (1200 mm of table) holding one cluster of the given growth type."""
    growth = GrowthType(growth)
    rng = np.random.default_rng([seed, ord(growth.value)])
    table = TableSpec()
    x = float(rng.uniform(*CLUSTER_X_RANGE_MM))
    main = _PlantBuilder(rng, table, "p1", x)
    targets = place_cluster(main, growth, x)
    _foliage(main, int(rng.integers(1, 4)))
    plants = [main]
    # Neighbouring plants with their own unripe berries, at least 150 mm away from the cluster.
    for k, other_x in enumerate((x - 380.0, x + 380.0), start=2):
        if table.x_start_mm + 60 < other_x < table.x_end_mm - 60:
            other = _PlantBuilder(rng, table, f"p{k}", other_x)
            _loose_berries(other, int(rng.integers(0, 3)), targets)
            _foliage(other, int(rng.integers(1, 3)))
            plants.append(other)
    return Scene(
        name=f"type-{growth.value}-seed-{seed}",
        growth_type=growth,
        seed=seed,
        sunlight=float(rng.uniform(0.0, 400.0)),
        table=table,
        plants=tuple(p.build() for p in plants),
    )


def generate_row(length_mm: float, seed: int, *, sunlight: float | None = None) -> Scene:
    """A row segment of ``length_mm`` with plants every 220-320 mm and a mix of growth types."""
    if length_mm < 300:
        raise ValueError("a row segment must be at least 300 mm long")
    rng = np.random.default_rng([seed, 0x524F57])
    table = TableSpec(x_start_mm=0.0, x_end_mm=length_mm)
    kinds = list(ROW_TYPE_MIX)
    weights = np.array([ROW_TYPE_MIX[k] for k in kinds])
    plants: list[PlantSpec] = []
    x = float(rng.uniform(100, 200))
    i = 1
    while x < length_mm - 100:
        plant = _PlantBuilder(rng, table, f"p{i}", x)
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        targets = [] if kind is None else place_cluster(plant, kind, x)
        _loose_berries(plant, int(rng.integers(0, 3)), targets)
        _foliage(plant, int(rng.integers(1, 4)))
        _drop_clashes(plant, [b for p in plants[-2:] for b in p.berries])
        plants.append(plant.build())
        x += float(rng.uniform(*PLANT_SPACING_MM))
        i += 1
    return Scene(
        name=f"row-{int(length_mm)}mm-seed-{seed}",
        growth_type=None,
        seed=seed,
        sunlight=float(rng.uniform(0.0, 400.0)) if sunlight is None else sunlight,
        table=table,
        plants=tuple(plants),
    )
