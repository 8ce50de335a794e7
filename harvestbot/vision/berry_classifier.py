"""Is this red blob a whole strawberry? A logistic regression on scale-free blob features, for
photographs (no depth, no known pixel size).

With depth a blob's size in millimetres rules out specks, lamps and large red things; a
photograph has no such measure, so the evidence is the blob's own shape, colour and texture and
its neighbours: solidity, elongation and rectangularity of the outline, shading and highlights
inside, saturation and brightness against the light model, the ring round it (foliage, a larger
red thing it is the edge of, darkness), its size relative to the other candidates of the image,
and its size in pixels saturated at ``SIZE_SATURATION_PX`` (a blob of a few pixels shows too
little to be a berry, a bigger one gains nothing by being bigger). Weights are fitted by
``harvestbot train berries`` on the training split of annotated photos and committed as JSON
(``data/berry_classifier.json``); inference is one small matrix product per image.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
import numpy.typing as npt

from harvestbot.core.errors import ConfigurationError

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
DEFAULT_WEIGHTS = "berry_classifier.json"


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


@dataclass(frozen=True, slots=True)
class BerryClassifier:
    """Standardisation, weights, bias and the decision threshold of the logistic regression."""

    mean: FloatArray
    scale: FloatArray
    weights: FloatArray
    bias: float
    threshold: float

    def probability(self, features: FloatArray) -> FloatArray:
        """P(whole berry) for each row of ``features``."""
        z = ((features - self.mean) / self.scale) @ self.weights + self.bias
        out: FloatArray = 1.0 / (1.0 + np.exp(-np.clip(z, -40, 40)))
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready weights (what ``train berries`` writes)."""
        return {
            "features": list(FEATURES),
            "mean": [round(v, 6) for v in self.mean.tolist()],
            "scale": [round(v, 6) for v in self.scale.tolist()],
            "weights": [round(v, 6) for v in self.weights.tolist()],
            "bias": round(self.bias, 6),
            "threshold": round(self.threshold, 4),
        }

    @staticmethod
    def from_dict(data: Any, source: str) -> BerryClassifier:
        """Weights as written by :meth:`as_dict`; a clear error when they do not fit."""
        try:
            if list(data["features"]) != list(FEATURES):
                raise ValueError(f"features {data['features']} are not {list(FEATURES)}")
            arrays = [np.array(data[k], float) for k in ("mean", "scale", "weights")]
            if any(a.shape != (len(FEATURES),) for a in arrays):
                raise ValueError(f"mean, scale and weights need {len(FEATURES)} numbers each")
            return BerryClassifier(
                arrays[0], arrays[1], arrays[2], float(data["bias"]), float(data["threshold"])
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigurationError(f"bad berry-classifier weights: {e}", source=source) from None


def fit_logistic(
    features: FloatArray, labels: npt.NDArray[np.bool_], *, l2: float = 1e-2, iterations: int = 50
) -> BerryClassifier:
    """Fit by Newton's method (L2-regularised, standardised features); threshold 0.5."""
    mean = features.mean(axis=0)
    scale = features.std(axis=0)
    scale[scale < 1e-9] = 1.0
    x = np.hstack([(features - mean) / scale, np.ones((len(features), 1))])
    y = labels.astype(float)
    w = np.zeros(x.shape[1])
    reg = l2 * len(y) * np.eye(x.shape[1])
    reg[-1, -1] = 0.0
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(x @ w, -40, 40)))
        grad = x.T @ (p - y) + reg @ w
        hess = (x * (p * (1 - p))[:, None]).T @ x + reg
        step = np.linalg.solve(hess, grad)
        w -= step
        if float(np.abs(step).max()) < 1e-8:
            break
    return BerryClassifier(mean, scale, w[:-1], float(w[-1]), 0.5)


@functools.cache
def default_classifier() -> BerryClassifier:
    """The committed weights (read once per process)."""
    text = resources.files("harvestbot.vision").joinpath("data", DEFAULT_WEIGHTS).read_text()
    return BerryClassifier.from_dict(json.loads(text), f"harvestbot/vision/data/{DEFAULT_WEIGHTS}")
