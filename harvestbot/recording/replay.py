"""Today's perception on recorded frames, compared with what was detected when they were taken.

Each recorded detection is paired with the nearest new one (3D distance in the arm frame when
both are localised, else the image centroid) within ``PAIR_MM`` / ``PAIR_PX``: a pair is
*matched*, or *moved* when the positions differ by more than ``MOVED_MM``; a recorded detection
left without a partner is *lost*, a new one *new*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from harvestbot.core.types import Detection
from harvestbot.recording.reader import RecordedFrame
from harvestbot.recording.tap import detection_json

#: Positions further apart than this are two berries, not one that moved (mm; about a radius).
PAIR_MM = 20.0
#: The same for detections without depth, in pixels of the image.
PAIR_PX = 15.0
#: A paired detection further than this from its recorded position has moved (mm).
MOVED_MM = 5.0


@dataclass
class FrameChange:
    """What changed in one frame."""

    frame_id: int
    time_s: float
    area_id: int | None
    recorded: list[dict[str, Any]]
    today: list[dict[str, Any]]
    matched: int = 0
    moved: list[tuple[int, int, float]] = field(default_factory=list)  # (old, new, mm)
    lost: list[int] = field(default_factory=list)  # indices into recorded
    new: list[int] = field(default_factory=list)  # indices into today

    @property
    def changed(self) -> bool:
        """Anything but matches."""
        return bool(self.moved or self.lost or self.new)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "frame_id": self.frame_id,
            "time_s": self.time_s,
            "area_id": self.area_id,
            "matched": self.matched,
            "moved": [
                {"recorded": self.recorded[a], "today": self.today[b], "distance_mm": round(d, 2)}
                for a, b, d in self.moved
            ],
            "lost": [self.recorded[i] for i in self.lost],
            "new": [self.today[i] for i in self.new],
        }


def _distance(a: dict[str, Any], b: dict[str, Any]) -> tuple[float, float]:
    """(distance, pairing radius) in mm when both are localised, else in pixels."""
    if a["xyz_mm"] is not None and b["xyz_mm"] is not None:
        return math.dist(a["xyz_mm"], b["xyz_mm"]), PAIR_MM
    return math.dist(a["centroid_px"], b["centroid_px"]), PAIR_PX


def compare(recorded: RecordedFrame, detections: list[Detection]) -> FrameChange:
    """Pair one frame's recorded detections with today's (closest pairs first)."""
    old = list(recorded.perception["detections"])
    new = [detection_json(d) for d in detections]
    change = FrameChange(
        recorded.frame.frame_id,
        recorded.frame.timestamp_s,
        recorded.perception.get("area_id"),
        old,
        new,
    )
    candidates = []
    for i, a in enumerate(old):
        for j, b in enumerate(new):
            d, radius = _distance(a, b)
            if d <= radius:
                candidates.append((d, i, j))
    used_old: set[int] = set()
    used_new: set[int] = set()
    for _d, i, j in sorted(candidates):
        if i in used_old or j in used_new:
            continue
        used_old.add(i)
        used_new.add(j)
        moved = moved_mm(old[i], new[j])
        if moved is not None and moved > MOVED_MM:
            change.moved.append((i, j, moved))
        else:
            change.matched += 1
    change.lost = [i for i in range(len(old)) if i not in used_old]
    change.new = [j for j in range(len(new)) if j not in used_new]
    return change


def moved_mm(a: dict[str, Any], b: dict[str, Any]) -> float | None:
    """How far a localised detection moved (mm); None when either has no 3D position."""
    if a["xyz_mm"] is None or b["xyz_mm"] is None:
        return None
    return math.dist(a["xyz_mm"], b["xyz_mm"])


def totals(changes: list[FrameChange]) -> dict[str, int]:
    """Counts over all frames."""
    return {
        "frames": len(changes),
        "changed_frames": sum(1 for c in changes if c.changed),
        "recorded_detections": sum(len(c.recorded) for c in changes),
        "today_detections": sum(len(c.today) for c in changes),
        "matched": sum(c.matched for c in changes),
        "moved": sum(len(c.moved) for c in changes),
        "lost": sum(len(c.lost) for c in changes),
        "new": sum(len(c.new) for c in changes),
    }
