"""The simulated polytunnel: one world, the single source of truth for every emulator and the
renderer.

It holds the rows of table-top plants (a row is a sequence of scene segments laid end to end),
the pushing physics of each plant (``sim.physics``), the two grippers (their positions come from
whoever moves the arms: the CAN drive emulators or the direct simulated arms), each gripper's
punnet and its fill, the punnet station, and the base's offset along the current row.

Frames (docs/conventions.md): berries live in the *row frame* of their row (x along the row
from the first segment's start); grippers are given in the *arm frame*; with the base at offset
``s`` along the row, ``x_row = x_arm + s``.

Time: the world integrates at the fixed step ``PhysicsParams.dt_s``; ``advance_to(t)`` runs every
whole step up to ``t``. With a ``clock`` the world advances itself to ``clock.now()`` whenever a
sensor is read or an actuator acts, so emulators need not drive it. Gripper motion between two
``set_gripper`` calls is linear over the time advanced. A source callable
(``set_gripper_source``) is asked for the position at every step; a source that only knows where
the arm is *now* (it returns the same point for the middle and the end of an advance) is sampled
once per advance and the gripper moves linearly from the previous sample, so a move between two
syncs is swept, not jumped.

What happened at each cut is kept as a :class:`CutRecord` (which berries were in the mouth,
which were severed and why not, too-big berries riding on the rim, unripe berries swallowed,
tangles dragged, what was pushed) so records and the evaluation can classify failures into the
paper's Table 3 categories from mechanisms.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from harvestbot.config.models import RobotConfig
from harvestbot.core.clock import Clock
from harvestbot.core.errors import ConfigurationError, HarvestbotError
from harvestbot.core.geometry import Vec3
from harvestbot.core.ir_section import Distances3, MouthGeometry
from harvestbot.core.types import ArmId, BasePose, FailureCause
from harvestbot.sim.cutter import (
    CutParams,
    CutVerdict,
    calyx_position,
    cut_draw,
    judge_cut,
    peduncle_path,
)
from harvestbot.sim.gripper_sensors import (
    Capsule,
    SensorParams,
    berry_section,
    fill_distances,
    ir_clean_distances,
    ir_noisy,
    sunlight_reading,
)
from harvestbot.sim.physics import (
    BerryInit,
    Episode,
    GripperPose,
    LeafInit,
    PhysicsParams,
    PlantSlice,
    berry_volume_mm3,
)
from harvestbot.sim.render import Box
from harvestbot.sim.scene import BerrySpec, Scene

#: Width of the x buckets that find the plants near a gripper quickly.
_BUCKET_MM = 100.0
#: A gripper within this distance (each axis) of its station pick point can take or return a punnet.
STATION_REACH_MM = 50.0
#: Height of the fingers' box below the mouth (fingers, punnet and clamps) for the renderer.
GRIPPER_BODY_HEIGHT_MM = 150.0
#: Half-width of the y/z beam box of an arm behind its gripper, for the renderer.
ARM_BEAM_HALF_MM = 30.0


#: A cached IR view of one arm: (validity key, the noise-free distances of its three sensors).
_IrView = tuple[object, Distances3]


class WorldError(HarvestbotError):
    """A request the world cannot honour (unknown berry, arm or row)."""


@dataclass(frozen=True, slots=True)
class OccluderBox:
    """An axis-aligned box in the arm frame (mm) that hides what lies behind it from the camera."""

    min_mm: Vec3
    max_mm: Vec3
    label: str


@dataclass(frozen=True, slots=True)
class RenderInputs:
    """The live inputs of ``sim.render.render_frame`` for the segment in front of the camera.

    ``occluders`` are ``sim.render.Box`` objects (arm frame); pass them all as keyword arguments:
    ``render_frame(inputs.scene, camera, base_x_mm=inputs.base_x_mm, ...)``.
    """

    scene: Scene
    base_x_mm: float
    berry_positions: Mapping[str, Vec3]
    hidden: frozenset[str]
    occluders: tuple[Box, ...]


@dataclass(frozen=True, slots=True)
class BerryTruth:
    """What is really true of one berry now (row frame unless the name says arm)."""

    id: str
    scene_id: str
    row: int
    segment: int
    center_mm: Vec3
    center_arm_mm: Vec3
    scene_center_mm: Vec3
    diameter_mm: float
    length_mm: float
    ripeness: float
    ripe: bool
    target: bool
    tangled_with: tuple[str, ...]
    picked: bool
    swallowed_by: ArmId | None
    in_punnet: bool
    speed_mm_s: float
    displacement_mm: float
    lift_mm: float
    in_mouth_of: ArmId | None
    too_big: bool


@dataclass(frozen=True, slots=True)
class PeduncleCut:
    """The cut model's verdict on one peduncle in the mouth."""

    berry_id: str
    verdict: CutVerdict
    offset_mm: float | None


