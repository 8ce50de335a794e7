"""The berry refiner: its crops and box arithmetic, the suppression of one berry's fragments, the
ONNX file the trainer writes (the same numbers as the PyTorch net it was fitted as), and clear
errors for weights that are not its net."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from harvestbot.core.errors import ConfigurationError
from harvestbot.vision.blob_features import FEATURES
from harvestbot.vision.refiner import (
    CONTEXT,
    CROP_PX,
    Refiner,
    boxes_from_crop,
    boxes_to_crop,
    context_squares,
    crop_stack,
    default_refiner,
    suppress,
)
from harvestbot.vision.refiner_training import RefinerNet, TrainingSet, fit, onnx_bytes
from harvestbot.vision.segment import reframed


def test_context_square_is_centred_on_the_box_and_context_times_its_longer_side():
    ((sx, sy, side),) = context_squares([(10.0, 20.0, 30.0, 30.0)])
    assert side == pytest.approx(CONTEXT * 20)
    assert (sx + side / 2, sy + side / 2) == pytest.approx((20.0, 25.0))


def test_boxes_survive_the_trip_through_crop_units():
    boxes = np.array([[10.0, 20.0, 30.0, 30.0], [100.0, 5.0, 140.0, 60.0]])
    squares = context_squares([tuple(b) for b in boxes])
    units = boxes_to_crop(squares, boxes)
    # The box is the middle of its square (1 / CONTEXT of its longer side).
    assert units[0, 0] == pytest.approx(0.5 - 0.5 / CONTEXT)
    assert boxes_from_crop(squares, units) == pytest.approx(boxes)


def test_crops_are_zero_outside_the_image_and_scaled_to_the_net_size():
    image = np.full((50, 50, 3), 200, np.uint8)
    crops = crop_stack(image, context_squares([(0.0, 0.0, 20.0, 20.0)]))
    assert crops.shape == (1, CROP_PX, CROP_PX, 3)
    # The square reaches 10 px beyond the top-left corner: that quarter is black.
    assert crops[0, :6, :6].max() == 0 and crops[0, -6:, -6:].min() == 200


def test_fragments_of_one_berry_become_the_likeliest_one():
    boxes = np.array([[0.0, 0.0, 10.0, 10.0], [1.0, 1.0, 11.0, 11.0], [30.0, 30.0, 40.0, 40.0]])
    assert sorted(suppress(boxes, np.array([0.6, 0.9, 0.7]))) == [1, 2]


def test_a_mask_moves_into_the_refined_box():
    mask = np.ones((4, 4), bool)
    out = reframed(mask, (10, 10, 14, 14), (8, 12, 16, 16))
    assert out.shape == (4, 8)
    # Rows 12-13 of the old box, columns 10-13: the rest of the new box is not the mask.
    assert out.sum() == 8 and out[:2, 2:6].all() and not out[2:].any()


def _tiny_set(n: int = 24) -> TrainingSet:
    rng = np.random.default_rng(0)
    return TrainingSet(
        crops=rng.integers(0, 255, (n, CROP_PX, CROP_PX, 3), dtype=np.uint8),
        features=rng.normal(3.0, 2.0, (n, len(FEATURES))),
        labels=np.arange(n) % 2 == 0,
        boxes=np.tile([0.25, 0.25, 0.75, 0.75], (n, 1)),
        has_box=np.ones(n, bool),
        upside_down=np.zeros(n, bool),
    )


def test_the_onnx_file_computes_what_the_fitted_net_does():
    data = _tiny_set()
    net, _ = fit(data, epochs=1, seed=3)
    refiner = Refiner(onnx_bytes(net, 0.7), "test")
    probability, boxes = refiner.forward(data.crops, data.features)
    x = torch.tensor(data.crops).permute(0, 3, 1, 2).float() / 255
    mean, scale = net.get_buffer("feature_mean"), net.get_buffer("feature_scale")
    f = (torch.tensor(data.features).float() - mean) / scale
    with torch.no_grad():
        out = net(x, f).numpy()
    assert boxes == pytest.approx(out[:, 1:], abs=1e-4)
    # The threshold 0.7 is folded in: P >= 0.5 there is P >= 0.7 of the fitted net.
    torch_p = 1 / (1 + np.exp(-out[:, 0]))
    assert ((probability >= 0.5) == (torch_p >= 0.7)).all()
    assert probability == pytest.approx(1 / (1 + np.exp(-(out[:, 0] - np.log(0.7 / 0.3)))))


def test_training_is_repeatable():
    data = _tiny_set()
    a = fit(data, epochs=1, seed=5)[0].state_dict()
    b = fit(data, epochs=1, seed=5)[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_weights_that_are_not_the_refiner_net_are_named_in_the_error(tmp_path):
    with pytest.raises(ConfigurationError, match="not a readable ONNX net") as e:
        Refiner(b"not a net", "w.onnx")
    assert "w.onnx" in str(e.value)
    other = RefinerNet(len(FEATURES) + 2)  # a net for other features
    with pytest.raises(ConfigurationError, match="features"):
        Refiner(onnx_bytes(other, 0.5), "other.onnx")
    with pytest.raises(ConfigurationError, match="cannot read"):
        Refiner.from_file(tmp_path / "missing.onnx")


def test_the_committed_weights_load_and_score_a_crop():
    probability, boxes = default_refiner().forward(
        np.zeros((2, CROP_PX, CROP_PX, 3), np.uint8), np.zeros((2, len(FEATURES)))
    )
    assert probability.shape == (2,) and boxes.shape == (2, 4)
