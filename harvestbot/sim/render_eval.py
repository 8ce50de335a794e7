"""Accuracy of the perception pipeline on rendered frames, against the renderer's ground truth.

Test scenes put several growth-type clusters (scenegen's ``place_cluster``) side by side in one
1200 mm image area, so one frame holds 6-12 ripe berries among unripe ones, with extra leaves
hanging in front of some clusters. Sunlight is set per frame.

Matching: a detection belongs to the berry whose flesh covers most of its mask (at least
``MATCH_SHARE`` of it). Positives are ripe berries with at least half their flesh visible.
A detection on a ripe berry that is less than half visible is neither right nor wrong; a detection
on an unripe berry, on nothing, or a second detection on the same berry is a false positive.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from harvestbot.config.models import RobotConfig
from harvestbot.core.types import RIPE_THRESHOLD, Detection, GrowthType
from harvestbot.sim.render import RenderedFrame, render_frame
from harvestbot.sim.scene import LeafSpec, PlantSpec, Scene, TableSpec
from harvestbot.sim.scenegen import _PlantBuilder, place_cluster
from harvestbot.vision.light import ThresholdMode
from harvestbot.vision.pipeline import Perception
from harvestbot.vision.segment import SegmentationMode

#: A detection matches a berry whose flesh fills at least this share of the detection's mask.
MATCH_SHARE = 0.3
#: Cluster types in the test scenes and their weights (more pairs than a real row, to test splits).
TEST_TYPE_MIX: dict[GrowthType, float] = {
    GrowthType.A: 0.3,
    GrowthType.B: 0.3,
    GrowthType.C: 0.2,
    GrowthType.D: 0.12,
    GrowthType.E: 0.08,
}
#: Probability that a cluster gets a leaf hanging in front of it (towards the camera).
FRONT_LEAF_PROBABILITY = 0.3


def perception_scene(seed: int, sunlight: float, *, clusters: int = 7) -> Scene:
    """A 1200 mm image area with ``clusters`` growth-type clusters side by side."""
    rng = np.random.default_rng([seed, 0x7E57])
    table = TableSpec()
    kinds = list(TEST_TYPE_MIX)
    weights = np.array([TEST_TYPE_MIX[k] for k in kinds])
    xs = np.linspace(110.0, 1090.0, clusters) + rng.uniform(-12, 12, clusters)
    plants: list[PlantSpec] = []
    for i, x in enumerate(xs, start=1):
        builder = _PlantBuilder(rng, table, f"p{i}", float(x))
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        targets = place_cluster(builder, kind, float(x))
        if rng.random() < FRONT_LEAF_PROBABILITY:
            t = targets[0]
            builder.leaves.append(
                LeafSpec(
                    id=f"p{i}-front",
                    center_mm=(
                        t.center_mm[0] + float(rng.uniform(-35, 35)),
                        t.center_mm[1] - float(rng.uniform(30, 60)),
                        t.center_mm[2] + float(rng.uniform(-25, 25)),
                    ),
                    size_mm=(float(rng.uniform(40, 70)), float(rng.uniform(50, 90))),
                    yaw_deg=float(rng.uniform(-30, 30)),
                    pitch_deg=float(rng.uniform(60, 88)),
                )
            )
        builder.add_leaf(
            (float(x) + float(rng.normal(0, 40)), table.front_y_mm - 20, table.top_z_mm - 20),
            float(rng.uniform(50, 90)),
            float(rng.uniform(70, 120)),
        )
        plants.append(builder.build())
    return Scene(
        name=f"perception-test-{seed}",
        seed=seed,
        sunlight=float(sunlight),
        table=table,
        plants=tuple(plants),
    )


@dataclass
class Tally:
    """Counts and errors accumulated over frames."""

    positives: int = 0
    true_positives: int = 0
    detections: int = 0
    false_positives: int = 0
    errors_mm: list[float] = field(default_factory=list)
    pairs: int = 0
    pairs_split: int = 0

    @property
    def recall(self) -> float:
        """Found positives over all positives."""
        return self.true_positives / self.positives if self.positives else 1.0

    @property
    def precision(self) -> float:
        """Right detections over all judged detections."""
        judged = self.true_positives + self.false_positives
        return self.true_positives / judged if judged else 1.0

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready figures."""
        return {
            "positives": self.positives,
            "true_positives": self.true_positives,
            "false_positives": self.false_positives,
            "recall": round(self.recall, 4),
            "precision": round(self.precision, 4),
            # Compared with the F1 on photographs (bench perception --photos): the sim-real gap.
            "f1": round(
                2 * self.recall * self.precision / max(1e-9, self.recall + self.precision), 4
            ),
            "median_error_mm": (
                round(statistics.median(self.errors_mm), 2) if self.errors_mm else None
            ),
            "p90_error_mm": (
                round(float(np.percentile(self.errors_mm, 90)), 2) if self.errors_mm else None
            ),
            "pairs": self.pairs,
            "pairs_split": self.pairs_split,
            "split_rate": round(self.pairs_split / self.pairs, 4) if self.pairs else None,
        }


