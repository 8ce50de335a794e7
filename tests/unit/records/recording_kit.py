"""A short simulated run recorded to MCAP, shared by the recording and replay tests (a uniquely
named module, not a conftest)."""

from __future__ import annotations

from pathlib import Path

from harvestbot.app import SimOptions, simulated_robot
from harvestbot.config import load_config
from harvestbot.control.area import HarvestSettings
from harvestbot.sim.farm import scene_farm
from harvestbot.sim.scenegen import generate_row

#: Two image areas of a generated row: a few seconds at --speed max with direct devices.
ROW_MM, ROW_SEED = 2400.0, 5


async def recorded_run(tmp_path: Path) -> tuple[Path, Path, dict[str, int]]:
    """Run the row with direct devices on a VirtualClock, recorded; returns the database, the
    recording and what the test saw (events emitted, frames perceived, messages dropped)."""
    config = load_config(None)
    farm = scene_farm(generate_row(ROW_MM, ROW_SEED), config)
    db, mcap = tmp_path / "run.sqlite", tmp_path / "run.mcap"
    options = SimOptions(
        seed=1,
        speed=None,
        wire=False,
        db_path=str(db),
        settings=HarvestSettings(arms=2),
        record=str(mcap),
    )
    seen = {"events": 0}
    async with simulated_robot(config, farm, options) as rig:
        rig.events.add_listener(lambda _e: seen.__setitem__("events", seen["events"] + 1))
        await rig.coordinator.run()
        seen["frames"] = rig.coordinator.perceiver.frames
    seen["dropped"] = sum(rig.extras["recording"].stats.dropped.values())  # type: ignore[attr-defined]
    return db, mcap, seen
