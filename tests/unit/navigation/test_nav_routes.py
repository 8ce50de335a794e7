"""Restrictions, routes and harvest tours: one-way edges and robot types are honoured."""

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvestbot.cli import main
from harvestbot.core.errors import PlanningError
from harvestbot.navigation import (
    EdgeAction,
    Node,
    NodeKind,
    TopoMap,
    harvest_tour,
    load_map,
    paper_tunnel,
    parse_restriction,
    route,
    synthetic_farm,
)
from harvestbot.navigation.restrictions import RestrictionSyntaxError


@pytest.mark.parametrize(
    ("text", "short", "tall"),
    [
        ("'True'", True, True),
        ("", True, True),
        ("False", False, False),
        ("robot_short", True, False),
        ("robot_tall", False, True),
        ("robot_short | robot_tall", True, True),
        ("robot_short & robot_tall", False, False),  # LCAS's sympy semantics
        ("~robot_tall", True, False),
        ("(robot_short | robot_tall) & obstacleFree_1", True, True),
        ("allowedside_a", False, False),  # an unimplemented condition is False, as in LCAS
        ("~allowedside_a", True, True),
        ("task_harvesting & robot_short", True, False),
    ],
)
def test_restrictions_evaluate_like_lcas(text, short, tall):
    r = parse_restriction(text)
    assert r.allows("robot_short") is short and r.allows("short") is short
    assert r.allows("robot_tall") is tall


@pytest.mark.parametrize("text", ["robot_short &", "(robot_short", "robot_short )", "a $ b", "& x"])
def test_malformed_restrictions_are_rejected(text):
    with pytest.raises(RestrictionSyntaxError):
        parse_restriction(text)


def test_yaml_booleans_are_restrictions_too():
    assert parse_restriction(True).allows("x") and not parse_restriction(False).allows("x")


def line_map() -> TopoMap:
    """a <-> b -> c -> a, with a short cut a -> c restricted to tall robots."""
    m = TopoMap("line")
    for name, x in (("a", 0.0), ("b", 1.0), ("c", 2.0)):
        m.add_node(Node(name, NodeKind.STATION if name == "a" else NodeKind.WAYPOINT, x, 0.0))
    m.add_node(Node("d", NodeKind.WAYPOINT, 1.0, 3.0, restriction=parse_restriction("robot_tall")))
    m.add_edge("a", "b", EdgeAction.FORWARD)
    m.add_edge("b", "a", EdgeAction.FORWARD)
    m.add_edge("b", "c", EdgeAction.FORWARD)
    m.add_edge("c", "a", EdgeAction.FREE)
    m.add_edge("a", "c", EdgeAction.FREE, restriction=parse_restriction("robot_tall"))
    m.add_edge("c", "d", EdgeAction.FREE)
    m.add_edge("d", "a", EdgeAction.FREE)
    return m


def test_routes_honour_one_way_edges_and_restrictions():
    m = line_map()
    assert route(m, "a", "c", "robot_short").nodes == ("a", "b", "c")
    assert route(m, "a", "c", "robot_tall").nodes == ("a", "c")
    assert route(m, "c", "b", None).nodes == ("c", "a", "b")  # b <- c is one-way the other way
    r = route(m, "a", "c", "robot_short")
    assert r.length_m == pytest.approx(2.0)
    assert [leg.action for leg in r.legs] == [EdgeAction.FORWARD, EdgeAction.FORWARD]
    with pytest.raises(PlanningError, match="node d is restricted for robot type robot_short"):
        route(m, "a", "d", "robot_short")
    with pytest.raises(PlanningError, match="no node 'zz'"):
        route(m, "a", "zz", None)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 10_000))
def test_farm_routes_are_shortest_and_connected(i, j):
    farm = FARM
    names = NAMES
    a, b = names[i % len(names)], names[j % len(names)]
    r = route(farm, a, b, "robot_short")
    assert r.nodes[0] == a and r.nodes[-1] == b
    for leg, (x, y) in zip(r.legs, zip(r.nodes, r.nodes[1:], strict=False), strict=True):
        assert (leg.source, leg.target) == (x, y)
        assert farm.graph.has_edge(x, y)
    # Never shorter than the straight line.
    na, nb = farm.node(a), farm.node(b)
    assert r.length_m >= math.hypot(na.x_m - nb.x_m, na.y_m - nb.y_m) - 1e-9