def match(rendered: RenderedFrame, detections: Iterable[Detection]) -> dict[int, str | None]:
    """Berry id matched by each detection (by index), None when it covers no berry."""
    truth = rendered.truth
    out: dict[int, str | None] = {}
    for k, det in enumerate(detections):
        x0, y0, x1, y1 = det.bbox_px
        ids = truth.id_image[y0:y1, x0:x1]
        mask = det.mask if det.mask is not None else np.ones(ids.shape, bool)
        covered = ids[mask & (ids >= 0)]
        if covered.size == 0:
            out[k] = None
            continue
        counts = np.bincount(covered)
        best = int(np.argmax(counts))
        out[k] = truth.berry_ids[best] if counts[best] >= MATCH_SHARE * mask.sum() else None
    return out


def score_frame(rendered: RenderedFrame, detections: list[Detection], tally: Tally) -> None:
    """Add one frame's outcome to ``tally``."""
    truth = rendered.truth
    positives = set(truth.ripe_visible(0.5, RIPE_THRESHOLD))
    matched = match(rendered, detections)
    seen: set[str] = set()
    tally.positives += len(positives)
    tally.detections += len(detections)
    for k, berry in matched.items():
        if berry is None or truth.ripeness[berry] < RIPE_THRESHOLD or berry in seen:
            tally.false_positives += 1
            continue
        seen.add(berry)
        if berry not in positives:
            continue  # a ripe berry less than half visible: neither right nor wrong
        tally.true_positives += 1
        det = detections[k]
        if det.xyz_mm is not None:
            tally.errors_mm.append(det.xyz_mm.distance_to(truth.centers_arm_mm[berry]))
    # Touching ripe pairs (types B and D): both targets of one plant visible -> both found?
    by_plant: dict[str, list[str]] = {}
    for b in positives:
        by_plant.setdefault(b.rsplit("-b", 1)[0], []).append(b)
    for plant, members in by_plant.items():
        pair = [b for b in members if b in (f"{plant}-b1", f"{plant}-b2")]
        if len(pair) == 2 and _touching(rendered, pair[0], pair[1]):
            tally.pairs += 1
            tally.pairs_split += int(all(b in seen for b in pair))


def detection_labels(rendered: RenderedFrame, detections: list[Detection]) -> list[bool | None]:
    """Per detection, as :func:`score_frame` judges it: True (a ripe visible berry, first time),
    False (a false positive), None (a ripe berry less than half visible: neither)."""
    truth = rendered.truth
    positives = set(truth.ripe_visible(0.5, RIPE_THRESHOLD))
    seen: set[str] = set()
    out: list[bool | None] = [False] * len(detections)
    for k, berry in match(rendered, detections).items():
        if berry is None or truth.ripeness[berry] < RIPE_THRESHOLD or berry in seen:
            continue
        seen.add(berry)
        out[k] = True if berry in positives else None
    return out


def _touching(rendered: RenderedFrame, a: str, b: str) -> bool:
    ca, cb = rendered.truth.centers_arm_mm[a], rendered.truth.centers_arm_mm[b]
    reach = (rendered.truth.diameters_mm[a] + rendered.truth.diameters_mm[b]) / 2
    return ca.distance_to(cb) <= 1.6 * reach


def evaluate(
    config: RobotConfig,
    seeds: Iterable[int],
    sunlights: Iterable[float],
    *,
    segmentation: SegmentationMode = "improved",
    threshold_mode: ThresholdMode = "adaptive",
) -> dict[str, object]:
    """Recall, precision, 3D error and split rate per sunlight level and overall."""
    perception = Perception(
        config.vision,
        config.camera,
        config.planning,
        segmentation=segmentation,
        threshold_mode=threshold_mode,
    )
    overall = Tally()
    per_light: dict[str, dict[str, float | int | None]] = {}
    seed_list = list(seeds)
    for light in sunlights:
        tally = Tally()
        for seed in seed_list:
            rendered = render_frame(perception_scene(seed, light), config.camera, seed=seed)
            result = perception.process(rendered.frame, light)
            score_frame(rendered, result.detections, tally)
            score_frame(rendered, result.detections, overall)
        per_light[f"{light:g}"] = tally.as_dict()
    return {
        "segmentation": segmentation,
        "threshold_mode": threshold_mode,
        "frames": len(seed_list) * len(per_light),
        "overall": overall.as_dict(),
        "per_light": per_light,
        "min_recall": min(
            (float(v["recall"]) for v in per_light.values() if v["recall"] is not None),
            default=math.nan,
        ),
    }
