"""Our asyncio CiA 301/402 layer on python-can for the arms and the punnet station.

- ``codec``: pure encode/decode of every frame we send or receive (no IO);
- ``od``: the object-dictionary entries we use and the fixed PDO mapping;
- ``network``: the bus owner (one reader task, one writer task), NMT, SDO client, SYNC,
  heartbeat producer and consumer, EMCY consumer;
- ``axis``: the per-axis CiA 402 state machine and profile-position handshake;
- ``arm`` / ``station``: the section 6.2 arm server and the punnet station on top;
- ``robot``: ``CanRobot.open(config, clock)`` builds all of it from the config.

Wire details are documented in docs/protocols/can.md.
"""

from harvestbot.drivers.can.arm import CanArm
from harvestbot.drivers.can.robot import CanRobot
from harvestbot.drivers.can.station import CanPunnetStation

__all__ = ["CanArm", "CanPunnetStation", "CanRobot"]
