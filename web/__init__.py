"""The operator console (viser): renders Snapshots from ``harvestbot.state`` and sends Commands.

It never imports drivers, the simulator or control internals (an import-linter contract).
"""
