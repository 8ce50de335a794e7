"""The real mobile base over rosbridge v2 (``rosbridge.RosbridgePlatform``), its velocity
controller and the rosbridge JSON frames (``messages``)."""

from harvestbot.drivers.platform.rosbridge import LinkState, RosbridgePlatform

__all__ = ["LinkState", "RosbridgePlatform"]
