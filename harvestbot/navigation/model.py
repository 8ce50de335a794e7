"""The topological map of a farm: nodes with a pose and a kind, directed edges with an action.

Paper section 4 (Figure 3): nodes are goals or gateways, edges are navigable paths; each edge has
an action (how the base drives it) and edges may be one-way. The map is a ``networkx.DiGraph``
wrapped in :class:`TopoMap`; a two-way connection is two directed edges. Poses are in the world
frame in metres and radians (docs/conventions.md); row offsets for the harvest are in mm.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum

import networkx as nx

from harvestbot.core.types import BasePose
from harvestbot.navigation.restrictions import Restriction, parse_restriction


class NodeKind(StrEnum):
    """What a node is for."""

    STATION = "station"  # the charging station: tours start and end here
    GATEWAY = "gateway"  # between the station and the tunnels, or in a headland
    ROW_END = "row_end"  # at either end of a row
    IMAGE_AREA = "image_area"  # inside a row: the base stops here and the arms pick
    WAYPOINT = "waypoint"  # any other pass-through point


class EdgeAction(StrEnum):
    """How the base drives an edge (section 4)."""

    FORWARD = "forward"  # waypoint following, driving forwards
    SIDEWAYS = "sideways"  # waypoint following, crabbing sideways (four-wheel steering)
    REVERSE = "reverse"  # waypoint following, backwards (into the charging station)
    FREE = "free"  # free navigation with obstacle avoidance (dynamic window approach)
    DOCK = "dock"  # slow, precise approach with the goal's heading

    @property
    def follows_waypoints(self) -> bool:
        """True for simple waypoint following: an obstacle means stop and wait, never go round."""
        return self is not EdgeAction.FREE


@dataclass(frozen=True, slots=True)
class Node:
    """One topological node. ``row`` is set for row ends and image areas."""

    name: str
    kind: NodeKind
    x_m: float
    y_m: float
    yaw_rad: float = 0.0
    row: str | None = None
    restriction: Restriction = field(default_factory=lambda: parse_restriction("True"))

    @property
    def pose(self) -> BasePose:
        """The node's pose as the base's goal."""
        return BasePose(self.x_m, self.y_m, self.yaw_rad)


@dataclass(frozen=True, slots=True)
class Edge:
    """One directed edge ``source -> target``.

    ``row`` names the row an in-row edge belongs to. ``speed_m_s`` caps the speed on this edge
    (None: the configured speed of the action). ``length_m`` is the straight-line distance.
    """

    edge_id: str
    source: str
    target: str
    action: EdgeAction
    length_m: float
    row: str | None = None
    restriction: Restriction = field(default_factory=lambda: parse_restriction("True"))
    speed_m_s: float | None = None


@dataclass(frozen=True, slots=True)
class Row:
    """A row along a table, between its two row-end nodes.

    Its row frame (docs/conventions.md) has x along the line from ``start`` towards ``end``,
    with x = 0 where the table starts, ``table_start_m`` past the start node.
    """

    row_id: str
    start: str
    end: str
    table_start_m: float = 0.0


class TopoMap:
    """A topological map: nodes, directed edges, rows and the charging station.

    Build it with :meth:`add_node` / :meth:`add_edge` / :meth:`add_row`, then check it with
    ``harvestbot.navigation.validate.validate_map``. Loaders do both.
    """

    def __init__(self, name: str, source: str = "<map>") -> None:
        self.name = name
        self.source = source
        self.graph: nx.DiGraph = nx.DiGraph()
        self.rows: dict[str, Row] = {}
        self._edges_by_id: dict[str, Edge] = {}
        #: Bumped on every change so derived data (restricted graphs) can be cached safely.
        self.version = 0
        #: Derived data keyed by (what, version); owned by routing.
        self.cache: dict[tuple[object, ...], object] = {}

    # -- building ---------------------------------------------------------------------------
    def add_node(self, node: Node) -> None:
        """Add a node; raises ValueError for a duplicate name."""
        if node.name in self.graph:
            raise ValueError(f"duplicate node name {node.name!r}")
        self.graph.add_node(node.name, node=node)
        self.version += 1

    def add_edge(
        self,
        source: str,
        target: str,
        action: EdgeAction,
        *,
        edge_id: str | None = None,
        row: str | None = None,
        restriction: Restriction | None = None,
        speed_m_s: float | None = None,
    ) -> Edge:
        """Add the edge ``source -> target``; ValueError for a missing node or a duplicate."""
        for end in (source, target):
            if end not in self.graph:
                raise ValueError(f"edge {source}->{target} names a missing node {end!r}")
        eid = edge_id or f"{source}_{target}"
        if eid in self._edges_by_id:
            raise ValueError(f"duplicate edge id {eid!r}")
        if self.graph.has_edge(source, target):
            raise ValueError(f"edge {eid!r} duplicates edge {source}->{target}")
        a, b = self.node(source), self.node(target)
        edge = Edge(
            edge_id=eid,
            source=source,
            target=target,
            action=action,
            length_m=math.hypot(b.x_m - a.x_m, b.y_m - a.y_m),
            row=row,
            restriction=restriction or parse_restriction("True"),
            speed_m_s=speed_m_s,
        )
        self.graph.add_edge(source, target, edge=edge, length=edge.length_m)
        self._edges_by_id[eid] = edge
        self.version += 1
        return edge

    def add_row(self, row: Row) -> None:
        """Declare a row; ValueError for a duplicate id."""
        if row.row_id in self.rows:
            raise ValueError(f"duplicate row id {row.row_id!r}")
        self.rows[row.row_id] = row

    # -- reading ----------------------------------------------------------------------------
    def node(self, name: str) -> Node:
        """The node called ``name``; KeyError if there is none."""
        try:
            node: Node = self.graph.nodes[name]["node"]
        except KeyError:
            raise KeyError(f"no node {name!r} in map {self.name!r}") from None
        return node

    def edge(self, source: str, target: str) -> Edge:
        """The directed edge ``source -> target``; KeyError if there is none."""
        try:
            edge: Edge = self.graph.edges[source, target]["edge"]
        except KeyError:
            raise KeyError(f"no edge {source}->{target} in map {self.name!r}") from None
        return edge

    def edge_by_id(self, edge_id: str) -> Edge:
        """The edge with id ``edge_id``; KeyError if there is none."""
        return self._edges_by_id[edge_id]

    def has_edge_id(self, edge_id: str) -> bool:
        """True if an edge has the id ``edge_id``."""
        return edge_id in self._edges_by_id

    def nodes(self) -> Iterator[Node]:
        """Every node, in insertion order."""
        for _, data in self.graph.nodes(data=True):
            yield data["node"]

    def edges(self) -> Iterator[Edge]:
        """Every directed edge, in insertion order."""
        for _, _, data in self.graph.edges(data=True):
            yield data["edge"]

    def has_node(self, name: str) -> bool:
        """True if a node is called ``name``."""
        return name in self.graph

    def unknown_node(self, name: str) -> str:
        """ "no node 'X'" with the nearest names the map has (for a mistyped node name)."""
        names = [str(n) for n in self.graph.nodes]
        close = difflib.get_close_matches(name, names, n=5, cutoff=0.6)
        if not close:  # a part of a name: "dock" for dock-0, dock-1, ...
            close = sorted(n for n in names if name.lower() in n.lower())[:5]
        if close:
            return f"no node {name!r} (nearest names: {', '.join(close)})"
        return f"no node {name!r}, nor one with a similar name ({len(names)} nodes)"

    @property
    def station(self) -> Node:
        """The charging station (the first node of kind station); KeyError without one."""
        for node in self.nodes():
            if node.kind is NodeKind.STATION:
                return node
        raise KeyError(f"map {self.name!r} has no charging station")

    def row_nodes(self, row_id: str) -> list[Node]:
        """The row's nodes ordered by their offset along the row from its start."""
        row = self.rows[row_id]
        nodes = [n for n in self.nodes() if n.row == row_id]
        return sorted(nodes, key=lambda n: self.row_offset_mm(row, n))

    def row_offset_mm(self, row: Row, node: Node) -> float:
        """``node``'s offset along ``row`` from the row's start (mm, row frame x)."""
        a, b = self.node(row.start), self.node(row.end)
        dx, dy = b.x_m - a.x_m, b.y_m - a.y_m
        length = math.hypot(dx, dy)
        if length == 0:
            return 0.0
        along_m = ((node.x_m - a.x_m) * dx + (node.y_m - a.y_m) * dy) / length
        return (along_m - row.table_start_m) * 1000.0

    def row_length_mm(self, row_id: str) -> float:
        """Distance between the row's start and end nodes (mm)."""
        row = self.rows[row_id]
        a, b = self.node(row.start), self.node(row.end)
        return math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) * 1000.0

    def is_one_way(self, edge: Edge) -> bool:
        """True when the edge has no edge back from its target to its source."""
        return not self.graph.has_edge(edge.target, edge.source)

    def __len__(self) -> int:
        return int(self.graph.number_of_nodes())
