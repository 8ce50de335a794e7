"""Map generators: the paper's tunnel (section 4, Figure 3) and synthetic farms for benchmarks.

Image areas are spaced by the camera's view width along the row (``image_spacing_m``), so that
consecutive images tile the table without gaps.
"""

from __future__ import annotations

import itertools
import math

from harvestbot.config.models import RobotConfig
from harvestbot.navigation.model import EdgeAction, Node, NodeKind, Row, TopoMap
from harvestbot.navigation.restrictions import parse_restriction

#: Paper tunnel geometry (the research farm's tunnel is not dimensioned in the paper; these are
#: typical table-top values): row pitch, table length, and how far the row ends sit off the table.
PAPER_ROW_PITCH_M = 1.6
PAPER_TABLE_LENGTH_M = 12.0
PAPER_ROW_END_CLEARANCE_M = 1.0
NORTH = math.pi / 2
SOUTH = -math.pi / 2


def image_spacing_m(config: RobotConfig) -> float:
    """Spacing of image areas along a row: the camera's view width at the berry plane, less the
    configured overlap (metres)."""
    distance_mm = config.navigation.berry_plane_y_mm - config.camera.extrinsic.translation_mm[1]
    width_mm = config.camera.view_width_mm(distance_mm) - config.navigation.image_area_overlap_mm
    if width_mm <= 0:
        raise ValueError("navigation.image_area_overlap_mm leaves no view width")
    return width_mm / 1000.0


#: An uncovered sliver at the table's far end shorter than this needs no extra image: it is
#: narrower than the smallest berry (12 mm, vision.min_berry_diameter_mm).
TILE_SLACK_M = 0.01


def image_offsets_m(table_length_m: float, spacing_m: float) -> list[float]:
    """Base offsets along a table of ``table_length_m`` so that images of ``spacing_m`` tile it:
    0, s, 2s, ... with the last image ending at (within TILE_SLACK_M) or past the table's end."""
    count = max(1, math.ceil((table_length_m - TILE_SLACK_M) / spacing_m))
    return [i * spacing_m for i in range(count)]


def paper_tunnel(spacing_m: float = 1.2) -> TopoMap:
    """The tunnel of the paper's Figure 3.

    A charging station and two gateway nodes lead to four rows with a row end on either side and
    image areas inside. Rows 1-2 are one-way (row 1 northwards, row 2 southwards), rows 3-4
    two-way. Reverse drive into the station, forward drive out of it; free navigation (dynamic
    window) between the gateways; sideways drive between rows in the headlands and forward drive
    from the tunnel gateway into row 1; in-row edges follow waypoints (forward).
    """
    m = TopoMap("paper_tunnel")
    m.add_node(Node("station", NodeKind.STATION, -3.0, -3.5, NORTH))
    m.add_node(Node("gw_station", NodeKind.GATEWAY, -3.0, -1.5, NORTH))
    m.add_node(Node("gw_tunnel", NodeKind.GATEWAY, 0.0, -1.5, NORTH))
    m.add_edge("station", "gw_station", EdgeAction.FORWARD)
    m.add_edge("gw_station", "station", EdgeAction.REVERSE)
    m.add_edge("gw_station", "gw_tunnel", EdgeAction.FREE)
    m.add_edge("gw_tunnel", "gw_station", EdgeAction.FREE)
    offsets = image_offsets_m(PAPER_TABLE_LENGTH_M, spacing_m)
    far_y = PAPER_TABLE_LENGTH_M + 2 * PAPER_ROW_END_CLEARANCE_M
    for i in range(1, 5):
        rid = f"row{i}"
        x = (i - 1) * PAPER_ROW_PITCH_M
        yaw = SOUTH if i == 2 else NORTH
        m.add_node(Node(f"{rid}_south", NodeKind.ROW_END, x, 0.0, yaw, rid))
        chain = [f"{rid}_south"]
        for k, off in enumerate(offsets, start=1):
            name = f"{rid}_ia{k:02d}"
            y = PAPER_ROW_END_CLEARANCE_M + off
            m.add_node(Node(name, NodeKind.IMAGE_AREA, x, y, yaw, rid))
            chain.append(name)
        m.add_node(Node(f"{rid}_north", NodeKind.ROW_END, x, far_y, yaw, rid))
        chain.append(f"{rid}_north")
        m.add_row(Row(rid, f"{rid}_south", f"{rid}_north", PAPER_ROW_END_CLEARANCE_M))
        forward = i != 2
        for a, b in itertools.pairwise(chain):
            if i == 1 or i > 2:
                m.add_edge(a, b, EdgeAction.FORWARD, row=rid)
            if not forward or i > 2:
                m.add_edge(b, a, EdgeAction.FORWARD, row=rid)
    m.add_edge("gw_tunnel", "row1_south", EdgeAction.FORWARD)
    m.add_edge("row1_south", "gw_tunnel", EdgeAction.REVERSE)
    for i in range(1, 4):
        for end in ("south", "north"):
            a, b = f"row{i}_{end}", f"row{i + 1}_{end}"
            m.add_edge(a, b, EdgeAction.SIDEWAYS)
            m.add_edge(b, a, EdgeAction.SIDEWAYS)
    return m


