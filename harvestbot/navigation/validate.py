"""Graph checks of a topological map, each problem one line naming the node, edge or row.

What is checked (structural problems such as missing nodes or unknown actions are caught when the
file is parsed):
- exactly one charging station;
- rows: declared ends exist, are row ends of that row; row-tagged nodes belong to a declared row;
  in-row edges join nodes of their row;
- a row whose one-way edges make it a dead end (a node inside it that its edges lead into but not
  on, or no way to drive it from one end to the other);
- optionally, image areas spaced no wider than the camera's view (no unseen strip of plants).

Reachability is not an error: a farm map is often used in part, each robot type on the rows its
restrictions leave it (a real LCAS farm restricts most edges to ``robot_short`` or ``robot_tall``).
``reachability_warnings`` names, per robot type, the parts of the map the robot cannot reach from
the station or cannot return from; routes and tours fail only for what they cannot reach.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import networkx as nx

from harvestbot.core.errors import ConfigurationError
from harvestbot.navigation.model import NodeKind, TopoMap
from harvestbot.navigation.restrictions import normalise_robot_type
from harvestbot.navigation.routing import admissible_graph

#: Map files store coordinates to 0.1 mm; spacing within a millimetre of the view is not a gap.
SPACING_TOLERANCE_M = 0.001


def _err(tmap: TopoMap, key: str, message: str) -> ConfigurationError:
    return ConfigurationError(message, source=tmap.source, key=key)


def map_problems(
    tmap: TopoMap, *, max_image_spacing_m: float | None = None, require_station: bool = True
) -> list[ConfigurationError]:
    """Every problem found, in a stable order (station, rows, spacing); what a robot type can
    reach is not a problem of the map (``reachability_warnings``). ``require_station=False``
    accepts a map without a station (an imported farm map before one is named)."""
    problems: list[ConfigurationError] = []
    stations = [n.name for n in tmap.nodes() if n.kind is NodeKind.STATION]
    if not stations and require_station:
        problems.append(_err(tmap, "nodes", "no node of kind station (the charging station)"))
        return problems
    if len(stations) > 1:
        problems.append(
            _err(tmap, f"node {stations[1]}", f"a second charging station (first: {stations[0]})")
        )
    problems += _row_problems(tmap)
    if max_image_spacing_m is not None:
        problems += _spacing_problems(tmap, max_image_spacing_m)
    return problems


def harvest_problems(tmap: TopoMap) -> list[str]:
    """Why a valid map cannot support a harvest tour at all (no station, no rows, no image
    areas), each with what to do; empty when it can. Robot types are not considered."""
    problems: list[str] = []
    if not any(n.kind is NodeKind.STATION for n in tmap.nodes()):
        problems.append(
            "it has no charging station: tag one charging_station in the map, or name it with "
            '--station NODE (docs/maps.md, "Preparing a farm\'s map")'
        )
    if not tmap.rows:
        problems.append(
            "no rows found (no row:<ID> tags, no row_traversal chains, no node names indexed "
            "along rows like <row>-c<k>): "
            "tag the rows' nodes (docs/maps.md, \"Preparing a farm's map\")"
        )
    elif not any(n.kind is NodeKind.IMAGE_AREA for n in tmap.nodes()):
        problems.append(
            f"its {len(tmap.rows)} row(s) have no image areas (only their two ends): give the "
            "rows nodes along the table, or import with the camera's image spacing"
        )
    return problems


def robot_types_named(tmap: TopoMap) -> list[str]:
    """The robot types the map's restrictions name (``robot_short`` -> ``short``), sorted."""
    found: set[str] = set()
    restrictions = [n.restriction for n in tmap.nodes()] + [e.restriction for e in tmap.edges()]
    for restriction in set(restrictions):
        for atom in restriction.atoms():
            if atom.lower().startswith("robot_"):
                found.add(normalise_robot_type(atom))
    return sorted(found)


