"""Real farms' LCAS tmap2 maps, with no harvestbot-specific tags (docs/maps.md, "LCAS tmap2
import" and "Preparing a farm's map").

The excerpts are hand-written in the shapes of public LCAS maps: ROS 1 files like riseholme.tmap2
(``restrictions: {robot_type: '', task_name: '', transition: ''}``, ``config: {top_vel: ...}``,
``goal: {target_pose: $node.pose}``, ``WayPoint<k>`` names, three ``dock_<k>`` nodes entered by
``dock`` and left by ``undock`` edges, rows of ``row_traversal`` edges that run on into the
headland), row-tagged files like clockhouse's (``meta.tag: [188-189]``, ``t0-r0-c<k>`` names),
and small ones with one-way ``move_base`` edges and no station (test.tmap2).
"""

import json
import math
from pathlib import Path

import pytest
import yaml

from harvestbot.cli import main
from harvestbot.core.errors import ConfigurationError, PlanningError
from harvestbot.navigation import (
    EdgeAction,
    NodeKind,
    harvest_tour,
    load_map,
    route,
    validate_map,
)
from harvestbot.navigation.tmap2 import NO_ROWS, import_tmap2

# A ROS 1 farm excerpt in riseholme.tmap2's shape: three docks, a headland, and two rows of three
# plant nodes whose row_traversal chains run on to a headland node at their top.
ROS1 = """
meta: {last_updated: 2021-02-14_16-34-32}
metric_map: farm
name: farm_rtk
pointset: farm_rtk
transformation:
  child: topo_map
  parent: map
  rotation: {w: 1.0, x: 0.0, y: 0.0, z: 0.0}
  translation: {x: 0.0, y: 0.0, z: 0.0}
nodes:
- meta: {map: farm, node: dock_0, pointset: farm_rtk}
  node:
    name: dock_0
    localise_by_topic: ''
    pose:
      orientation: {w: 1.0, x: 0.0, y: 0.0, z: 0.0}
      position: {x: -2.0, y: 4.0, z: 1.6e-05}
    properties: {xy_goal_tolerance: 0.3, yaw_goal_tolerance: 6.28}
    restrictions: {robot_type: ''}
    verts: [{x: 0.69, y: 0.28}, {x: -0.69, y: 0.28}, {x: -0.69, y: -0.28}]
    edges:
    - action: undock
      action_type: undock_msgs/UndockGoal
      config: {inflation_radius: 0.0, recovery_behaviours_config: '', top_vel: 0.55}
      edge_id: dock_0_WayPoint72
      fail_policy: fail
      goal: {target_pose: $node.pose}
      node: WayPoint72
      restrictions: {robot_type: '', task_name: '', transition: ''}
- meta: {map: farm, node: dock_1, pointset: farm_rtk}
  node:
    name: dock_1
    pose:
      orientation: {w: 1.0, x: 0.0, y: 0.0, z: 0.0}
      position: {x: -2.0, y: 2.5, z: 0.0}
    restrictions: {robot_type: ''}
    edges:
    - {action: undock, action_type: undock_msgs/UndockGoal, edge_id: dock_1_WayPoint72,
       goal: {target_pose: $node.pose}, node: WayPoint72,
       restrictions: {robot_type: '', task_name: '', transition: ''}}
- meta: {map: farm, node: WayPoint72, pointset: farm_rtk}
  node:
    name: WayPoint72
    pose:
      orientation: {w: 0.998, x: 2.4e-08, y: 2.4e-08, z: 0.061}
      position: {x: 0.0, y: 3.0, z: 0.0}
    restrictions: {robot_type: ''}
    edges:
    - {action: dock, action_type: dock_msgs/DockGoal, edge_id: WayPoint72_dock_0,
       goal: {target_pose: $node.pose}, node: dock_0, restrictions: {robot_type: ''}}
    - {action: dock, action_type: dock_msgs/DockGoal, edge_id: WayPoint72_dock_1,
       goal: {target_pose: $node.pose}, node: dock_1, restrictions: {robot_type: ''}}
    - {action: move_base, action_type: move_base_msgs/MoveBaseGoal, edge_id: WayPoint72_WayPoint9,
       config: {top_vel: 0.55}, goal: {target_pose: $node.pose}, node: WayPoint9,
       restrictions: {robot_type: '', task_name: '', transition: ''}}
- meta: {map: farm, node: WayPoint9, pointset: farm_rtk}
  node:
    name: WayPoint9
    pose: {orientation: {w: -0.66, x: 0, y: 0, z: 0.75}, position: {x: 0.0, y: 0.0, z: 0.0}}
    restrictions: {robot_type: ''}
    edges:
    - {action: move_base, edge_id: WayPoint9_WayPoint72, node: WayPoint72,
       restrictions: {robot_type: ''}}
    - {action: move_base, edge_id: WayPoint9_WayPoint8, node: WayPoint8,
       restrictions: {robot_type: ''}}
    - {action: move_base, edge_id: WayPoint9_WayPoint10, node: WayPoint10,
       restrictions: {robot_type: ''}}
- meta: {map: farm, node: WayPoint10, pointset: farm_rtk}
  node:
    name: WayPoint10
    pose: {orientation: {w: 0.7, x: 0, y: 0, z: -0.7}, position: {x: 1.5, y: 0.0, z: 0.0}}
    restrictions: {robot_type: ''}
    edges:
    - {action: move_base, edge_id: WayPoint10_WayPoint9, node: WayPoint9,
       restrictions: {robot_type: ''}}
    - {action: row_traversal, action_type: row_traversal_msgs/RowTraversalGoal,
       edge_id: WayPoint10_WayPoint4, node: WayPoint4, config: {top_vel: 0.55},
       restrictions: {robot_type: '', task_name: '', transition: ''}}
- meta: {map: farm, node: WayPoint8, pointset: farm_rtk}
  node:
    name: WayPoint8
    pose: {orientation: {w: 0.7, x: 0, y: 0, z: -0.7}, position: {x: 0.0, y: -1.0, z: 0.0}}
    restrictions: {robot_type: ''}
    edges:
    - {action: move_base, edge_id: WayPoint8_WayPoint9, node: WayPoint9,
       restrictions: {robot_type: ''}}
    - {action: row_traversal, edge_id: WayPoint8_WayPoint7, node: WayPoint7,
       restrictions: {robot_type: ''}}
"""


