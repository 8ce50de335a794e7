"""The per-frame perception pipeline: frame (+ sunlight reading) -> ripe berries in the arm frame
with their obstacle blocks.

``Perception`` holds only frozen configuration, so one instance may serve several threads at once
(``asyncio.to_thread(perception.process, frame, sunlight)``); nothing is cached between calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from harvestbot.config.models import CameraConfig, PlanningConfig, VisionConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.types import Detection, RgbdFrame
from harvestbot.vision.blocks import obstacle_blocks_many, ray_stack
from harvestbot.vision.light import HsvWindow, ThresholdMode, estimate_light, threshold_window
from harvestbot.vision.localise import (
    Localised,
    arm_rows,
    depth_stats,
    flat_and_flush,
    localise,
    surroundings_depth,
)
from harvestbot.vision.refiner import Refiner, default_refiner
from harvestbot.vision.segment import Blob, Rejected, SegmentationMode, segment


@dataclass(frozen=True, slots=True, eq=False)
class PerceptionResult:
    """Everything one frame produced.

    ``detections`` are ripe berries (``xyz_mm``/``diameter_mm`` in the arm frame when depth was
    usable); ``rejected`` are blobs that were not, with the reason; ``window`` is the HSV threshold
    window used and ``light`` the sunlight level it was built for (``light_source`` says whether
    that came from the gripper's reading, the image itself, or the fixed setting);
    ``timings_ms`` has one entry per stage and ``total``.
    """

    frame_id: int
    timestamp_s: float
    detections: list[Detection]
    rejected: list[Rejected]
    window: HsvWindow
    light: float
    light_source: str
    timings_ms: dict[str, float] = field(default_factory=dict)
    #: Photographs: each detection's blob features (None with depth), in order.
    features: list[tuple[float, ...] | None] = field(default_factory=list)


class Perception:
    """Ripe-berry detection and localisation for one camera.

    ``segmentation`` and ``threshold_mode`` override the config: ``segmentation="paper"`` with
    ``threshold_mode="adaptive"`` is the paper's system; ``"improved"`` adds hole filling,
    splitting of touching berries, shape rejection and a one-sided S/V window. ``min_ripeness``
    overrides ``vision.min_red_fraction``: the smallest red share of a berry reported.
    ``refiner`` judges blobs of frames without depth and gives the whole berry's box (default:
    the committed weights; None: no judgement, every candidate kept with its colour box, as
    ``train berries`` needs).
    """

    def __init__(
        self,
        vision: VisionConfig,
        camera: CameraConfig,
        planning: PlanningConfig,
        *,
        segmentation: SegmentationMode | None = None,
        threshold_mode: ThresholdMode | None = None,
        min_ripeness: float | None = None,
        refiner: Refiner | Literal["default"] | None = "default",
    ) -> None:
        self.vision = vision
        self.camera = camera
        self.planning = planning
        self.segmentation: SegmentationMode = segmentation or vision.segmentation
        self.threshold_mode: ThresholdMode = threshold_mode or vision.threshold_mode
        #: Smallest red fraction of a berry reported (``detect --min-ripeness``).
        self.min_ripeness = vision.min_red_fraction if min_ripeness is None else min_ripeness
        #: Judges blobs in frames without depth (photographs); None keeps every candidate.
        self.refiner = default_refiner() if refiner == "default" else refiner
        self.arm_from_camera = camera.extrinsic.arm_from_camera()
        self.camera_from_arm = self.arm_from_camera.inverse()
        self.arm_rows = arm_rows(self.arm_from_camera)
        # Read-only viewing rays for the configured image size (shared safely by threads).
        self.rays_intrinsics = camera.intrinsics()
        self.ray_stack = ray_stack(self.rays_intrinsics, self.arm_from_camera)

    def window(self, sunlight: float) -> HsvWindow:
        """The threshold window this pipeline uses at a sunlight reading."""
        return threshold_window(
            self.vision,
            sunlight,
            mode=self.threshold_mode,
            open_upper=self.segmentation == "improved",
        )

    def process(self, frame: RgbdFrame, sunlight: float | None) -> PerceptionResult:
        """Detect and localise ripe berries in one frame.

        ``sunlight`` is the gripper's IR reading taken for this frame; None estimates the light
        level from the image (plain photographs). Depth may be all zeros (no depth camera): then
        detections carry no 3D position and ``depth_ok`` is False.
        """
        f = 1000.0 / cv2.getTickFrequency()
        t0 = cv2.getTickCount()
        color = frame.color_bgr
        if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
            raise ConfigurationError(
                f"expected an HxWx3 uint8 BGR image, got shape {color.shape} {color.dtype}",
                key=f"frame {frame.frame_id}",
            )
        # RGB2HSV on BGR data mirrors the hue (red -> 120): one inRange pass, no wrap-around.
        hsv: npt.NDArray[np.uint8] = np.asarray(cv2.cvtColor(color, cv2.COLOR_RGB2HSV))
        t1 = cv2.getTickCount()
        if sunlight is None:
            light, source = estimate_light(hsv, self.vision, mirrored=True), "image"
        else:
            light, source = float(sunlight), "ir"
        if self.threshold_mode == "fixed":
            source = "fixed"
        window = self.window(light)
        intr = frame.intrinsics
        depth = frame.depth_mm
        # A sparse look (every 16th row: contiguous memory, cheap) is enough to tell a depth image
        # from an all-zero placeholder.
        has_depth = depth.shape == color.shape[:2] and (
            cv2.countNonZero(depth[::16]) > 0 or bool(depth.any())
        )
        t2 = cv2.getTickCount()
        seg = segment(
            hsv,
            window,
            mode=self.segmentation,
            morph_kernel_px=self.vision.morph_kernel_px,
            min_red_fraction=self.min_ripeness,
            depth_mm=frame.depth_mm if has_depth else None,
            refiner=self.refiner,
        )
        cam = self.camera
        rays = self.ray_stack if intr == self.rays_intrinsics else None
        detections: list[Detection | None] = []
        features: list[tuple[float, ...] | None] = []
        located: list[tuple[int, Localised, Blob]] = []  # (slot in detections, 3D, blob)
        rejected = list(seg.rejected)
        ta = cv2.getTickCount()
        # Depth statistics of every blob in one vectorised pass.
        surfaces: list[float | None] = [None] * len(seg.blobs)
        spreads: list[float] = [math.inf] * len(seg.blobs)
        if has_depth:
            surfaces, spreads = depth_stats(seg.blobs, depth, cam.depth_min_mm, cam.depth_max_mm)
        v = self.vision
        for blob, surface, spread in zip(seg.blobs, surfaces, spreads, strict=True):
            if surface is None:
                around = surroundings_depth(blob, depth) if has_depth else None
                if around is not None and around > v.max_range_mm:
                    rejected.append(Rejected(blob.bbox_px, "out of reach (no depth, far behind)"))
                    continue
                detections.append(
                    Detection(
                        bbox_px=blob.bbox_px,
                        centroid_px=blob.center_px,
                        diameter_px=blob.diameter_px,
                        score=blob.score,
                        ripeness=blob.ripeness,
                        mask=blob.mask,
                    )
                )
                features.append(blob.features)
                continue
            if self.segmentation == "improved" and flat_and_flush(blob, depth, surface, spread):
                rejected.append(Rejected(blob.bbox_px, "flat and flush with a surface (paint)"))
                continue
            loc = localise(blob, surface, intr, self.arm_from_camera, rows=self.arm_rows)
            if loc.center_camera_mm.z > v.max_range_mm:
                rejected.append(Rejected(blob.bbox_px, "out of reach (too far from the camera)"))
                continue
            if not v.min_berry_diameter_mm <= loc.diameter_mm <= v.max_berry_diameter_mm:
                rejected.append(
                    Rejected(blob.bbox_px, f"{loc.diameter_mm:.0f} mm cannot be a berry")
                )
                continue
            located.append((len(detections), loc, blob))
            detections.append(None)
            features.append(blob.features)
        tb = cv2.getTickCount()
        localise_ticks = tb - ta
        # One vectorised pass over the cloud around every target of the frame.
        all_blocks = obstacle_blocks_many(
            [(loc, blob) for _, loc, blob in located],
            depth,
            intr,
            self.arm_from_camera,
            self.camera_from_arm,
            threshold=self.planning.point_threshold,
            table_screen_mm=self.vision.table_screen_mm,
            depth_min_mm=cam.depth_min_mm,
            depth_max_mm=cam.depth_max_mm,
            rays=rays,
        )
        for (slot, loc, blob), blocks in zip(located, all_blocks, strict=True):
            # Positional (cheaper than keywords, once per berry): bbox_px, centroid_px,
            # diameter_px, score, ripeness, mask, xyz_mm, diameter_mm, depth_ok, blocks.
            detections[slot] = Detection(
                blob.bbox_px,
                blob.center_px,
                blob.diameter_px,
                blob.score,
                blob.ripeness,
                blob.mask,
                loc.center_arm_mm,
                loc.diameter_mm,
                True,
                blocks,
            )
        block_ticks = cv2.getTickCount() - tb
        t4 = cv2.getTickCount()
        timings = {
            "hsv": (t1 - t0) * f,
            "window": (t2 - t1) * f,
            **seg.timings_ms,
            "localise": localise_ticks * f,
            "blocks": block_ticks * f,
            "total": (t4 - t0) * f,
        }
        return PerceptionResult(
            frame_id=frame.frame_id,
            timestamp_s=frame.timestamp_s,
            detections=[d for d in detections if d is not None],
            rejected=rejected,
            window=window,
            light=light,
            light_source=source,
            timings_ms=timings,
            features=features,
        )
