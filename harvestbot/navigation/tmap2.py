"""Import of LCAS topological_navigation ``tmap2`` maps (the navigation system the paper used).

A tmap2 file is YAML: ``meta``, ``name``, ``metric_map``, ``pointset``, optional
``transformation``, and ``nodes``, a list whose entries carry ``meta`` (map, node, pointset) and
``node``: ``name``, ``pose`` (position, orientation quaternion), ``edges`` (``edge_id``, target
``node``, ``action`` such as ``move_base``/``NavigateToPose``/``row_traversal``/``row_change``,
``restrictions_planning`` such as ``robot_short`` or ``'True'``, ``config``/``properties`` that
may hold a speed), ``properties``, ``restrictions_planning`` and ``verts``. Real files share
sub-trees through YAML anchors and aliases (``goal: &id001`` ... ``goal: *id001``); the YAML
loader resolves them and nothing here mutates what it reads. Older files carry
``restrictions: {robot_type: ...}`` instead of ``restrictions_planning``.

The import maps LCAS actions onto ours (``DEFAULT_ACTIONS``, extendable per call; an unknown
name by its ``action_type``), keeps every planning restriction as an expression, picks the
charging station (tagged, else named like a station or dock; the first of several), and finds
rows (``tmap2_rows``: grower's ``row:<ID>`` tags, ``row_traversal`` chains cut at bends, or
``<row>-c<k>`` names): a row's two ends become row ends, its inner nodes image areas. With
``spacing_m`` set, in-row links longer than the camera's view are split by extra image-area nodes
so that consecutive images leave no gap. Fields with no meaning for our base (``fail_policy``,
``goal``, ``verts``, tolerances, ``localise_by_topic``, ``transformation``) are ignored.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import networkx as nx

from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import wrong_kind
from harvestbot.navigation.layouts import TILE_SLACK_M
from harvestbot.navigation.mapfile import read_yaml
from harvestbot.navigation.model import EdgeAction, Node, NodeKind, Row, TopoMap
from harvestbot.navigation.restrictions import (
    Restriction,
    RestrictionSyntaxError,
    parse_restriction,
)
from harvestbot.navigation.tmap2_rows import (
    FoundRow,
    name_groups,
    orient_and_name,
    straight_chains,
    tagged_rows,
)
from harvestbot.navigation.tmap2_sample import synthesize_tmap2

__all__ = ["DEFAULT_ACTIONS", "ImportReport", "import_tmap2", "load_tmap2", "synthesize_tmap2"]

#: LCAS action names (ROS 1 move_base era and ROS 2 Nav2 era) and what they mean for our base.
DEFAULT_ACTIONS: dict[str, EdgeAction] = {
    "move_base": EdgeAction.FREE,
    "NavigateToPose": EdgeAction.FREE,
    "navigate_to_pose": EdgeAction.FREE,
    "NavigateThroughPoses": EdgeAction.FREE,
    "navigate_to_poses": EdgeAction.FREE,
    "human_aware_navigation": EdgeAction.FREE,
    "row_traversal": EdgeAction.FORWARD,
    "row_change": EdgeAction.SIDEWAYS,
    "goal_align": EdgeAction.FORWARD,
    # ROS 2 topological_navigation's Nav2 behaviour: drive straight on the current heading.
    "DriveOnHeading": EdgeAction.FORWARD,
    "drive_on_heading": EdgeAction.FORWARD,
    "dock": EdgeAction.DOCK,
    "docking": EdgeAction.DOCK,
    # Backing out of the charging station (riseholme.tmap2: dock_0 -> WayPoint72).
    "undock": EdgeAction.REVERSE,
    "undocking": EdgeAction.REVERSE,
}
#: For an action name not in the table, the ROS goal type in ``action_type`` tells what it does.
ACTION_TYPES: tuple[tuple[re.Pattern[str], EdgeAction], ...] = (
    (re.compile(r"undock", re.IGNORECASE), EdgeAction.REVERSE),
    (re.compile(r"dock", re.IGNORECASE), EdgeAction.DOCK),
    (re.compile(r"RowTraversal", re.IGNORECASE), EdgeAction.FORWARD),
    (re.compile(r"MoveBase|NavigateToPose|NavigateThroughPoses", re.IGNORECASE), EdgeAction.FREE),
)
#: LCAS actions that drive along a row (their chains are the rows).
ROW_ACTIONS = frozenset({"row_traversal"})
#: What marks a charging station in LCAS files (``meta.tag`` or ``properties.semantics``).
STATION_TAGS = frozenset({"charging_station", "charging", "station", "dock", "base_station"})
#: A tag's number (``base_station_0`` in LCAS's generated farm maps) does not change what it is.
_NUMBERED = re.compile(r"_\d+$")
_STATION_NAME = re.compile(r"charg|station|dock", re.IGNORECASE)
#: Notes of a map that cannot support a harvest tour as imported (``map check`` shows them).
NO_STATION = (
    "no charging station found (no node tagged charging_station, none named like a station or dock)"
)
NO_ROWS = (
    "no rows found: no node tagged row:<ID>, no chain of row_traversal edges, no node names "
    "indexed along rows (<row>-c<k>); the map cannot support a harvest tour until its rows are "
    'tagged (docs/maps.md, "Preparing a farm\'s map")'
)


@dataclass
class ImportReport:
    """The imported map and what the import did."""

    tmap: TopoMap
    lcas_actions: dict[str, int] = field(default_factory=dict)
    inserted_image_areas: int = 0
    notes: list[str] = field(default_factory=list)


def _yaw_from_quaternion(q: Any, source: str, key: str) -> float:
    if q is None:
        return 0.0
    if not isinstance(q, dict):
        raise ConfigurationError(
            "pose.orientation must be a quaternion {w, x, y, z}", source=source, key=key
        )
    try:
        w, x, y, z = (float(q.get(k, 0.0) or 0.0) for k in ("w", "x", "y", "z"))
    except (TypeError, ValueError):
        raise ConfigurationError(
            "pose.orientation needs numbers w, x, y, z", source=source, key=key
        ) from None
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _alternatives(condition: str, value: Any) -> str | None:
    """``robot_a | robot_b`` from ROS 1's ``'a, b'`` (or a list); None when empty."""
    items = value if isinstance(value, list) else str(value or "").split(",")
    atoms = []
    for item in items:
        t = str(item).strip().lower()
        if t.startswith(f"{condition}_"):  # 'robot_short' written in full
            t = t[len(condition) + 1 :]
        if t:
            atoms.append(f"{condition}_{t}")
    return " | ".join(atoms) or None