def _ros1_row(names_from_top: list[str], x: float, top: str) -> list[dict]:
    """Plant nodes of one row 3 m apart, going south; ``top`` is the headland node above."""
    entries = []
    chain = [top, *names_from_top]
    for i, name in enumerate(names_from_top, start=1):
        neighbours = [chain[i - 1]] + ([chain[i + 1]] if i + 1 < len(chain) else [])
        entries.append(
            {
                "meta": {"map": "farm", "node": name, "pointset": "farm_rtk"},
                "node": {
                    "name": name,
                    "pose": {
                        "orientation": {"w": 0.75, "x": 4e-08, "y": -3e-09, "z": -0.66},
                        "position": {"x": x, "y": -1.0 - 3.0 * i, "z": 0.0},
                    },
                    "restrictions": {"robot_type": ""},
                    "edges": [
                        {
                            "action": "row_traversal",
                            "action_type": "row_traversal_msgs/RowTraversalGoal",
                            "config": {"top_vel": 0.55},
                            "edge_id": f"{name}_{n}",
                            "fail_policy": "fail",
                            "goal": {"target_pose": "$node.pose"},
                            "node": n,
                            "restrictions": {"robot_type": "", "task_name": "", "transition": ""},
                        }
                        for n in neighbours
                    ],
                },
            }
        )
    return entries


def ros1_farm() -> dict:
    d = yaml.safe_load(ROS1)
    d["nodes"] += _ros1_row(["WayPoint7", "WayPoint6", "WayPoint5"], 0.0, "WayPoint8")
    d["nodes"] += _ros1_row(["WayPoint4", "WayPoint3", "WayPoint2"], 1.5, "WayPoint10")
    for entry in d["nodes"]:
        if entry["node"]["name"] == "WayPoint4":  # its top link goes to the headland node
            entry["node"]["edges"][0]["node"] = "WayPoint10"
            entry["node"]["edges"][0]["edge_id"] = "WayPoint4_WayPoint10"
    return d


