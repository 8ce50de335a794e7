"""Pushing physics: pymunk in the horizontal slice through the plant at the gripper's height.

The model (docs/simulation.md, every number in :class:`PhysicsParams` with its source):

- Each plant is one pymunk ``Space`` (a *slice*): plants stand 220-380 mm apart, so berries of
  different plants never touch, and a slice with no gripper in reach and nothing moving is not
  stepped at all.
- A berry is a body in the horizontal plane held to its free-hanging point by a damped spring
  of the pendulum stiffness ``k = m g / L`` (``L`` = peduncle + calyx-to-centre), damping ratio
  ``swing_damping_ratio``. Two springs anchored far away along x and y make the spring isotropic
  and damp both directions. Lifting it sideways by ``d`` raises it by ``L - sqrt(L^2 - d^2)``.
- The berry's *footprint* in the slice is its widest section below the gripper's rim (the slice
  moves with the gripper): nothing while the rim is below the tip, the section at the rim while
  the rim climbs the lower part, the full radius above the centre (``berry_radius_at``).
- The gripper is a kinematic body driven by velocity: a ring of segments whose inner wall is the
  45 mm mouth and whose outer wall pushes what is outside; a disc fills the mouth while the
  fingers are closed. A footprint that grows over the rim is pushed in if its centre is inside
  the mouth, out if it is outside: a berry outside the mouth meets a second set of capsules
  centred on the mouth's edge (the fingertips are thin, their outer faces deflect what they meet),
  so the boundary is the mouth's edge and not the middle of the finger wall.
- A berry whose section at the rim would be wider than the mouth while its centre is over the
  mouth cannot enter: it rides on the rim (it is lifted with the gripper) and is recorded as too
  big. A leaf lying across the mouth when the rim reaches it (flatter than the friction angle)
  shelters the mouth: berries above it ride on it until it has bent ``leaf_max_lift_mm``.
- Berries touch each other through per-pair minimum-distance constraints (pymunk ``SlideJoint``
  with a large max) at the contact distance of their 3D shapes; touching pairs lean on each other
  with ``preload_mm``, so picking one moves the other and sets it swinging (Table 3, B(3)).
- A tangled peduncle is a rope (``SlideJoint`` with min 0) between the berry and what it is
  tangled with: pushing one drags the other (Table 3, C(3)).
- Leaves are capsules on damped springs (position and angle) that only the gripper touches.

Fixed time step ``dt_s``; a slice with no gripper in reach advances in fixed steps of
``coarse_factor * dt_s``; a settled slice is frozen. Everything is deterministic: the same inputs
give bit-identical results (pymunk single-threaded, BASELINE solver).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import pymunk

from harvestbot.core.types import ArmId
from harvestbot.sim.scene import BerrySpec, berry_radius_at

#: Anchor distance of the two axis springs: far enough that the spring acts along one axis only.
_FAR_MM = 1.0e5
#: Steps between two checks whether a slice has settled (cheaper than checking every step).
_SETTLE_CHECK_STEPS = 8
#: Farthest a berry is assumed to swing or be pushed from its free point (quick reject only).
_SWING_BOUND_MM = 150.0
#: Where a gripper's body waits in a plant's slice while the gripper is elsewhere (mm).
_PARK_MM = -1.0e4
#: SlideJoint max used as "no upper limit" for contact constraints.
_NO_LIMIT_MM = 1.0e6

_CAT_RING = 0b00001
_CAT_DISC = 0b00010
_CAT_BERRY = 0b00100
_CAT_HELD = 0b01000
_CAT_LEAF = 0b10000
_CAT_OUT = 0b100000
_CAT_WALL = 0b1000000
_NONE = pymunk.ShapeFilter(categories=_CAT_BERRY, mask=0)
_FREE = pymunk.ShapeFilter(categories=_CAT_BERRY, mask=_CAT_RING | _CAT_DISC)
_HELD = pymunk.ShapeFilter(categories=_CAT_HELD, mask=_CAT_RING)
_OUTSIDE = pymunk.ShapeFilter(categories=_CAT_OUT, mask=_CAT_WALL)
_LEAF_ON = pymunk.ShapeFilter(categories=_CAT_LEAF, mask=_CAT_RING | _CAT_DISC)
_LEAF_OFF = pymunk.ShapeFilter(categories=_CAT_LEAF, mask=0)
_RING = pymunk.ShapeFilter(categories=_CAT_RING, mask=_CAT_BERRY | _CAT_HELD | _CAT_LEAF)
_DISC_ON = pymunk.ShapeFilter(categories=_CAT_DISC, mask=_CAT_BERRY | _CAT_LEAF)
_DISC_OFF = pymunk.ShapeFilter(categories=_CAT_DISC, mask=0)
_WALL = pymunk.ShapeFilter(categories=_CAT_WALL, mask=_CAT_OUT)


@dataclass(frozen=True, slots=True)
class PhysicsParams:
    """Every physical parameter of the pushing physics; sources in docs/simulation.md."""

    dt_s: float = 0.010
    coarse_factor: int = 2
    gravity_mm_s2: float = 9810.0
    berry_density_g_mm3: float = 0.95e-3
    swing_damping_ratio: float = 0.05
    preload_mm: float = 3.0
    touch_gap_mm: float = 3.0
    tie_slack_mm: float = 3.0
    tie_max_force: float = 1.0e6
    mouth_radius_mm: float = 22.5
    finger_wall_mm: float = 12.0
    ring_segments: int = 24
    friction: float = 0.5
    leaf_mass_g: float = 2.0
    leaf_stiffness_g_s2: float = 2500.0
    leaf_bend_stiffness: float = 7.0e6
    leaf_damping_ratio: float = 0.3
    leaf_core_fraction: float = 0.25
    leaf_max_lift_mm: float = 25.0
    reach_mm: float = 110.0
    settle_speed_mm_s: float = 1.0
    settle_time_s: float = 0.4
    teleport_speed_mm_s: float = 3000.0
    iterations: int = 15

    @property
    def ring_mid_radius_mm(self) -> float:
        """Radius of the ring's centre line (the segments' capsules span the finger wall)."""
        return self.mouth_radius_mm + self.finger_wall_mm / 2

    @property
    def outer_radius_mm(self) -> float:
        """Outer radius of the fingers (what pushes obstacles outside the mouth)."""
        return self.mouth_radius_mm + self.finger_wall_mm


@dataclass(frozen=True, slots=True)
class BerryInit:
    """A berry as the physics needs it, in the row frame (mm)."""

    id: str
    spec: BerrySpec
    x_mm: float
    y_mm: float
    z_mm: float
    anchor_mm: tuple[float, float, float]
    tangled_with: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class LeafInit:
    """A leaf in the row frame: centre, size (width, length) and yaw/pitch in degrees."""

    id: str
    x_mm: float
    y_mm: float
    z_mm: float
    width_mm: float
    length_mm: float
    yaw_deg: float
    pitch_deg: float


@dataclass(slots=True)
class GripperPose:
    """One gripper in the row frame during a step: mouth centre and whether the fingers are open."""

    arm: ArmId
    x_mm: float
    y_mm: float
    z_mm: float
    vx_mm_s: float = 0.0
    vy_mm_s: float = 0.0
    fingers_open: bool = True


@dataclass(slots=True)
class Episode:
    """What one gripper did to the plants since the episode began (its last cut or reset)."""

    started_s: float = 0.0
    entered: set[str] = field(default_factory=set)
    too_big: set[str] = field(default_factory=set)
    leaf_blocked: set[str] = field(default_factory=set)
    sheltering_leaves: set[str] = field(default_factory=set)
    ties_taut: set[tuple[str, str]] = field(default_factory=set)
    pushed_mm: dict[str, float] = field(default_factory=dict)


def berry_volume_mm3(spec: BerrySpec, samples: int = 48) -> float:
    """Volume of the conical-ellipsoid berry (integral of the section areas)."""
    up, down = spec.length_mm * 0.4, spec.length_mm * 0.6
    total = 0.0
    for lo, hi in ((-down, 0.0), (0.0, up)):
        h = (hi - lo) / samples
        for i in range(samples):
            r = berry_radius_at(spec, lo + (i + 0.5) * h)
            total += math.pi * r * r * h
    return total


def footprint_radius(spec: BerrySpec, dz_mm: float) -> float:
    """Widest section radius of the berry below a plane ``dz_mm`` above its centre."""
    if dz_mm >= 0.0:
        return spec.diameter_mm / 2
    return berry_radius_at(spec, dz_mm)


def block_height(spec: BerrySpec, radius_mm: float) -> float | None:
    """Height (relative to the centre, negative) where the lower section reaches ``radius_mm``.

    None when the berry is nowhere wider than ``radius_mm`` (it fits through the mouth).
    """
    if spec.diameter_mm / 2 <= radius_mm:
        return None
    lo, hi = -spec.length_mm * 0.6, 0.0  # radius grows monotonically from the tip to the centre
    for _ in range(40):
        mid = (lo + hi) / 2
        if berry_radius_at(spec, mid) > radius_mm:
            hi = mid
        else:
            lo = mid
    return lo


def contact_distance(a: BerrySpec, za: float, b: BerrySpec, zb: float) -> float:
    """Horizontal centre distance at which two berries touch (their widest common-height sum)."""
    top = min(za + a.length_mm * 0.4, zb + b.length_mm * 0.4)
    bottom = max(za - a.length_mm * 0.6, zb - b.length_mm * 0.6)
    if top <= bottom:
        return 0.0
    best = 0.0
    for i in range(33):
        z = bottom + (top - bottom) * i / 32
        best = max(best, berry_radius_at(a, z - za) + berry_radius_at(b, z - zb))
    return best


class _Berry:
    """Internal state of one berry body."""

    __slots__ = (
        "block_dz",
        "body",
        "constraints",
        "far_mm",
        "filter",
        "footprint_mm",
        "free_x",
        "free_y",
        "held_by",
        "idle",
        "in_mouth_of",
        "init",
        "length_mm",
        "length_sq",
        "lift_mm",
        "mass_g",
        "pos_epoch",
        "px",
        "py",
        "radius_mm",
        "reach_mm",
        "rise_cap_sq",
        "shape",
        "shape_radius",
        "spec",
        "tip_mm",
        "z_base",
        "z_tip_mm",
    )

    def __init__(self, init: BerryInit, params: PhysicsParams) -> None:
        self.init = init
        spec = init.spec
        self.spec = spec
        self.mass_g = params.berry_density_g_mm3 * berry_volume_mm3(spec)
        self.length_mm = spec.peduncle.length_mm + 0.4 * spec.length_mm
        self.length_sq = self.length_mm * self.length_mm
        self.rise_cap_sq = (0.95 * self.length_mm) ** 2
        self.radius_mm = spec.diameter_mm / 2
        self.tip_mm = 0.6 * spec.length_mm
        # Constants of the per-step footprint test (see PlantSlice._update_footprints).
        self.reach_mm = params.outer_radius_mm + 40.0 + self.radius_mm
        self.far_mm = self.reach_mm + _SWING_BOUND_MM
        self.block_dz = block_height(spec, params.mouth_radius_mm)
        self.body = pymunk.Body(self.mass_g, math.inf)
        self.body.position = (init.x_mm, init.y_mm)
        # The body's position as last read, valid while pos_epoch is its slice's epoch.
        self.px, self.py = init.x_mm, init.y_mm
        self.pos_epoch = -1
        self.shape_radius = 0.01
        self.shape = pymunk.Circle(self.body, self.shape_radius)
        self.shape.friction = params.friction
        self.shape.elasticity = 0.0
        self.shape.filter = _NONE
        self.filter = _NONE
        self.constraints: list[pymunk.Constraint] = []
        self.free_x = init.x_mm
        self.free_y = init.y_mm
        self.lift_mm = 0.0
        self.footprint_mm = 0.0
        self.held_by: ArmId | None = None
        # True while lift, footprint, held_by and filter are at rest (no gripper close).
        self.idle = True
        self.in_mouth_of: ArmId | None = None
        self.z_base = init.z_mm
        self.z_tip_mm = init.z_mm - self.tip_mm - 2.0

    def settle_base(self) -> None:
        """Fix the height offset once the free point is known (the scene height is the observed
        one, with the berry already displaced by any pre-load)."""
        self.z_base = self.init.z_mm - self.rise(self.init.x_mm, self.init.y_mm)
        self.z_tip_mm = self.z_base - self.tip_mm - 2.0

    def release(self) -> None:
        """No gripper close: no lift, no footprint, not held, and the shape touches nothing."""
        self.lift_mm = 0.0
        self.footprint_mm = 0.0
        self.held_by = None
        if self.filter is not _NONE:
            self.filter = _NONE
            self.shape.filter = _NONE
        self.idle = True

    def xy(self, epoch: int) -> tuple[float, float]:
        """The body's position, read from pymunk once per physics step (``epoch``)."""
        if self.pos_epoch != epoch:
            pos = self.body.position
            self.px, self.py = pos.x, pos.y
            self.pos_epoch = epoch
        return self.px, self.py

    def rise(self, x: float, y: float) -> float:
        """How much the pendulum rises when its centre is at (x, y)."""
        d2 = (x - self.free_x) ** 2 + (y - self.free_y) ** 2
        if self.rise_cap_sq < d2:
            d2 = self.rise_cap_sq
        return self.length_mm - math.sqrt(self.length_sq - d2)


