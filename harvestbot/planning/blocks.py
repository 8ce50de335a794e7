"""The planner's view of the twelve ROI obstacle blocks (paper section 8.1.1, Figure 11).

The block layout itself (``Layer``, ``Box``, ``block_boxes``, ``target_box``, ``check_size``,
``size_from_diameter``, ``under_box``) lives in :mod:`harvestbot.core.blocks`, shared with the
vision layer and the console, and is re-exported here.

Every block has a unit vector pointing from the block towards the origin, along the y axis or at
45 degrees to the x axis (the paper's B' and T'): :data:`BLOCK_UNIT`.
"""

from __future__ import annotations

import math

from harvestbot.core.blocks import (
    Box,
    Layer,
    block_boxes,
    check_size,
    size_from_diameter,
    target_box,
    under_box,
)
from harvestbot.core.types import BlockName

__all__ = [
    "BLOCK_UNIT",
    "MIRROR_X",
    "OPPOSITE_PAIRS",
    "Box",
    "Layer",
    "block_boxes",
    "check_size",
    "size_from_diameter",
    "target_box",
    "under_box",
]

_S = 1.0 / math.sqrt(2.0)

#: Unit vectors (x, y) from each block towards the origin (the paper's B' and T').
BLOCK_UNIT: dict[BlockName, tuple[float, float]] = {
    BlockName.LF: (_S, _S),
    BlockName.LR: (_S, -_S),
    BlockName.F: (0.0, 1.0),
    BlockName.R: (0.0, -1.0),
    BlockName.RF: (-_S, _S),
    BlockName.RR: (-_S, -_S),
}

#: The three pairs of opposite blocks whose vectors cancel (eq. 5).
OPPOSITE_PAIRS: tuple[tuple[BlockName, BlockName], ...] = (
    (BlockName.LF, BlockName.RR),
    (BlockName.F, BlockName.R),
    (BlockName.RF, BlockName.LR),
)

#: Left-right mirror image of each block name (x -> -x).
MIRROR_X: dict[BlockName, BlockName] = {
    BlockName.LF: BlockName.RF,
    BlockName.RF: BlockName.LF,
    BlockName.LR: BlockName.RR,
    BlockName.RR: BlockName.LR,
    BlockName.F: BlockName.F,
    BlockName.R: BlockName.R,
}