def _legacy_restriction(value: dict[str, Any]) -> str:
    """ROS 1's ``restrictions: {robot_type: ..., task_name: ...}`` as an expression."""
    parts = [
        f"({alt})" if "|" in alt else alt
        for alt in (
            _alternatives("robot", value.get("robot_type")),
            _alternatives("task", value.get("task_name")),
        )
        if alt
    ]
    return " & ".join(parts) or "True"


def _restriction_of(entry: dict[str, Any], source: str, key: str) -> Restriction:
    value: Any = entry.get("restrictions_planning")
    legacy = entry.get("restrictions")
    if value is None and isinstance(legacy, dict):
        value = _legacy_restriction(legacy)
    elif value is None and isinstance(legacy, str):
        value = legacy
    try:
        return parse_restriction(value)
    except RestrictionSyntaxError as e:
        raise ConfigurationError(str(e), source=source, key=key) from None


#: Speed keys: ROS 2 ``properties.max_speed``, ROS 1 ``config.top_vel``, or a ``config`` list of
#: ``{namespace, name, value}`` reconfigure entries naming the planner's top speed.
_SPEED_KEYS = ("max_speed", "top_vel", "max_vel_x")


def _number(v: Any) -> float | None:
    if isinstance(v, int | float) and not isinstance(v, bool) and v > 0:
        return float(v)
    return None


