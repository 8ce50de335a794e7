"""The map format, the paper's tunnel and validation: bad maps exit 2 with one line naming the
node or edge."""

import itertools
from pathlib import Path

import pytest
import yaml

from harvestbot.cli import main
from harvestbot.config import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.navigation import (
    EdgeAction,
    NodeKind,
    dump_map,
    image_spacing_m,
    load_map,
    map_problems,
    paper_tunnel,
    parse_map,
    reachability_warnings,
    validate_map,
)

ROOT = Path(__file__).resolve().parents[3]
MAPS = ROOT / "fixtures" / "maps"
PAPER = MAPS / "paper_tunnel.yaml"


def test_paper_fixture_is_what_the_generator_writes_for_the_default_camera():
    spacing = image_spacing_m(RobotConfig())
    assert 1.15 <= spacing <= 1.25
    on_disk = load_map(PAPER)
    generated = parse_map(yaml.safe_load(dump_map(paper_tunnel(spacing))), "generated")
    assert yaml.safe_load(dump_map(on_disk)) == yaml.safe_load(dump_map(generated))


def test_paper_tunnel_has_the_structure_of_section_4():
    m = load_map(PAPER)
    kinds = {k: sum(1 for n in m.nodes() if n.kind is k) for k in NodeKind}
    assert kinds[NodeKind.STATION] == 1 and kinds[NodeKind.GATEWAY] >= 2
    assert kinds[NodeKind.ROW_END] == 8 and len(m.rows) == 4
    # Rows 1-2 one-way, rows 3-4 two-way.
    for row_id in m.rows:
        in_row = [e for e in m.edges() if e.row == row_id]
        one_way = all(m.is_one_way(e) for e in in_row)
        assert one_way == (row_id in ("row1", "row2")), row_id
        assert {e.action for e in in_row} == {EdgeAction.FORWARD}
    assert m.edge("gw_station", "station").action is EdgeAction.REVERSE
    assert m.edge("station", "gw_station").action is EdgeAction.FORWARD
    between = {e.action for e in m.edges() if e.row is None and "row" in e.source}
    assert between <= {EdgeAction.FORWARD, EdgeAction.SIDEWAYS, EdgeAction.REVERSE}
    assert any(e.action is EdgeAction.FREE for e in m.edges())


def test_image_areas_tile_the_table_at_the_view_width():
    m = load_map(PAPER)
    spacing = image_spacing_m(RobotConfig())
    validate_map(m, max_image_spacing_m=spacing)
    for row_id in m.rows:
        offsets = [
            m.row_offset_mm(m.rows[row_id], n)
            for n in m.row_nodes(row_id)
            if n.kind is NodeKind.IMAGE_AREA
        ]
        assert offsets[0] == pytest.approx(0.0, abs=0.1)
        gaps = [b - a for a, b in itertools.pairwise(offsets)]
        assert all(g == pytest.approx(spacing * 1000, abs=0.2) for g in gaps)
        assert offsets[-1] + spacing * 1000 >= 12_000 - 10  # the 12 m table is covered
    # A narrower view than the spacing leaves strips unseen: a named error.
    with pytest.raises(ConfigurationError, match=r"row row1: image areas .* apart"):
        validate_map(m, max_image_spacing_m=spacing * 0.9)


def test_dump_and_parse_round_trip():
    m = paper_tunnel(1.0)
    again = parse_map(yaml.safe_load(dump_map(m)), "x")
    assert len(again) == len(m)
    assert {(e.source, e.target, e.action) for e in again.edges()} == {
        (e.source, e.target, e.action) for e in m.edges()
    }


BAD = {
    "missing_node.yaml": "edge r1_ia1_r1_ia3 (r1_ia1->r1_ia3): goes to a missing node 'r1_ia3'",
    "duplicate_node.yaml": "node r1_ia1: duplicate node name",
    "duplicate_edge.yaml": "edge e1 (r1_ia1->r1_ia2): duplicate edge id 'e1'",
    "unknown_action.yaml": "edge r1_s_r1_ia1 (r1_s->r1_ia1): unknown action 'fly'",
    "no_return.yaml": "row r1: dead end at r1_n",
    "dead_end_row.yaml": "row r1: dead end at node r1_ia2",
}


@pytest.mark.parametrize(("name", "expected"), sorted(BAD.items()))
def test_bad_maps_exit_2_with_one_line_naming_the_node_or_edge(capsys, name, expected):
    path = MAPS / "bad" / name
    code = main(["map", "check", str(path)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1, err
    assert str(path) in err and expected in err, err


def test_an_unreachable_node_is_a_warning_naming_it(capsys):
    path = MAPS / "bad" / "unreachable.yaml"
    assert main(["map", "check", str(path)]) == 0
    out, err = capsys.readouterr()
    assert f"{path}: valid map" in out
    assert err == (
        f"harvestbot: warning: {path}: robot type short: 1 node (island) cannot be reached "
        "from station\n"
    )


def test_a_node_that_cannot_return_is_named():
    text = (MAPS / "bad" / "unreachable.yaml").read_text()
    data = yaml.safe_load(text)
    # Turn the island's edge around: now it can be reached but never return.
    for e in data["edges"]:
        if e["from"] == "island":
            e["from"], e["to"] = "gw", "island"
    m = parse_map(data, "m.yaml")
    assert map_problems(m) == []
    assert reachability_warnings(m, None) == [
        "any robot: 1 node (island) can be reached from station but cannot return to it"
    ]


def test_restricted_nodes_need_not_be_reachable_for_other_robots():
    data = yaml.safe_load((MAPS / "bad" / "unreachable.yaml").read_text())
    for n in data["nodes"]:
        if n["name"] == "island":
            n["restrictions"] = "robot_tall"
    m = parse_map(data, "m.yaml")
    assert reachability_warnings(m, "robot_short") == []
    assert reachability_warnings(m, "robot_tall") == [
        "robot type tall: 1 node (island) cannot be reached from station"
    ]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["nodes"][0].update(kind="gateway"), "no node of kind station"),
        (lambda d: d["nodes"][3].update(kind="bush"), "node r1_ia1: unknown kind 'bush'"),
        (lambda d: d["nodes"][3].pop("row"), "node r1_ia1: a image_area needs a row"),
        (lambda d: d["rows"][0].update(end="gw"), "row r1: end gw is not a row_end"),
        (lambda d: d["edges"][2].update(restrictions="robot_short &"), "ends too early"),
    ],
)
def test_other_structural_problems_are_named(mutate, message):
    data = yaml.safe_load((MAPS / "bad" / "missing_node.yaml").read_text())
    data["edges"][3]["to"] = "r1_ia2"  # repair the missing node first
    parse_map(data, "ok.yaml")
    mutate(data)
    with pytest.raises(ConfigurationError, match=message):
        validate_map(parse_map(data, "m.yaml"))


def test_map_check_info_and_draw_commands(capsys, tmp_path):
    assert main(["map", "check", "--json"]) == 0
    assert '"valid": true' in capsys.readouterr().out
    assert main(["map", "info"]) == 0
    out = capsys.readouterr().out
    assert "nodes 51" in out and "rows 4" in out and "sideways" in out
    png = tmp_path / "m.png"
    assert main(["map", "draw", "--png", str(png)]) == 0
    assert png.stat().st_size > 5000
    assert main(["map", "draw", "--png", str(tmp_path / "m.jpg")]) == 2