class _Leaf:
    __slots__ = (
        "body",
        "can_shelter",
        "core_mm",
        "far_mm",
        "half_mm",
        "init",
        "on",
        "shape",
        "shelters",
        "slipped",
        "touch_mm",
        "z_low",
    )

    def __init__(self, init: LeafInit, params: PhysicsParams) -> None:
        self.init = init
        pitch = math.radians(init.pitch_deg)
        self.half_mm = init.length_mm / 2 * math.cos(pitch)
        self.core_mm = init.width_mm / 2 * params.leaf_core_fraction
        # Quick reject on the rest point, and the distance at which the fingers touch it.
        self.far_mm = self.half_mm + params.outer_radius_mm + _SWING_BOUND_MM
        self.touch_mm = params.outer_radius_mm + self.core_mm + 5.0
        self.z_low = init.z_mm - init.length_mm / 2 * abs(math.sin(pitch)) - 1.0
        m = params.leaf_mass_g
        moment = pymunk.moment_for_segment(m, (-self.half_mm, 0), (self.half_mm, 0), self.core_mm)
        self.body = pymunk.Body(m, moment)
        self.body.position = (init.x_mm, init.y_mm)
        self.body.angle = math.radians(init.yaw_deg)
        self.shape = pymunk.Segment(self.body, (-self.half_mm, 0), (self.half_mm, 0), self.core_mm)
        self.shape.friction = params.friction
        self.shape.filter = _LEAF_OFF
        self.on = False
        self.shelters: ArmId | None = None
        self.slipped: set[ArmId] = set()
        # A leaf inclined more than the friction angle slides off a rising rim at once.
        self.can_shelter = abs(pitch) < math.atan(params.friction)

    def set_on(self, on: bool) -> None:
        """Whether the leaf touches the fingers (its shape collides with them)."""
        if on != self.on:
            self.on = on
            self.shape.filter = _LEAF_ON if on else _LEAF_OFF

    def distance_to(self, x: float, y: float) -> float:
        """Horizontal distance from a point to the leaf's centre line."""
        px, py = self.body.position
        c, s = math.cos(self.body.angle), math.sin(self.body.angle)
        t = max(-self.half_mm, min(self.half_mm, (x - px) * c + (y - py) * s))
        return math.hypot(px + t * c - x, py + t * s - y)


