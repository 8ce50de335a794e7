"""The issue's perception targets on rendered frames (a few dozen frames, seeds not used while
developing): recall/precision >= 0.95 for ripe berries at least half visible over sunlight 0-400,
median 3D error <= 5 mm, touching pairs split >= 90 %, and the Figure 4 effect."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from harvestbot.config import load_config
from harvestbot.core.types import RgbdFrame
from harvestbot.sim.render import render_frame
from harvestbot.sim.render_eval import Tally, evaluate, perception_scene, score_frame
from harvestbot.vision.pipeline import Perception

CONFIG = load_config(None)
LEVELS = (0.0, 100.0, 200.0, 300.0, 400.0)
SEEDS = range(900, 906)  # held out from development


@pytest.fixture(scope="module")
def improved():
    return evaluate(CONFIG, SEEDS, LEVELS, segmentation="improved")


def test_recall_precision_error_and_splits(improved):
    o = improved["overall"]
    assert o["positives"] >= 200
    assert o["recall"] >= 0.95
    assert o["precision"] >= 0.95
    assert o["median_error_mm"] <= 5.0
    assert o["pairs"] >= 20
    assert o["split_rate"] >= 0.9


def test_adaptive_thresholds_keep_recall_at_every_light_level(improved):
    assert all(v["recall"] >= 0.9 for v in improved["per_light"].values())


def test_figure_4_fixed_low_light_thresholds_fail_in_bright_light(improved):
    seeds = range(900, 904)
    for segmentation in ("paper", "improved"):
        fixed = evaluate(CONFIG, seeds, (400.0,), segmentation=segmentation, threshold_mode="fixed")
        adaptive = evaluate(CONFIG, seeds, (400.0,), segmentation=segmentation)
        assert fixed["per_light"]["400"]["recall"] < 0.5
        # The paper's pipeline is limited by its segmentation, not by its thresholds.
        assert adaptive["per_light"]["400"]["recall"] >= fixed["per_light"]["400"]["recall"] + 0.3
    # With fixed thresholds recall collapses in bright light; adaptive ones hold at every level.
    assert min(v["recall"] for v in improved["per_light"].values()) >= 0.9


def test_paper_segmentation_splits_fewer_pairs(improved):
    paper = evaluate(CONFIG, SEEDS, (200.0,), segmentation="paper")
    assert paper["overall"]["split_rate"] < improved["overall"]["split_rate"]


def test_without_depth_detections_have_no_3d_position():
    r = render_frame(perception_scene(901, 200.0), CONFIG.camera, seed=1)
    frame = RgbdFrame(
        color_bgr=r.frame.color_bgr,
        depth_mm=np.zeros_like(r.frame.depth_mm),
        intrinsics=r.frame.intrinsics,
        timestamp_s=0.0,
        frame_id=1,
    )
    result = Perception(CONFIG.vision, CONFIG.camera, CONFIG.planning).process(frame, None)
    assert result.detections
    assert all(d.xyz_mm is None and not d.depth_ok for d in result.detections)
    assert result.light_source == "image"
    tally = Tally()
    score_frame(r, result.detections, tally)
    assert tally.recall >= 0.8


async def test_process_is_safe_in_worker_threads():
    perception = Perception(CONFIG.vision, CONFIG.camera, CONFIG.planning)
    frames = [render_frame(perception_scene(902 + k, 150.0), CONFIG.camera, seed=k).frame
              for k in range(2)]  # fmt: skip
    alone = [perception.process(f, 150.0) for f in frames]
    together = await asyncio.gather(
        *(asyncio.to_thread(perception.process, f, 150.0) for f in frames * 3)
    )
    for i, res in enumerate(together):
        ref = alone[i % 2]
        assert [d.bbox_px for d in res.detections] == [d.bbox_px for d in ref.detections]
        assert [d.blocks for d in res.detections] == [d.blocks for d in ref.detections]


def test_detections_carry_obstacle_blocks_and_arm_frame_positions():
    r = render_frame(perception_scene(903, 250.0), CONFIG.camera, seed=2)
    result = Perception(CONFIG.vision, CONFIG.camera, CONFIG.planning).process(r.frame, 250.0)
    assert set(result.timings_ms) >= {"hsv", "threshold", "localise", "blocks", "total"}
    with_depth = [d for d in result.detections if d.depth_ok]
    assert with_depth
    for d in with_depth:
        assert d.blocks is not None and d.blocks.threshold == CONFIG.planning.point_threshold
        assert 200 < d.xyz_mm.y < 400  # hanging in the berry plane (arm frame y)
        assert CONFIG.vision.min_berry_diameter_mm <= d.diameter_mm <= 70
    # Clusters have neighbours: some target sees an occupied block.
    assert any(d.blocks.top_occupied or d.blocks.bottom_occupied for d in with_depth)
