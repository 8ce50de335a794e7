"""The project's own map format (YAML, ``format: harvestbot-map/1``), see docs/maps.md.

``parse_map`` turns parsed YAML into a :class:`TopoMap` and reports the first problem as one
``ConfigurationError`` naming the node or edge; ``load_map`` is the explicit file loader;
``dump_map`` writes the same format back (two-way pairs are written once).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from harvestbot.config.loader import validate_mapping
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import file_kind, wrong_kind
from harvestbot.navigation.model import EdgeAction, Node, NodeKind, Row, TopoMap
from harvestbot.navigation.restrictions import RestrictionSyntaxError, parse_restriction

MAP_FORMAT = "harvestbot-map/1"
_LOG = logging.getLogger("harvestbot.navigation")

Name = Annotated[str, Field(min_length=1, max_length=128)]
Metres = Annotated[float, Field(ge=-100_000.0, le=100_000.0)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class NodeSpec(_Model):
    """One node as written in the file."""

    name: Name
    kind: str
    x_m: Metres
    y_m: Metres
    yaw_deg: Annotated[float, Field(ge=-360.0, le=360.0)] = 0.0
    row: Name | None = None
    restrictions: str | bool = "True"


class EdgeSpec(_Model):
    """One connection as written in the file (two directed edges when ``two_way``)."""

    id: Name | None = None
    from_: Name = Field(alias="from")
    to: Name
    action: str
    direction: Literal["one_way", "two_way"] = "two_way"
    return_action: str | None = None
    return_id: Name | None = None
    row: Name | None = None
    restrictions: str | bool = "True"
    speed_m_s: Annotated[float, Field(gt=0, le=5)] | None = None


class RowSpec(_Model):
    """A row: its row frame's x runs from ``start`` to ``end``."""

    id: Name
    start: Name
    end: Name
    table_start_m: Annotated[float, Field(ge=-1000, le=1000)] = 0.0


class MapSpec(_Model):
    """The whole file."""

    format: Literal["harvestbot-map/1"]
    name: Name
    nodes: list[NodeSpec] = Field(min_length=1)
    edges: list[EdgeSpec] = Field(default_factory=list)
    rows: list[RowSpec] = Field(default_factory=list)


def _kind(spec: NodeSpec, source: str) -> NodeKind:
    try:
        return NodeKind(spec.kind)
    except ValueError:
        allowed = ", ".join(k.value for k in NodeKind)
        raise ConfigurationError(
            f"unknown kind {spec.kind!r} (expected one of {allowed})",
            source=source,
            key=f"node {spec.name}",
        ) from None


def parse_action(value: str, source: str, edge: str) -> EdgeAction:
    """Our action named ``value``; ConfigurationError naming the edge otherwise."""
    try:
        return EdgeAction(value)
    except ValueError:
        allowed = ", ".join(a.value for a in EdgeAction)
        raise ConfigurationError(
            f"unknown action {value!r} (expected one of {allowed})", source=source, key=edge
        ) from None


def _restriction(value: str | bool, source: str, key: str) -> Any:
    try:
        return parse_restriction(value)
    except RestrictionSyntaxError as e:
        raise ConfigurationError(str(e), source=source, key=key) from None


def parse_map(data: Any, source: str) -> TopoMap:
    """Build a map from parsed YAML; ConfigurationError (one line) for the first problem.

    Structural problems are found here (missing nodes, duplicates, unknown kinds and actions);
    graph problems (reachability, dead-end rows) by ``validate_map``.
    """
    spec = validate_mapping(MapSpec, data, source)
    tmap = TopoMap(spec.name, source)
    for n in spec.nodes:
        key = f"node {n.name}"
        if tmap.has_node(n.name):
            raise ConfigurationError("duplicate node name", source=source, key=key)
        tmap.add_node(
            Node(
                name=n.name,
                kind=_kind(n, source),
                x_m=n.x_m,
                y_m=n.y_m,
                yaw_rad=math.radians(n.yaw_deg),
                row=n.row,
                restriction=_restriction(n.restrictions, source, key),
            )
        )
    for e in spec.edges:
        key = f"edge {e.id or f'{e.from_}_{e.to}'} ({e.from_}->{e.to})"
        for end in (e.from_, e.to):
            if not tmap.has_node(end):
                raise ConfigurationError(f"goes to a missing node {end!r}", source=source, key=key)
        if e.from_ == e.to:
            raise ConfigurationError("starts and ends at the same node", source=source, key=key)
        action = parse_action(e.action, source, key)
        restriction = _restriction(e.restrictions, source, key)
        pairs = [(e.from_, e.to, action, e.id)]
        if e.direction == "two_way":
            back = parse_action(e.return_action or e.action, source, key)
            pairs.append((e.to, e.from_, back, e.return_id))
        elif e.return_action is not None or e.return_id is not None:
            raise ConfigurationError(
                "return_action/return_id need direction: two_way", source=source, key=key
            )
        for a, b, act, eid in pairs:
            try:
                tmap.add_edge(
                    a,
                    b,
                    act,
                    edge_id=eid,
                    row=e.row,
                    restriction=restriction,
                    speed_m_s=e.speed_m_s,
                )
            except ValueError as err:
                raise ConfigurationError(str(err), source=source, key=key) from None
    for r in spec.rows:
        try:
            tmap.add_row(Row(r.id, r.start, r.end, r.table_start_m))
        except ValueError as err:
            raise ConfigurationError(str(err), source=source, key=f"row {r.id}") from None
    return tmap