class _GripperBody:
    __slots__ = ("body", "closed", "disc", "parked", "ring", "vx", "vy", "wall", "x", "y")

    def __init__(self, space: pymunk.Space, params: PhysicsParams) -> None:
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.x, self.y = _PARK_MM, _PARK_MM
        self.vx = self.vy = 0.0
        self.parked = True
        self.body.position = (self.x, self.y)
        n = params.ring_segments
        rm = params.ring_mid_radius_mm
        pts = [
            (rm * math.cos(2 * math.pi * i / n), rm * math.sin(2 * math.pi * i / n))
            for i in range(n)
        ]
        self.ring = [
            pymunk.Segment(self.body, pts[i], pts[(i + 1) % n], params.finger_wall_mm / 2)
            for i in range(n)
        ]
        # What is outside the mouth meets the fingers' outer surface: capsules centred on the
        # mouth's edge, so a berry whose centre is outside the mouth is always pushed outwards
        # (the fingertips are thin; their outer faces deflect what they meet, section 2.4).
        rim = params.mouth_radius_mm
        edge = [
            (rim * math.cos(2 * math.pi * i / n), rim * math.sin(2 * math.pi * i / n))
            for i in range(n)
        ]
        self.wall = [
            pymunk.Segment(self.body, edge[i], edge[(i + 1) % n], params.finger_wall_mm)
            for i in range(n)
        ]
        for seg in self.ring:
            seg.friction = params.friction
            seg.filter = _RING
        for seg in self.wall:
            seg.friction = params.friction
            seg.filter = _WALL
        self.disc = pymunk.Circle(self.body, params.mouth_radius_mm)
        self.disc.friction = params.friction
        self.disc.filter = _DISC_OFF
        self.closed = False
        space.add(self.body, *self.ring, *self.wall, self.disc)

    def park(self) -> None:
        """Out of the way (the gripper is far from this plant)."""
        self.body.velocity = (0.0, 0.0)
        self.vx = self.vy = 0.0
        self.x, self.y = _PARK_MM, _PARK_MM
        self.body.position = (self.x, self.y)
        self.parked = True