def _speed_of(edge: dict[str, Any]) -> float | None:
    for holder in (edge.get("properties"), edge.get("config")):
        if isinstance(holder, dict):
            for k in _SPEED_KEYS:
                if (v := _number(holder.get(k))) is not None:
                    return v
        elif isinstance(holder, list):
            for item in holder:
                named = isinstance(item, dict) and item.get("name") in _SPEED_KEYS
                if named and (v := _number(item.get("value"))) is not None:
                    return v
    return None


def _tags_of(meta: dict[str, Any]) -> list[str]:
    tags = meta.get("tag") or []
    if isinstance(tags, str):
        tags = [tags]
    return [str(t) for t in tags] if isinstance(tags, list) else []


def _station_evidence(name: str, tags: list[str], props: dict[str, Any]) -> int:
    """2 for a node tagged a station, 1 for one named like a station or dock, 0 otherwise."""
    semantics = str(props.get("semantics", "")).lower()
    tagged = {_NUMBERED.sub("", t.lower()) for t in tags}
    if STATION_TAGS & tagged or semantics in STATION_TAGS:
        return 2
    return 1 if _STATION_NAME.search(name) else 0


def _natural(name: str) -> list[Any]:
    """Sort key putting dock_2 before dock_10."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def _position(node: dict[str, Any], source: str, key: str) -> tuple[float, float, float]:
    pose = node.get("pose")
    if not isinstance(pose, dict):
        raise ConfigurationError("has no pose", source=source, key=key)
    pos = pose.get("position")
    if not isinstance(pos, dict):
        raise ConfigurationError("has no pose.position", source=source, key=key)
    try:
        x, y = float(pos["x"]), float(pos["y"])
    except (KeyError, TypeError, ValueError):
        raise ConfigurationError(
            "pose.position needs numbers x and y", source=source, key=key
        ) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigurationError("pose.position is not finite", source=source, key=key)
    return x, y, _yaw_from_quaternion(pose.get("orientation"), source, key)


def _action_of(lcas: str, action_type: str, table: dict[str, EdgeAction]) -> EdgeAction | None:
    """Our action for an LCAS action name, else for its ROS goal type; None if neither is known."""
    if lcas in table:
        return table[lcas]
    for pattern, action in ACTION_TYPES:
        if pattern.search(action_type):
            return action
    return None


@dataclass
class _RawNode:
    x: float
    y: float
    yaw: float
    restriction: Restriction
    tags: list[str]
    station: int


@dataclass(frozen=True)
class _RawEdge:
    source: str
    target: str
    edge_id: str
    action: EdgeAction
    restriction: Restriction
    speed: float | None
    lcas: str


def _read_nodes(
    data: dict[str, Any], source: str
) -> tuple[dict[str, _RawNode], list[tuple[str, dict[str, Any], str]]]:
    nodes: dict[str, _RawNode] = {}
    raw_edges: list[tuple[str, dict[str, Any], str]] = []
    for i, entry in enumerate(data["nodes"]):
        node = entry.get("node") if isinstance(entry, dict) else None
        if not isinstance(node, dict):
            raise ConfigurationError("entry has no node mapping", source=source, key=f"nodes[{i}]")
        meta = entry.get("meta") if isinstance(entry.get("meta"), dict) else {}
        node_name = str(node.get("name") or meta.get("node") or "")
        if not node_name:
            raise ConfigurationError("node has no name", source=source, key=f"nodes[{i}]")
        key = f"node {node_name}"
        if node_name in nodes:
            raise ConfigurationError("duplicate node name", source=source, key=key)
        x, y, yaw = _position(node, source, key)
        props_raw = node.get("properties")
        props: dict[str, Any] = props_raw if isinstance(props_raw, dict) else {}
        tags = _tags_of(meta)
        nodes[node_name] = _RawNode(
            x,
            y,
            yaw,
            _restriction_of(node, source, key),
            tags,
            _station_evidence(node_name, tags, props),
        )
        edges = node.get("edges") or []
        if not isinstance(edges, list):
            raise ConfigurationError("edges must be a list", source=source, key=key)
        for j, edge in enumerate(edges):
            if not isinstance(edge, dict) or "node" not in edge:
                raise ConfigurationError(
                    "edge without a target node", source=source, key=f"{key} edges[{j}]"
                )
            eid = str(edge.get("edge_id") or f"{node_name}_{edge['node']}")
            raw_edges.append((node_name, edge, eid))
    return nodes, raw_edges


def _choose_station(
    nodes: dict[str, _RawNode], station: str | None, optional: bool, report: ImportReport
) -> str | None:
    source = report.tmap.source
    if station is not None:
        if station not in nodes:
            close = difflib.get_close_matches(station, list(nodes), n=5, cutoff=0.6)
            hint = f" (nearest names: {', '.join(close)})" if close else ""
            raise ConfigurationError(f"no node {station!r} to be the station{hint}", source=source)
        return station
    best = max((n.station for n in nodes.values()), default=0)
    candidates = sorted((name for name, n in nodes.items() if n.station == best), key=_natural)
    if best == 0:
        if optional:
            report.notes.append(NO_STATION)
            return None
        raise ConfigurationError(f"{NO_STATION}; name one with --station NODE", source=source)
    if len(candidates) > 1:
        report.notes.append(
            f"several candidate stations ({', '.join(candidates)}): {candidates[0]} is the "
            "station; choose another with --station NODE"
        )
    return candidates[0]


def _read_edges(
    raw_edges: list[tuple[str, dict[str, Any], str]],
    nodes: dict[str, _RawNode],
    table: dict[str, EdgeAction],
    report: ImportReport,
) -> list[_RawEdge]:
    source = report.tmap.source
    parsed: list[_RawEdge] = []
    guessed: dict[tuple[str, str], int] = {}
    for src, edge, eid in raw_edges:
        target = str(edge["node"])
        key = f"edge {eid} ({src}->{target})"
        if target not in nodes:
            raise ConfigurationError(f"goes to a missing node {target!r}", source=source, key=key)
        lcas = str(edge.get("action") or "move_base")
        action_type = str(edge.get("action_type") or "")
        report.lcas_actions[lcas] = report.lcas_actions.get(lcas, 0) + 1
        action = _action_of(lcas, action_type, table)
        if action is None:
            raise ConfigurationError(
                f"action {lcas!r} has no meaning here (known: {', '.join(sorted(table))}); map "
                f"it with --action {lcas}=forward|sideways|reverse|free|dock",
                source=source,
                key=key,
            )
        if lcas not in table:
            guessed[(lcas, action.value)] = guessed.get((lcas, action.value), 0) + 1
        restriction = _restriction_of(edge, source, key)
        parsed.append(_RawEdge(src, target, eid, action, restriction, _speed_of(edge), lcas))
    for (lcas, ours), count in sorted(guessed.items()):
        report.notes.append(
            f"action {lcas!r} ({count} edges) is driven as {ours}, from its action_type; map it "
            f"otherwise with --action {lcas}=..."
        )
    return parsed


def _find_rows(
    nodes: dict[str, _RawNode],
    parsed: list[_RawEdge],
    station: str | None,
    report: ImportReport,
) -> list[FoundRow]:
    pos = {n: (r.x, r.y) for n, r in nodes.items()}
    tags = {n: r.tags for n, r in nodes.items()}
    notes = report.notes
    chains: list[tuple[str, list[str]]] = [
        (f"tag:{row_id}", names) for row_id, names in tagged_rows(tags, pos, notes).items()
    ]
    in_tagged = {n for _, c in chains for n in c}
    links = nx.Graph()
    links.add_edges_from(
        (e.source, e.target)
        for e in parsed
        if e.lcas in ROW_ACTIONS and e.source != e.target and not {e.source, e.target} & in_tagged
    )
    chains += [
        ("row_traversal", c) for c in straight_chains(links, pos, notes, "row_traversal edges")
    ]
    if not chains:
        for prefix, members in name_groups(nodes).items():
            group = set(members)
            named = nx.Graph()
            named.add_edges_from(
                (e.source, e.target)
                for e in parsed
                if e.source in group and e.target in group and e.source != e.target
            )
            what = f"edges between the nodes of row {prefix} (by their names)"
            chains += [(f"name:{prefix}", c) for c in straight_chains(named, pos, notes, what)]
    # Rows start at the station's side; without a station, at the side of the other nodes (the
    # headland and tracks the rows are entered from).
    in_rows = {n for _, c in chains for n in c}
    outside = [pos[n] for n in nodes if n not in in_rows]
    station_pos = (
        pos[station]
        if station is not None
        else (
            (sum(p[0] for p in outside) / len(outside), sum(p[1] for p in outside) / len(outside))
            if outside
            else None
        )
    )
    rows = []
    for row in orient_and_name(chains, pos, tags, set(nodes), station_pos):
        if station in row.nodes:
            notes.append(f"row {row.row_id} runs through the station {station}; left as waypoints")
        else:
            rows.append(row)
    if not rows:
        notes.append(NO_ROWS)
    return rows


def import_tmap2(
    data: Any,
    source: str,
    *,
    actions: dict[str, EdgeAction] | None = None,
    station: str | None = None,
    spacing_m: float | None = None,
    station_optional: bool = False,
) -> ImportReport:
    """Convert parsed tmap2 data into our map. ConfigurationError (one line, naming the node or
    edge) for anything we cannot read: a missing pose, an edge to a missing node, a duplicate
    name, an action with no meaning for us (extend ``actions``), no station (unless
    ``station_optional``: then the map has none and ``ImportReport.notes`` says so).

    Of several candidate stations the first by name is taken (a note names the others). Rows
    are found as ``tmap2_rows`` describes; a map with none gets a note (``NO_ROWS``)."""
    table = {**DEFAULT_ACTIONS, **(actions or {})}
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list):
        raise ConfigurationError(
            "not a tmap2 map: expected a mapping with a nodes list", source=source
        )
    name = str(data.get("name") or data.get("pointset") or Path(source).stem)
    tmap = TopoMap(name, source)
    report = ImportReport(tmap)
    nodes, raw_edges = _read_nodes(data, source)
    chosen = _choose_station(nodes, station, station_optional, report)
    parsed = _read_edges(raw_edges, nodes, table, report)
    rows = sorted(_find_rows(nodes, parsed, chosen, report), key=lambda r: _natural(r.row_id))
    row_of: dict[str, str] = {}
    kinds: dict[str, NodeKind] = {}
    for row in rows:
        for n in row.nodes:
            row_of[n] = row.row_id
            kinds[n] = (
                NodeKind.ROW_END if n in (row.nodes[0], row.nodes[-1]) else NodeKind.IMAGE_AREA
            )
    for n, raw in nodes.items():
        kind = NodeKind.STATION if n == chosen else kinds.get(n, NodeKind.WAYPOINT)
        tmap.add_node(Node(n, kind, raw.x, raw.y, raw.yaw, row_of.get(n), raw.restriction))
    for row in rows:
        tmap.add_row(Row(row.row_id, row.nodes[0], row.nodes[-1]))
    in_row = {link: row.row_id for row in rows for link in row.links}
    _add_edges(tmap, report, _inherit_row_speeds(parsed, rows), in_row, spacing_m)
    return report


def _inherit_row_speeds(parsed: list[_RawEdge], rows: list[FoundRow]) -> list[_RawEdge]:
    """Along a row, an edge without a speed takes the one before it in the driving direction:
    ROS 2 topological_navigation merges consecutive edges of one action into one goal, so a
    ``max_speed`` on an aisle's first edge holds for the whole aisle."""
    by_pair = {(e.source, e.target): i for i, e in enumerate(parsed)}
    out = list(parsed)
    for row in rows:
        for order in (row.nodes, row.nodes[::-1]):
            speed: float | None = None
            for a, b in itertools.pairwise(order):
                i = by_pair.get((a, b))
                if i is None:
                    speed = None
                elif out[i].speed is not None:
                    speed = out[i].speed
                elif speed is not None:
                    out[i] = dataclasses.replace(out[i], speed=speed)
    return out


