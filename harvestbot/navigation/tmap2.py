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

The import maps LCAS actions onto ours (``DEFAULT_ACTIONS``, extendable per call), keeps every
planning restriction as an expression, and finds rows as the chains of in-row (``row_traversal``)
edges: a chain's two ends become row ends, its inner nodes image areas. With ``spacing_m`` set,
in-row links longer than the camera's view are split by extra image-area nodes so that
consecutive images leave no gap.
"""

from __future__ import annotations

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
    "dock": EdgeAction.DOCK,
    "docking": EdgeAction.DOCK,
}
#: LCAS actions that drive along a row (their chains are the rows).
ROW_ACTIONS = frozenset({"row_traversal"})
#: What marks a charging station in LCAS files (``meta.tag`` or ``properties.semantics``).
STATION_TAGS = frozenset({"charging_station", "charging", "station", "dock"})
_STATION_NAME = re.compile(r"charg|station|dock", re.IGNORECASE)


@dataclass
class ImportReport:
    """The imported map and what the import did."""

    tmap: TopoMap
    lcas_actions: dict[str, int] = field(default_factory=dict)
    inserted_image_areas: int = 0
    notes: list[str] = field(default_factory=list)


def _yaw_from_quaternion(q: Any) -> float:
    if not isinstance(q, dict):
        return 0.0
    w, x, y, z = (float(q.get(k, 0.0) or 0.0) for k in ("w", "x", "y", "z"))
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _restriction_of(entry: dict[str, Any], source: str, key: str) -> Restriction:
    value: Any = entry.get("restrictions_planning")
    if value is None and isinstance(entry.get("restrictions"), dict):
        robot = str(entry["restrictions"].get("robot_type") or "").strip()
        value = " | ".join(f"robot_{t.strip()}" for t in robot.split(",") if t.strip()) or "True"
    try:
        return parse_restriction(value)
    except RestrictionSyntaxError as e:
        raise ConfigurationError(str(e), source=source, key=key) from None


def _speed_of(edge: dict[str, Any]) -> float | None:
    for holder in (edge.get("properties"), edge.get("config")):
        if isinstance(holder, dict):
            for k in ("max_speed", "top_vel"):
                v = holder.get(k)
                if isinstance(v, int | float) and not isinstance(v, bool) and v > 0:
                    return float(v)
    return None


def _is_station(name: str, meta: dict[str, Any], props: dict[str, Any]) -> bool:
    tags = meta.get("tag") or []
    if isinstance(tags, str):
        tags = [tags]
    semantics = str(props.get("semantics", ""))
    return (
        bool(STATION_TAGS & {str(t).lower() for t in tags})
        or semantics in STATION_TAGS
        or (bool(_STATION_NAME.search(name)))
    )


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
    return x, y, _yaw_from_quaternion(pose.get("orientation"))


def _row_id_for(names: list[str], taken: set[str], index: int) -> str:
    # The part before the last separator: ``r1.5`` for ``r1.5-ca``, ``t1-r2`` for ``t1-r2-c3``.
    prefixes = {re.split(r"[-_](?=[^-_]*$)", n, maxsplit=1)[0] for n in names}
    if len(prefixes) == 1:
        (prefix,) = prefixes
        if prefix and prefix not in taken and prefix not in names:
            return prefix
    return f"row{index}"


def import_tmap2(
    data: Any,
    source: str,
    *,
    actions: dict[str, EdgeAction] | None = None,
    station: str | None = None,
    spacing_m: float | None = None,
) -> ImportReport:
    """Convert parsed tmap2 data into our map. ConfigurationError (one line, naming the node or
    edge) for anything we cannot read: a missing pose, an edge to a missing node, a duplicate
    name, an action with no meaning for us (extend ``actions``), no or several stations."""
    table = {**DEFAULT_ACTIONS, **(actions or {})}
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list):
        raise ConfigurationError(
            "not a tmap2 map: expected a mapping with a nodes list", source=source
        )
    name = str(data.get("name") or data.get("pointset") or Path(source).stem)
    tmap = TopoMap(name, source)
    report = ImportReport(tmap)
    raw_edges: list[tuple[str, dict[str, Any], str]] = []
    stations: list[str] = []
    nodes: dict[str, tuple[float, float, float, Restriction]] = {}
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
        nodes[node_name] = (x, y, yaw, _restriction_of(node, source, key))
        props_raw = node.get("properties")
        props: dict[str, Any] = props_raw if isinstance(props_raw, dict) else {}
        if station is None and _is_station(node_name, meta, props):
            stations.append(node_name)
        for j, edge in enumerate(node.get("edges") or []):
            if not isinstance(edge, dict) or "node" not in edge:
                raise ConfigurationError(
                    "edge without a target node", source=source, key=f"{key} edges[{j}]"
                )
            eid = str(edge.get("edge_id") or f"{node_name}_{edge['node']}")
            raw_edges.append((node_name, edge, eid))
    if station is not None:
        if station not in nodes:
            raise ConfigurationError(f"no node {station!r} to be the station", source=source)
        stations = [station]
    if not stations:
        raise ConfigurationError(
            "no charging station found (no node tagged charging_station); name one with "
            "--station NODE",
            source=source,
        )
    if len(stations) > 1:
        raise ConfigurationError(
            f"several candidate stations ({', '.join(stations)}); choose one with --station NODE",
            source=source,
        )
    # Rows: chains of in-row edges.
    links = nx.Graph()
    parsed: list[tuple[str, str, str, EdgeAction, Restriction, float | None, str]] = []
    for src, edge, eid in raw_edges:
        key = f"edge {eid} ({src}->{edge['node']})"
        target = str(edge["node"])
        if target not in nodes:
            raise ConfigurationError(f"goes to a missing node {target!r}", source=source, key=key)
        lcas = str(edge.get("action", "move_base"))
        report.lcas_actions[lcas] = report.lcas_actions.get(lcas, 0) + 1
        if lcas not in table:
            raise ConfigurationError(
                f"action {lcas!r} has no meaning here (known: {', '.join(sorted(table))}); map "
                f"it with --action {lcas}=forward|sideways|reverse|free|dock",
                source=source,
                key=key,
            )
        parsed.append(
            (
                src,
                target,
                eid,
                table[lcas],
                _restriction_of(edge, source, key),
                _speed_of(edge),
                lcas,
            )
        )
        if lcas in ROW_ACTIONS:
            links.add_edge(src, target)
    row_of: dict[str, str] = {}
    kinds: dict[str, NodeKind] = {}
    rows: list[Row] = []
    components = sorted((sorted(c) for c in nx.connected_components(links)), key=lambda c: c[0])
    taken: set[str] = set(nodes)
    for index, members in enumerate(components, start=1):
        sub = links.subgraph(members)
        ends = sorted(n for n in members if sub.degree(n) <= 1)
        if len(members) < 2 or len(ends) != 2 or sub.number_of_edges() != len(members) - 1:
            report.notes.append(
                f"in-row edges around {members[0]} do not form a simple chain; left as waypoints"
            )
            continue
        row_id = _row_id_for(members, taken, index)
        taken.add(row_id)
        rows.append(Row(row_id, ends[0], ends[1]))
        for n in members:
            row_of[n] = row_id
            kinds[n] = NodeKind.ROW_END if n in ends else NodeKind.IMAGE_AREA
    for n, (x, y, yaw, restriction) in nodes.items():
        kind = NodeKind.STATION if n == stations[0] else kinds.get(n, NodeKind.WAYPOINT)
        tmap.add_node(Node(n, kind, x, y, yaw, row_of.get(n), restriction))
    for row in rows:
        tmap.add_row(row)
    _add_edges(tmap, report, parsed, row_of, spacing_m)
    return report


def _add_edges(
    tmap: TopoMap,
    report: ImportReport,
    parsed: list[tuple[str, str, str, EdgeAction, Restriction, float | None, str]],
    row_of: dict[str, str],
    spacing_m: float | None,
) -> None:
    inserted: dict[frozenset[str], list[str]] = {}
    for src, target, eid, action, restriction, speed, lcas in parsed:
        key = f"edge {eid} ({src}->{target})"
        row = (
            row_of.get(src)
            if lcas in ROW_ACTIONS and row_of.get(src) == row_of.get(target)
            else None
        )
        if tmap.graph.has_edge(src, target) or src == target:
            # Real files repeat an edge now and then (or loop on a node); the first one counts.
            report.notes.append(f"{key}: repeats an edge or loops on its node; skipped")
            continue
        chain = [src, target]
        if row is not None and spacing_m:
            pair = frozenset((src, target))
            if pair not in inserted:
                inserted[pair] = _insert_image_areas(tmap, report, src, target, row, spacing_m)
            mids = inserted[pair]
            # Names were made walking from the lexically first end; reverse for the other way.
            chain = [src, *(mids if src == min(pair) else mids[::-1]), target]
        try:
            for k, (a, b) in enumerate(itertools.pairwise(chain)):
                part_id = eid if len(chain) == 2 else f"{eid}~{k}"
                tmap.add_edge(
                    a, b, action, edge_id=part_id, row=row, restriction=restriction, speed_m_s=speed
                )
        except ValueError as e:
            raise ConfigurationError(str(e), source=tmap.source, key=key) from None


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
) -> ImportReport:
    """Read and convert a tmap2 file (the explicit loader); see ``import_tmap2``."""
    problem = wrong_kind(path, "an LCAS tmap2 map", ("an LCAS tmap2 map",))
    if problem is not None:
        raise ConfigurationError(problem, source=str(path))
    data = read_yaml(path, "tmap2 map")
    return import_tmap2(data, str(path), actions=actions, station=station, spacing_m=spacing_m)


def synthesize_tmap2(
    rows: int,
    nodes_per_row: int,
    *,
    row_pitch_m: float = 1.6,
    node_spacing_m: float = 3.0,
    tall_rows: tuple[int, ...] = (),
    name: str = "synthetic_polytunnel",
) -> dict[str, Any]:
    """An LCAS-style tmap2 map as data (for the sample fixture, tests and the import benchmark).

    Shaped like LCAS's strawberry-polytunnel maps: rows ``r<k>`` of nodes ``r<k>-ca`` (headland
    end), ``r<k>-c<i>``, ``r<k>-cz`` joined by two-way ``row_traversal`` edges; ``row_change``
    between neighbouring row ends; a headland chain of ``WayPoint<k>`` nodes with
    ``NavigateToPose`` edges into the rows (straight and diagonal); a ``ChargingStation`` tagged
    ``charging_station``. Rows in ``tall_rows`` carry ``restrictions_planning: robot_tall``, the
    others ``robot_short``; headland edges ``'True'``. Every node shares one ``goal`` and one
    ``verts`` object, so a YAML dump writes them once with an anchor and then as aliases, as
    real files do. Node count: rows * nodes_per_row + (rows - 1) + 1.
    """
    goal = {"target_pose": {"header": {"frame_id": "$node.parent_frame"}, "pose": "$node.pose"}}
    verts = [
        {"x": round(0.69 * math.cos(a), 6), "y": round(0.69 * math.sin(a), 6)}
        for a in (math.pi / 8 + k * math.pi / 4 for k in range(8))
    ]
    props = {"xy_goal_tolerance": 0.3, "yaw_goal_tolerance": 0.1}
    entries: dict[str, dict[str, Any]] = {}

    def add(node: str, x: float, y: float, yaw: float, restriction: str, tag: str | None) -> None:
        meta: dict[str, Any] = {"map": name, "node": node, "pointset": name}
        if tag:
            meta["tag"] = [tag]
        entries[node] = {
            "meta": meta,
            "node": {
                "edges": [],
                "localise_by_topic": "",
                "name": node,
                "parent_frame": "map",
                "pose": {
                    "orientation": {
                        "w": math.cos(yaw / 2),
                        "x": 0.0,
                        "y": 0.0,
                        "z": math.sin(yaw / 2),
                    },
                    "position": {"x": round(x, 4), "y": round(y, 4), "z": 0.0},
                },
                "properties": props,
                "restrictions_planning": restriction,
                "restrictions_runtime": "obstacleFree_1",
                "verts": verts,
            },
        }

    def link(a: str, b: str, action: str, restriction: str) -> None:
        entries[a]["node"]["edges"].append(
            {
                "action": action,
                "action_type": "geometry_msgs/PoseStamped",
                "config": [],
                "edge_id": f"{a}_{b}",
                "fail_policy": "fail",
                "fluid_navigation": True,
                "goal": goal,
                "node": b,
                "recovery_behaviours_config": "",
                "restrictions_planning": restriction,
                "restrictions_runtime": "obstacleFree_1",
            }
        )

    if nodes_per_row < 3:
        raise ValueError("a row needs at least 3 nodes (two ends and one inside)")
    add("ChargingStation", -3.0, -4.0, math.pi / 2, "True", "charging_station")
    for r in range(rows):
        restriction = "robot_tall" if r in tall_rows else "robot_short"
        names = [f"r{r}-ca"] + [f"r{r}-c{i}" for i in range(nodes_per_row - 2)] + [f"r{r}-cz"]
        for i, n in enumerate(names):
            add(n, r * row_pitch_m, i * node_spacing_m, math.pi / 2, restriction, None)
        for a, b in itertools.pairwise(names):
            link(a, b, "row_traversal", restriction)
            link(b, a, "row_traversal", restriction)
        if r < rows - 1:
            add(f"WayPoint{r}", (r + 0.5) * row_pitch_m, -2.0, 0.0, "True", None)
    for r in range(rows - 1):
        for end in ("ca", "cz"):
            link(f"r{r}-{end}", f"r{r + 1}-{end}", "row_change", "True")
            link(f"r{r + 1}-{end}", f"r{r}-{end}", "row_change", "True")
        wp = f"WayPoint{r}"
        for row_end in (f"r{r}-ca", f"r{r + 1}-ca"):
            link(wp, row_end, "NavigateToPose", "True")
            link(row_end, wp, "NavigateToPose", "True")
        if r > 0:
            link(wp, f"WayPoint{r - 1}", "NavigateToPose", "True")
            link(f"WayPoint{r - 1}", wp, "NavigateToPose", "True")
    first = "WayPoint0" if rows > 1 else "r0-ca"
    link("ChargingStation", first, "NavigateToPose", "True")
    link(first, "ChargingStation", "NavigateToPose", "True")
    return {
        "meta": {"last_updated": "2026-12-14_00-00-00"},
        "metric_map": name,
        "name": name,
        "nodes": list(entries.values()),
        "pointset": name,
        "transformation": {
            "child": "topo_map",
            "parent": "map",
            "rotation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        },
    }
