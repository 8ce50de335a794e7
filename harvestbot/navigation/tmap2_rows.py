"""Finding the rows of a farm's LCAS tmap2 map, which has no harvestbot-specific row records.

A row is an ordered chain of nodes along a table: its two ends become row ends, its inner nodes
image areas. Three sources are tried, the first that applies to a node wins:

1. a tag: nodes whose ``meta.tag`` holds ``row:<ID>`` (a grower's, docs/maps.md "Preparing a
   farm's map") form row ``<ID>``, those tagged ``row_<k>`` (LCAS's generated maps) row
   ``row_<k>``, ordered along the row's line;
2. LCAS's in-row action: the chains of ``row_traversal`` edges;
3. only when neither found any row, node names in the LCAS convention ``<row>-c<k>``
   (``r1.5-c0``, ``t0-r0-c12``, ``r2-ca`` ... ``r2-cz``) joined by edges of any action.

Real chains are not always clean: ``row_traversal`` runs on into the headland or across to the
next row (a U), and tangles branch. A chain that bends or branches is cut by dropping its links
that leave the component's main direction (more than ``BEND_DEG``); what is left is kept where it
is a simple chain, else reported. Rows are then oriented alike (start at the station's side, or
without a station at the side of the map's other nodes, where rows are entered) and the generic
names ``row<k>`` are numbered across the farm: ``row1`` at one side, ``rowN`` at the other.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import networkx as nx

#: Links turning more than this from a chain's main direction are not part of a row.
BEND_DEG = 30.0
#: Row tags in a node's ``meta.tag`` list: the grower's ``row:<ID>`` (row ``<ID>``), or the
#: ``row_<k>`` that LCAS's generated farm maps carry (chf_south_small.tmap2: row ``row_0007``).
ROW_TAG = re.compile(r"^(?:row:(?P<id>\S+)|(?P<whole>row_\S+))$")
#: LCAS node names inside a row: ``<row>-c<k>``; lettered ones (``ca``, ``cb``, ``cz``) are the
#: ends and the goal-align points (ROS 2 topological_navigation aligns from ``ca`` to ``cb``).
ROW_NODE_NAME = re.compile(r"^(?P<row>.+)[-_]c(?:\d+|[a-z])$")
#: A link passing this close (m) to another node of its row, between its ends, skips that node.
SKIP_OFFSET_M = 0.3

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class FoundRow:
    """A row: its id, where it came from, and its nodes in order from start to end."""

    row_id: str
    source: str  # "tag", "row_traversal" or "name" (given as "tag:<ID>" / "name:<ID>")
    nodes: tuple[str, ...]

    @property
    def links(self) -> list[frozenset[str]]:
        """The consecutive node pairs: the row's in-row connections."""
        return [frozenset(p) for p in zip(self.nodes, self.nodes[1:], strict=False)]


def _axis(points: Iterable[tuple[Point, Point]]) -> tuple[float, float]:
    """The main direction of a set of segments (sign-free: angles doubled, length-weighted)."""
    sx = sy = 0.0
    for (ax, ay), (bx, by) in points:
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length == 0:
            continue
        angle = 2 * math.atan2(dy, dx)
        sx += length * math.cos(angle)
        sy += length * math.sin(angle)
    half = math.atan2(sy, sx) / 2
    return math.cos(half), math.sin(half)


def _deviation_deg(a: Point, b: Point, axis: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dx, dy)
    if length == 0:
        return 0.0
    cos = abs(dx * axis[0] + dy * axis[1]) / length
    return math.degrees(math.acos(min(1.0, cos)))