class PlantSlice:
    """The pymunk slice of one plant: its berries, leaves, pair contacts, ties and the grippers."""

    def __init__(
        self,
        plant_id: str,
        berries: Sequence[BerryInit],
        leaves: Sequence[LeafInit],
        params: PhysicsParams,
        *,
        crown_xy_mm: tuple[float, float] | None = None,
    ) -> None:
        self.plant_id = plant_id
        self.params = params
        self.space = pymunk.Space(threaded=False)
        self.space.iterations = params.iterations
        self.space.gravity = (0.0, 0.0)
        self.space.collision_slop = 0.05  # mm: pymunk's default 0.1 is meant for pixels
        self._berries: dict[str, _Berry] = {}
        self._leaves: dict[str, _Leaf] = {}
        self._grippers: dict[ArmId, _GripperBody] = {}
        self._ties: list[tuple[str, str, pymunk.SlideJoint]] = []
        self.awake = True
        self._quiet_s = 0.0
        self._resting = False
        self._since_check = 0
        self.time_s = 0.0
        # Counts the pymunk steps: a berry's cached position is valid while its epoch is this.
        self._epoch = 0
        # True while no gripper has been in reach since every berry and leaf was released.
        self._released = True
        for init in berries:
            self._berries[init.id] = _Berry(init, params)
        for linit in leaves:
            self._leaves[linit.id] = _Leaf(linit, params)
        self._build_pairs()
        for b in self._berries.values():
            b.settle_base()
            self._add_hanging(b)
        for leaf in self._leaves.values():
            self._add_leaf(leaf)
        self._build_ties(crown_xy_mm)
        xs = [b.init.x_mm for b in self._berries.values()] + [
            leaf.init.x_mm for leaf in self._leaves.values()
        ]
        ys = [b.init.y_mm for b in self._berries.values()] + [
            leaf.init.y_mm for leaf in self._leaves.values()
        ]
        # Nothing hangs lower than this: a rim below it touches nothing (pendulums only rise).
        lows = [b.init.z_mm - b.tip_mm for b in self._berries.values()]
        lows += [leaf.z_low for leaf in self._leaves.values()]
        self.z_low_mm = min(lows) - 2.0 if lows else math.inf
        pad = 80.0
        self.bbox = (
            (min(xs) - pad, min(ys) - pad, max(xs) + pad, max(ys) + pad)
            if xs
            else (0.0, 0.0, 0.0, 0.0)
        )
        x0, y0, x1, y1 = self.bbox
        r = params.reach_mm
        #: (x min, y min, x max, y max, z min) a gripper must be strictly inside to be in reach.
        self.reach_box = (x0 - r, y0 - r, x1 + r, y1 + r, self.z_low_mm)

    # -- construction ---------------------------------------------------------------------------

    def _build_pairs(self) -> None:
        p = self.params
        items = list(self._berries.values())
        for i, a in enumerate(items):
            for b in items[i + 1 :]:
                d = contact_distance(a.spec, a.init.z_mm, b.spec, b.init.z_mm)
                if d <= 0.0:
                    continue
                dx, dy = b.init.x_mm - a.init.x_mm, b.init.y_mm - a.init.y_mm
                h = math.hypot(dx, dy)
                if h > d + 40.0:
                    continue
                touching = 1e-6 < h < d + p.touch_gap_mm
                # Touching pairs (gap up to touch_gap_mm) are in contact where they hang now.
                joint = pymunk.SlideJoint(
                    a.body, b.body, (0, 0), (0, 0), h if touching else min(h, d), _NO_LIMIT_MM
                )
                a.constraints.append(joint)
                b.constraints.append(joint)
                self.space.add(joint)
                if touching:
                    # A touching pair leans on each other with one force F along the pair's axis:
                    # each free point lies F/k inside the other, so the scene's positions are an
                    # exact equilibrium (spring forces balanced by the contacts) however many
                    # neighbours a berry touches.
                    ka, kb = self._stiffness(a), self._stiffness(b)
                    force = p.preload_mm * min(ka, kb)
                    ux, uy = dx / h, dy / h
                    a.free_x += ux * force / ka
                    a.free_y += uy * force / ka
                    b.free_x -= ux * force / kb
                    b.free_y -= uy * force / kb

    def _stiffness(self, b: _Berry) -> float:
        """Horizontal stiffness of a berry on its peduncle: the pendulum's m g / L."""
        return b.mass_g * self.params.gravity_mm_s2 / b.length_mm

    def _add_hanging(self, b: _Berry) -> None:
        p = self.params
        k = self._stiffness(b)
        c = 2.0 * p.swing_damping_ratio * math.sqrt(k * b.mass_g)
        static = self.space.static_body
        sx = pymunk.DampedSpring(
            static, b.body, (b.free_x + _FAR_MM, b.free_y), (0, 0), _FAR_MM, k, c
        )
        sy = pymunk.DampedSpring(
            static, b.body, (b.free_x, b.free_y + _FAR_MM), (0, 0), _FAR_MM, k, c
        )
        b.constraints += [sx, sy]
        self.space.add(b.body, b.shape, sx, sy)

    def _add_leaf(self, leaf: _Leaf) -> None:
        p = self.params
        k = p.leaf_stiffness_g_s2
        m = p.leaf_mass_g
        c = 2.0 * p.leaf_damping_ratio * math.sqrt(k * m)
        static = self.space.static_body
        x, y = leaf.init.x_mm, leaf.init.y_mm
        sx = pymunk.DampedSpring(static, leaf.body, (x + _FAR_MM, y), (0, 0), _FAR_MM, k, c)
        sy = pymunk.DampedSpring(static, leaf.body, (x, y + _FAR_MM), (0, 0), _FAR_MM, k, c)
        kr = p.leaf_bend_stiffness
        cr = 2.0 * p.leaf_damping_ratio * math.sqrt(kr * leaf.body.moment)
        rest = leaf.body.angle
        rot = pymunk.DampedRotarySpring(static, leaf.body, rest, kr, cr)
        self.space.add(leaf.body, leaf.shape, sx, sy, rot)

    def _build_ties(self, crown_xy_mm: tuple[float, float] | None) -> None:
        slack = self.params.tie_slack_mm
        for b in self._berries.values():
            for other_id in b.init.tangled_with:
                other_body: pymunk.Body | None = None
                ox, oy = 0.0, 0.0
                if other_id in self._berries:
                    other_body = self._berries[other_id].body
                    ox, oy = other_body.position
                elif other_id in self._leaves:
                    other_body = self._leaves[other_id].body
                    ox, oy = other_body.position
                elif crown_xy_mm is not None:  # tied to a stem of the plant: a fixed point
                    other_body = self.space.static_body
                    ox, oy = crown_xy_mm
                if other_body is None:
                    continue
                bx, by = b.body.position
                rest = math.hypot(ox - bx, oy - by)
                anchor = (ox, oy) if other_body is self.space.static_body else (0.0, 0.0)
                joint = pymunk.SlideJoint(b.body, other_body, (0, 0), anchor, 0.0, rest + slack)
                # A tangle holds this much before it slips (the fingers always win in the end).
                joint.max_force = self.params.tie_max_force
                b.constraints.append(joint)
                if other_id in self._berries:
                    self._berries[other_id].constraints.append(joint)
                self.space.add(joint)
                self._ties.append((b.init.id, other_id, joint))

    def gripper_body(self, arm: ArmId) -> _GripperBody:
        """The kinematic body of one arm's gripper in this slice (made on first use)."""
        g = self._grippers.get(arm)
        if g is None:
            g = _GripperBody(self.space, self.params)
            self._grippers[arm] = g
        return g

    # -- queries --------------------------------------------------------------------------------

    def berry_ids(self) -> list[str]:
        """Ids of the berries still hanging in this slice."""
        return list(self._berries)

    def leaf_ids(self) -> list[str]:
        """Ids of the leaves of this slice."""
        return list(self._leaves)

    def has_berry(self, berry_id: str) -> bool:
        """True while the berry hangs here."""
        return berry_id in self._berries

    def berry_xyz(self, berry_id: str) -> tuple[float, float, float]:
        """Current centre (row frame, mm) of a hanging berry."""
        b = self._berries[berry_id]
        x, y = b.xy(self._epoch)
        return (x, y, self._z_of(b, x, y))

    def berries_near(
        self, x_mm: float, y_mm: float, reach_mm: float
    ) -> list[tuple[str, tuple[float, float, float]]]:
        """(id, centre) of the hanging berries whose centre lies within ``reach_mm`` of (x, y)
        along both axes, in the slice's order."""
        out = []
        epoch = self._epoch
        for bid, b in self._berries.items():
            x, y = b.xy(epoch)
            if abs(x - x_mm) > reach_mm or abs(y - y_mm) > reach_mm:
                continue
            out.append((bid, (x, y, self._z_of(b, x, y))))
        return out

    def berry_velocity(self, berry_id: str) -> tuple[float, float]:
        """Horizontal velocity (mm/s)."""
        vx, vy = self._berries[berry_id].body.velocity
        return (vx, vy)

    def berry_state(self, berry_id: str) -> tuple[float, float, ArmId | None, ArmId | None]:
        """(lift_mm, footprint_mm, in_mouth_of, held_by) of a berry."""
        b = self._berries[berry_id]
        return (b.lift_mm, b.footprint_mm, b.in_mouth_of, b.held_by)

    def berries_in_mouth(self, arm: ArmId) -> list[str]:
        """Berries whose centre is over the arm's mouth with part of them below the rim."""
        return [i for i, b in self._berries.items() if b.in_mouth_of is arm]

    def sheltering_leaf(self, arm: ArmId) -> str | None:
        """The leaf lying across the arm's mouth, if any."""
        for i, leaf in self._leaves.items():
            if leaf.shelters is arm:
                return i
        return None

    def leaf_pose(self, leaf_id: str) -> tuple[float, float, float, float]:
        """(x_mm, y_mm, angle_rad, half_length_mm) of a leaf's centre line."""
        leaf = self._leaves[leaf_id]
        x, y = leaf.body.position
        return (x, y, leaf.body.angle, leaf.half_mm)

    def ties(self) -> list[tuple[str, str, float, float]]:
        """(berry, tied-to, current length, max length) of every tangle still in place."""
        out = []
        for a, b, joint in self._ties:
            pa = joint.a.local_to_world(joint.anchor_a)
            pb = joint.b.local_to_world(joint.anchor_b)
            out.append((a, b, math.dist(pa, pb), joint.max))
        return out

    def _z_of(self, b: _Berry, x: float, y: float) -> float:
        return b.z_base + b.rise(x, y) + b.lift_mm

    def in_reach(self, grippers: Iterable[GripperPose]) -> bool:
        """True when some gripper is within reach of this plant: horizontally near it with its
        rim above the plant's lowest point (travelling underneath touches nothing)."""
        x0, y0, x1, y1, zl = self.reach_box
        return any(x0 < g.x_mm < x1 and y0 < g.y_mm < y1 and g.z_mm > zl for g in grippers)

    # -- stepping -------------------------------------------------------------------------------

    def step(
        self,
        dt_s: float,
        grippers: Sequence[GripperPose],
        episodes: Mapping[ArmId, Episode],
        near: Sequence[GripperPose],
    ) -> None:
        """Advance this slice by ``dt_s``; each gripper ends the step at its pose.

        ``near``: the grippers in reach (``in_reach``), which the caller knows already.
        """
        if near:
            self._released = False
            self._update_leaves(near, episodes)
            contact = self._update_footprints(near, episodes) or any(
                leaf.on for leaf in self._leaves.values()
            )
        else:
            self._release()
            contact = False
        # Nothing touches and nothing moves: the step would change nothing but the grippers.
        glide = not contact and self._resting
        near_arms = {g.arm for g in near} if near else ()
        bodies = self._grippers
        for g in grippers:
            gb = bodies.get(g.arm)
            if gb is None:
                gb = self.gripper_body(g.arm)
            if g.arm in near_arms:
                vx, vy = (g.x_mm - gb.x) / dt_s, (g.y_mm - gb.y) / dt_s
                if glide or math.hypot(vx, vy) > self.params.teleport_speed_mm_s:
                    # Placed directly: nothing in the way, or it jumped (arrived from far away).
                    gb.body.position = (g.x_mm, g.y_mm)
                    vx = vy = 0.0
                # Otherwise driven by velocity to where the arm is at the end of the step.
                if vx != gb.vx or vy != gb.vy:
                    gb.body.velocity = (vx, vy)
                    gb.vx, gb.vy = vx, vy
                gb.x, gb.y = g.x_mm, g.y_mm
                gb.parked = False
                g.vx_mm_s, g.vy_mm_s = vx, vy
                closed = not g.fingers_open
                if closed != gb.closed:
                    gb.closed = closed
                    gb.disc.filter = _DISC_ON if closed else _DISC_OFF
            elif not gb.parked:
                gb.park()
        if not glide:
            self.space.step(dt_s)
            self._epoch += 1
        self.time_s += dt_s
        self._after_step(near, episodes, dt_s)

    def _release(self) -> None:
        """No gripper in reach: no leaf shelters a mouth or touches the fingers and no berry has
        a footprint (what ``_update_leaves`` and ``_update_footprints`` give for no gripper)."""
        if self._released:
            return
        for leaf in self._leaves.values():
            leaf.shelters = None
            leaf.set_on(False)
        for b in self._berries.values():
            if not b.idle:
                b.release()
        self._released = True

    def _update_leaves(
        self, near: Sequence[GripperPose], episodes: Mapping[ArmId, Episode]
    ) -> None:
        r_in = self.params.mouth_radius_mm
        max_lift = self.params.leaf_max_lift_mm
        for leaf_id, leaf in self._leaves.items():
            on = False
            shelters: ArmId | None = None
            for g in near:
                if g.z_mm <= leaf.z_low:
                    if leaf.slipped:
                        leaf.slipped.discard(g.arm)
                    continue
                if leaf.shelters is g.arm:
                    if g.z_mm - leaf.z_low <= max_lift:
                        shelters = g.arm
                        continue
                    # Bent as far as it goes: the leaf slides off the fingers and is pushed aside.
                    leaf.slipped.add(g.arm)
                far = leaf.far_mm
                if abs(g.x_mm - leaf.init.x_mm) > far or abs(g.y_mm - leaf.init.y_mm) > far:
                    continue  # nowhere near (quick reject on the leaf's rest point)
                d = leaf.distance_to(g.x_mm, g.y_mm)
                if d > leaf.touch_mm:
                    continue
                if (
                    leaf.can_shelter
                    and not leaf.on
                    and g.arm not in leaf.slipped
                    and d < 0.5 * r_in
                    and g.z_mm - leaf.z_low < 10.0
                ):
                    shelters = g.arm  # the rim came up under the leaf's midrib: it covers the mouth
                    episodes[g.arm].sheltering_leaves.add(leaf_id)
                else:
                    on = True
            leaf.shelters = shelters
            leaf.set_on(on and shelters is None)

    def _update_footprints(
        self, near: Sequence[GripperPose], episodes: Mapping[ArmId, Episode]
    ) -> bool:
        """Size each berry's shape to its footprint at the nearest gripper's rim (lifting what
        cannot enter); True when some berry has a footprint (contact is possible)."""
        r_in = self.params.mouth_radius_mm
        r_max = r_in - 0.5
        # Which leaf shelters each arm's mouth, looked up when a berry over a mouth needs it.
        shelter: dict[ArmId, str | None] = {}
        epoch = self._epoch
        contact = False
        for bid, b in self._berries.items():
            # Quick reject on the free point: a berry swings at most ``_SWING_BOUND_MM`` from it.
            far = b.far_mm
            low = b.z_tip_mm
            fx, fy = b.free_x, b.free_y
            for g in near:
                if g.z_mm > low and abs(g.x_mm - fx) < far and abs(g.y_mm - fy) < far:
                    break
            else:  # no gripper close: no footprint
                if not b.idle:
                    b.release()
                continue
            b.idle = False
            x, y = b.xy(epoch)
            best: GripperPose | None = None
            rho = math.inf
            for g in near:
                d = math.hypot(x - g.x_mm, y - g.y_mm)
                if d < rho:
                    best, rho = g, d
            radius = 0.0
            lift = 0.0
            held: ArmId | None = None
            if best is not None and rho < b.reach_mm:
                dz = best.z_mm - (b.z_base + b.rise(x, y))
                r_f = footprint_radius(b.spec, dz)
                if r_f > 0.0 and rho < r_in:
                    ep = episodes[best.arm]
                    if best.arm not in shelter:
                        shelter[best.arm] = self.sheltering_leaf(best.arm)
                    if shelter[best.arm] is not None:
                        # Resting on the leaf that covers the mouth: lifted from the tip up.
                        lift = max(0.0, dz + b.tip_mm)
                        r_f = min(r_f, r_max)
                        ep.leaf_blocked.add(bid)
                    elif b.block_dz is not None and dz > b.block_dz:
                        lift = dz - b.block_dz  # too wide for the mouth: rides on the rim
                        r_f = r_max
                        ep.too_big.add(bid)
                    else:
                        r_f = min(r_f, r_max)
                    if not best.fingers_open or b.held_by is best.arm:
                        held = best.arm  # inside when the fingers closed: the disc spares it
                radius = r_f
            b.lift_mm = lift
            b.footprint_mm = radius
            b.held_by = held
            if radius < 0.2:
                if b.filter is not _NONE:
                    b.filter = _NONE
                    b.shape.filter = _NONE
                continue
            contact = True
            # Held by closed fingers; free inside the mouth; outside it, only the fingers' faces.
            inside = _FREE if rho < r_in else _OUTSIDE
            want = _HELD if held is not None else inside
            if abs(radius - b.shape_radius) > 1e-3:
                b.shape.unsafe_set_radius(radius)
                b.shape_radius = radius
            if want is not b.filter:
                b.filter = want
                b.shape.filter = want
        return contact

    def _after_step(
        self, near: Sequence[GripperPose], episodes: Mapping[ArmId, Episode], dt_s: float
    ) -> None:
        p = self.params
        if near:
            r_in = p.mouth_radius_mm
            epoch = self._epoch
            for bid, b in self._berries.items():
                b.in_mouth_of = None
                if b.footprint_mm < 0.2:
                    continue
                x, y = b.xy(epoch)
                disp = math.hypot(x - b.init.x_mm, y - b.init.y_mm)
                for g in near:
                    ep = episodes[g.arm]
                    if disp > 0.5 and disp > ep.pushed_mm.get(bid, 0.0):
                        ep.pushed_mm[bid] = disp
                    if b.in_mouth_of is None and math.hypot(x - g.x_mm, y - g.y_mm) < r_in:
                        b.in_mouth_of = g.arm
                        ep.entered.add(bid)
            for a_id, other, joint in self._ties:
                a = self._berries.get(a_id)
                if a is None or a.in_mouth_of is None:
                    continue
                pa = joint.a.local_to_world(joint.anchor_a)
                pb = joint.b.local_to_world(joint.anchor_b)
                if math.dist(pa, pb) > joint.max - 0.3:
                    episodes[a.in_mouth_of].ties_taut.add((a_id, other))
        self._since_check += 1
        if self._since_check < _SETTLE_CHECK_STEPS:
            return
        self._since_check = 0
        limit = p.settle_speed_mm_s**2
        # Vec2d.length_squared, without the property call.
        moving = False
        for b in self._berries.values():
            vx, vy = b.body.velocity
            if vx**2 + vy**2 > limit:
                moving = True
                break
        if not moving:
            for leaf in self._leaves.values():
                vx, vy = leaf.body.velocity
                if vx**2 + vy**2 > limit:
                    moving = True
                    break
        if moving:
            self._quiet_s = 0.0
            self._resting = False
            return
        self._quiet_s += dt_s * _SETTLE_CHECK_STEPS
        if self._quiet_s >= p.settle_time_s:
            self._resting = True
            if not near:
                self._freeze()

    def _freeze(self) -> None:
        for b in self._berries.values():
            b.body.velocity = (0.0, 0.0)
        for leaf in self._leaves.values():
            leaf.body.velocity = (0.0, 0.0)
            leaf.body.angular_velocity = 0.0
        self.awake = False

    def wake(self, *, disturbed: bool = True) -> None:
        """Resume stepping: something was removed (``disturbed``) or a gripper came into reach
        (then a settled plant stays settled until something touches it)."""
        self.awake = True
        if disturbed:
            self._quiet_s = 0.0
            self._resting = False

    # -- changes --------------------------------------------------------------------------------

    def remove_berry(self, berry_id: str) -> None:
        """Take a berry out (cut and swallowed): its body, shape, springs, contacts and ties."""
        b = self._berries.pop(berry_id)
        for c in b.constraints:
            if c in self.space.constraints:
                self.space.remove(c)
        self.space.remove(b.shape, b.body)
        self._ties = [t for t in self._ties if t[0] != berry_id and t[1] != berry_id]
        for other in self._berries.values():
            other.constraints = [c for c in other.constraints if c in self.space.constraints]
        self.wake()
