"""The simulated farm: a topological map and the plants along each of its rows.

Three ways to get one, for ``harvestbot run --sim [SCENE_OR_ROW_OR_FARM]``:
- nothing: the paper's tunnel (``navigation.layouts.paper_tunnel``) with a generated row of
  table-top plants along each of its four tables (seeded);
- a scene file (one image area or a row segment): a one-row tunnel holding it;
- a farm file (YAML, ``format: harvestbot-farm/1``): a map file and, per row, scene files or a
  generated row (documented in docs/simulation.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from harvestbot.config.models import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import file_kind, wrong_kind
from harvestbot.navigation.layouts import (
    PAPER_ROW_END_CLEARANCE_M,
    PAPER_TABLE_LENGTH_M,
    image_offsets_m,
    image_spacing_m,
    paper_tunnel,
)
from harvestbot.navigation.mapfile import load_map
from harvestbot.navigation.model import EdgeAction, Node, NodeKind, Row, TopoMap
from harvestbot.navigation.validate import validate_map
from harvestbot.sim.scene import Scene, load_scene
from harvestbot.sim.scenegen import generate_row

FARM_FORMAT = "harvestbot-farm/1"
#: How to run a simulation on a file of another kind.
_NOT_A_FARM = {
    "a map file": (
        ": a map alone has no plants; name it in a farm file (`map: FILE` with its `rows:`, "
        "docs/simulation.md) and pass that to --sim"
    ),
    "an LCAS tmap2 map": (
        ": import it with `harvestbot map import`, then name the map in a farm file "
        "(docs/simulation.md)"
    ),
}


@dataclass(frozen=True)
class SimFarm:
    """A map and, for each of its rows (in ``row_ids`` order), the scene segments along it."""

    name: str
    map: TopoMap
    row_ids: tuple[str, ...]
    rows: tuple[tuple[Scene, ...], ...]
    seed: int

    def row_index(self, row_id: str) -> int:
        """Index of a map row in the world's rows."""
        try:
            return self.row_ids.index(row_id)
        except ValueError:
            raise ConfigurationError(f"row {row_id!r} has no plants in this farm") from None

    def ripe_berries(self) -> int:
        """How many ripe berries grow on the farm."""
        return sum(b.ripe for row in self.rows for s in row for b in s.berries())


def paper_farm(config: RobotConfig, seed: int) -> SimFarm:
    """The paper's four-row tunnel with a generated 12 m row of plants along each table."""
    tmap = paper_tunnel(image_spacing_m(config))
    ids = tuple(sorted(tmap.rows))
    rows = tuple(
        (generate_row(PAPER_TABLE_LENGTH_M * 1000.0, seed * 100 + i),) for i, _ in enumerate(ids)
    )
    return SimFarm("paper_tunnel", tmap, ids, rows, seed)


def single_row_map(length_mm: float, config: RobotConfig, name: str = "one_row") -> TopoMap:
    """A station, a gateway and one two-way row whose image areas tile ``length_mm`` of table."""
    m = TopoMap(name)
    north = math.pi / 2
    m.add_node(Node("station", NodeKind.STATION, -2.0, -2.0, north))
    m.add_node(Node("gw", NodeKind.GATEWAY, 0.0, -1.0, north))
    m.add_edge("station", "gw", EdgeAction.FORWARD)
    m.add_edge("gw", "station", EdgeAction.REVERSE)
    m.add_node(Node("row1_south", NodeKind.ROW_END, 0.0, 0.0, north, "row1"))
    m.add_edge("gw", "row1_south", EdgeAction.FORWARD)
    m.add_edge("row1_south", "gw", EdgeAction.REVERSE)
    chain = ["row1_south"]
    for k, off in enumerate(image_offsets_m(length_mm / 1000.0, image_spacing_m(config)), 1):
        node = f"row1_ia{k:02d}"
        m.add_node(
            Node(node, NodeKind.IMAGE_AREA, 0.0, PAPER_ROW_END_CLEARANCE_M + off, north, "row1")
        )
        chain.append(node)
    far = length_mm / 1000.0 + 2 * PAPER_ROW_END_CLEARANCE_M
    m.add_node(Node("row1_north", NodeKind.ROW_END, 0.0, far, north, "row1"))
    chain.append("row1_north")
    for a, b in itertools.pairwise(chain):
        m.add_edge(a, b, EdgeAction.FORWARD, row="row1")
        m.add_edge(b, a, EdgeAction.FORWARD, row="row1")
    m.add_row(Row("row1", "row1_south", "row1_north", PAPER_ROW_END_CLEARANCE_M))
    validate_map(m)
    return m


def scene_farm(scene: Scene, config: RobotConfig) -> SimFarm:
    """One scene (an image area or a row segment) as a one-row tunnel."""
    length = scene.table.x_end_mm
    tmap = single_row_map(length, config, f"scene:{scene.name}")
    return SimFarm(scene.name, tmap, ("row1",), ((scene,),), scene.seed or 0)


def load_farm(path: str | Path, config: RobotConfig) -> SimFarm:
    """A scene file or a farm file (told apart by their ``format`` key)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError("file not found", source=str(p))
    problem = wrong_kind(p, "a scene or farm file", ("a scene file", "a farm file"))
    if problem is not None:
        hint = _NOT_A_FARM.get(file_kind(p) or "", "")
        raise ConfigurationError(problem + hint, source=str(p))
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise ConfigurationError(f"cannot read as YAML: {e}", source=str(p)) from None
    if isinstance(data, dict) and data.get("format") == FARM_FORMAT:
        return _farm_file(p, data, config)
    return scene_farm(load_scene(p), config)


def _farm_file(path: Path, data: dict[str, Any], config: RobotConfig) -> SimFarm:
    source = str(path)
    unknown = set(data) - {"format", "name", "map", "seed", "rows"}
    if unknown:
        raise ConfigurationError(
            "unknown key (allowed: format, name, map, seed, rows)",
            source=source,
            key=sorted(unknown)[0],
        )
    seed = data.get("seed", 0)
    if not isinstance(seed, int):
        raise ConfigurationError("must be an integer", source=source, key="seed")
    map_ref = data.get("map")
    if not isinstance(map_ref, str):
        raise ConfigurationError("must name a map file", source=source, key="map")
    # Image areas at the configured camera's view width, as the paper tunnel's are.
    tmap = load_map(path.parent / map_ref, spacing_m=image_spacing_m(config))
    rows_data = data.get("rows")
    if not isinstance(rows_data, dict) or not rows_data:
        raise ConfigurationError("must map row ids to scenes", source=source, key="rows")
    ids, rows = [], []
    for i, (row_id, spec) in enumerate(rows_data.items()):
        key = f"rows.{row_id}"
        if row_id not in tmap.rows:
            raise ConfigurationError(f"the map has no row {row_id!r}", source=source, key=key)
        if isinstance(spec, dict) and set(spec) == {"generate_mm"}:
            scenes: tuple[Scene, ...] = (generate_row(float(spec["generate_mm"]), seed * 100 + i),)
        elif isinstance(spec, list) and spec and all(isinstance(s, str) for s in spec):
            scenes = tuple(load_scene(path.parent / s) for s in spec)
        else:
            raise ConfigurationError(
                "expected {generate_mm: LENGTH} or a list of scene files", source=source, key=key
            )
        ids.append(row_id)
        rows.append(scenes)
    return SimFarm(str(data.get("name", path.stem)), tmap, tuple(ids), tuple(rows), seed)