def _skips_a_node(pos: Mapping[str, Point], a: str, b: str, members: list[str]) -> bool:
    """True when another of ``members`` lies on the segment a-b, strictly between its ends."""
    (ax, ay), (bx, by) = pos[a], pos[b]
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    if length2 == 0:
        return False
    for c in members:
        if c in (a, b):
            continue
        cx, cy = pos[c]
        t = ((cx - ax) * dx + (cy - ay) * dy) / length2
        if 0.05 < t < 0.95 and abs((cx - ax) * dy - (cy - ay) * dx) / math.sqrt(length2) < (
            SKIP_OFFSET_M
        ):
            return True
    return False


def _chain_order(graph: nx.Graph) -> list[str] | None:
    """The nodes of a simple chain in order, None for anything else."""
    ends = sorted(n for n in graph if graph.degree(n) <= 1)
    if graph.number_of_nodes() < 2 or len(ends) != 2:
        return None
    if graph.number_of_edges() != graph.number_of_nodes() - 1:
        return None
    path: list[str] = nx.shortest_path(graph, ends[0], ends[1])
    return path


def straight_chains(
    links: nx.Graph, pos: Mapping[str, Point], notes: list[str], what: str
) -> list[list[str]]:
    """The straight simple chains of ``links`` (one per row), cutting bends and branches."""
    chains: list[list[str]] = []
    for members in sorted((sorted(c) for c in nx.connected_components(links)), key=lambda c: c[0]):
        sub = nx.Graph(links.subgraph(members))
        # Maps that link each node to every later one along a corridor (CERTH's): keep the links
        # between neighbours.
        sub.remove_edges_from([(a, b) for a, b in sub.edges if _skips_a_node(pos, a, b, members)])
        segments = [(pos[a], pos[b]) for a, b in sub.edges]
        axis = _axis(segments)
        straight = nx.Graph()
        straight.add_edges_from(
            (a, b) for a, b in sub.edges if _deviation_deg(pos[a], pos[b], axis) <= BEND_DEG
        )
        dropped = sub.number_of_edges() - straight.number_of_edges()
        pieces = [straight.subgraph(c) for c in nx.connected_components(straight)]
        kept = 0
        for piece in sorted(pieces, key=lambda p: min(p)):
            order = _chain_order(piece)
            if order is None:
                notes.append(
                    f"{what} around {min(piece)} branch instead of forming a chain; its "
                    f"{piece.number_of_nodes()} nodes are left as waypoints"
                )
                continue
            chains.append(order)
            kept += 1
        if dropped:
            notes.append(
                f"{what} around {members[0]}: {dropped} link(s) turning off the row's line were "
                f"left out of the row, giving {kept} row(s)"
            )
    return chains


def tagged_rows(
    tags: Mapping[str, list[str]], pos: Mapping[str, Point], notes: list[str]
) -> dict[str, list[str]]:
    """Rows named by the grower's ``row:<ID>`` tags, each ordered along its line."""
    members: dict[str, list[str]] = {}
    for name, node_tags in tags.items():
        ids = {m.group("id") or m.group("whole") for t in node_tags if (m := ROW_TAG.match(t))}
        if len(ids) > 1:
            notes.append(
                f"node {name}: tagged for several rows ({', '.join(sorted(ids))}); ignored"
            )
            continue
        for row_id in ids:
            members.setdefault(row_id, []).append(name)
    rows: dict[str, list[str]] = {}
    for row_id, names in sorted(members.items()):
        if len(names) < 2:
            notes.append(f"row {row_id}: only one node ({names[0]}) is tagged for it")
            continue
        ax, ay = _axis((pos[a], pos[b]) for a in names for b in names if a < b)
        rows[row_id] = sorted(names, key=lambda n: pos[n][0] * ax + pos[n][1] * ay)
    return rows


_LAST_INDEX = re.compile(r"\d+(?!.*\d)")
_SEPARATORS = re.compile(r"[-_.]")