def _add_edges(
    tmap: TopoMap,
    report: ImportReport,
    parsed: list[_RawEdge],
    in_row: dict[frozenset[str], str],
    spacing_m: float | None,
) -> None:
    inserted: dict[frozenset[str], list[str]] = {}
    made_forward = 0
    for e in parsed:
        src, target, eid, action = e.source, e.target, e.edge_id, e.action
        key = f"edge {eid} ({src}->{target})"
        pair = frozenset((src, target))
        row = in_row.get(pair)
        if tmap.graph.has_edge(src, target) or src == target:
            # Real files repeat an edge now and then (or loop on a node); the first one counts.
            report.notes.append(f"{key}: repeats an edge or loops on its node; skipped")
            continue
        if row is not None and action is EdgeAction.FREE:
            # Inside a row the base follows waypoints (section 4), whatever the file's planner.
            action = EdgeAction.FORWARD
            made_forward += 1
        chain = [src, target]
        if row is not None and spacing_m:
            if pair not in inserted:
                inserted[pair] = _insert_image_areas(tmap, report, src, target, row, spacing_m)
            mids = inserted[pair]
            # Names were made walking from the lexically first end; reverse for the other way.
            chain = [src, *(mids if src == min(pair) else mids[::-1]), target]
        if tmap.has_edge_id(eid):
            report.notes.append(
                f"{key}: its edge_id is used by another edge; renamed {src}_{target}"
            )
            eid = f"{src}_{target}"
        try:
            for k, (a, b) in enumerate(itertools.pairwise(chain)):
                part_id = eid if len(chain) == 2 else f"{eid}~{k}"
                tmap.add_edge(
                    a,
                    b,
                    action,
                    edge_id=part_id,
                    row=row,
                    restriction=e.restriction,
                    speed_m_s=e.speed,
                )
        except ValueError as err:
            raise ConfigurationError(str(err), source=tmap.source, key=key) from None
    if made_forward:
        report.notes.append(
            f"{made_forward} in-row edges with a free-navigation action are driven as forward "
            "(waypoint following)"
        )