def read_yaml(path: str | Path, what: str) -> Any:
    """Parse a YAML file (anchors and aliases resolved); ConfigurationError when impossible."""
    p = Path(path)
    source = str(p)
    if not p.is_file():
        raise ConfigurationError(f"{what} file not found", source=source)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigurationError(f"cannot read: {e}", source=source) from None
    try:
        data = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as e:
        line = str(e).replace("\n", " ")
        raise ConfigurationError(f"not valid YAML: {line}", source=source) from None
    if data is None:
        raise ConfigurationError(f"file is empty (expected a {what})", source=source)
    return data


def load_map(
    path: str | Path,
    *,
    validate: bool = True,
    robot_type: str | None = None,
    spacing_m: float | None = None,
) -> TopoMap:
    """Load a map file of our format, or a farm's LCAS tmap2 map, and (by default) validate it.

    A tmap2 map is imported as ``harvestbot map import`` would (docs/maps.md): its station is
    the tagged one or the first dock, and in-row links longer than ``spacing_m`` (default: the
    default camera's view width, ``image_spacing_m``) get image areas; what the import decided is
    logged at info level. With ``robot_type``, the parts of the map that robot may use but cannot
    reach from the station are logged as warnings (``harvestbot.navigation``); they are not
    errors.
    """
    from harvestbot.navigation.validate import reachability_warnings, validate_map

    if file_kind(path) == "an LCAS tmap2 map":
        tmap = _import_tmap2(path, spacing_m)
    else:
        problem = wrong_kind(path, "a map file (YAML, format: harvestbot-map/1)", ("a map file",))
        if problem is not None:
            raise ConfigurationError(problem, source=str(path))
        tmap = parse_map(read_yaml(path, "map"), str(path))
    if validate:
        validate_map(tmap)
    if robot_type is not None:
        for line in reachability_warnings(tmap, robot_type):
            _LOG.warning("%s: %s", tmap.source, line)
    return tmap


def _import_tmap2(path: str | Path, spacing_m: float | None) -> TopoMap:
    from harvestbot.config.models import RobotConfig
    from harvestbot.navigation.layouts import image_spacing_m
    from harvestbot.navigation.tmap2 import load_tmap2

    spacing = image_spacing_m(RobotConfig()) if spacing_m is None else spacing_m
    report = load_tmap2(path, spacing_m=spacing)
    for note in report.notes:
        _LOG.info("%s: %s", report.tmap.source, note)
    return report.tmap


def map_to_data(tmap: TopoMap) -> dict[str, Any]:
    """The map as plain data in our format (two-way pairs with the same row folded into one)."""
    nodes: list[dict[str, Any]] = []
    for n in tmap.nodes():
        d: dict[str, Any] = {
            "name": n.name,
            "kind": n.kind.value,
            "x_m": round(n.x_m, 4),
            "y_m": round(n.y_m, 4),
            "yaw_deg": round(math.degrees(n.yaw_rad), 3),
        }
        if n.row is not None:
            d["row"] = n.row
        if not n.restriction.unrestricted:
            d["restrictions"] = n.restriction.text
        nodes.append(d)
    edges: list[dict[str, Any]] = []
    done: set[str] = set()
    for e in tmap.edges():
        if e.edge_id in done:
            continue
        d = {"id": e.edge_id, "from": e.source, "to": e.target, "action": e.action.value}
        back = tmap.graph.edges[e.target, e.source]["edge"] if not tmap.is_one_way(e) else None
        foldable = (
            back is not None
            and back.edge_id not in done
            and back.row == e.row
            and back.restriction == e.restriction
            and back.speed_m_s == e.speed_m_s
        )
        if foldable and back is not None:
            d["direction"] = "two_way"
            if back.action != e.action:
                d["return_action"] = back.action.value
            if back.edge_id != f"{e.target}_{e.source}":
                d["return_id"] = back.edge_id
            done.add(back.edge_id)
        else:
            d["direction"] = "one_way"
        if e.row is not None:
            d["row"] = e.row
        if not e.restriction.unrestricted:
            d["restrictions"] = e.restriction.text
        if e.speed_m_s is not None:
            d["speed_m_s"] = e.speed_m_s
        done.add(e.edge_id)
        edges.append(d)
    rows = [
        {"id": r.row_id, "start": r.start, "end": r.end, "table_start_m": r.table_start_m}
        for r in tmap.rows.values()
    ]
    return {"format": MAP_FORMAT, "name": tmap.name, "nodes": nodes, "edges": edges, "rows": rows}


def dump_map(tmap: TopoMap, header: str | None = None) -> str:
    """The map as YAML text of our format (``header`` lines become comments at the top)."""
    text = yaml.safe_dump(map_to_data(tmap), sort_keys=False, default_flow_style=None, width=100)
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text
    return text


def save_map(tmap: TopoMap, path: str | Path, header: str | None = None) -> None:
    """Write the map to ``path`` in our format."""
    Path(path).write_text(dump_map(tmap, header), encoding="utf-8")