def row_of_name(name: str) -> str | None:
    """The row a node's name places it in: ``r1.5`` for LCAS's ``r1.5-c0`` (``r1.5-ca``, ``-cb``),
    else the name without its last index where another index is left to tell rows apart
    (``c0_a`` for ``c0_p3_a``, ``t0-r0`` for ``t0-r0-c7``); None for ``WayPoint12``."""
    m = ROW_NODE_NAME.match(name)
    if m:
        return m.group("row")
    last = _LAST_INDEX.search(name)
    if last is None:
        return None
    key = name[: last.start()] + "#" + name[last.end() :]
    if not any(c.isdigit() for c in key):
        return None
    kept = re.split(r"([-_.])", key)
    # Drop the indexed token and one separator beside it: c0_p#_a -> c0_a.
    i = next(k for k, t in enumerate(kept) if "#" in t)
    if i + 1 < len(kept) and _SEPARATORS.fullmatch(kept[i + 1]):
        del kept[i : i + 2]
    elif i > 0 and _SEPARATORS.fullmatch(kept[i - 1]):
        del kept[i - 1 : i + 1]
    else:
        del kept[i]
    row = "".join(kept)
    return row or None


def name_groups(names: Iterable[str]) -> dict[str, list[str]]:
    """Nodes grouped by ``row_of_name`` (groups of three or more)."""
    groups: dict[str, list[str]] = {}
    for name in names:
        row = row_of_name(name)
        if row is not None:
            groups.setdefault(row, []).append(name)
    return {row: sorted(ns) for row, ns in groups.items() if len(ns) >= 3}


def common_row_id(names: list[str], tags: Mapping[str, list[str]], taken: set[str]) -> str | None:
    """A name for a row's nodes: their common ``<row>-c<k>`` part (``r1.5`` for ``r1.5-ca`` ...),
    else the one tag they all share (a row-tagged map's ``188-189``), else None."""
    prefixes = {re.split(r"[-_](?=[^-_]*$)", n, maxsplit=1)[0] for n in names}
    if len(prefixes) == 1:
        (prefix,) = prefixes
        if prefix and prefix not in taken and prefix not in names:
            return prefix
    shared = set.intersection(*(set(tags.get(n, [])) for n in names))
    if len(shared) == 1:
        (tag,) = shared
        if tag not in taken:
            return tag
    return None


def orient_and_name(
    chains: list[tuple[str, list[str]]],
    pos: Mapping[str, Point],
    tags: Mapping[str, list[str]],
    taken: set[str],
    entry: Point | None,
) -> list[FoundRow]:
    """Orient the chains alike (starting on ``entry``'s side: the station, or where the other
    nodes are), name the unnamed ``row<k>`` in order across the farm."""
    if not chains:
        return []
    ax, ay = _axis((pos[c[0]], pos[c[-1]]) for _, c in chains)
    if entry is not None:
        # Point the common direction away from the entry: rows start at the entry's side.
        centre = [sum(pos[n][i] for _, c in chains for n in c) for i in (0, 1)]
        count = sum(len(c) for _, c in chains)
        if (centre[0] / count - entry[0]) * ax + (centre[1] / count - entry[1]) * ay < 0:
            ax, ay = -ax, -ay

    def along(n: str) -> float:
        return pos[n][0] * ax + pos[n][1] * ay

    def across(c: list[str]) -> float:
        return sum(-pos[n][0] * ay + pos[n][1] * ax for n in c) / len(c)

    oriented = [(src, c if along(c[0]) <= along(c[-1]) else c[::-1]) for src, c in chains]
    oriented.sort(key=lambda sc: (across(sc[1]), sc[1][0]))
    rows: list[FoundRow] = []
    used = set(taken)
    k = 0
    for source, chain in oriented:
        kind, _, given = source.partition(":")
        # A tag's or a name's row id, unless a row of it was already named (a chain cut in two).
        row_id = given if given and given not in used else common_row_id(chain, tags, used) or ""
        source = kind
        while not row_id or row_id in used:
            k += 1
            row_id = f"row{k}"
        used.add(row_id)
        rows.append(FoundRow(row_id, source, tuple(chain)))
    return rows