@dataclass(frozen=True, slots=True)
class CutRecord:
    """What happened when one gripper's cutter fired (and during the lift before it)."""

    time_s: float
    arm: ArmId
    gripper_row_mm: Vec3
    gripper_arm_mm: Vec3
    in_mouth: tuple[str, ...]
    peduncles: tuple[PeduncleCut, ...]
    severed: tuple[str, ...]
    ripe_swallowed: tuple[str, ...]
    unripe_swallowed: tuple[str, ...]
    too_big: tuple[str, ...]
    leaf_blocked: tuple[str, ...]
    sheltering_leaves: tuple[str, ...]
    tangles_dragged: tuple[tuple[str, str], ...]
    entered: tuple[str, ...]
    pushed_mm: Mapping[str, float]
    into_punnet: bool
    episode_started_s: float
    #: The fingers were open at the cut: a severed berry was not held and fell to the ground.
    fingers_open: bool = False


@dataclass(slots=True)
class Punnet:
    """One punnet: what it holds."""

    serial: int
    fill_g: float = 0.0
    berries: list[str] = field(default_factory=list)


@dataclass(slots=True)
class _Gripper:
    arm: ArmId
    position: Vec3
    target: Vec3
    source: Callable[[float], Vec3] | None = None
    sampled: bool | None = None
    fingers_open: bool = True
    clamps_open: bool = False
    punnet: Punnet | None = None
    episode: Episode = field(default_factory=Episode)


@dataclass(slots=True)
class _BerryEntry:
    world_id: str
    spec: BerrySpec
    row: int
    segment: int
    slice_index: int
    init: BerryInit
    mass_g: float
    tangled_with: tuple[str, ...]
    picked: bool = False
    swallowed_by: ArmId | None = None
    in_punnet: bool = False
    final_mm: tuple[float, float, float] | None = None


@dataclass(slots=True)
class _Row:
    segments: list[tuple[Scene, float]]  # (scene, row-frame offset of its x_start)
    plants: list[tuple[str, list[BerryInit], list[LeafInit], tuple[float, float, float]]]
    leaves: dict[str, tuple[int, tuple[float, float, float]]]
    crowns: dict[str, tuple[float, float, float]]
    length_mm: float
    # The physics of a row is built when it is first needed (a tunnel has many rows).
    slices: list[PlantSlice] = field(default_factory=list)
    buckets: dict[int, list[int]] = field(default_factory=dict)
    built: bool = False


