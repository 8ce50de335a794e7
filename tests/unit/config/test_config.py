from pathlib import Path

import numpy as np
import pytest

from harvestbot.config import DEFAULT_CONFIG, RobotConfig, load_config
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import ArmId

FIXTURES = Path(__file__).resolve().parents[3] / "fixtures" / "config"


def test_shipped_configs_are_valid():
    sim = load_config(FIXTURES / "sim.toml")
    real = load_config(FIXTURES / "robot.example.toml")
    assert sim.camera.driver.value == "sim"
    assert real.can.interface == "socketcan"
    assert load_config(None) == load_config(DEFAULT_CONFIG)


def test_defaults_match_the_paper():
    c = RobotConfig()
    assert c.rail.safety_distance_mm == 300
    assert c.motion.max_velocity_mm_s == 600
    assert c.gripper.mouth_diameter_mm == 45
    assert (c.planning.push_radius_mm, c.planning.offset_mm, c.planning.point_threshold) == (
        50,
        3,
        50,
    )
    arm1 = c.arm(ArmId.ARM1)
    assert arm1.y.max_mm - arm1.y.min_mm == 500 and arm1.z.max_mm - arm1.z.min_mm == 500


def test_default_camera_spans_the_rail_with_four_subsections():
    c = RobotConfig()
    distance = 300.0 - c.camera.extrinsic.translation_mm[1]  # to the berry plane y = 300 mm
    width = c.camera.view_width_mm(distance)
    assert 1150 <= width <= 1250
    assert 280 <= width / 4 <= 320
    # The optical axis (camera +z) points towards the plants (arm +y).
    t = c.camera.extrinsic.arm_from_camera()
    np.testing.assert_allclose(t.apply([0, 0, distance]), [600, 300, 300], atol=1e-6)


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("bogus = 1\n", r"bogus: unknown key"),
        ("[camera]\nwidht = 640\n", r"camera\.widht: unknown key"),
        ("[camera]\nwidth = 'big'\n", r"camera\.width: .*integer.*'big'"),
        ("[camera]\nwidth = 10\n", r"camera\.width: .*greater than or equal to 64"),
        ("[rail]\nsafety_distance_mm = 5000\n", r"rail\.safety_distance_mm: .*less than or equal"),
        ("[planning]\norder = 'random'\n", r"planning\.order: .*'paper' or 'optimal'"),
        ("[[arms]]\nid = 1\n", r"arms\.0\.x: required key is missing"),
        ("[can]\ncontroller_node_id = 1\n", r"clashes with a drive"),
        ("[camera]\ncx = 900\n", r"principal point"),
        ("this is = = not toml", r"not valid TOML"),
        ("", r"file is empty"),
    ],
)
def test_bad_config_names_the_key(tmp_path, text, expect):
    with pytest.raises(ConfigurationError, match=expect) as info:
        load_config(write(tmp_path, text))
    assert str(tmp_path) in str(info.value)


def test_missing_and_directory_paths(tmp_path):
    with pytest.raises(ConfigurationError, match="file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigurationError, match="not a regular file"):
        load_config(tmp_path)


def test_binary_file_is_a_clear_error(tmp_path):
    p = tmp_path / "c.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigurationError, match=r"expected TOML; c\.toml is a binary file"):
        load_config(p)
