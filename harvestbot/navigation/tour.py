"""The harvest tour: from the station through every row holding image areas, then back.

Each row is driven once from one row end to the other along its in-row edges, stopping at its
image areas in driving order; one-way rows are driven the way their edges point, two-way rows in
whichever direction is nearer. Rows are taken nearest-first (greedy on route length from where
the base is), which for a tunnel of parallel rows gives the serpentine of the paper's video. The
legs between rows and to and from the station are shortest routes. Everything honours one-way
edges and the planning restrictions of the robot type.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Collection
from dataclasses import dataclass

import networkx as nx

from harvestbot.core.errors import PlanningError
from harvestbot.navigation.model import NodeKind, TopoMap
from harvestbot.navigation.routing import Leg, admissible_graph, route_along


@dataclass(frozen=True, slots=True)
class ImageStop:
    """An image area on the tour: where the base stops so the arms can pick.

    ``offset_mm`` is the base's offset along the row in the row frame (docs/conventions.md:
    ``x_arm = x_row - offset_mm``); ``leg_index`` is the index of the leg that arrives here;
    ``direction`` is +1 when the row is driven from its start towards its end, else -1.
    """

    node: str
    row: str
    offset_mm: float
    leg_index: int
    direction: int


@dataclass(frozen=True, slots=True)
class TourSegment:
    """The legs to drive before stopping at ``stop`` (None: the last segment, to the station)."""

    legs: tuple[Leg, ...]
    stop: ImageStop | None


@dataclass(frozen=True, slots=True)
class Tour:
    """The whole harvest tour for one robot type."""

    start: str
    finish: str
    rows: tuple[str, ...]
    legs: tuple[Leg, ...]
    stops: tuple[ImageStop, ...]
    #: With ``partial``: the rows with image areas left out, each with the reason (which names
    #: no row, so that rows left out for the same reason are listed together).
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def length_m(self) -> float:
        """Total driven length."""
        return math.fsum(leg.length_m for leg in self.legs)

    def segments(self) -> list[TourSegment]:
        """The tour cut at its image areas: drive ``legs``, stop at ``stop``, repeat."""
        out: list[TourSegment] = []
        first = 0
        for stop in self.stops:
            out.append(TourSegment(self.legs[first : stop.leg_index + 1], stop))
            first = stop.leg_index + 1
        out.append(TourSegment(self.legs[first:], None))
        return out


@dataclass(frozen=True, slots=True)
class _Traversal:
    row: str
    path: tuple[str, ...]
    direction: int

    @property
    def entry(self) -> str:
        return self.path[0]

    @property
    def exit(self) -> str:
        return self.path[-1]


def _row_parts(
    tmap: TopoMap, graph: nx.DiGraph
) -> tuple[dict[str, nx.DiGraph], dict[str, set[str]]]:
    """For every row, its usable in-row edges and its usable image areas (one pass each over the
    map: a farm has hundreds of rows)."""
    inside: dict[str, nx.DiGraph] = {row_id: nx.DiGraph() for row_id in tmap.rows}
    for a, b, d in graph.edges(data=True):
        row = d["edge"].row
        if row in inside:
            inside[row].add_edge(a, b, length=d["length"])
    stops: dict[str, set[str]] = {row_id: set() for row_id in tmap.rows}
    for name, d in graph.nodes(data=True):
        node = d["node"]
        if node.kind is NodeKind.IMAGE_AREA and node.row in stops:
            stops[node.row].add(name)
    return inside, stops


def _traversals(
    tmap: TopoMap, inside: nx.DiGraph, wanted: set[str], row_id: str
) -> list[_Traversal]:
    row = tmap.rows[row_id]
    found: list[_Traversal] = []
    for a, b, direction in ((row.start, row.end, 1), (row.end, row.start, -1)):
        if a not in inside or b not in inside:
            continue
        try:
            path = nx.shortest_path(inside, a, b, weight="length")
        except nx.NetworkXNoPath:
            continue
        if wanted <= set(path):
            found.append(_Traversal(row_id, tuple(path), direction))
    return found


def _nearest(graph: nx.DiGraph, source: str, targets: set[str]) -> tuple[float, list[str]] | None:
    """Dijkstra from ``source`` stopping at the first of ``targets`` settled: its distance and
    path (None when none is reachable). The greedy tour asks this once per row, so stopping
    early keeps a large farm's tour fast."""
    dist = {source: 0.0}
    prev: dict[str, str] = {}
    heap = [(0.0, source)]
    done: set[str] = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        if u in targets:
            path = [u]
            while path[-1] != source:
                path.append(prev[path[-1]])
            return d, path[::-1]
        done.add(u)
        for v, data in graph.adj[u].items():
            nd = d + data["length"]
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
    return None


