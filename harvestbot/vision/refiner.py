"""The berry refiner of photographs: a tiny convolutional net that looks at each colour
candidate in its context and says whether it is a ripe berry and where the whole berry's box is.

Colour finds the visible red of a berry; in a photograph a leaf often hides part of it, so the
red blob's box covers half the fruit, and a turning berry or a red-brown leaf passes the colour
window too. The refiner sees a square crop ``CONTEXT`` times the candidate's size round it,
scaled to ``CROP_PX`` (so it is blind to the image's scale), plus the candidate's scale-free blob
features (``blob_features.FEATURES``), and returns P(ripe berry) and the berry's box in the
crop's coordinates (R-CNN style: the fragment behind a leaf regresses to the whole fruit, and
fragments of one berry regress to one box, merged by :func:`suppress`). Weights are fitted by
``harvestbot train berries`` on a training split (PyTorch, training only) and committed as
ONNX (``data/berry_refiner.onnx``); inference runs it with OpenCV's ``cv2.dnn``, so the product
needs no PyTorch. The file is self-contained: the features' standardisation is folded into the
first layer that reads them and the decision threshold into the logit's bias, so a candidate is
a berry when its probability reaches 0.5.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.core.errors import ConfigurationError
from harvestbot.vision.blob_features import FEATURES
from harvestbot.vision.scoring import iou_matrix

U8 = npt.NDArray[Any]
Box = tuple[float, float, float, float]

#: Side of the square crop the net sees, and the crop's side as a multiple of the candidate's
#: longer side (a fragment half a berry wide still has the whole berry in view).
CROP_PX = 32
CONTEXT = 2.0
#: Smallest crop side in image pixels (a speck is seen with some surroundings).
MIN_CONTEXT_PX = 12.0
#: Outputs per candidate: the logit of P(ripe berry), then the box (x0, y0, x1, y1) in crop
#: units (0..1 across the square).
OUTPUTS = 5
#: A candidate is a ripe berry at this probability (the trained threshold is folded in).
THRESHOLD = 0.5
#: Two refined boxes overlapping more than this are one berry (the likelier one is kept).
SUPPRESS_IOU = 0.45
DEFAULT_WEIGHTS = "berry_refiner.onnx"
#: The net's input names: the crops (N x 3 x CROP_PX x CROP_PX, HSV / 255) and the blob
#: features (N x number of features, raw).
CROPS_INPUT, FEATURES_INPUT = "crops", "features"


def context_squares(boxes: Sequence[Box]) -> npt.NDArray[np.float64]:
    """For each box ``(x0, y0, x1, y1)``: the square crop round it ``(x0, y0, side)``."""
    if not boxes:
        return np.zeros((0, 3))
    b = np.asarray(boxes, float)
    side = np.maximum(CONTEXT * np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]), MIN_CONTEXT_PX)
    cx, cy = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
    return np.stack([cx - 0.5 * side, cy - 0.5 * side, side], axis=1)


def crop_stack(image: U8, squares: npt.NDArray[np.float64]) -> npt.NDArray[np.uint8]:
    """The squares cut from ``image`` (HxWx3 uint8; zeros outside it), each resized to
    ``CROP_PX`` (area averaging when shrinking): an N x CROP_PX x CROP_PX x 3 stack."""
    height, width = image.shape[:2]
    out = np.zeros((len(squares), CROP_PX, CROP_PX, 3), np.uint8)
    for k, (sx, sy, side) in enumerate(squares.tolist()):
        x0, y0 = round(sx), round(sy)
        n = max(2, round(side))
        x1, y1 = x0 + n, y0 + n
        ix0, iy0, ix1, iy1 = max(0, x0), max(0, y0), min(width, x1), min(height, y1)
        if (ix0, iy0, ix1, iy1) == (x0, y0, x1, y1):
            region = image[y0:y1, x0:x1]
        else:
            region = np.zeros((n, n, 3), np.uint8)
            if ix1 > ix0 and iy1 > iy0:
                region[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = image[iy0:iy1, ix0:ix1]
        interpolation = cv2.INTER_AREA if n > CROP_PX else cv2.INTER_LINEAR
        out[k] = cv2.resize(region, (CROP_PX, CROP_PX), interpolation=interpolation)
    return out


def boxes_from_crop(
    squares: npt.NDArray[np.float64], crop_boxes: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Boxes in crop units (0..1 across the square) back in image pixels."""
    return squares[:, :2].repeat(2, axis=0).reshape(-1, 4) + crop_boxes * squares[:, 2:3]


