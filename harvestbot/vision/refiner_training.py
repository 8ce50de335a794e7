"""Fitting the berry refiner (:mod:`harvestbot.vision.refiner`) with PyTorch, and writing it as
the self-contained ONNX file the product reads with ``cv2.dnn``.

Training only: PyTorch (and ``onnx``, which its exporter needs) come with the ``train`` extra
(``pip install -e '.[train]'``, pinned to the CPU build on this machine's disk); nothing at run
time imports this module. Training is seeded and single-threaded, so a run gives the same
weights every time on one machine.

Each candidate is seen as it is and as ``jitter`` copies of its box moved and scaled a little
(the net must not depend on exactly where colour cut the fragment), flipped left-right at
random, and photographs from above also upside down (a berry on the mulch lies any way; one
hanging from a table-top plant does not); saturation and brightness are scaled a little.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from harvestbot.vision.refiner import (
    CROP_PX,
    CROPS_INPUT,
    FEATURES_INPUT,
    OUTPUTS,
    U8,
    Box,
    boxes_to_crop,
    context_squares,
    crop_stack,
)

#: Channels of the three 3x3 convolutions (each followed by 2x2 max pooling) and of the
#: hidden layer that joins them with the blob features.
CHANNELS = (16, 32, 64)
HIDDEN = 32
#: Jitter of the candidate boxes: centre shift as a share of the box's size, scale factor.
JITTER_SHIFT = 0.2
JITTER_SCALE = 0.25
#: Weight of the box loss (smooth L1 in crop units) beside the classification loss.
BOX_WEIGHT = 8.0
#: Saturation and brightness of each training crop scaled by up to this share either way
#: (another camera, another light).
COLOUR_JITTER = 0.15
BATCH = 256
LEARNING_RATE = 3e-3


class RefinerNet(nn.Module):
    """Three convolutions, then a 4x4 convolution over what is left (a fully connected layer,
    written as a convolution so that OpenCV's importer takes any batch size) added to a 1x1
    convolution of the features, ReLU, and a 1x1 convolution to the outputs."""

    def __init__(self, n_features: int) -> None:
        super().__init__()
        sizes = (3, *CHANNELS)
        self.convs = nn.ModuleList(
            nn.Conv2d(sizes[i], sizes[i + 1], 3, padding=1) for i in range(len(CHANNELS))
        )
        side = CROP_PX // 2 ** len(CHANNELS)
        self.joined = nn.Conv2d(CHANNELS[-1], HIDDEN, side)
        self.from_features = nn.Conv2d(n_features, HIDDEN, 1, bias=False)
        self.out = nn.Conv2d(HIDDEN, OUTPUTS, 1)
        # The features' standardisation (set by :func:`fit`, folded away by :func:`onnx_bytes`).
        self.register_buffer("feature_mean", torch.zeros(n_features))
        self.register_buffer("feature_scale", torch.ones(n_features))

    def forward(self, crops: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """N x OUTPUTS: the logit, then the box in crop units."""
        x = crops
        for conv in self.convs:
            x = torch.max_pool2d(torch.relu(conv(x)), 2)
        hidden = torch.relu(self.joined(x) + self.from_features(features[:, :, None, None]))
        out: torch.Tensor = self.out(hidden)[:, :, 0, 0]
        return out


@dataclass
class TrainingSet:
    """Crops (N x CROP_PX x CROP_PX x 3 HSV), blob features, labels (ripe berry or not), the
    berry's box in crop units (where known), and whether the crop may be turned upside down."""

    crops: npt.NDArray[np.uint8]
    features: npt.NDArray[np.float64]
    labels: npt.NDArray[np.bool_]
    boxes: npt.NDArray[np.float64]
    has_box: npt.NDArray[np.bool_]
    upside_down: npt.NDArray[np.bool_]

    @staticmethod
    def join(parts: list[TrainingSet]) -> TrainingSet:
        """Several sets as one."""
        return TrainingSet(
            *(np.concatenate([getattr(p, k) for p in parts]) for k in TrainingSet.__annotations__)
        )


def image_samples(
    hsv: U8,
    boxes: list[Box],
    features: npt.NDArray[np.float64],
    labels: list[bool],
    targets: list[Box | None],
    *,
    jitter: int,
    upside_down: bool,
    rng: np.random.Generator,
) -> TrainingSet:
    """One image's candidates (and ``jitter`` moved copies of each): crops and targets.
    ``targets``: the whole berry's box of each positive candidate (None: not known)."""
    variants: list[npt.NDArray[np.float64]] = []
    for box in boxes:
        b = np.asarray(box, float)
        size = b[2:] - b[:2]
        centre = 0.5 * (b[:2] + b[2:])
        moved = [b]
        for _ in range(jitter):
            c = centre + rng.uniform(-JITTER_SHIFT, JITTER_SHIFT, 2) * size
            half = 0.5 * size * math.exp(rng.uniform(-JITTER_SCALE, JITTER_SCALE))
            moved.append(np.concatenate([c - half, c + half]))
        variants.append(np.array(moved))
    n = jitter + 1
    all_boxes = np.concatenate(variants) if variants else np.zeros((0, 4))
    squares = context_squares([tuple(b) for b in all_boxes.tolist()])
    target = np.array([t if t is not None else b for t, b in zip(targets, boxes, strict=True)])
    return TrainingSet(
        crops=crop_stack(hsv, squares),
        features=np.repeat(features, n, axis=0),
        labels=np.repeat(np.asarray(labels, bool), n),
        boxes=boxes_to_crop(squares, np.repeat(target.reshape(-1, 4), n, axis=0)),
        has_box=np.repeat(np.array([t is not None for t in targets], bool), n),
        upside_down=np.full(len(all_boxes), upside_down),
    )


def fit(data: TrainingSet, *, epochs: int, seed: int) -> tuple[RefinerNet, dict[str, float]]:
    """Fit the net (AdamW, one-cycle learning rate, seeded, one thread); the final loss."""
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    mean = data.features.mean(axis=0)
    scale = data.features.std(axis=0)
    scale[scale < 1e-9] = 1.0
    net = RefinerNet(data.features.shape[1])
    net.get_buffer("feature_mean").copy_(torch.tensor(mean))
    net.get_buffer("feature_scale").copy_(torch.tensor(scale))
    x = torch.tensor(data.crops).permute(0, 3, 1, 2).float() / 255.0
    f = (torch.tensor(data.features).float() - net.get_buffer("feature_mean")) / net.get_buffer(
        "feature_scale"
    )
    y = torch.tensor(data.labels).float()
    target = torch.tensor(data.boxes).float()
    has_box = torch.tensor(data.has_box & data.labels)
    may_turn = torch.tensor(data.upside_down)
    steps = max(1, epochs * math.ceil(len(x) / BATCH))
    opt = torch.optim.AdamW(net.parameters(), LEARNING_RATE, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, LEARNING_RATE, total_steps=steps)
    loss_sum = 0.0
    for _ in range(epochs):
        order = torch.randperm(len(x))
        loss_sum = 0.0
        for i in range(0, len(x), BATCH):
            idx = order[i : i + BATCH]
            crops, boxes = _flipped(x[idx], target[idx].clone(), may_turn[idx])
            gain = torch.empty(len(idx), 3, 1, 1).uniform_(1 - COLOUR_JITTER, 1 + COLOUR_JITTER)
            gain[:, 0] = 1.0  # hue stays
            crops = (crops * gain).clamp(0.0, 1.0)
            out = net(crops, f[idx])
            loss = nn.functional.binary_cross_entropy_with_logits(out[:, 0], y[idx])
            own = has_box[idx]
            if bool(own.any()):
                box_loss = nn.functional.smooth_l1_loss(out[own, 1:], boxes[own], beta=0.05)
                loss = loss + BOX_WEIGHT * box_loss
            opt.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            schedule.step()
            loss_sum += loss.item() * len(idx)
    return net.eval(), {"final_loss": round(loss_sum / max(1, len(x)), 4)}


def _flipped(
    crops: torch.Tensor, boxes: torch.Tensor, may_turn: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Half the crops mirrored left-right, half of those allowed also upside down (boxes too)."""
    n = len(crops)
    mirror = torch.rand(n) < 0.5
    crops = torch.where(mirror[:, None, None, None], crops.flip(3), crops)
    x0, x1 = boxes[:, 0].clone(), boxes[:, 2].clone()
    boxes[:, 0] = torch.where(mirror, 1 - x1, x0)
    boxes[:, 2] = torch.where(mirror, 1 - x0, x1)
    turn = (torch.rand(n) < 0.5) & may_turn
    crops = torch.where(turn[:, None, None, None], crops.flip(2), crops)
    y0, y1 = boxes[:, 1].clone(), boxes[:, 3].clone()
    boxes[:, 1] = torch.where(turn, 1 - y1, y0)
    boxes[:, 3] = torch.where(turn, 1 - y0, y1)
    return crops, boxes


def onnx_bytes(net: RefinerNet, threshold: float) -> bytes:
    """The net as ONNX, taking raw features (their standardisation folded into the layer that
    reads them) and with ``threshold`` folded into the logit's bias (P >= 0.5 there is P >=
    ``threshold`` here)."""
    n_features = net.from_features.in_channels
    folded = RefinerNet(n_features)
    folded.load_state_dict(net.state_dict())
    with torch.no_grad():
        scale = net.get_buffer("feature_scale")
        mean = net.get_buffer("feature_mean")
        w = net.from_features.weight / scale[None, :, None, None]
        folded.from_features.weight.copy_(w)
        bias = folded.joined.bias
        assert bias is not None
        bias -= (w[:, :, 0, 0] * mean[None, :]).sum(dim=1)
        out_bias = folded.out.bias
        assert out_bias is not None
        out_bias[0] -= math.log(threshold / (1.0 - threshold))
    # The TorchScript exporter (deprecated upstream in favour of torch.export) writes the plain
    # operator set OpenCV's importer reads and needs no onnxscript.
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        path = Path(tmp) / "refiner.onnx"
        _export(folded, n_features, path)
        return path.read_bytes()


def _export(net: RefinerNet, n_features: int, path: Path) -> None:
    torch.onnx.export(
        net.eval(),
        (torch.zeros(1, 3, CROP_PX, CROP_PX), torch.zeros(1, n_features)),
        str(path),
        dynamo=False,
        input_names=[CROPS_INPUT, FEATURES_INPUT],
        output_names=["out"],
        dynamic_axes={CROPS_INPUT: {0: "n"}, FEATURES_INPUT: {0: "n"}, "out": {0: "n"}},
    )