def _isolated(d: dict):
    """Import naming the station and undock's meaning, so a test sees only its own subject."""
    return import_tmap2(d, "farm.tmap2", station="dock_0", actions={"undock": EdgeAction.REVERSE})


def _write(tmp_path: Path, data: dict, name: str = "farm.tmap2") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_ros1_farm_map_with_three_docks_imports_and_tours_without_options():
    report = import_tmap2(ros1_farm(), "farm.tmap2")
    m = report.tmap
    assert m.station.name == "dock_0"
    assert any("several candidate stations (dock_0, dock_1)" in n for n in report.notes)
    assert m.edge("dock_0", "WayPoint72").action is EdgeAction.REVERSE  # undock
    assert m.edge("WayPoint72", "dock_0").action is EdgeAction.DOCK
    assert m.edge("WayPoint10", "WayPoint4").speed_m_s == 0.55  # config.top_vel
    # Two rows, numbered across the farm (west first), starting at the station's (north) side.
    assert {r: (m.rows[r].start, m.rows[r].end) for r in m.rows} == {
        "row1": ("WayPoint8", "WayPoint5"),
        "row2": ("WayPoint10", "WayPoint2"),
    }
    assert m.node("WayPoint6").kind is NodeKind.IMAGE_AREA
    validate_map(m)
    tour = harvest_tour(m, "short")
    assert tour.rows == ("row1", "row2")
    assert [s.node for s in tour.stops] == [
        *("WayPoint7", "WayPoint6"),
        *("WayPoint4", "WayPoint3"),
    ]


@pytest.mark.parametrize(
    ("robot_type", "allowed"),
    [
        ("robot_short", {"short"}),
        ("short, robot_tall", {"short", "tall"}),
        ("", {"short", "tall", "x"}),
    ],
)
def test_ros1_robot_types_are_read_with_or_without_their_robot_prefix(robot_type, allowed):
    d = ros1_farm()
    d["nodes"][4]["node"]["restrictions"] = {"robot_type": robot_type, "task_name": ""}
    node = _isolated(d).tmap.node("WayPoint10")
    assert {t for t in ("short", "tall", "x") if node.restriction.allows(t)} == allowed


def test_a_ros1_task_name_restricts_by_task():
    d = ros1_farm()
    d["nodes"][4]["node"]["restrictions"] = {"robot_type": "short", "task_name": "harvesting"}
    r = _isolated(d).tmap.node("WayPoint10").restriction
    assert r.allows("short", "harvesting") and not r.allows("short", "spraying")
    assert not r.allows("tall", "harvesting")


def test_a_row_traversal_chain_round_a_headland_is_cut_into_its_rows():
    # The far ends of the two rows joined by a row_traversal link: one U-shaped chain.
    d = ros1_farm()
    for entry in d["nodes"]:
        name = entry["node"]["name"]
        if name in ("WayPoint5", "WayPoint2"):
            other = "WayPoint2" if name == "WayPoint5" else "WayPoint5"
            entry["node"]["edges"].append(
                {"action": "row_traversal", "edge_id": f"{name}_{other}", "node": other}
            )
    report = _isolated(d)
    m = report.tmap
    assert sorted(m.rows) == ["row1", "row2"]
    assert (m.rows["row1"].end, m.rows["row2"].end) == ("WayPoint5", "WayPoint2")
    assert m.edge("WayPoint5", "WayPoint2").row is None  # the crossing is not in a row
    assert any("turning off the row's line" in n for n in report.notes)
    assert harvest_tour(m, "short").rows == ("row1", "row2")


def test_a_diagonal_row_traversal_branch_is_left_out_of_the_row():
    d = ros1_farm()
    for entry in d["nodes"]:
        if entry["node"]["name"] == "WayPoint6":
            entry["node"]["edges"].append(
                {"action": "row_traversal", "edge_id": "WayPoint6_WayPoint3", "node": "WayPoint3"}
            )
    m = _isolated(d).tmap
    assert sorted(m.rows) == ["row1", "row2"]
    assert m.node("WayPoint6").row == "row1" and m.node("WayPoint3").row == "row2"
    assert m.edge("WayPoint6", "WayPoint3").row is None


