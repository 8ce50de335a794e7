"""Shortest routes over the map for one robot type, honouring one-way edges and restrictions.

Edge cost is its length in metres. A node or edge whose planning restriction does not allow the
robot type is left out, as LCAS's restrictions manager removes it from the planning map. The
restricted graph is built once per (map version, robot type) and cached on the map; routes use
A* with the straight-line distance as heuristic (admissible: every edge is a straight line).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import networkx as nx

from harvestbot.core.errors import PlanningError
from harvestbot.core.types import BasePose
from harvestbot.navigation.model import Edge, EdgeAction, TopoMap
from harvestbot.navigation.restrictions import Restriction


@dataclass(frozen=True, slots=True)
class Leg:
    """One edge to drive: the goal is the target node's pose."""

    edge_id: str
    source: str
    target: str
    action: EdgeAction
    goal: BasePose
    length_m: float
    row: str | None = None
    speed_m_s: float | None = None

    @classmethod
    def of(cls, tmap: TopoMap, edge: Edge) -> Leg:
        """The leg that drives ``edge``."""
        return cls(
            edge_id=edge.edge_id,
            source=edge.source,
            target=edge.target,
            action=edge.action,
            goal=tmap.node(edge.target).pose,
            length_m=edge.length_m,
            row=edge.row,
            speed_m_s=edge.speed_m_s,
        )


@dataclass(frozen=True, slots=True)
class Route:
    """A shortest route: the nodes passed (first = start) and the legs between them."""

    nodes: tuple[str, ...]
    legs: tuple[Leg, ...]

    @property
    def length_m(self) -> float:
        """Total edge length."""
        return math.fsum(leg.length_m for leg in self.legs)


def admissible_graph(tmap: TopoMap, robot_type: str | None) -> nx.DiGraph:
    """The map's graph without the nodes and edges restricted for ``robot_type``.

    ``robot_type`` None ignores restrictions. The result is cached; do not modify it.
    """
    key = ("admissible", robot_type, tmap.version)
    cached = tmap.cache.get(key)
    if isinstance(cached, nx.DiGraph):
        return cached
    verdicts: dict[Restriction, bool] = {}

    def allows(r: Restriction) -> bool:
        # Maps repeat a handful of expressions thousands of times: evaluate each once.
        v = verdicts.get(r)
        if v is None:
            v = verdicts[r] = robot_type is None or r.allows(robot_type)
        return v

    base = tmap.graph
    nodes_ok = {name for name, d in base.nodes(data=True) if allows(d["node"].restriction)}
    edges_ok = [
        (a, b, d)
        for a, b, d in base.edges(data=True)
        if a in nodes_ok and b in nodes_ok and allows(d["edge"].restriction)
    ]
    if len(nodes_ok) == base.number_of_nodes() and len(edges_ok) == base.number_of_edges():
        graph: nx.DiGraph = base
    else:
        graph = nx.DiGraph()
        graph.add_nodes_from((name, base.nodes[name]) for name in nodes_ok)
        graph.add_edges_from(edges_ok)
    tmap.cache = {k: v for k, v in tmap.cache.items() if k[-1] == tmap.version}
    tmap.cache[key] = graph
    return graph


def route(tmap: TopoMap, start: str, goal: str, robot_type: str | None) -> Route:
    """The shortest route from ``start`` to ``goal`` for ``robot_type``.

    Raises PlanningError naming the nodes when either is unknown, restricted, or unreachable.
    """
    graph = admissible_graph(tmap, robot_type)
    for name in (start, goal):
        if not tmap.has_node(name):
            raise PlanningError(f"map {tmap.name}: {tmap.unknown_node(name)}")
        if name not in graph:
            raise PlanningError(
                f"map {tmap.name}: node {name} is restricted for robot type {robot_type}"
            )
    nodes = graph.nodes

    def distance(a: str, b: str) -> float:
        na, nb = nodes[a]["node"], nodes[b]["node"]
        return math.hypot(na.x_m - nb.x_m, na.y_m - nb.y_m)

    try:
        path: list[str] = nx.astar_path(graph, start, goal, heuristic=distance, weight="length")
    except nx.NetworkXNoPath:
        raise PlanningError(
            f"map {tmap.name}: node {goal} cannot be reached from {start} by robot type "
            f"{robot_type} (no route over the edges it may use)"
        ) from None
    return route_along(tmap, path)


def route_along(tmap: TopoMap, path: list[str]) -> Route:
    """The route through the given node sequence (each consecutive pair must be an edge)."""
    legs = tuple(Leg.of(tmap, tmap.edge(a, b)) for a, b in itertools.pairwise(path))
    return Route(tuple(path), legs)


def route_lengths_from(tmap: TopoMap, start: str, robot_type: str | None) -> dict[str, float]:
    """Shortest route length (m) from ``start`` to every node it can reach."""
    graph = admissible_graph(tmap, robot_type)
    lengths: dict[str, float] = nx.single_source_dijkstra_path_length(graph, start, weight="length")
    return lengths
