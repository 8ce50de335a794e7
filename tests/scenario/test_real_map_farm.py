"""A simulated harvest on a farm whose map is a grower's tmap2 export (LCAS naming: the station is
a dock called ``dock-0``, not ``station``): the base starts at the map's own charging station and
harvests an image area of a row the map names."""

from __future__ import annotations

import asyncio
from pathlib import Path

import yaml
from scenario_kit import RUN_TIMEOUT_S, rig_with_watch, running, sim_config

from harvestbot.navigation.mapfile import load_map
from harvestbot.navigation.tour import harvest_tour
from harvestbot.sim.farm import load_farm
from harvestbot.state import RunState

MAP = Path(__file__).resolve().parents[2] / "fixtures" / "maps" / "lcas_farm.tmap2"


async def test_a_farm_on_a_tmap2_map_starts_at_its_dock_and_harvests(tmp_path):
    config = sim_config()
    tmap = load_map(MAP)
    assert tmap.station.name != "station"
    # The first row with image areas the robot can drive (others: no plants in this farm).
    row = harvest_tour(tmap, config.platform.robot_type, partial=True).stops[0].row
    farm_file = tmp_path / "farm.yaml"
    farm_file.write_text(
        yaml.safe_dump(
            {
                "format": "harvestbot-farm/1",
                "name": "lcas",
                "map": str(MAP),
                "seed": 2,
                "rows": {row: {"generate_mm": 2400.0}},
            }
        )
    )
    farm = load_farm(farm_file, config)
    async with (
        rig_with_watch(config, farm, wire=False, db=tmp_path / "r.sqlite", max_areas=1) as (
            rig,
            watch,
        ),
        running(rig) as run,
    ):
        start = rig.coordinator.devices.platform.pose()
        await asyncio.wait_for(run, RUN_TIMEOUT_S)
        tracker = rig.coordinator.tracker
    dock = tmap.station
    assert (round(start.x_m, 2), round(start.y_m, 2)) == (round(dock.x_m, 2), round(dock.y_m, 2))
    assert tracker.run_state is RunState.STOPPED, tracker.message
    assert tracker.counters().image_areas == 1 and watch.reports
