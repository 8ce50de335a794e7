"""LCAS tmap2 import: the real structure (anchors and aliases, ROS 1 and ROS 2 action names,
old and new restriction keys), action mapping, rows found from row_traversal chains."""

import json
from pathlib import Path

import pytest
import yaml

from harvestbot.cli import main
from harvestbot.core.errors import ConfigurationError
from harvestbot.navigation import (
    EdgeAction,
    NodeKind,
    harvest_tour,
    load_map,
    reachability_warnings,
    validate_map,
)
from harvestbot.navigation.tmap2 import import_tmap2, load_tmap2, synthesize_tmap2

ROOT = Path(__file__).resolve().parents[3]
SAMPLE = ROOT / "fixtures" / "maps" / "sample_polytunnel.tmap2"

# A hand-written file in the layout of LCAS's maps: shared goal via an anchor, a node-level
# alias for properties, the old ``restrictions: {robot_type: ...}`` form on one node, a ROS 1
# ``move_base`` edge and ROS 2 ``NavigateToPose`` edges, an edge ``config`` with ``top_vel``.
TEXT = """
meta: {last_updated: 2022-06-23_13-10-11}
metric_map: riseholme
name: tiny_tunnel
pointset: tiny_tunnel
nodes:
- meta: {map: riseholme, node: home1, pointset: tiny_tunnel, tag: [charging_station]}
  node:
    name: home1
    parent_frame: map
    pose:
      orientation: {w: 0.7071068, x: 0.0, y: 0.0, z: 0.7071068}
      position: {x: 0.0, y: -2.0, z: 0.0}
    properties: &props {xy_goal_tolerance: 0.3, yaw_goal_tolerance: 0.1}
    restrictions_planning: 'True'
    verts: &verts [{x: 0.5, y: 0.5}, {x: -0.5, y: 0.5}, {x: -0.5, y: -0.5}]
    edges:
    - action: move_base
      edge_id: home1_r1-ca
      goal: &goal
        target_pose: {header: {frame_id: $node.parent_frame}, pose: $node.pose}
      node: r1-ca
      restrictions_planning: 'True'
      config: {top_vel: 0.4}
- meta: {map: riseholme, node: r1-ca, pointset: tiny_tunnel}
  node:
    name: r1-ca
    pose: {orientation: {w: 1.0, x: 0, y: 0, z: 0}, position: {x: 0.0, y: 0.0, z: 0.0}}
    properties: *props
    restrictions_planning: robot_short
    verts: *verts
    edges:
    - {action: row_traversal, edge_id: r1-ca_r1-c0, goal: *goal, node: r1-c0,
       restrictions_planning: robot_short}
    - {action: NavigateToPose, edge_id: r1-ca_home1, goal: *goal, node: home1,
       restrictions_planning: 'True'}
- meta: {map: riseholme, node: r1-c0, pointset: tiny_tunnel}
  node:
    name: r1-c0
    pose: {orientation: {w: 1.0, x: 0, y: 0, z: 0}, position: {x: 0.0, y: 3.0, z: 0.0}}
    properties: *props
    restrictions: {robot_type: short}
    verts: *verts
    edges:
    - {action: row_traversal, edge_id: r1-c0_r1-ca, goal: *goal, node: r1-ca}
    - {action: row_traversal, edge_id: r1-c0_r1-cz, goal: *goal, node: r1-cz}
- meta: {map: riseholme, node: r1-cz, pointset: tiny_tunnel}
  node:
    name: r1-cz
    pose: {orientation: {w: 1.0, x: 0, y: 0, z: 0}, position: {x: 0.0, y: 6.0, z: 0.0}}
    properties: *props
    restrictions_planning: robot_short
    verts: *verts
    edges:
    - {action: row_traversal, edge_id: r1-cz_r1-c0, goal: *goal, node: r1-c0,
       restrictions_planning: robot_short}
"""


def data():
    return yaml.safe_load(TEXT)


def test_the_hand_written_lcas_file_imports_with_rows_kinds_and_restrictions():
    report = import_tmap2(data(), "tiny.tmap2")
    m = report.tmap
    assert m.name == "tiny_tunnel" and len(m) == 4
    assert m.station.name == "home1"
    assert list(m.rows) == ["r1"]
    assert (m.rows["r1"].start, m.rows["r1"].end) == ("r1-ca", "r1-cz")
    assert m.node("r1-c0").kind is NodeKind.IMAGE_AREA
    assert m.node("r1-ca").kind is NodeKind.ROW_END
    assert m.node("home1").yaw_rad == pytest.approx(1.5708, abs=1e-4)
    assert m.edge("home1", "r1-ca").action is EdgeAction.FREE  # move_base
    assert m.edge("home1", "r1-ca").speed_m_s == 0.4  # config.top_vel
    assert m.edge("r1-ca", "home1").action is EdgeAction.FREE  # NavigateToPose
    assert (
        m.edge("r1-ca", "r1-c0").action is EdgeAction.FORWARD
        and m.edge("r1-ca", "r1-c0").row == "r1"
    )
    assert m.node("r1-c0").restriction.text == "robot_short"  # from restrictions.robot_type
    assert report.lcas_actions == {"move_base": 1, "row_traversal": 4, "NavigateToPose": 1}
    validate_map(m)
    assert reachability_warnings(m, "robot_short") == []
    # A tall robot may not use the row at all, so there is nothing to harvest.
    assert harvest_tour(m, "robot_tall").stops == ()
    assert [s.node for s in harvest_tour(m, "robot_short").stops] == ["r1-c0"]


