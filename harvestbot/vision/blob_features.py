"""What a red blob in a photograph shows of being a whole strawberry: scale-free blob features
(no depth, no known pixel size), read by the berry refiner (``vision/refiner.py``).

With depth a blob's size in millimetres rules out specks, lamps and large red things; a
photograph has no such measure, so the evidence is the blob's own shape, colour and texture and
its neighbours: solidity, elongation and rectangularity of the outline, shading and highlights
inside, saturation and brightness against the light model, the ring round it (foliage, a larger
red thing it is the edge of, darkness), its size relative to the other candidates of the image,
and its size in pixels saturated at ``SIZE_SATURATION_PX`` (a blob of a few pixels shows too
little to be a berry, a bigger one gains nothing by being bigger).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Pixel size (square root of the area) above which size is no further evidence.
SIZE_SATURATION_PX = 24.0
#: The features, in the order of the weight vector.
FEATURES = (
    "size_saturated",
    "log_area_vs_largest",
    "log_area_vs_median",
    "solidity",
    "elongation",
    "rectangularity",
    "shading_range",
    "saturation_vs_model",
    "brightness_vs_model",
    "brightness_spread",
    "ripeness",
    "ring_red",
    "ring_green",
    "ring_dark",
    "highlight",
    "fruit_growth",
    "broad_pale",
    "image_fill",
)


@dataclass(frozen=True, slots=True)
class BlobEvidence:
    """What one candidate shows, before its neighbours are known (see :func:`feature_matrix`)."""

    area_px: float
    solidity: float
    elongation: float
    rectangularity: float
    shading_range: float
    saturation_vs_model: float
    brightness_vs_model: float
    brightness_spread: float
    ripeness: float
    ring_red: float
    ring_green: float
    ring_dark: float
    highlight: float
    fruit_growth: float
    broad_pale: float


def feature_matrix(evidence: list[BlobEvidence], image_px: int) -> FloatArray:
    """One row of :data:`FEATURES` per candidate of one image of ``image_px`` pixels
    (neighbours: the others; ``image_fill``: the share of the image's side the blob spans, which
    tells a close view that a berry fills from a speck in a wide one)."""
    if not evidence:
        return np.zeros((0, len(FEATURES)))
    areas = np.array([e.area_px for e in evidence], float)
    largest, median = float(areas.max()), float(np.median(areas))
    rows = [
        [
            min(math.sqrt(e.area_px), SIZE_SATURATION_PX) / SIZE_SATURATION_PX,
            math.log(e.area_px / largest),
            math.log(e.area_px / median),
            e.solidity,
            min(e.elongation, 4.0),
            e.rectangularity,
            min(e.shading_range, 4.0),
            e.saturation_vs_model,
            e.brightness_vs_model,
            e.brightness_spread,
            e.ripeness,
            e.ring_red,
            e.ring_green,
            e.ring_dark,
            e.highlight,
            min(e.fruit_growth, 4.0),
            e.broad_pale,
            math.sqrt(e.area_px / image_px),
        ]
        for e in evidence
    ]
    return np.array(rows, float)
