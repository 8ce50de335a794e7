"""harvestbot: the software of an autonomous strawberry-harvesting robot.

See docs/architecture.md for the layers and docs/conventions.md for frames and units.
"""

__version__ = "0.1.0"