FARM = synthetic_farm(5, 40)
NAMES = [n.name for n in FARM.nodes()]


def test_tall_robots_never_enter_short_only_rows():
    a, b = "station", "t4_r2_ia005"  # row 2 of each farm tunnel is robot_short only
    assert route(FARM, a, b, "robot_short")
    with pytest.raises(PlanningError):
        route(FARM, a, b, "robot_tall")


def test_paper_tour_drives_every_row_once_in_order_and_returns():
    m = paper_tunnel(1.2)
    tour = harvest_tour(m, "robot_short")
    assert tour.rows == ("row1", "row2", "row3", "row4")
    assert tour.legs[0].source == "station" and tour.legs[-1].target == "station"
    assert tour.legs[0].action is EdgeAction.FORWARD
    assert tour.legs[-1].action is EdgeAction.REVERSE
    for leg, nxt in zip(tour.legs, tour.legs[1:], strict=False):
        assert leg.target == nxt.source
        assert m.graph.has_edge(leg.source, leg.target)
    image_areas = [n.name for n in m.nodes() if n.kind is NodeKind.IMAGE_AREA]
    assert sorted(s.node for s in tour.stops) == sorted(image_areas)
    # Row 1 northwards (offsets rising), row 2 southwards (falling) as their one-way edges say.
    for row_id, direction in (("row1", 1), ("row2", -1)):
        offsets = [s.offset_mm for s in tour.stops if s.row == row_id]
        assert offsets == sorted(offsets, reverse=direction < 0)
        assert {s.direction for s in tour.stops if s.row == row_id} == {direction}
    for s in tour.stops:
        assert tour.legs[s.leg_index].target == s.node
    assert {s.offset_mm for s in tour.stops} >= {0.0}
    segments = tour.segments()
    assert len(segments) == len(tour.stops) + 1 and segments[-1].stop is None
    assert sum(len(seg.legs) for seg in segments) == len(tour.legs)


def test_tour_follows_a_restriction_away_from_a_row():
    m = paper_tunnel(1.2)
    graph_nodes = {n.name: n for n in m.nodes()}
    # Make row 4 tall-only: a short robot's tour skips it.
    for name, n in graph_nodes.items():
        if n.row == "row4":
            m.graph.nodes[name]["node"] = Node(
                n.name, n.kind, n.x_m, n.y_m, n.yaw_rad, n.row, parse_restriction("robot_tall")
            )
    m.version += 1
    assert harvest_tour(m, "robot_short").rows == ("row1", "row2", "row3")


def test_a_one_way_row_that_points_the_wrong_way_cannot_be_toured():
    m = TopoMap("x")
    m.add_node(Node("st", NodeKind.STATION, 0, -1))
    m.add_node(Node("s", NodeKind.ROW_END, 0, 0, row="r"))
    m.add_node(Node("i", NodeKind.IMAGE_AREA, 0, 1, row="r"))
    m.add_node(Node("n", NodeKind.ROW_END, 0, 2, row="r"))
    from harvestbot.navigation import Row

    m.add_row(Row("r", "s", "n"))
    m.add_edge("st", "s", EdgeAction.FORWARD)
    m.add_edge("s", "st", EdgeAction.REVERSE)
    m.add_edge("s", "i", EdgeAction.FORWARD, row="r")
    m.add_edge("n", "i", EdgeAction.FORWARD, row="r")
    with pytest.raises(PlanningError, match="row r cannot be driven end to end"):
        harvest_tour(m, None)


def test_route_and_tour_commands(capsys):
    assert main(["map", "route", "station", "row4_ia03", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["nodes"][0] == "station" and data["nodes"][-1] == "row4_ia03"
    assert data["length_m"] > 0
    assert main(["map", "tour", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["image_areas"]) == 40 and data["rows"] == ["row1", "row2", "row3", "row4"]
    assert main(["map", "route", "station", "nowhere"]) == 2
    assert "no node 'nowhere'" in capsys.readouterr().err


def test_fixture_loads_with_restrictions_for_the_configured_robot():
    m = load_map(
        Path(__file__).resolve().parents[3] / "fixtures/maps/paper_tunnel.yaml",
        robot_type="robot_short",
    )
    assert len(m) == 51