def boxes_to_crop(
    squares: npt.NDArray[np.float64], boxes: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Image boxes in the crop units of their squares (the inverse of :func:`boxes_from_crop`)."""
    return (boxes - squares[:, :2].repeat(2, axis=0).reshape(-1, 4)) / squares[:, 2:3]


class Refiner:
    """The net, read from ONNX bytes; one ``cv2.dnn`` net per thread (a net's forward pass is
    not safe to share), built when a thread first needs it."""

    def __init__(self, onnx: bytes, name: str) -> None:
        self.onnx = onnx
        self.name = name
        self._local = threading.local()
        self.n_features = len(FEATURES)
        # Fail now, naming the file, rather than at the first photograph.
        self.forward(np.zeros((1, CROP_PX, CROP_PX, 3), np.uint8), np.zeros((1, len(FEATURES))))

    def _net(self) -> Any:
        net = getattr(self._local, "net", None)
        if net is None:
            try:
                net = cv2.dnn.readNetFromONNX(np.frombuffer(self.onnx, np.uint8))
            except cv2.error as e:
                raise ConfigurationError(
                    f"bad berry-refiner weights (not a readable ONNX net): {e.msg}",
                    source=self.name,
                ) from None
            self._local.net = net
        return net

    def forward(
        self, crops: npt.NDArray[np.uint8], features: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """P(ripe berry) and the box in crop units for each crop (N x CROP_PX x CROP_PX x 3
        uint8, HSV as the pipeline holds it) with its blob features (N x len(FEATURES))."""
        n = len(crops)
        if not n:
            return np.zeros(0), np.zeros((0, 4))
        net = self._net()
        blob = cv2.dnn.blobFromImages(list(crops), 1.0 / 255.0)
        try:
            net.setInput(blob, CROPS_INPUT)
            net.setInput(np.ascontiguousarray(features, np.float32), FEATURES_INPUT)
            out = np.asarray(net.forward(), np.float64)
        except cv2.error as e:
            raise ConfigurationError(
                f"bad berry-refiner weights (inputs {CROPS_INPUT!r} N x 3 x {CROP_PX} x "
                f"{CROP_PX} and {FEATURES_INPUT!r} N x {len(FEATURES)} expected): {e.msg}",
                source=self.name,
            ) from None
        if out.size != n * OUTPUTS:
            raise ConfigurationError(
                f"bad berry-refiner weights: {OUTPUTS} outputs per candidate expected, "
                f"got shape {out.shape}",
                source=self.name,
            )
        out = out.reshape(n, OUTPUTS)
        probability = 1.0 / (1.0 + np.exp(-np.clip(out[:, 0], -40, 40)))
        return probability, out[:, 1:]

    def refine(
        self, hsv: U8, boxes: Sequence[Box], features: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """P(ripe berry) and the whole berry's box (image pixels) for each candidate box."""
        squares = context_squares(boxes)
        probability, crop_boxes = self.forward(crop_stack(hsv, squares), features)
        return probability, boxes_from_crop(squares, crop_boxes)

    @staticmethod
    def from_file(path: Path) -> Refiner:
        """The net of an ONNX file (ConfigurationError naming it when it is not one)."""
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ConfigurationError(
                f"cannot read berry-refiner weights: {e}", source=str(path)
            ) from None
        return Refiner(data, str(path))


def suppress(boxes: npt.NDArray[np.float64], scores: npt.NDArray[np.float64]) -> list[int]:
    """Indices kept by greedy non-maximum suppression at ``SUPPRESS_IOU`` (likeliest first)."""
    order = np.argsort(-scores, kind="stable").tolist()
    listed: list[Box] = [tuple(b) for b in boxes.tolist()]
    iou = iou_matrix(listed, listed)
    kept: list[int] = []
    for i in order:
        if all(iou[i, j] <= SUPPRESS_IOU for j in kept):
            kept.append(i)
    return kept


@functools.cache
def default_refiner() -> Refiner:
    """The committed weights (read once per process)."""
    data = resources.files("harvestbot.vision").joinpath("data", DEFAULT_WEIGHTS).read_bytes()
    return Refiner(data, f"harvestbot/vision/data/{DEFAULT_WEIGHTS}")
