"""Scoring detections against annotated boxes: greedy one-to-one matching by IoU, precision,
recall and F1.

Boxes are ``(x0, y0, x1, y1)`` in pixels with exclusive upper bounds (the detector's
``bbox_px``); annotation readers convert to that.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Box = tuple[float, float, float, float]


def iou_matrix(a: Sequence[Box], b: Sequence[Box]) -> npt.NDArray[np.float64]:
    """Intersection over union of every box of ``a`` with every box of ``b`` (len(a) x len(b))."""
    if not a or not b:
        return np.zeros((len(a), len(b)))
    pa, pb = np.asarray(a, float)[:, None, :], np.asarray(b, float)[None, :, :]
    iw = np.clip(np.minimum(pa[..., 2], pb[..., 2]) - np.maximum(pa[..., 0], pb[..., 0]), 0, None)
    ih = np.clip(np.minimum(pa[..., 3], pb[..., 3]) - np.maximum(pa[..., 1], pb[..., 1]), 0, None)
    inter = iw * ih
    area_a = (pa[..., 2] - pa[..., 0]) * (pa[..., 3] - pa[..., 1])
    area_b = (pb[..., 2] - pb[..., 0]) * (pb[..., 3] - pb[..., 1])
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


@dataclass(frozen=True, slots=True)
class Matching:
    """One image's matching at one IoU threshold: which detections and truths were paired."""

    pairs: list[tuple[int, int]]  # (detection index, truth index)
    false_positives: list[int]
    missed: list[int]


def match(detections: Sequence[Box], truths: Sequence[Box], min_iou: float) -> Matching:
    """Greedy matching, highest IoU first, each box used once (the usual detection scoring)."""
    iou = iou_matrix(detections, truths)
    pairs: list[tuple[int, int]] = []
    if iou.size:
        order = np.argsort(-iou, axis=None, kind="stable")
        used_d: set[int] = set()
        used_t: set[int] = set()
        for flat in order.tolist():
            d, t = divmod(flat, iou.shape[1])
            if iou[d, t] < min_iou:
                break
            if d in used_d or t in used_t:
                continue
            used_d.add(d)
            used_t.add(t)
            pairs.append((d, t))
    dd = {d for d, _ in pairs}
    tt = {t for _, t in pairs}
    return Matching(
        pairs,
        [i for i in range(len(detections)) if i not in dd],
        [i for i in range(len(truths)) if i not in tt],
    )


@dataclass(slots=True)
class Tally:
    """Running counts over images at one IoU threshold."""

    true_positives: int = 0
    false_positives: int = 0
    missed: int = 0

    def add(self, m: Matching) -> None:
        """Count one image's matching."""
        self.true_positives += len(m.pairs)
        self.false_positives += len(m.false_positives)
        self.missed += len(m.missed)

    def as_dict(self) -> dict[str, float | int]:
        """Precision, recall, F1 (0 when undefined) and the counts."""
        tp, fp, fn = self.true_positives, self.false_positives, self.missed
        p = tp / (tp + fp) if tp + fp else 0.0
        r = tp / (tp + fn) if tp + fn else 0.0
        f1 = 2 * p * r / (p + r) if p + r else 0.0
        return {
            "precision": round(p, 4),
            "recall": round(r, 4),
            "f1": round(f1, 4),
            "true_positives": tp,
            "false_positives": fp,
            "missed": fn,
        }