def synthetic_farm(tunnels: int, nodes_per_tunnel: int, *, spacing_m: float = 1.2) -> TopoMap:
    """A farm of ``tunnels`` tunnels in a line along a main track, ``nodes_per_tunnel`` each.

    Each tunnel has a gateway on the track, three rows with row ends and image areas (the node
    count is filled by the image areas), and headland edges; the first row of each tunnel is
    one-way and its last row is for short robots only (restriction ``robot_short``), so the
    benchmarks exercise both. One station sits at the start of the track.
    """
    rows_per_tunnel = 3
    per_row = (nodes_per_tunnel - 1) // rows_per_tunnel
    if per_row < 3:
        raise ValueError("nodes_per_tunnel must be at least 10 (gateway + 3 rows of 3)")
    m = TopoMap(f"farm_{tunnels}x{nodes_per_tunnel}")
    m.add_node(Node("station", NodeKind.STATION, -5.0, -4.0, NORTH))
    m.add_node(Node("track_start", NodeKind.GATEWAY, -5.0, -2.0, NORTH))
    m.add_edge("station", "track_start", EdgeAction.FORWARD)
    m.add_edge("track_start", "station", EdgeAction.REVERSE)
    short_only = parse_restriction("robot_short")
    tunnel_width_m = rows_per_tunnel * PAPER_ROW_PITCH_M + 2.0
    previous = "track_start"
    for t in range(tunnels):
        x0 = t * tunnel_width_m
        gw = f"t{t}_gw"
        m.add_node(Node(gw, NodeKind.GATEWAY, x0, -2.0, NORTH))
        m.add_edge(previous, gw, EdgeAction.FREE)
        m.add_edge(gw, previous, EdgeAction.FREE)
        previous = gw
        ends: list[tuple[str, str]] = []
        for r in range(rows_per_tunnel):
            rid = f"t{t}_r{r}"
            x = x0 + r * PAPER_ROW_PITCH_M
            restriction = short_only if r == rows_per_tunnel - 1 else None
            names = [f"{rid}_s"] + [f"{rid}_ia{k:03d}" for k in range(per_row - 2)] + [f"{rid}_n"]
            for k, name in enumerate(names):
                kind = NodeKind.ROW_END if k in (0, len(names) - 1) else NodeKind.IMAGE_AREA
                node = Node(name, kind, x, k * spacing_m, NORTH, rid)
                if restriction is not None:
                    node = Node(name, kind, x, k * spacing_m, NORTH, rid, restriction)
                m.add_node(node)
            m.add_row(Row(rid, names[0], names[-1], spacing_m))
            for a, b in itertools.pairwise(names):
                m.add_edge(a, b, EdgeAction.FORWARD, row=rid)
                if r != 0:
                    m.add_edge(b, a, EdgeAction.FORWARD, row=rid)
            ends.append((names[0], names[-1]))
        m.add_edge(gw, ends[0][0], EdgeAction.FORWARD)
        m.add_edge(ends[0][0], gw, EdgeAction.REVERSE)
        for (s1, n1), (s2, n2) in itertools.pairwise(ends):
            for a, b in ((s1, s2), (n1, n2)):
                m.add_edge(a, b, EdgeAction.SIDEWAYS)
                m.add_edge(b, a, EdgeAction.SIDEWAYS)
    return m