class World:
    """The simulated polytunnel (see the module docstring)."""

    def __init__(
        self,
        rows: Sequence[Sequence[Scene]],
        *,
        config: RobotConfig | None = None,
        seed: int = 0,
        physics: PhysicsParams | None = None,
        sensors: SensorParams | None = None,
        cut: CutParams | None = None,
        clock: Clock | None = None,
    ) -> None:
        if not rows or any(not r for r in rows):
            raise ConfigurationError("a world needs at least one row with one scene segment")
        self.config = config or RobotConfig()
        mouth_r = self.config.gripper.mouth_diameter_mm / 2
        self.physics = physics or PhysicsParams(mouth_radius_mm=mouth_r)
        self.sensors = sensors or SensorParams()
        self.cut_params = cut or CutParams(mouth_radius_mm=mouth_r)
        self.seed = seed
        self.clock = clock
        g = self.config.gripper
        self.mouth = MouthGeometry(g.mouth_diameter_mm, g.ir_angles_deg, g.ir_range_mm)
        self._prefix = sum(len(r) for r in rows) > 1
        self._berries: dict[str, _BerryEntry] = {}
        self._rows = [self._build_row(i, list(r)) for i, r in enumerate(rows)]
        self.row_index = 0
        self.base_offset_mm = 0.0
        self.base_pose: BasePose | None = None
        self._steps = 0
        self._t0 = clock.now() if clock is not None else 0.0
        self._awake: set[int] = set(range(len(self._built(0).slices)))
        self._grippers: dict[ArmId, _Gripper] = {}
        for arm_cfg in self.config.arms:
            home = Vec3(arm_cfg.x.home_mm, arm_cfg.y.home_mm, arm_cfg.z.home_mm)
            self._grippers[arm_cfg.id] = _Gripper(arm_cfg.id, home, home)
        self._glist = list(self._grippers.values())
        self._poses = [GripperPose(g.arm, 0.0, 0.0, 0.0) for g in self._glist]
        self._episodes = {g.arm: g.episode for g in self._glist}
        self._interpolate: dict[ArmId, bool] = {}
        self.station_up = False
        self.station_empty = self.config.punnet_station.capacity_punnets
        self.station_full: list[Punnet] = []
        self.collected_punnets: list[Punnet] = []  # full punnets taken off at restocks
        self.dropped_punnets: list[Punnet] = []
        self._punnet_serial = 0
        self._cut_counts: dict[str, int] = {}
        self.cuts: list[CutRecord] = []
        self.ground: list[str] = []  # severed with no punnet under them
        self._rng_ir = {a: np.random.default_rng([seed, int(a), 1]) for a in self._grippers}
        self._rng_fill = {a: np.random.default_rng([seed, int(a), 2]) for a in self._grippers}
        self._rng_sun = {a: np.random.default_rng([seed, int(a), 3]) for a in self._grippers}
        self.slice_steps = 0
        self.physics_cpu_s = 0.0
        self._near_cache: dict[ArmId, tuple[object, list[PlantSlice]]] = {}
        # What the IR sensors see (sections, leaves) per arm, valid while the world neither
        # stepped nor lost a berry (the sensors are read several times per step).
        self._ir_cache: dict[ArmId, _IrView] = {}
        self._removals = 0

    @classmethod
    def from_scene(cls, scene: Scene, **kwargs: object) -> World:
        """A world of one row holding one scene (one image area or one row segment)."""
        return cls([[scene]], **kwargs)  # type: ignore[arg-type]

    # -- construction ---------------------------------------------------------------------------

    def _wid(self, row: int, seg: int, local: str) -> str:
        return f"r{row}s{seg}/{local}" if self._prefix else local

    def _build_row(self, row: int, scenes: list[Scene]) -> _Row:
        """Register a row's berries and leaves (the physics is built on first use)."""
        segments: list[tuple[Scene, float]] = []
        offset = 0.0
        plants: list[tuple[str, list[BerryInit], list[LeafInit], tuple[float, float, float]]] = []
        leaves: dict[str, tuple[int, tuple[float, float, float]]] = {}
        crowns: dict[str, tuple[float, float, float]] = {}
        for seg, scene in enumerate(scenes):
            segments.append((scene, offset))
            dx = offset - scene.table.x_start_mm
            for plant in scene.plants:
                pid = self._wid(row, seg, plant.id)
                crown = (plant.crown_mm[0] + dx, plant.crown_mm[1], plant.crown_mm[2])
                crowns[pid] = crown
                inits = []
                for b in plant.berries:
                    wid = self._wid(row, seg, b.id)
                    ties = tuple(self._wid(row, seg, t) for t in b.tangled_with)
                    ax, ay, az = b.peduncle.anchor_mm
                    init = BerryInit(
                        wid,
                        b,
                        b.center_mm[0] + dx,
                        b.center_mm[1],
                        b.center_mm[2],
                        (ax + dx, ay, az),
                        ties,
                    )
                    inits.append(init)
                    self._berries[wid] = _BerryEntry(
                        wid,
                        b,
                        row,
                        seg,
                        len(plants),
                        init,
                        self.physics.berry_density_g_mm3 * berry_volume_mm3(b),
                        ties,
                    )
                linits = []
                for leaf in plant.leaves:
                    lid = self._wid(row, seg, leaf.id)
                    c = (leaf.center_mm[0] + dx, leaf.center_mm[1], leaf.center_mm[2])
                    leaves[lid] = (len(plants), c)
                    linits.append(
                        LeafInit(
                            lid, *c, leaf.size_mm[0], leaf.size_mm[1], leaf.yaw_deg, leaf.pitch_deg
                        )
                    )
                plants.append((pid, inits, linits, crown))
            offset += scene.table.x_end_mm - scene.table.x_start_mm
        return _Row(segments, plants, leaves, crowns, offset)

    def harvested_before(self, berry_ids: set[str]) -> int:
        """Take off the plants the berries an earlier run of this farm picked (a resumed run
        after a crash: the records say what is gone); returns how many were taken."""
        taken = 0
        for bid in sorted(berry_ids & self._berries.keys()):
            e = self._berries[bid]
            if e.picked:
                continue
            r = self._rows[e.row]
            if r.built:
                r.slices[e.slice_index].remove_berry(bid)
                self._removals += 1
            else:
                inits = r.plants[e.slice_index][1]
                inits[:] = [i for i in inits if i.id != bid]
            e.picked = True
            taken += 1
        return taken

    def _built(self, row: int) -> _Row:
        """A row with its physics (built now if this is its first use)."""
        r = self._rows[row]
        if r.built:
            return r
        r.slices = [
            PlantSlice(pid, inits, linits, self.physics, crown_xy_mm=crown[:2])
            for pid, inits, linits, crown in r.plants
        ]
        reach = self.physics.reach_mm
        for i, sl in enumerate(r.slices):
            x0, _, x1, _ = sl.bbox
            for k in range(
                math.floor((x0 - reach) / _BUCKET_MM), math.floor((x1 + reach) / _BUCKET_MM) + 1
            ):
                r.buckets.setdefault(k, []).append(i)
        r.built = True
        return r

    # -- base -------------------------------------------------------------------------------------

    @property
    def rows(self) -> int:
        """How many rows the world holds."""
        return len(self._rows)

    def row_length_mm(self, row: int | None = None) -> float:
        """Length of a row (all its segments)."""
        return self._row(self.row_index if row is None else row).length_mm

    def set_base(self, offset_mm: float, row: int | None = None) -> None:
        """Put the base at ``offset_mm`` along ``row`` (the current row when None)."""
        self.sync()
        if row is not None and row != self.row_index:
            self._row(row)
            self.row_index = row
            self._awake = set(range(len(self._built(row).slices)))
        self.base_offset_mm = float(offset_mm)

    def set_base_pose(self, pose: BasePose) -> None:
        """Record the base's pose in the world frame (kept for the console and records)."""
        self.base_pose = pose

    def _row(self, row: int) -> _Row:
        if not 0 <= row < len(self._rows):
            raise WorldError(f"world: no row {row} (it has {len(self._rows)})")
        return self._rows[row]

    def arm_to_row(self, p: Vec3) -> Vec3:
        """A point in the arm frame expressed in the current row's frame."""
        return Vec3(p.x + self.base_offset_mm, p.y, p.z)

    def row_to_arm(self, p: Vec3) -> Vec3:
        """A point in the current row's frame expressed in the arm frame."""
        return Vec3(p.x - self.base_offset_mm, p.y, p.z)

    # -- grippers ---------------------------------------------------------------------------------

    def _gripper(self, arm: ArmId) -> _Gripper:
        g = self._grippers.get(ArmId(arm))
        if g is None:
            raise WorldError(f"world: no {ArmId(arm).label} configured")
        return g

    def set_gripper(
        self,
        arm: ArmId,
        position: Vec3,
        *,
        fingers_open: bool | None = None,
        t_s: float | None = None,
    ) -> None:
        """Where the arm's mouth is (arm frame). With ``t_s`` the world first advances to it.

        The gripper moves linearly from where it is to ``position`` over the next advance.
        """
        if t_s is not None:
            self.advance_to(t_s)
        else:
            self.sync()
        g = self._gripper(arm)
        g.target = position
        if fingers_open is not None:
            g.fingers_open = fingers_open

    def set_gripper_source(
        self,
        arm: ArmId,
        source: Callable[[float], Vec3] | None,
        *,
        sampled: bool | None = None,
    ) -> None:
        """A callable giving the mouth's position (arm frame) at a time; None to stop using it.

        ``sampled``: True when the callable ignores its argument and reports where the arm is now
        (then it is read once per advance and interpolated), False when it honours the time (read
        at every step), None to tell per advance (see the module docstring).
        """
        self.sync()
        g = self._gripper(arm)
        g.source = source
        g.sampled = sampled

    def gripper_position(self, arm: ArmId) -> Vec3:
        """The mouth's position (arm frame) at the world's time."""
        return self._gripper(arm).position

    def fingers_open(self, arm: ArmId) -> bool:
        """Whether the arm's fingers are open."""
        return self._gripper(arm).fingers_open

    def gripper_world(self, arm: ArmId) -> WorldGripper:
        """The GripperWorld of one arm (for the firmware emulator or the direct gripper)."""
        self._gripper(arm)
        return WorldGripper(self, ArmId(arm))

    # -- time -------------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """The world's time (a whole number of steps from its start)."""
        return self._t0 + self._steps * self.physics.dt_s

    def sync(self) -> None:
        """Advance to the clock's time, if the world has a clock."""
        if self.clock is not None:
            self.advance_to(self.clock.now())

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` (whole fixed steps)."""
        self.advance_to(self.time_s + dt_s)

    def advance_to(self, t_s: float) -> None:
        """Run every fixed physics step that ends at or before ``t_s``."""
        dt = self.physics.dt_s
        n = math.floor((t_s - self._t0) / dt + 1e-9) - self._steps
        if n <= 0:
            return
        cpu0 = time.process_time()
        t_start = self.time_s
        t_end = t_start + n * dt
        row = self._rows[self.row_index]
        slices, buckets = row.slices, row.buckets
        grippers = self._glist
        poses = self._poses
        episodes = self._episodes
        coarse = self.physics.coarse_factor
        offset = self.base_offset_mm
        awake = self._awake
        for g, pose in zip(grippers, poses, strict=True):
            pose.fingers_open = g.fingers_open
            episodes[g.arm] = g.episode
            if g.source is not None:
                end = g.source(t_end)
                sampled = g.sampled
                if sampled is None:  # a source of "now" gives one point for any time asked
                    sampled = n > 1 and g.source(t_start + dt * (n // 2)) == end
                g.target = end
                self._interpolate[g.arm] = sampled
        # How each gripper moves during this advance (decided once): asked of its source at every
        # step, standing still, or linear from where it was to its target.
        plans: list[tuple[Callable[[float], Vec3] | None, Vec3 | None]] = []
        for g in grippers:
            if g.source is not None and not self._interpolate.get(g.arm, False):
                plans.append((g.source, None))
            else:
                plans.append((None, g.target if g.position is g.target else None))
        span = t_end - t_start
        for _ in range(n):
            t_k = self._t0 + (self._steps + 1) * dt
            near: dict[int, list[GripperPose]] = {}
            for g, pose, (source, still) in zip(grippers, poses, plans, strict=True):
                if still is not None:
                    x, y, z = still.x, still.y, still.z
                elif source is not None:
                    p = source(t_k)
                    x, y, z = p.x, p.y, p.z
                elif t_k >= t_end:
                    p = g.target
                    x, y, z = p.x, p.y, p.z
                else:
                    a, b = g.position, g.target
                    f = (t_k - t_start) / span
                    x, y, z = a.x + (b.x - a.x) * f, a.y + (b.y - a.y) * f, a.z + (b.z - a.z) * f
                pose.x_mm = x = x + offset
                pose.y_mm = y
                pose.z_mm = z
                for si in buckets.get(math.floor(x / _BUCKET_MM), ()):
                    # PlantSlice.in_reach, inline (it runs for every gripper at every step).
                    x0, y0, x1, y1, zl = slices[si].reach_box
                    if x0 < x < x1 and y0 < y < y1 and z > zl:
                        near.setdefault(si, []).append(pose)
            if near or awake:
                for si in sorted(near.keys() | awake):
                    sl = slices[si]
                    close = near.get(si)
                    if close is not None:
                        if not sl.awake:
                            sl.wake(disturbed=False)
                        awake.add(si)
                        sl.step(dt, poses, episodes, close)
                        self.slice_steps += 1
                    elif self._steps % coarse == 0:
                        sl.step(dt * coarse, poses, episodes, ())
                        self.slice_steps += 1
                    if not sl.awake:
                        awake.discard(si)
            self._steps += 1
        # Where the advance leaves each gripper: its plan's source asked once more at t_end (a
        # source reading an emulator's "now" need not repeat its last step's answer), or its target.
        for g, (source, _) in zip(grippers, plans, strict=True):
            g.position = source(t_end) if source is not None else g.target
        self.physics_cpu_s += time.process_time() - cpu0

    # -- ground truth ------------------------------------------------------------------------------

    def berry_ids(self, row: int | None = None) -> list[str]:
        """World ids of every berry (of one row, or of all rows), in scene order."""
        return [e.world_id for e in self._berries.values() if row is None or e.row == row]

    def target_ids(self, row: int | None = None) -> list[str]:
        """World ids of the scenes' targets (marked, or every ripe berry when none is marked)."""
        out: list[str] = []
        for r, row_obj in enumerate(self._rows):
            if row is not None and r != row:
                continue
            for seg, (scene, _) in enumerate(row_obj.segments):
                out += [self._wid(r, seg, b.id) for b in scene.targets()]
        return out

    def _entry(self, berry_id: str) -> _BerryEntry:
        e = self._berries.get(berry_id)
        if e is None:
            raise WorldError(f"world: no berry {berry_id!r}")
        return e

    def _slice_of(self, e: _BerryEntry) -> PlantSlice:
        return self._built(e.row).slices[e.slice_index]

    def berry_center_mm(self, berry_id: str) -> Vec3:
        """Current centre of a berry in its row's frame (where it was when it was picked)."""
        e = self._entry(berry_id)
        sl = self._slice_of(e)
        if sl.has_berry(berry_id):
            return Vec3(*sl.berry_xyz(berry_id))
        assert e.final_mm is not None
        return Vec3(*e.final_mm)

    def ground_truth_berry(self, berry_id: str) -> BerryTruth:
        """Everything true of one berry now."""
        self.sync()
        e = self._entry(berry_id)
        sl = self._slice_of(e)
        hanging = sl.has_berry(berry_id)
        c = self.berry_center_mm(berry_id)
        speed = math.hypot(*sl.berry_velocity(berry_id)) if hanging else 0.0
        lift, _, in_mouth, _ = sl.berry_state(berry_id) if hanging else (0.0, 0.0, None, None)
        s = e.spec
        scene_c = Vec3(e.init.x_mm, e.init.y_mm, e.init.z_mm)
        offset = self.base_offset_mm if e.row == self.row_index else 0.0
        return BerryTruth(
            id=berry_id,
            scene_id=s.id,
            row=e.row,
            segment=e.segment,
            center_mm=c,
            center_arm_mm=Vec3(c.x - offset, c.y, c.z),
            scene_center_mm=scene_c,
            diameter_mm=s.diameter_mm,
            length_mm=s.length_mm,
            ripeness=s.ripeness,
            ripe=s.ripe,
            target=s.target,
            tangled_with=e.tangled_with,
            picked=e.picked,
            swallowed_by=e.swallowed_by,
            in_punnet=e.in_punnet,
            speed_mm_s=speed,
            displacement_mm=c.distance_to(scene_c),
            lift_mm=lift,
            in_mouth_of=in_mouth,
            too_big=s.diameter_mm > 2 * self.physics.mouth_radius_mm,
        )

    def leaf_pose(self, leaf_id: str, row: int | None = None) -> tuple[Vec3, float]:
        """A leaf's current centre (row frame, its scene height) and yaw in radians."""
        self.sync()
        r = self._built(self.row_index if row is None else row)
        if leaf_id not in r.leaves:
            raise WorldError(f"world: no leaf {leaf_id!r} in row {self.row_index}")
        si, c = r.leaves[leaf_id]
        x, y, yaw, _ = r.slices[si].leaf_pose(leaf_id)
        return Vec3(x, y, c[2]), yaw

    def snapshot_positions(self, row: int | None = None) -> dict[str, Vec3]:
        """Current centres (row frame) of every berry still hanging in a row (default current)."""
        self.sync()
        r = self.row_index if row is None else row
        out: dict[str, Vec3] = {}
        for e in self._berries.values():
            if e.row == r and not e.picked:
                out[e.world_id] = Vec3(*self._slice_of(e).berry_xyz(e.world_id))
        return out

    def nearest_berry(
        self, point_arm: Vec3, *, max_distance_mm: float = 40.0, ripe_only: bool = False
    ) -> str | None:
        """The hanging berry of the current row closest to a point in the arm frame."""
        p = self.arm_to_row(point_arm)
        best, best_d = None, max_distance_mm
        for bid, c in self.snapshot_positions().items():
            if ripe_only and not self._berries[bid].spec.ripe:
                continue
            d = c.distance_to(p)
            if d <= best_d:
                best, best_d = bid, d
        return best

    # -- the renderer -----------------------------------------------------------------------------

    def render_inputs(self) -> RenderInputs:
        """Scene, base offset, live berry positions, hidden berries and occluders for the frame.

        The segment is the one in front of the camera (the camera's x in the arm frame plus the
        base offset); positions and ids are that scene's own.
        """
        self.sync()
        row = self._rows[self.row_index]
        cam_x = self.config.camera.extrinsic.translation_mm[0] + self.base_offset_mm
        seg = 0
        for i, (_scene, off) in enumerate(row.segments):
            if cam_x >= off:
                seg = i
        scene, off = row.segments[seg]
        dx = off - scene.table.x_start_mm
        positions: dict[str, Vec3] = {}
        hidden: set[str] = set()
        for b in scene.berries():
            wid = self._wid(self.row_index, seg, b.id)
            e = self._berries[wid]
            if e.picked:
                hidden.add(b.id)
                continue
            x, y, z = self._slice_of(e).berry_xyz(wid)
            positions[b.id] = Vec3(x - dx, y, z)
        return RenderInputs(
            scene=scene,
            base_x_mm=self.base_offset_mm - dx,
            berry_positions=positions,
            hidden=frozenset(hidden),
            occluders=tuple(_render_box(b) for b in self.occluders()),
        )

    def occluders(self) -> tuple[OccluderBox, ...]:
        """Each arm's gripper (fingers and punnet) and the beam behind it, in the arm frame."""
        out: list[OccluderBox] = []
        r = self.physics.outer_radius_mm
        for g in self._grippers.values():
            p = g.position
            out.append(
                OccluderBox(
                    Vec3(p.x - r, p.y - r, p.z - GRIPPER_BODY_HEIGHT_MM),
                    Vec3(p.x + r, p.y + r, p.z),
                    f"{g.arm.label}-gripper",
                )
            )
            h = ARM_BEAM_HALF_MM
            out.append(
                OccluderBox(
                    Vec3(p.x - h, -200.0, p.z - GRIPPER_BODY_HEIGHT_MM - 2 * h),
                    Vec3(p.x + h, p.y - r, p.z - GRIPPER_BODY_HEIGHT_MM),
                    f"{g.arm.label}-beam",
                )
            )
        return tuple(out)

    # -- sensing ----------------------------------------------------------------------------------

    def _near_slices(self, arm: ArmId) -> list[PlantSlice]:
        key = (self._steps, self.row_index, self.base_offset_mm, arm)
        cached = self._near_cache.get(arm)
        if cached is not None and cached[0] == key:
            return cached[1]
        row = self._rows[self.row_index]
        p = self.arm_to_row(self._gripper(arm).position)
        pose = GripperPose(arm, p.x, p.y, p.z)
        out = [
            row.slices[i]
            for i in row.buckets.get(math.floor(p.x / _BUCKET_MM), ())
            if row.slices[i].in_reach((pose,))
        ]
        self._near_cache[arm] = (key, out)
        return out

    def mouth_sections(self, arm: ArmId) -> list[tuple[str, float, float, float]]:
        """(berry, x, y, radius) of every berry section in the cutter plane over the mouth, in
        the gripper frame (mm)."""
        g = self._gripper(arm)
        p = self.arm_to_row(g.position)
        reach = self.mouth.radius_mm + 60.0  # no section lies farther than its fruit's radius
        out = []
        for sl in self._near_slices(arm):
            for bid, c in sl.berries_near(p.x, p.y, reach):
                spec = self._berries[bid].spec
                sec = berry_section(spec, c, p.z)
                if sec is None:
                    continue
                x, y, r = sec[0] - p.x, sec[1] - p.y, sec[2]
                if math.hypot(x, y) < self.mouth.radius_mm + r:
                    out.append((bid, x, y, r))
        return out

    def _mouth_leaves(self, arm: ArmId) -> list[Capsule]:
        p = self.arm_to_row(self._gripper(arm).position)
        out = []
        for sl in self._near_slices(arm):
            lid = sl.sheltering_leaf(arm)
            if lid is None:
                continue
            x, y, ang, half = sl.leaf_pose(lid)
            c, s = math.cos(ang), math.sin(ang)
            out.append(
                Capsule(
                    x - half * c - p.x,
                    y - half * s - p.y,
                    x + half * c - p.x,
                    y + half * s - p.y,
                    1.0,
                )
            )
        return out

    def ir_distances_mm(self, arm: ArmId, *, noise: bool = True) -> Distances3:
        """The three internal IR sensors of an arm's gripper."""
        self.sync()
        key = (self._steps, self._removals, self.row_index, self.base_offset_mm, arm)
        cached = self._ir_cache.get(arm)
        if cached is not None and cached[0] == key:
            clean = cached[1]
        else:
            sections = [(x, y, r) for _, x, y, r in self.mouth_sections(arm)]
            clean = ir_clean_distances(
                sections, self._mouth_leaves(arm), self.mouth, self.sensors.ir_min_radius_mm
            )
            self._ir_cache[arm] = (key, clean)
        return ir_noisy(
            clean,
            self.mouth,
            self._rng_ir[ArmId(arm)],
            self.sensors.ir_noise_mm if noise else 0.0,
        )

    def sunlight(self, arm: ArmId) -> float:
        """The ambient IR reading at an arm's gripper: its segment's light with sensor noise."""
        self.sync()
        row = self._rows[self.row_index]
        x = self.arm_to_row(self._gripper(arm).position).x
        level = row.segments[0][0].sunlight
        for scene, off in row.segments:
            if x >= off:
                level = scene.sunlight
        return sunlight_reading(level, self._rng_sun[ArmId(arm)], self.sensors)

    def punnet(self, arm: ArmId) -> Punnet | None:
        """The punnet an arm holds, if any."""
        return self._gripper(arm).punnet

    def fill_distances_mm(self, arm: ArmId) -> tuple[float, float]:
        """The two berry-amount sensors of an arm's gripper."""
        self.sync()
        g = self._gripper(arm)
        cfg = self.config.gripper
        return fill_distances(
            g.punnet.fill_g if g.punnet else 0.0,
            attached=g.punnet is not None,
            empty_mm=cfg.fill_empty_mm,
            full_mm=cfg.fill_full_mm,
            capacity_g=cfg.punnet_capacity_g,
            rng=self._rng_fill[ArmId(arm)],
            noise_mm=self.sensors.fill_noise_mm,
        )

    # -- actuators --------------------------------------------------------------------------------

    def on_fingers(self, arm: ArmId, open_: bool) -> None:
        """The fingers finished opening or closing."""
        self.sync()
        self._gripper(arm).fingers_open = open_

    def restock_station(self) -> None:
        """A farm hand took the full punnets off the station and loaded it with empty ones."""
        self.sync()
        self.collected_punnets.extend(self.station_full)
        self.station_full = []
        self.station_empty = self.config.punnet_station.capacity_punnets

    def set_station_up(self, up: bool) -> None:
        """The punnet station reached its upper (True) or lower (False) position."""
        self.sync()
        self.station_up = up

    def station_pick_point(self, arm: ArmId) -> Vec3:
        """Where (arm frame) an arm's gripper takes and returns punnets: its park position on the
        rail, retracted (y 0) and low (z 0), with the station lifted to it."""
        cfg = self.config.arm(ArmId(arm))
        return Vec3(cfg.park_x_mm, 0.0, 0.0)

    def _at_station(self, arm: ArmId) -> bool:
        p = self._gripper(arm).position
        s = self.station_pick_point(arm)
        return self.station_up and all(
            abs(a - b) <= STATION_REACH_MM for a, b in zip(p.as_tuple(), s.as_tuple(), strict=True)
        )

    def on_clamps(self, arm: ArmId, open_: bool) -> None:
        """The clamps finished opening (release the punnet) or closing (take one at the station)."""
        self.sync()
        g = self._gripper(arm)
        g.clamps_open = open_
        if open_ and g.punnet is not None:
            if self._at_station(arm):
                self.station_full.append(g.punnet)
            else:
                self.dropped_punnets.append(g.punnet)
            g.punnet = None
        elif not open_ and g.punnet is None and self._at_station(arm) and self.station_empty > 0:
            self.station_empty -= 1
            self._punnet_serial += 1
            g.punnet = Punnet(self._punnet_serial)

    def give_punnet(self, arm: ArmId) -> Punnet:
        """Put an empty punnet on a gripper directly (tests and runs that skip the station)."""
        g = self._gripper(arm)
        self._punnet_serial += 1
        g.punnet = Punnet(self._punnet_serial)
        g.clamps_open = False
        return g.punnet

    def episode(self, arm: ArmId) -> Episode:
        """What the arm's gripper has done to the plants since its last cut (live object)."""
        self.sync()
        return self._gripper(arm).episode

    def reset_episode(self, arm: ArmId) -> None:
        """Start a new episode (an attempt begins)."""
        self.sync()
        self._gripper(arm).episode = Episode(started_s=self.time_s)

    def on_cut(self, arm: ArmId) -> CutRecord:
        """Fire the arm's cutter: judge every peduncle in the mouth, drop what is severed into
        the punnet (or on the ground), record what happened and start a new episode."""
        self.sync()
        g = self._gripper(arm)
        arm = ArmId(arm)
        p = self.arm_to_row(g.position)
        row = self._rows[self.row_index]
        verdicts: list[PeduncleCut] = []
        severed: list[tuple[PlantSlice, str]] = []
        in_mouth: list[str] = []
        for sl in self._near_slices(arm):
            for bid in sl.berries_in_mouth(arm):
                in_mouth.append(bid)
                e = self._berries[bid]
                path = peduncle_path(
                    calyx_position(e.spec, sl.berry_xyz(bid)),
                    e.init.anchor_mm,
                    self._tie_points(row, e),
                )
                k = self._cut_counts.get(bid, 0)
                self._cut_counts[bid] = k + 1
                verdict, off = judge_cut(
                    path, (p.x, p.y), p.z, cut_draw(self.seed, bid, k), self.cut_params
                )
                verdicts.append(PeduncleCut(bid, verdict, off))
                if verdict is CutVerdict.SEVERED:
                    severed.append((sl, bid))
        held = not g.fingers_open  # open fingers hold nothing: the cut berry falls past them
        for sl, bid in severed:
            e = self._berries[bid]
            e.final_mm = sl.berry_xyz(bid)
            sl.remove_berry(bid)
            self._removals += 1
            e.picked = True  # off the plant (in the punnet or on the ground)
            e.swallowed_by = arm
            if g.punnet is not None and held:
                e.in_punnet = True
                g.punnet.fill_g += e.mass_g
                g.punnet.berries.append(bid)
            else:
                self.ground.append(bid)
            si = e.slice_index
            self._awake.add(si)
        ep = g.episode
        cut_ids = tuple(b for _, b in severed)
        record = CutRecord(
            time_s=self.time_s,
            arm=arm,
            gripper_row_mm=p,
            gripper_arm_mm=g.position,
            in_mouth=tuple(in_mouth),
            peduncles=tuple(verdicts),
            severed=cut_ids,
            ripe_swallowed=tuple(b for b in cut_ids if self._berries[b].spec.ripe),
            unripe_swallowed=tuple(b for b in cut_ids if not self._berries[b].spec.ripe),
            too_big=tuple(sorted(ep.too_big)),
            leaf_blocked=tuple(sorted(ep.leaf_blocked)),
            sheltering_leaves=tuple(sorted(ep.sheltering_leaves)),
            tangles_dragged=tuple(sorted(ep.ties_taut)),
            entered=tuple(sorted(ep.entered)),
            pushed_mm=dict(sorted(ep.pushed_mm.items())),
            into_punnet=g.punnet is not None and held,
            episode_started_s=ep.started_s,
            fingers_open=not held,
        )
        self.cuts.append(record)
        g.episode = Episode(started_s=self.time_s)
        return record

    def _tie_points(self, row: _Row, e: _BerryEntry) -> list[tuple[float, float, float]]:
        """Where a tangled peduncle is held: the tied berry's calyx, a leaf or the plant's stem."""
        out = []
        for t in e.tangled_with:
            other = self._berries.get(t)
            if other is not None:
                if other.picked:
                    continue
                sl = self._slice_of(other)
                out.append(calyx_position(other.spec, sl.berry_xyz(t)))
            elif t in row.leaves:
                si, c = row.leaves[t]
                x, y, _, _ = row.slices[si].leaf_pose(t)
                out.append((x, y, c[2]))
            elif t in row.crowns:
                out.append(row.crowns[t])
        return out

    # -- what the mechanisms say ------------------------------------------------------------------

    def mechanism_causes(self, record: CutRecord, target_id: str) -> tuple[FailureCause, ...]:
        """The Table 3 categories the world's mechanisms show for one cut aimed at a target.

        Empty when the target was severed alone. Categories that need the controller's or the
        vision's knowledge (not detected, not segmented, unreachable, swinging: compare
        :meth:`displacement_since` with the perception snapshot) are not decided here.
        """
        causes: list[FailureCause] = []
        if target_id in record.too_big:
            causes.append(FailureCause.TOO_BIG)
        if any(a == target_id or b == target_id for a, b in record.tangles_dragged):
            causes.append(FailureCause.TANGLED)
        if record.unripe_swallowed:
            causes.append(FailureCause.UNRIPE_SWALLOWED)
        if target_id in record.severed:
            return tuple(causes)
        verdict = next((p.verdict for p in record.peduncles if p.berry_id == target_id), None)
        if verdict is not None and not causes:
            causes.append(FailureCause.NOT_CUT)
        if target_id not in record.entered and not causes:
            causes.append(FailureCause.LOCALISATION)  # the mouth never got round the target
        return tuple(causes)

    def displacement_since(self, snapshot: Mapping[str, Vec3], berry_id: str) -> float:
        """How far a berry is now (mm) from where a :meth:`snapshot_positions` saw it."""
        return self.berry_center_mm(berry_id).distance_to(snapshot[berry_id])

    # -- accounting -------------------------------------------------------------------------------

    def stats(self) -> dict[str, float]:
        """Steps taken, slice steps, simulated seconds and CPU seconds spent in physics."""
        return {
            "steps": float(self._steps),
            "slice_steps": float(self.slice_steps),
            "simulated_s": self._steps * self.physics.dt_s,
            "physics_cpu_s": self.physics_cpu_s,
        }


def _render_box(box: OccluderBox) -> Box:
    """The renderer's Box for one occluder."""
    return Box(box.min_mm, box.max_mm)


class WorldGripper:
    """One arm's view of the world: the ``GripperWorld`` of ``sim.gripper_world``."""

    def __init__(self, world: World, arm: ArmId) -> None:
        self.world = world
        self.arm = arm
        self.last_cut: CutRecord | None = None

    def sunlight(self) -> float:
        """Ambient IR at this gripper (emitters off)."""
        return self.world.sunlight(self.arm)

    def ir_distances_mm(self) -> Distances3:
        """The three internal IR sensors."""
        return self.world.ir_distances_mm(self.arm)

    def punnet_attached(self) -> bool:
        """True while a punnet is held."""
        self.world.sync()
        return self.world.punnet(self.arm) is not None

    def fill_distances_mm(self) -> tuple[float, float]:
        """The two berry-amount sensors."""
        return self.world.fill_distances_mm(self.arm)

    def on_fingers(self, open_: bool) -> None:
        """The fingers finished moving."""
        self.world.on_fingers(self.arm, open_)

    def on_clamps(self, open_: bool) -> None:
        """The clamps finished moving."""
        self.world.on_clamps(self.arm, open_)

    def on_cut(self) -> bool:
        """The cutter closed: True when a peduncle was severed and its berry dropped."""
        self.last_cut = self.world.on_cut(self.arm)
        return bool(self.last_cut.severed)
