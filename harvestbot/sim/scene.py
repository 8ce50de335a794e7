"""The scene format: table-top plants, berries on peduncles, leaves and the sunlight level.

A scene is a YAML file (docs/scenes.md). Coordinates are millimetres in the *row frame*: x along
the table from the segment's start, y horizontal away from the robot (towards the plants), z up
from the arm frame's floor. With the base at the segment's origin the row frame is the arm frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from harvestbot.config.loader import read_text_file, validate_mapping
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import file_kind, wrong_kind
from harvestbot.core.geometry import Vec3
from harvestbot.core.types import RIPE_THRESHOLD, GrowthType

SCENE_FORMAT = "harvestbot-scene/1"
SCENE_KINDS = ("a scene file",)
#: What to do with a file of another kind given where a scene (or farm) is expected.
_KIND_HINTS = {
    "a map file": " (maps go to the map commands, or to a farm file's `map:` key; docs/maps.md)",
    "a farm file": " (farm files are for `run --sim`)",
    "an LCAS tmap2 map": " (import it with `harvestbot map import`; docs/maps.md)",
}

Coord = Annotated[float, Field(ge=-100_000.0, le=1_000_000.0)]
Point = tuple[Coord, Coord, Coord]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Peduncle(_Model):
    """The fruit stalk: where it leaves the plant and how long it is."""

    anchor_mm: Point
    length_mm: Annotated[float, Field(gt=5.0, le=500.0)]


class BerrySpec(_Model):
    """One strawberry. ``center_mm`` is the centre of its widest section."""

    id: Annotated[str, Field(min_length=1, max_length=64)]
    center_mm: Point
    diameter_mm: Annotated[float, Field(gt=5.0, le=90.0)]
    length_mm: Annotated[float, Field(gt=5.0, le=120.0)]
    ripeness: Annotated[float, Field(ge=0.0, le=1.0)]
    tilt_deg: Annotated[float, Field(ge=0.0, le=80.0)] = 0.0
    tilt_azimuth_deg: Annotated[float, Field(ge=-360.0, le=360.0)] = 0.0
    peduncle: Peduncle
    tangled_with: tuple[str, ...] = ()
    target: bool = False

    @property
    def center(self) -> Vec3:
        """Centre as a Vec3 (row frame, mm)."""
        return Vec3(*self.center_mm)

    @property
    def ripe(self) -> bool:
        """True for a picking target by colour."""
        return self.ripeness >= RIPE_THRESHOLD


class LeafSpec(_Model):
    """A leaf as an ellipse of ``size_mm`` (width, length), rotated by yaw then pitch."""

    id: Annotated[str, Field(min_length=1, max_length=64)]
    center_mm: Point
    size_mm: tuple[Annotated[float, Field(gt=5, le=400)], Annotated[float, Field(gt=5, le=400)]]
    yaw_deg: Annotated[float, Field(ge=-360, le=360)] = 0.0
    pitch_deg: Annotated[float, Field(ge=-90, le=90)] = 0.0


class PlantSpec(_Model):
    """One plant on the table: its crown and what hangs from it."""

    id: Annotated[str, Field(min_length=1, max_length=64)]
    crown_mm: Point
    berries: tuple[BerrySpec, ...] = ()
    leaves: tuple[LeafSpec, ...] = ()


class TableSpec(_Model):
    """The table-top gutter (row frame): front edge towards the robot, top surface height."""

    x_start_mm: Coord = 0.0
    x_end_mm: Coord = 1200.0
    front_y_mm: Coord = 380.0
    depth_mm: Annotated[float, Field(gt=10, le=2000)] = 220.0
    top_z_mm: Coord = 480.0
    thickness_mm: Annotated[float, Field(gt=5, le=1000)] = 80.0

    @model_validator(mode="after")
    def _check(self) -> TableSpec:
        if self.x_end_mm <= self.x_start_mm:
            raise ValueError("x_end_mm must be greater than x_start_mm")
        return self


class Scene(_Model):
    """A whole scene: one image area (a growth-type cluster) or a row segment."""

    format: Literal["harvestbot-scene/1"] = SCENE_FORMAT
    name: Annotated[str, Field(min_length=1, max_length=200)]
    growth_type: GrowthType | None = None
    seed: int | None = None
    sunlight: Annotated[float, Field(ge=0.0, le=2000.0)]
    table: TableSpec = TableSpec()
    plants: tuple[PlantSpec, ...]

    @model_validator(mode="after")
    def _check(self) -> Scene:
        check_scene_consistency(self)
        return self

    def berries(self) -> list[BerrySpec]:
        """Every berry of every plant, in file order."""
        return [b for p in self.plants for b in p.berries]

    def leaves(self) -> list[LeafSpec]:
        """Every leaf of every plant, in file order."""
        return [leaf for p in self.plants for leaf in p.leaves]

    def targets(self) -> list[BerrySpec]:
        """Berries marked as the scene's targets (or every ripe berry when none is marked)."""
        marked = [b for b in self.berries() if b.target]
        return marked or [b for b in self.berries() if b.ripe]

    def berry(self, berry_id: str) -> BerrySpec:
        """Look a berry up by id."""
        for b in self.berries():
            if b.id == berry_id:
                return b
        raise KeyError(berry_id)