def harvest_tour(
    tmap: TopoMap,
    robot_type: str | None,
    *,
    start: str | None = None,
    partial: bool = False,
    rows: Collection[str] | None = None,
) -> Tour:
    """The harvest tour from ``start`` (default: the station) back to the station, over every
    row of the map or only ``rows`` (a simulated farm that plants some rows of a farm's map).

    Raises PlanningError naming the row or node when a row with image areas cannot be driven end
    to end, or a row or the station cannot be reached. With ``partial`` the tour covers the rows
    the robot can drive and reach from ``start`` and lists the others in ``Tour.skipped`` (a farm
    map used in part); it still fails when it cannot start or get back to the station.
    """
    graph = admissible_graph(tmap, robot_type)
    try:
        station = tmap.station.name
    except KeyError:
        raise PlanningError(
            f"map {tmap.name} has no charging station, where a tour starts and ends (name one "
            "with --station NODE; docs/maps.md)"
        ) from None
    if not any(n.kind is NodeKind.IMAGE_AREA and n.row is not None for n in tmap.nodes()):
        raise PlanningError(
            f"map {tmap.name} has no rows with image areas: nothing to harvest ("
            f"{len(tmap.rows)} rows; `harvestbot map check` says why, docs/maps.md how to tag "
            "them)"
        )
    here = start or station
    if not tmap.has_node(here):
        raise PlanningError(f"map {tmap.name}: start: {tmap.unknown_node(here)}")
    if here not in graph:
        raise PlanningError(
            f"map {tmap.name}: start node {here} is restricted for robot type {robot_type}"
        )
    reachable = nx.descendants(graph, here) | {here}
    home = nx.ancestors(graph, station) | {station}
    inside, row_stops = _row_parts(tmap, graph)
    options: dict[str, list[_Traversal]] = {}
    skipped: list[tuple[str, str]] = []
    for row_id in tmap.rows:
        if not row_stops[row_id] or (rows is not None and row_id not in rows):
            continue
        found = _traversals(tmap, inside[row_id], row_stops[row_id], row_id)
        if not found:
            reason = (
                f"cannot be driven end to end past all its image areas by robot type {robot_type}"
            )
            if not partial:
                raise PlanningError(f"map {tmap.name}: row {row_id} {reason}")
            if inside[row_id].number_of_edges() == 0:
                reason = f"no in-row edge is open to robot type {robot_type}"
            skipped.append((row_id, reason))
            continue
        if partial and not any(t.entry in reachable for t in found):
            entries = sorted({t.entry for t in found})
            if len(entries) == 1:
                why = f"its end {entries[0]} cannot be reached from {here}"
            else:
                why = f"neither of its ends {' nor '.join(entries)} can be reached from {here}"
            skipped.append((row_id, why))
            continue
        if partial and not any(t.exit in home for t in found):
            exits = sorted({t.exit for t in found})
            skipped.append(
                (
                    row_id,
                    f"from its far end{'s' if len(exits) > 1 else ''} {' and '.join(exits)} "
                    f"there is no way back to {station}",
                )
            )
            continue
        options[row_id] = found
    path: list[str] = [here]
    stops: list[ImageStop] = []
    order: list[str] = []
    while options:
        by_entry: dict[str, list[_Traversal]] = {}
        for found in options.values():
            for t in found:
                by_entry.setdefault(t.entry, []).append(t)
        nearest = _nearest(graph, here, set(by_entry))
        if nearest is None:
            left = ", ".join(sorted(options))
            if not partial:
                raise PlanningError(f"map {tmap.name}: cannot reach row(s) {left} from {here}")
            where = f", where row {order[-1]} ends" if order else ""
            skipped += [(r, f"cannot be reached from {here}{where}") for r in options]
            break
        leg = nearest[1]
        # Of rows entered at the same node, the first in map order (as before: a stable tour).
        t = min(by_entry[leg[-1]], key=lambda x: list(tmap.rows).index(x.row))
        path += leg[1:]
        row = tmap.rows[t.row]
        for name in t.path[1:]:
            path.append(name)
            node = tmap.node(name)
            if node.kind is NodeKind.IMAGE_AREA:
                stops.append(
                    ImageStop(
                        name, t.row, tmap.row_offset_mm(row, node), len(path) - 2, t.direction
                    )
                )
        order.append(t.row)
        del options[t.row]
        here = t.exit
    if here != station:
        try:
            home = nx.astar_path(graph, here, station, weight="length")
        except nx.NetworkXNoPath:
            raise PlanningError(
                f"map {tmap.name}: no route from {here} back to {station}"
            ) from None
        path += home[1:]
    legs = route_along(tmap, path).legs
    return Tour(start or station, station, tuple(order), legs, tuple(stops), tuple(skipped))