def reachability_warnings(tmap: TopoMap, robot_type: str | None) -> list[str]:
    """One line per part of the map that ``robot_type`` may use but cannot reach from the station
    (or cannot return from), naming its rows and nodes; empty when it can use all of its part."""
    who = "any robot" if robot_type is None else f"robot type {normalise_robot_type(robot_type)}"
    try:
        station = tmap.station.name
    except KeyError:
        return []  # map_problems reports the missing station
    graph = admissible_graph(tmap, robot_type)
    if station not in graph:
        return [f"{who}: the station {station} is restricted for it, so it can use none of the map"]
    reach, back = _reach_and_back(graph, station)
    lines: list[str] = []
    for nodes, what in (
        (set(graph.nodes) - reach, f"cannot be reached from {station}"),
        (reach - back, f"can be reached from {station} but cannot return to it"),
    ):
        for part in _parts(tmap.graph, nodes):
            lines.append(f"{who}: {_describe(tmap, part)} {what}")
    return lines


def round_trip_nodes(tmap: TopoMap, robot_type: str | None) -> set[str]:
    """The nodes ``robot_type`` can drive to from the station and back (the part it can use)."""
    graph = admissible_graph(tmap, robot_type)
    station = tmap.station.name
    if station not in graph:
        return set()
    reach, back = _reach_and_back(graph, station)
    return reach & back


def _reach_and_back(graph: nx.DiGraph, station: str) -> tuple[set[str], set[str]]:
    reach: set[str] = nx.descendants(graph, station) | {station}
    back: set[str] = nx.ancestors(graph, station) | {station}
    return reach, back


def _parts(graph: nx.DiGraph, nodes: set[str]) -> list[list[str]]:
    """The pieces of ``nodes`` joined by any of the map's edges (whichever robot may use them,
    so a tunnel is one piece), largest first."""
    pieces = nx.weakly_connected_components(graph.subgraph(nodes))
    return sorted((sorted(p) for p in pieces), key=lambda p: (-len(p), p[0]))


#: At most this many node names in one warning (then "and N more").
_NAMES_SHOWN = 6


def _describe(tmap: TopoMap, part: list[str]) -> str:
    rows: dict[str, int] = {}
    loose: list[str] = []
    for name in part:
        row = tmap.node(name).row
        if row is None:
            loose.append(name)
        else:
            rows[row] = rows.get(row, 0) + 1
    bits = []
    for row_id, count in sorted(rows.items()):
        total = len(tmap.row_nodes(row_id))
        bits.append(f"row {row_id}" + ("" if count == total else f" ({count} of {total} nodes)"))
    bits += _names(loose)
    return f"{len(part)} node{'s' if len(part) != 1 else ''} ({', '.join(bits)})"


def _names(names: Iterable[str]) -> list[str]:
    names = list(names)
    if len(names) <= _NAMES_SHOWN:
        return names
    return [*names[:_NAMES_SHOWN], f"and {len(names) - _NAMES_SHOWN} more"]


def _row_problems(tmap: TopoMap) -> list[ConfigurationError]:
    problems: list[ConfigurationError] = []
    for n in tmap.nodes():
        if n.kind in (NodeKind.ROW_END, NodeKind.IMAGE_AREA) and n.row is None:
            problems.append(_err(tmap, f"node {n.name}", f"a {n.kind.value} needs a row"))
        elif n.row is not None and n.row not in tmap.rows:
            problems.append(_err(tmap, f"node {n.name}", f"names an undeclared row {n.row!r}"))
    for e in tmap.edges():
        if e.row is None:
            continue
        key = f"edge {e.edge_id} ({e.source}->{e.target})"
        if e.row not in tmap.rows:
            problems.append(_err(tmap, key, f"names an undeclared row {e.row!r}"))
            continue
        for end in (e.source, e.target):
            if tmap.node(end).row != e.row:
                problems.append(_err(tmap, key, f"is in row {e.row} but {end} is not"))
    if problems:
        return problems
    members: dict[str, list[str]] = {r: [] for r in tmap.rows}
    for n in tmap.nodes():
        if n.row is not None:
            members[n.row].append(n.name)
    row_edges: dict[str, list[tuple[str, str]]] = {r: [] for r in tmap.rows}
    for e in tmap.edges():
        if e.row is not None:
            row_edges[e.row].append((e.source, e.target))
    for row in tmap.rows.values():
        key = f"row {row.row_id}"
        bad = False
        for end in (row.start, row.end):
            if not tmap.has_node(end):
                problems.append(_err(tmap, key, f"names a missing end node {end!r}"))
                bad = True
            elif tmap.node(end).kind is not NodeKind.ROW_END or tmap.node(end).row != row.row_id:
                problems.append(_err(tmap, key, f"end {end} is not a row_end of this row"))
                bad = True
        if not bad:
            problems += _dead_end_problems(
                tmap, row.row_id, members[row.row_id], row_edges[row.row_id]
            )
    return problems


