"""Maps used in part (issue 16.5): a farm whose robot types each use some of it.

``fixtures/maps/lcas_farm.tmap2`` is shaped like a real LCAS strawberry-farm map: three docks,
nodes unrestricted, edges restricted to ``robot_short``, ``robot_tall`` or either, a tunnel per
robot type, and a row for each type reached only from another dock. Routes must exist exactly
where the file's own edges give the robot a path, and be as long as networkx's shortest path over
those edges (computed here from the raw YAML, not through our import)."""

import itertools
import math
from pathlib import Path

import networkx as nx
import pytest
import yaml

from harvestbot.cli import main
from harvestbot.config import RobotConfig
from harvestbot.core.errors import PlanningError
from harvestbot.navigation import harvest_tour, image_spacing_m, reachability_warnings, route
from harvestbot.navigation.tmap2 import load_tmap2

ROOT = Path(__file__).resolve().parents[3]
FARM = ROOT / "fixtures" / "maps" / "lcas_farm.tmap2"
ROBOTS = ("short", "tall")


def _allows(text: str, robot: str) -> bool:
    """The fixture's restrictions are 'True' or alternatives of robot_<type>."""
    terms = {t.strip() for t in str(text).strip("'").split("|")}
    return "True" in terms or f"robot_{robot}" in terms


def _raw_graph(robot: str) -> nx.DiGraph:
    data = yaml.safe_load(FARM.read_text())
    pos = {}
    for entry in data["nodes"]:
        p = entry["node"]["pose"]["position"]
        pos[entry["node"]["name"]] = (p["x"], p["y"])
    g = nx.DiGraph()
    g.add_nodes_from(pos)
    for entry in data["nodes"]:
        node = entry["node"]
        for e in node["edges"]:
            if _allows(e["restrictions_planning"], robot):
                a, b = node["name"], e["node"]
                g.add_edge(a, b, length=math.dist(pos[a], pos[b]))
    return g


@pytest.fixture(scope="module")
def farm():
    spacing = image_spacing_m(RobotConfig())
    return load_tmap2(FARM, station="dock-0", spacing_m=spacing).tmap


@pytest.mark.parametrize("robot", ROBOTS)
def test_routes_exist_where_the_files_edges_allow_and_are_shortest(farm, robot):
    raw = _raw_graph(robot)
    lengths = dict(nx.all_pairs_dijkstra_path_length(raw, weight="length"))
    names = sorted(raw.nodes)
    found = missing = 0
    for a, b in itertools.permutations(names[::2], 2):
        if b in lengths[a]:
            r = route(farm, a, b, robot)
            assert (r.nodes[0], r.nodes[-1]) == (a, b)
            assert r.length_m == pytest.approx(lengths[a][b], abs=1e-6)
            found += 1
        else:
            with pytest.raises(PlanningError, match=f"node {b} cannot be reached from {a}"):
                route(farm, a, b, robot)
            missing += 1
    assert found > 100 and missing > 100  # the fixture exercises both


def test_map_check_warns_per_robot_type_naming_the_part(capsys):
    assert main(["map", "check", str(FARM), "--station", "dock-0"]) == 0
    out, err = capsys.readouterr()
    assert "robot type short: 53 of 124 nodes within reach of dock-0 and back" in out
    assert "robot type tall: 40 of 124 nodes within reach of dock-0 and back" in out
    w = f"harvestbot: warning: {FARM}: robot type"
    assert err.splitlines() == [
        f"{w} short: 53 nodes (row t2-r1, row t2-r2, row t3-r1, WayPoint4, WayPoint5, WayPoint6, "
        "WayPoint7, dock-1) cannot be reached from dock-0",
        f"{w} short: 18 nodes (row t0-r1, WayPointW, dock-2) cannot be reached from dock-0",
        f"{w} tall: 48 nodes (row t1-r1, row t1-r2, row t1-r3) cannot be reached from dock-0",
        f"{w} tall: 18 nodes (row t3-r1, WayPoint7, dock-1) cannot be reached from dock-0",
        f"{w} tall: 18 nodes (row t0-r1, WayPointW, dock-2) cannot be reached from dock-0",
    ]


def test_route_command_works_in_the_tall_robots_part_and_names_what_it_cannot_reach(capsys):
    farm = str(FARM)
    argv = ["map", "route", farm, "dock-1", "t2-r1-c3", "--station", "dock-0"]
    assert main([*argv, "--robot-type", "tall"]) == 0
    assert "length 18.00 m" in capsys.readouterr().out
    assert main([*argv, "--robot-type", "short"]) == 2
    assert capsys.readouterr().err == (
        "harvestbot: error: map lcas_strawberry_farm: node t2-r1-c3 cannot be reached from "
        "dock-1 by robot type short (no route over the edges it may use)\n"
    )


@pytest.mark.parametrize(
    ("robot", "rows", "left_out"),
    [
        (
            "short",
            ("t1-r1", "t1-r2", "t1-r3"),
            {"t0-r1": "neither of its ends t0-r1-ca nor t0-r1-cz can be reached from dock-0"}
            | dict.fromkeys(
                ("t2-r1", "t2-r2", "t3-r1"), "no in-row edge is open to robot type short"
            ),
        ),
        (
            "tall",
            ("t2-r1", "t2-r2"),
            {"t3-r1": "neither of its ends t3-r1-ca nor t3-r1-cz can be reached from dock-0"}
            | dict.fromkeys(
                ("t0-r1", "t1-r1", "t1-r2", "t1-r3"), "no in-row edge is open to robot type tall"
            ),
        ),
    ],
)
def test_partial_tour_covers_the_robots_part_and_lists_the_rest(farm, robot, rows, left_out):
    tour = harvest_tour(farm, robot, partial=True)
    assert tour.rows == rows and tour.finish == "dock-0"
    assert dict(tour.skipped) == left_out
    with pytest.raises(PlanningError):
        harvest_tour(farm, robot)  # the controller's strict tour still refuses


def test_tour_command_prints_the_rows_left_out(capsys):
    code = main(["map", "tour", str(FARM), "--station", "dock-0", "--robot-type", "tall"])
    out, err = capsys.readouterr()
    assert code == 0 and "28 image areas in rows t2-r1, t2-r2" in out
    assert (
        "harvestbot: warning: rows t0-r1, t1-r1, t1-r2, t1-r3 left out of the tour: no in-row "
        "edge is open to robot type tall"
    ) in err.splitlines()


def test_unknown_node_names_get_the_nearest_names(farm, capsys):
    with pytest.raises(PlanningError, match=r"no node 't3-r1-c33' \(nearest names: t3-r1-c3, "):
        route(farm, "dock-0", "t3-r1-c33", "tall")
    with pytest.raises(PlanningError, match=r"no node 'dock' \(nearest names: dock-"):
        route(farm, "dock", "t3-r1-c3", "tall")
    assert main(["map", "route", "statoin", "row1_north"]) == 2
    assert "no node 'statoin' (nearest names: station" in capsys.readouterr().err
    assert main(["map", "tour", "--start", "gw_tunel"]) == 2
    assert "start: no node 'gw_tunel' (nearest names: gw_tunnel" in capsys.readouterr().err


def test_a_station_restricted_for_a_robot_type_is_named():
    data = yaml.safe_load((ROOT / "fixtures" / "maps" / "bad" / "unreachable.yaml").read_text())
    data["nodes"][0]["restrictions"] = "robot_tall"
    from harvestbot.navigation import parse_map

    m = parse_map(data, "m.yaml")
    assert reachability_warnings(m, "short") == [
        "robot type short: the station station is restricted for it, so it can use none of the map"
    ]
