"""Graph checks of a topological map, each problem one line naming the node, edge or row.

What is checked (structural problems such as missing nodes or unknown actions are caught when the
file is parsed):
- exactly one charging station;
- rows: declared ends exist, are row ends of that row; row-tagged nodes belong to a declared row;
  in-row edges join nodes of their row;
- a row whose one-way edges make it a dead end (a node inside it that its edges lead into but not
  on, or no way to drive it from one end to the other);
- every node usable by the robot type can be reached from the station and can return to it;
- optionally, image areas spaced no wider than the camera's view (no unseen strip of plants).
"""

from __future__ import annotations

import itertools

import networkx as nx

from harvestbot.core.errors import ConfigurationError
from harvestbot.navigation.model import NodeKind, TopoMap
from harvestbot.navigation.routing import admissible_graph

#: Map files store coordinates to 0.1 mm; spacing within a millimetre of the view is not a gap.
SPACING_TOLERANCE_M = 0.001


def _err(tmap: TopoMap, key: str, message: str) -> ConfigurationError:
    return ConfigurationError(message, source=tmap.source, key=key)


def map_problems(
    tmap: TopoMap, *, robot_type: str | None = None, max_image_spacing_m: float | None = None
) -> list[ConfigurationError]:
    """Every problem found, in a stable order (station, rows, reachability, spacing)."""
    problems: list[ConfigurationError] = []
    stations = [n.name for n in tmap.nodes() if n.kind is NodeKind.STATION]
    if not stations:
        problems.append(_err(tmap, "nodes", "no node of kind station (the charging station)"))
        return problems
    if len(stations) > 1:
        problems.append(
            _err(tmap, f"node {stations[1]}", f"a second charging station (first: {stations[0]})")
        )
    problems += _row_problems(tmap)
    graph = admissible_graph(tmap, robot_type)
    station = stations[0]
    if station not in graph:
        problems.append(_err(tmap, f"node {station}", "the station is restricted for this robot"))
        return problems
    reach = nx.descendants(graph, station) | {station}
    back = nx.ancestors(graph, station) | {station}
    for name in graph.nodes:
        if name not in reach:
            problems.append(_err(tmap, f"node {name}", f"cannot be reached from {station}"))
        elif name not in back:
            problems.append(_err(tmap, f"node {name}", f"cannot return to {station}"))
    if max_image_spacing_m is not None:
        problems += _spacing_problems(tmap, max_image_spacing_m)
    return problems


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
    for row_id in tmap.rows:
        stops = [n for n in tmap.row_nodes(row_id) if n.kind is NodeKind.IMAGE_AREA]
        row = tmap.rows[row_id]
        for a, b in itertools.pairwise(stops):
            gap_m = (tmap.row_offset_mm(row, b) - tmap.row_offset_mm(row, a)) / 1000.0
            if gap_m > max_spacing_m + SPACING_TOLERANCE_M:
                problems.append(
                    _err(
                        tmap,
                        f"row {row_id}",
                        f"image areas {a.name} and {b.name} are {gap_m:.2f} m apart, more than "
                        f"the camera's view width {max_spacing_m:.2f} m (plants between unseen)",
                    )
                )
    return problems


def validate_map(
    tmap: TopoMap, *, robot_type: str | None = None, max_image_spacing_m: float | None = None
) -> TopoMap:
    """Raise the first problem of ``map_problems`` as a ConfigurationError; returns the map."""
    problems = map_problems(tmap, robot_type=robot_type, max_image_spacing_m=max_image_spacing_m)
    if problems:
        first = problems[0]
        if len(problems) > 1:
            raise ConfigurationError(f"{first} [and {len(problems) - 1} more problem(s)]") from None
        raise first
    return tmap
