"""The controller's knobs come from the robot's [planning] section; the command line's number of
arms and order win."""

from harvestbot.config import DEFAULT_CONFIG, load_config
from harvestbot.control.area import HarvestSettings

FIXTURES = DEFAULT_CONFIG.parent


def test_the_simulated_robot_runs_with_every_improvement():
    s = HarvestSettings.from_config(load_config(FIXTURES / "sim.toml"))
    assert (s.order, s.separation_rule) == ("optimal", "improved")
    assert s.reperceive_each_pick and s.sweep_after_pass and s.scan_to_target
    assert s.plan_reservations and s.follow_up_without_waiting


def test_a_robot_file_without_them_is_the_papers_robot_and_overrides_win():
    config = load_config(FIXTURES / "robot.example.toml")
    assert HarvestSettings.from_config(config) == HarvestSettings(arms=config.planning.arms)
    s = HarvestSettings.from_config(config, arms=1, order="optimal")
    assert (s.arms, s.order) == (1, "optimal")