def _insert_image_areas(
    tmap: TopoMap, report: ImportReport, a: str, b: str, row: str, spacing_m: float
) -> list[str]:
    first, second = sorted((a, b))
    p, q = tmap.node(first), tmap.node(second)
    length = math.hypot(q.x_m - p.x_m, q.y_m - p.y_m)
    parts = max(1, math.ceil((length - TILE_SLACK_M) / spacing_m))
    names: list[str] = []
    for k in range(1, parts):
        f = k / parts
        name = f"{first}~{second}~{k}"
        tmap.add_node(
            Node(
                name,
                NodeKind.IMAGE_AREA,
                p.x_m + f * (q.x_m - p.x_m),
                p.y_m + f * (q.y_m - p.y_m),
                p.yaw_rad,
                row,
                p.restriction,
            )
        )
        names.append(name)
    report.inserted_image_areas += len(names)
    return names


def load_tmap2(
    path: str | Path,
    *,
    actions: dict[str, EdgeAction] | None = None,
    station: str | None = None,
    spacing_m: float | None = None,
    station_optional: bool = False,
) -> ImportReport:
    """Read and convert a tmap2 file (the explicit loader); see ``import_tmap2``."""
    problem = wrong_kind(path, "an LCAS tmap2 map", ("an LCAS tmap2 map",))
    if problem is not None:
        raise ConfigurationError(problem, source=str(path))
    data = read_yaml(path, "tmap2 map")
    return import_tmap2(
        data,
        str(path),
        actions=actions,
        station=station,
        spacing_m=spacing_m,
        station_optional=station_optional,
    )