def test_long_in_row_links_get_image_areas_at_the_view_width():
    report = import_tmap2(data(), "tiny.tmap2", spacing_m=1.2)
    m = report.tmap
    # Two 3 m links, each split into three 1 m parts: 2 new image areas per link.
    assert report.inserted_image_areas == 4
    stops = harvest_tour(m, "robot_short").stops
    offsets = [s.offset_mm for s in stops]
    assert offsets == pytest.approx([1000, 2000, 3000, 4000, 5000])
    validate_map(m, max_image_spacing_m=1.2)
    assert reachability_warnings(m, "short") == []


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            lambda d: d["nodes"][1]["node"]["edges"][0].update(node="r9-c0"),
            "edge r1-ca_r1-c0 (r1-ca->r9-c0): goes to a missing node 'r9-c0'",
        ),
        (
            lambda d: d["nodes"][2]["node"]["edges"][0].update(action="teleport"),
            "edge r1-c0_r1-ca (r1-c0->r1-ca): action 'teleport' has no meaning here",
        ),
        (lambda d: d["nodes"][3]["node"].update(name="r1-c0"), "node r1-c0: duplicate node name"),
        (lambda d: d["nodes"][3]["node"].pop("pose"), "node r1-cz: has no pose"),
        (lambda d: d["nodes"][0]["meta"].pop("tag"), "no charging station found"),
        (lambda d: d.pop("nodes"), "not a tmap2 map"),
    ],
)
def test_bad_tmap2_files_are_named(mutate, message):
    d = data()
    mutate(d)
    with pytest.raises(ConfigurationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        import_tmap2(d, "tiny.tmap2")


def test_unknown_actions_can_be_mapped():
    d = data()
    d["nodes"][2]["node"]["edges"][0]["action"] = "teleport"
    m = import_tmap2(d, "x", actions={"teleport": EdgeAction.DOCK}).tmap
    assert m.edge("r1-c0", "r1-ca").action is EdgeAction.DOCK


def test_sample_fixture_uses_anchors_and_imports(tmp_path, capsys):
    text = SAMPLE.read_text()
    assert "&id001" in text and "*id001" in text and "robot_tall" in text
    out = tmp_path / "sample.yaml"
    assert main(["map", "import", str(SAMPLE), "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["rows"] == 4 and result["lcas_actions"]["row_change"] > 0
    m = load_map(out, robot_type="robot_short")
    assert harvest_tour(m, "robot_short").rows == ("r0", "r1", "r2")
    assert harvest_tour(m, "robot_tall").rows == ("r3",)
    # The imported file is checked directly too, and via the tmap2 suffix.
    assert main(["map", "check", str(out)]) == 0
    assert main(["map", "info", str(SAMPLE)]) == 0
    capsys.readouterr()


def test_import_reports_a_bad_action_mapping_as_usage(tmp_path, capsys):
    code = main(["map", "import", str(SAMPLE), "--out", str(tmp_path / "x.yaml"), "--action", "x"])
    assert code == 2 and "--action" in capsys.readouterr().err


def test_synthesized_file_has_the_benchmark_size():
    d = synthesize_tmap2(10, 19, tall_rows=(3,))
    assert len(d["nodes"]) == 200
    assert sum(len(n["node"]["edges"]) for n in d["nodes"]) == 450


def test_load_tmap2_reports_bad_yaml(tmp_path):
    p = tmp_path / "bad.tmap2"
    p.write_text("nodes: [\n")
    with pytest.raises(ConfigurationError, match="not valid YAML"):
        load_tmap2(p)


def test_a_repeated_edge_is_skipped_with_a_note():
    d = data()
    edges = d["nodes"][1]["node"]["edges"]
    edges.append({**edges[0], "edge_id": "r1-ca_r1-c0_again"})
    report = import_tmap2(d, "x")
    assert report.tmap.edge("r1-ca", "r1-c0").edge_id == "r1-ca_r1-c0"
    assert any("r1-ca_r1-c0_again" in n and "skipped" in n for n in report.notes)