def test_the_farm_commands_work_on_the_file_as_it_is(tmp_path, capsys):
    path = str(_write(tmp_path, ros1_farm()))
    assert main(["map", "check", path]) == 0
    out, err = capsys.readouterr()
    assert "valid map farm_rtk: " in out and ", 2 rows, " in out and "station dock_0" in out
    assert "note: several candidate stations (dock_0, dock_1): dock_0 is the station" in err
    assert main(["map", "route", path, "dock_1", "WayPoint2", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["nodes"][:3] == ["dock_1", "WayPoint72", "WayPoint9"] and r["nodes"][-1] == "WayPoint2"
    assert main(["map", "tour", path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == ["row1", "row2"]
    assert main(["map", "draw", path, "--png", str(tmp_path / "farm.png")]) == 0
    assert (tmp_path / "farm.png").stat().st_size > 0
    capsys.readouterr()


# In the shape of test.tmap2: move_base edges, several one-way, no station, no rows.
def station_less() -> dict:
    spec = {
        "WayPoint0": ((0, 0), ["WayPoint3"]),
        "WayPoint1": ((5, 0), ["WayPoint0", "WayPoint4", "WayPoint5"]),
        "WayPoint2": ((5, 5), ["WayPoint1", "WayPoint3", "WayPoint5"]),
        "WayPoint3": ((0, 5), ["WayPoint4"]),
        "WayPoint4": ((2.5, 2.5), ["WayPoint0", "WayPoint2"]),
        "WayPoint5": ((7.5, 2.5), ["WayPoint1", "WayPoint2"]),
    }
    goal = {"target_pose": {"header": {"frame_id": "$node.parent_frame"}, "pose": "$node.pose"}}
    nodes = []
    for name, ((x, y), targets) in spec.items():
        edges = [
            {
                "action": "move_base",
                "action_type": "move_base_msgs/MoveBaseGoal",
                "config": [],
                "edge_id": f"{name}_{t}",
                "fail_policy": "fail",
                "fluid_navigation": True,
                "goal": goal,
                "node": t,
                "restrictions_planning": "True",
                "restrictions_runtime": "True",
            }
            for t in targets
        ]
        nodes.append(
            {
                "meta": {"map": "small", "node": name, "pointset": "small"},
                "node": {
                    "edges": edges,
                    "name": name,
                    "parent_frame": "map",
                    "pose": {
                        "orientation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
                        "position": {"x": float(x), "y": float(y), "z": 0.0},
                    },
                    "properties": {"xy_goal_tolerance": 0.3, "yaw_goal_tolerance": 0.2},
                    "restrictions_planning": "True",
                    "restrictions_runtime": "True",
                },
            }
        )
    return {"meta": {"last_updated": "2022-11-28"}, "name": "small", "nodes": nodes}


def test_a_map_without_station_or_rows_is_checked_clearly_and_still_routes(tmp_path, capsys):
    path = str(_write(tmp_path, station_less(), "small.tmap2"))
    assert main(["map", "check", path]) == 2
    out, err = capsys.readouterr()
    assert "map small: 6 nodes, 12 edges, 0 rows, 0 image areas" in out
    lines = err.splitlines()
    assert f"harvestbot: error: {path}: cannot harvest: it has no charging station" in lines[0]
    assert "--station NODE" in lines[0]
    assert f"harvestbot: error: {path}: cannot harvest: no rows found" in lines[1]
    assert len(lines) == 2
    assert main(["map", "info", path]) == 0
    assert "station none" in capsys.readouterr().out
    # One-way edges: WayPoint0 has no edge to WayPoint1 (only 1 -> 0).
    assert main(["map", "route", path, "WayPoint0", "WayPoint1"]) == 0
    out = capsys.readouterr().out
    assert "WayPoint0 -> WayPoint3 -> WayPoint4 -> WayPoint2 -> WayPoint1" in out
    assert main(["map", "tour", path]) == 2
    assert "has no charging station" in capsys.readouterr().err
    assert main(["map", "check", path, "--station", "WayPoint0", "--json"]) == 2
    result = json.loads(capsys.readouterr().out)
    assert result["valid"] is False and len(result["problems"]) == 1
    assert "no rows found" in result["problems"][0]


def test_a_station_less_tour_is_refused_with_a_planning_error():
    m = import_tmap2(station_less(), "small.tmap2", station_optional=True).tmap
    assert NO_ROWS in import_tmap2(station_less(), "s", station="WayPoint0").notes
    with pytest.raises(PlanningError, match="has no charging station"):
        harvest_tour(m, "short")
    m2 = import_tmap2(station_less(), "s", station="WayPoint0").tmap
    with pytest.raises(PlanningError, match="no rows with image areas: nothing to harvest"):
        harvest_tour(m2, "short")
    assert route(m, "WayPoint0", "WayPoint1", "short").nodes[1] == "WayPoint3"


def _named_rows_farm(edge_action: str) -> dict:
    """Rows r1 and r2 named ``r<k>-c<i>`` but joined only by ``edge_action`` edges."""
    d = station_less()
    d["nodes"] = []

    def add(name, x, y, links, tags=None):
        meta = {"map": "f", "node": name, "pointset": "f"}
        if tags:
            meta["tag"] = tags
        d["nodes"].append(
            {
                "meta": meta,
                "node": {
                    "name": name,
                    "pose": {"position": {"x": x, "y": y, "z": 0.0}},
                    "edges": [
                        {"action": edge_action, "edge_id": f"{name}_{t}", "node": t} for t in links
                    ],
                },
            }
        )

    add("ChargingStation", -2.0, -2.0, ["r1-c0"], ["charging_station"])
    for r, x in (("r1", 0.0), ("r2", 1.6)):
        names = [f"{r}-c{i}" for i in range(4)]
        for i, name in enumerate(names):
            links = [n for n in (names[i - 1] if i else None, names[i + 1] if i < 3 else None) if n]
            if name == "r1-c0":
                links += ["ChargingStation", "r2-c0"]
            if name == "r2-c0":
                links.append("r1-c0")
            add(name, x, 2.0 * i, links)
    return d


def test_rows_are_found_by_lcas_names_when_no_edge_is_a_row_traversal():
    report = import_tmap2(_named_rows_farm("move_base"), "f.tmap2")
    m = report.tmap
    assert {r: (m.rows[r].start, m.rows[r].end) for r in m.rows} == {
        "r1": ("r1-c0", "r1-c3"),
        "r2": ("r2-c0", "r2-c3"),
    }
    # Inside rows the base follows waypoints, whatever the file's planner says.
    assert m.edge("r1-c1", "r1-c2").action is EdgeAction.FORWARD
    assert (
        m.edge("r1-c0", "r2-c0").action is EdgeAction.FREE and m.edge("r1-c0", "r2-c0").row is None
    )
    assert any("driven as forward" in n for n in report.notes)
    assert harvest_tour(m, "short").rows == ("r1", "r2")


def test_a_growers_row_tags_make_rows_of_any_nodes():
    d = _named_rows_farm("move_base")
    for entry in d["nodes"]:
        name = entry["node"]["name"]
        if name.startswith("r2-"):
            entry["meta"]["tag"] = ["row:bed-7"]
    m = import_tmap2(d, "f.tmap2").tmap
    assert "bed-7" in m.rows and (m.rows["bed-7"].start, m.rows["bed-7"].end) == ("r2-c0", "r2-c3")
    assert m.node("r2-c1").row == "bed-7"


def test_a_row_tagged_map_names_rows_by_the_shared_tag_when_names_do_not():
    d = _named_rows_farm("row_traversal")
    for entry in d["nodes"]:
        name = entry["node"]["name"]
        if name.startswith("r1-"):
            entry["node"]["name"] = entry["meta"]["node"] = name.replace("r1-c", "plant")
            entry["meta"]["tag"] = ["188-189"]
        for e in entry["node"]["edges"]:
            e["node"] = e["node"].replace("r1-c", "plant")
    m = import_tmap2(d, "f.tmap2").tmap
    assert sorted(m.rows) == ["188-189", "r2"]
    assert (m.rows["188-189"].start, m.rows["188-189"].end) == ("plant0", "plant3")


def test_an_unknown_action_is_driven_by_its_action_type_with_a_note():
    d = ros1_farm()
    edge = d["nodes"][3]["node"]["edges"][1]  # WayPoint9 -> WayPoint8
    edge.update(action="topological_navigation_goto", action_type="move_base_msgs/MoveBaseGoal")
    report = _isolated(d)
    assert report.tmap.edge("WayPoint9", "WayPoint8").action is EdgeAction.FREE
    assert any(
        "'topological_navigation_goto' (1 edges) is driven as free" in n for n in report.notes
    )


def test_a_ros2_config_list_gives_the_edge_speed():
    d = ros1_farm()
    d["nodes"][3]["node"]["edges"][1]["config"] = [
        {"namespace": "controller_server/FollowPath", "name": "max_vel_x", "value": 0.3}
    ]
    assert _isolated(d).tmap.edge("WayPoint9", "WayPoint8").speed_m_s == 0.3


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            lambda d: d["nodes"][2]["node"]["pose"].update(orientation={"w": "one"}),
            "node WayPoint72: pose.orientation needs numbers w, x, y, z",
        ),
        (
            lambda d: d["nodes"][2]["node"]["pose"]["position"].update(x=math.nan),
            "node WayPoint72: pose.position is not finite",
        ),
        (
            lambda d: d["nodes"][2]["node"].update(edges={"node": "dock_0"}),
            "node WayPoint72: edges must be a list",
        ),
    ],
)
def test_bad_real_files_name_the_node_and_key(mutate, message):
    d = ros1_farm()
    mutate(d)
    with pytest.raises(ConfigurationError, match=message):
        _isolated(d)


def test_a_named_station_that_does_not_exist_gets_the_nearest_names():
    with pytest.raises(ConfigurationError, match=r"no node 'dock0' to be the station \(nearest"):
        import_tmap2(ros1_farm(), "farm.tmap2", station="dock0")


def test_a_repeated_edge_id_is_renamed_with_a_note():
    d = ros1_farm()
    d["nodes"][3]["node"]["edges"][2]["edge_id"] = "WayPoint9_WayPoint8"
    report = _isolated(d)
    assert report.tmap.edge("WayPoint9", "WayPoint10").edge_id == "WayPoint9_WayPoint10"
    assert any("its edge_id is used by another edge" in n for n in report.notes)


def test_a_farm_too_large_for_the_default_scale_is_drawn_smaller(tmp_path, capsys):
    d = station_less()
    d["nodes"][5]["node"]["pose"]["position"]["x"] = 900.0  # a 900 m long farm
    path = str(_write(tmp_path, d, "long.tmap2"))
    assert main(["map", "draw", path, "--png", str(tmp_path / "long.png")]) == 0
    wrote = capsys.readouterr().err  # "wrote the map drawing (WxH px) to ..."
    width = int(wrote.split("(")[1].split("x")[0])
    assert 1000 < width < 2400 + 400  # the plot fits 2400 px; axes and legend beside it


def corridors() -> dict:
    """Two corridors in the shape of CERTH's tmap_certh_vogui_2sides.tmap2: nodes c<k>_p<i>_a and
    c<k>_p<i>_b at the same places, side a linked one way from each node to every later one,
    side b back the same way; ends c<k>_sa / c<k>_sb joined by ``row_change/move_base`` edges;
    side a restricted ``allowedside_a``, side b ``~allowedside_a``."""
    nodes = []

    def ends(name):  # the corridor ends c<k>_sa, c<k>_sb
        return name.endswith(("_sa", "_sb"))

    def add(name, x, y, restriction, targets, action="move_base"):
        nodes.append(
            {
                "meta": {"map": "certh", "node": name, "pointset": "certh"},
                "node": {
                    "name": name,
                    "parent_frame": "map",
                    "pose": {"position": {"x": x, "y": y, "z": 0.0}},
                    "restrictions_planning": restriction,
                    "edges": [
                        {
                            "action": action if ends(name) and ends(t) else "move_base",
                            "action_type": "move_base_msgs/MoveBaseGoal",
                            "config": [],
                            "edge_id": f"{name}_{t}",
                            "node": t,
                            "restrictions_planning": "True",
                        }
                        for t in targets
                    ],
                },
            }
        )

    for k, other in ((0, 1), (1, 0)):
        x = 1.5 * k
        for i in range(5):
            later = [f"c{k}_p{j}_a" for j in range(i + 1, 5)] or [f"c{k}_sb"]
            earlier = [f"c{k}_p{j}_b" for j in range(i - 1, -1, -1)] or [f"c{k}_sa"]
            add(f"c{k}_p{i}_a", x, -1.0 - i, "allowedside_a", later)
            add(f"c{k}_p{i}_b", x, -1.0 - i, "~allowedside_a", earlier)
        add(f"c{k}_sa", x, 0.0, "True", [f"c{k}_p0_a", f"c{other}_sa"], "row_change/move_base")
        add(f"c{k}_sb", x, -6.0, "True", [f"c{k}_p4_b", f"c{other}_sb"], "row_change/move_base")
    return {"name": "certh", "nodes": nodes}


def test_corridors_linking_each_node_to_every_later_one_give_rows_by_name():
    report = import_tmap2(corridors(), "certh.tmap2", station="c0_sa")
    m = report.tmap
    assert {r: (m.rows[r].start, m.rows[r].end) for r in m.rows} == {
        "c0_a": ("c0_p0_a", "c0_p4_a"),
        "c0_b": ("c0_p0_b", "c0_p4_b"),
        "c1_a": ("c1_p0_a", "c1_p4_a"),
        "c1_b": ("c1_p0_b", "c1_p4_b"),
    }
    # Only the links between neighbours are in the row; the rest skip nodes and are not.
    assert m.edge("c0_p1_a", "c0_p2_a").row == "c0_a" and m.edge("c0_p1_a", "c0_p3_a").row is None
    assert m.edge("c0_sa", "c1_sa").action is EdgeAction.FREE  # row_change/move_base
    assert any("'row_change/move_base' (4 edges) is driven as free" in n for n in report.notes)
    # allowedside_a is a condition no robot meets (LCAS sets unimplemented ones False): side a
    # is closed, and side b is entered only from the far end.
    tour = harvest_tour(m, "short", partial=True)
    assert tour.stops == () and dict(tour.skipped)["c0_b"] == (
        "its end c0_p4_b cannot be reached from c0_sa"
    )
    # From the far end instead, side b can be driven, but its end leads nowhere back.
    m = import_tmap2(corridors(), "certh.tmap2", station="c0_sb").tmap
    tour = harvest_tour(m, "short", partial=True)
    assert tour.stops == () and dict(tour.skipped)["c1_b"] == (
        "from its far end c1_p0_b there is no way back to c0_sb"
    )
    with pytest.raises(PlanningError, match=r"cannot reach row\(s\) c1_b from c0_p0_b"):
        harvest_tour(m, "short")  # the controller's tour refuses it


def test_load_map_reads_a_farms_tmap2_as_the_robot_and_farm_files_name_it(tmp_path):
    # navigation.map_file (the real robot) and a farm file's map: may name the farm's own file.
    path = _write(tmp_path, ros1_farm(), "farm.yaml")  # a tmap2 by its content, whatever its name
    m = load_map(path)
    assert m.station.name == "dock_0" and sorted(m.rows) == ["row1", "row2"]
    # In-row links get image areas at the default camera's view width (1.2 m): two in each 3 m
    # link, three in row2's 4 m link from the headland; plus the four plant nodes.
    assert len(harvest_tour(m, "short").stops) == 4 + 5 * 2 + 3
    assert len(harvest_tour(load_map(path, spacing_m=0), "short").stops) == 4


def test_a_speed_on_an_aisles_first_edge_holds_along_the_aisle():
    # ROS 2 topological_navigation merges consecutive row_traversal edges into one goal, so a
    # properties.max_speed on the entry edge applies to the whole aisle.
    d = ros1_farm()
    for entry in d["nodes"]:
        for e in entry["node"]["edges"]:
            e.pop("config", None)
            if e["edge_id"] == "WayPoint8_WayPoint7":
                e["properties"] = {"max_speed": 0.3}
    m = _isolated(d).tmap
    assert [
        m.edge(a, b).speed_m_s
        for a, b in [
            ("WayPoint8", "WayPoint7"),
            ("WayPoint7", "WayPoint6"),
            ("WayPoint6", "WayPoint5"),
        ]
    ] == [0.3, 0.3, 0.3]
    assert m.edge("WayPoint5", "WayPoint6").speed_m_s is None  # the other way has none
    assert m.edge("WayPoint10", "WayPoint4").speed_m_s is None  # another row


def test_ros2_row_names_and_actions():
    # ROS 2 topological_navigation: goal_align from <row>-ca to <row>-cb, DriveOnHeading edges.
    d = _named_rows_farm("DriveOnHeading")
    for entry in d["nodes"]:
        name = entry["node"]["name"]
        new = name.replace("-c0", "-ca").replace("-c1", "-cb")
        entry["node"]["name"] = entry["meta"]["node"] = new
        for e in entry["node"]["edges"]:
            e["node"] = e["node"].replace("-c0", "-ca").replace("-c1", "-cb")
            if e["node"].endswith("-cb") and new.endswith("-ca"):
                e["action"] = "goal_align"
    m = import_tmap2(d, "f.tmap2").tmap
    assert {r: (m.rows[r].start, m.rows[r].end) for r in m.rows} == {
        "r1": ("r1-ca", "r1-c3"),
        "r2": ("r2-ca", "r2-c3"),
    }
    assert m.edge("r1-ca", "r1-cb").action is EdgeAction.FORWARD  # goal_align
    assert m.edge("r1-cb", "r1-c2").action is EdgeAction.FORWARD  # DriveOnHeading


def generated_farm() -> dict:
    """In the shape of LCAS's generated farm maps (chf_south_small.tmap2): move_base edges only,
    WayPoint<k> tracks with tags cold_storage and base_station_0, headland nodes pri_hn-<k>
    tagged pri_head_row_<k>, rows rn-<row>-<k> 6 m apart tagged row_<row>."""
    nodes: dict[str, dict] = {}

    def add(name, x, y, tags):
        nodes[name] = {
            "meta": {"map": "", "node": name, "pointset": "gen", "tag": tags},
            "node": {
                "name": name,
                "parent_frame": "map",
                "pose": {"position": {"x": x, "y": y, "z": 0.0}},
                "restrictions_planning": "True",
                "edges": [],
            },
        }

    def link(a, b, eid):
        for s, t in ((a, b), (b, a)):
            nodes[s]["node"]["edges"].append(
                {
                    "action": "move_base",
                    "action_type": "move_base_msgs/MoveBaseGoal",
                    "config": [],
                    "edge_id": f"{eid}_{s}",
                    "fail_policy": "fail",
                    "node": t,
                    "restrictions_planning": "True",
                }
            )

    add("WayPoint0", -10.0, -20.0, ["cold_storage"])
    add("WayPoint4", -5.0, 0.6, ["local_storage_0", "base_station_0"])
    link("WayPoint0", "WayPoint4", "edge_WayPoint0_WayPoint4")
    for r in range(3):
        head = f"pri_hn-{r:04d}"
        add(head, -3.0, 0.6 + 1.2 * r, [f"pri_head_row_{r:04d}"])
        link(head, "WayPoint4" if r == 0 else f"pri_hn-{r - 1:04d}", f"edge_pri_heads_{r:04d}")
        previous = head
        for k in range(4):
            name = f"rn-{r:04d}-{k:04d}"
            add(name, 6.0 * k, 0.6 + 1.2 * r, [f"row_{r:04d}"])
            link(previous, name, f"edge_{r:04d}_{k:04d}")
            previous = name
    return {"name": "gen", "metric_map": "", "nodes": list(nodes.values())}


def test_a_generated_farm_map_gives_its_tagged_station_and_rows():
    report = import_tmap2(generated_farm(), "gen.tmap2")
    m = report.tmap
    assert m.station.name == "WayPoint4"  # tagged base_station_0
    assert {r: (m.rows[r].start, m.rows[r].end) for r in m.rows} == {
        f"row_{r:04d}": (f"rn-{r:04d}-0000", f"rn-{r:04d}-0003") for r in range(3)
    }
    assert m.node("pri_hn-0001").kind is NodeKind.WAYPOINT  # pri_head_row_ is not a row tag
    assert m.edge("rn-0001-0001", "rn-0001-0002").action is EdgeAction.FORWARD
    tour = harvest_tour(m, "short")
    assert tour.rows == ("row_0000", "row_0001", "row_0002") and len(tour.stops) == 6
