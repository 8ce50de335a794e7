"""LCAS-shaped sample tmap2 maps as data: the sample fixture, tests and the import benchmark
(``harvestbot bench navigation``) use them. The shape is that of LCAS's strawberry-polytunnel
maps; docs/maps.md describes the fields."""

from __future__ import annotations

import itertools
import math
from typing import Any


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