#: Two berries may overlap by at most this fraction of the sum of their radii (they are soft and
#: the generator places touching pairs; more than this is an impossible scene).
MAX_OVERLAP_FRACTION = 0.2


def check_scene_consistency(scene: Scene) -> None:
    """Cross-field rules that pydantic cannot express per field; raises ValueError with the path."""
    seen: dict[str, str] = {}
    for pi, plant in enumerate(scene.plants):
        _claim(seen, plant.id, f"plants.{pi}.id")
        for bi, berry in enumerate(plant.berries):
            path = f"plants.{pi}.berries.{bi}"
            _claim(seen, berry.id, f"{path}.id")
            reach = Vec3(*berry.peduncle.anchor_mm).distance_to(berry.center)
            if reach > berry.peduncle.length_mm + berry.length_mm:
                raise ValueError(
                    f"{path}.peduncle: berry centre is {reach:.0f} mm from the anchor, more than "
                    f"peduncle length + berry length "
                    f"({berry.peduncle.length_mm + berry.length_mm:.0f})"
                )
        for li, leaf in enumerate(plant.leaves):
            _claim(seen, leaf.id, f"plants.{pi}.leaves.{li}.id")
    berries = scene.berries()
    for i, a in enumerate(berries):
        for name in a.tangled_with:
            if name not in seen:
                raise ValueError(f"berry {a.id}: tangled_with names unknown id {name!r}")
            if name == a.id:
                raise ValueError(f"berry {a.id}: tangled_with names itself")
        for b in berries[i + 1 :]:
            limit = (1.0 - MAX_OVERLAP_FRACTION) * (a.diameter_mm + b.diameter_mm) / 2
            if a.center.distance_to(b.center) < limit:
                raise ValueError(f"berries {a.id} and {b.id} overlap (centres too close)")


def _claim(seen: dict[str, str], ident: str, path: str) -> None:
    if ident in seen:
        raise ValueError(f"{path}: duplicate id {ident!r} (first used at {seen[ident]})")
    seen[ident] = path


def parse_scene(data: Any, source: str) -> Scene:
    """Validate parsed YAML as a scene, raising ConfigurationError with the key path."""
    return validate_mapping(Scene, data, source)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file."""
    source = str(path)
    problem = wrong_kind(path, "a scene file (YAML, format: harvestbot-scene/1)", SCENE_KINDS)
    if problem is not None:
        raise ConfigurationError(
            problem + _KIND_HINTS.get(file_kind(path) or "", ""), source=source
        )
    text = read_text_file(path, "a YAML scene")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigurationError(f"not valid YAML{where}", source=source) from None
    return parse_scene(data, source)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """Plain data for YAML/JSON, rounded to 0.1 mm so files stay readable."""
    return _round(scene.model_dump(mode="json", exclude_defaults=False))


def dump_scene(scene: Scene) -> str:
    """The scene as YAML text."""
    return yaml.safe_dump(scene_to_dict(scene), sort_keys=False, default_flow_style=None, width=100)


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write a scene file atomically (write to a temporary file, then rename)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(dump_scene(scene), encoding="utf-8")
    tmp.replace(p)


def _round(value: Any) -> Any:
    if isinstance(value, float):
        r = round(value, 1)
        return 0.0 if r == 0 else r
    if isinstance(value, dict):
        return {k: _round(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_round(v) for v in value]
    return value


def berry_radius_at(berry: BerrySpec, dz_mm: float) -> float:
    """Radius of a berry's horizontal section ``dz_mm`` above its centre (a conical-ellipsoid).

    Above the centre the fruit narrows to the calyx like an ellipsoid; below it narrows faster to
    the tip, which is what the gripper's IR sensors see while lifting.
    """
    r = berry.diameter_mm / 2
    half_up = berry.length_mm * 0.4
    half_down = berry.length_mm * 0.6
    h = half_up if dz_mm >= 0 else half_down
    u = abs(dz_mm) / h
    if u >= 1:
        return 0.0
    if dz_mm >= 0:
        return r * math.sqrt(1 - u * u)
    return r * (1 - u**1.6) ** 0.6
