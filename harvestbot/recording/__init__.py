"""Run recording: MCAP files with Foxglove's well-known schemas (docs/recording.md).

``writer`` owns the file (a bounded queue and one writer thread), ``messages`` turns the robot's
data into Foxglove messages (on that thread), ``tap`` attaches a recorder to a running robot
without the controller knowing, ``reader`` reads a recording back for ``harvestbot replay``.
"""