def _dead_end_problems(
    tmap: TopoMap, row_id: str, members: list[str], edges: list[tuple[str, str]]
) -> list[ConfigurationError]:
    row = tmap.rows[row_id]
    inside = nx.DiGraph()
    inside.add_nodes_from(members)
    inside.add_edges_from(edges)
    key = f"row {row_id}"
    for name in members:
        if name in (row.start, row.end):
            continue
        if inside.out_degree(name) == 0:
            into = ", ".join(sorted(inside.predecessors(name))) or "nothing"
            return [
                _err(
                    tmap,
                    key,
                    f"dead end at node {name}: one-way edges lead into it (from {into}) "
                    "but none lead on",
                )
            ]
        if inside.in_degree(name) == 0:
            return [_err(tmap, key, f"node {name} cannot be entered: its row edges all lead out")]
    for end, other in ((row.end, row.start), (row.start, row.end)):
        leaves = any(b not in inside for b in tmap.graph.successors(end))
        if nx.has_path(inside, other, end) and inside.out_degree(end) == 0 and not leaves:
            return [
                _err(
                    tmap,
                    key,
                    f"dead end at {end}: its one-way edges lead there and nothing leaves it",
                )
            ]
    if not (nx.has_path(inside, row.start, row.end) or nx.has_path(inside, row.end, row.start)):
        return [_err(tmap, key, f"its edges do not lead from {row.start} to {row.end} either way")]
    return []


def _spacing_problems(tmap: TopoMap, max_spacing_m: float) -> list[ConfigurationError]:
    problems: list[ConfigurationError] = []
    by_row: dict[str, list[tuple[float, str]]] = {row_id: [] for row_id in tmap.rows}
    for n in tmap.nodes():  # one pass: a farm has hundreds of rows
        if n.kind is NodeKind.IMAGE_AREA and n.row in by_row:
            by_row[n.row].append((tmap.row_offset_mm(tmap.rows[n.row], n), n.name))
    for row_id, stops in by_row.items():
        stops.sort()
        for (a_mm, a), (b_mm, b) in itertools.pairwise(stops):
            gap_m = (b_mm - a_mm) / 1000.0
            if gap_m > max_spacing_m + SPACING_TOLERANCE_M:
                problems.append(
                    _err(
                        tmap,
                        f"row {row_id}",
                        f"image areas {a} and {b} are {gap_m:.2f} m apart, more than "
                        f"the camera's view width {max_spacing_m:.2f} m (plants between unseen)",
                    )
                )
    return problems


def validate_map(
    tmap: TopoMap, *, max_image_spacing_m: float | None = None, require_station: bool = True
) -> TopoMap:
    """Raise the first problem of ``map_problems`` as a ConfigurationError; returns the map."""
    problems = map_problems(
        tmap, max_image_spacing_m=max_image_spacing_m, require_station=require_station
    )
    if problems:
        first = problems[0]
        if len(problems) > 1:
            raise ConfigurationError(f"{first} [and {len(problems) - 1} more problem(s)]") from None
        raise first
    return tmap
