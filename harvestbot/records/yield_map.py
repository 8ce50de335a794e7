"""The grower's view of harvest records: per row and per metre of row, the berries picked, the
ripe berries seen but left (and why), the unripe berries swallowed and the punnets filled.

Positions come from the records: an attempt's perceived x in the arm frame plus its image area's
base offset is its place along the row (docs/conventions.md: ``x_row = x_arm + offset``). With
the world's truth (a simulated run: ``RipeBerry`` for every ripe berry of the tunnel, joined to
the attempts by ``berry_id``) every ripe berry is listed, picked or left, at its true place;
without it (the real robot) the targets the camera saw stand for the berries, and the detections
an area counted but never attempted are listed at the area's centre.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol


class Rows(Protocol):
    """What the yield reads records through: ``HarvestStore`` or a read-only connection."""

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[Any]: ...


PICKED = "picked"
LEFT = "left"
#: Why a ripe berry was left (the ``reason`` of a left berry).
UNREACHABLE = "unreachable"
FAILED_TWICE = "failed twice"
FAILED_ONCE = "failed once"  # the run ended before its second attempt
INTERRUPTED = "interrupted"  # a stop or a fault broke off its last attempt
NOT_ATTEMPTED = "not attempted"  # in a visited image area, never attempted
NOT_VISITED = "not visited"  # the run ended before its image area (truth only)
REASONS = (UNREACHABLE, FAILED_TWICE, FAILED_ONCE, INTERRUPTED, NOT_ATTEMPTED, NOT_VISITED)
#: The unripe berry went into the punnet with the target: the target counts as picked.
SWALLOWED = "unripe_swallowed_with_target"
#: Width of an image area along the row (mm): the arm frame's x stroke, the camera's view.
AREA_WIDTH_MM = 1200.0


@dataclass(frozen=True, slots=True)
class RipeBerry:
    """A ripe berry of the simulated world: its id (``berry_id`` in the records), row and place
    along the row (metres, row frame) and height (mm)."""

    berry_id: str
    row: str
    x_m: float
    z_mm: float = 0.0


@dataclass(frozen=True, slots=True)
class YieldBerry:
    """One ripe berry (or, without truth, one perceived target) and what became of it."""

    row: str
    x_m: float
    status: str  # picked / left
    reason: str | None  # why it was left (REASONS)
    berry_id: str | None = None
    attempts: int = 0
    z_mm: float | None = None


@dataclass
class YieldMap:
    """Everything ``records yield`` shows, for one or more runs."""

    runs: list[int]
    berries: list[YieldBerry] = field(default_factory=list)
    swallowed: list[tuple[str, float]] = field(default_factory=list)  # (row, x_m) per attempt
    punnets: list[tuple[str, float]] = field(default_factory=list)  # (row, x_m) when filled
    row_lengths_m: dict[str, float] = field(default_factory=dict)
    with_truth: bool = False
    unmatched_attempts: int = 0  # attempts at no ripe berry of the truth (truth only)

    def bins(self) -> list[dict[str, Any]]:
        """One entry per row and metre: picked, left by reason, swallowed, punnets."""
        cells: dict[tuple[str, int], Counter[str]] = defaultdict(Counter)
        for row, length in self.row_lengths_m.items():
            for m in range(max(1, math.ceil(length))):
                cells.setdefault((row, m), Counter())  # every metre is listed, even empty
        for b in self.berries:
            c = cells[(b.row, _metre(b.x_m))]
            c[b.status] += 1
            if b.reason:
                c[b.reason] += 1
        for row, x in self.swallowed:
            cells[(row, _metre(x))]["unripe swallowed"] += 1
        for row, x in self.punnets:
            cells[(row, _metre(x))]["punnets"] += 1
        out = []
        for (row, m), c in sorted(cells.items()):
            out.append(
                {
                    "row": row,
                    "metre": m,
                    "from_m": float(m),
                    "to_m": float(m + 1),
                    "picked": c[PICKED],
                    "left": c[LEFT],
                    **{r: c[r] for r in REASONS},
                    "unripe swallowed": c["unripe swallowed"],
                    "punnets": c["punnets"],
                }
            )
        return out

    def totals(self) -> dict[str, Any]:
        """Whole-run figures."""
        reasons = Counter(b.reason for b in self.berries if b.status == LEFT)
        rows: dict[str, Counter[str]] = defaultdict(Counter)
        for b in self.berries:
            rows[b.row][b.status] += 1
        return {
            "runs": self.runs,
            "with_truth": self.with_truth,
            "picked": sum(1 for b in self.berries if b.status == PICKED),
            "left": sum(1 for b in self.berries if b.status == LEFT),
            "left_by_reason": {r: reasons[r] for r in REASONS if reasons[r]},
            "unripe_swallowed": len(self.swallowed),
            "punnets_filled": len(self.punnets),
            "unmatched_attempts": self.unmatched_attempts,
            "rows": {r: {"picked": c[PICKED], "left": c[LEFT]} for r, c in sorted(rows.items())},
        }


def _metre(x_m: float) -> int:
    return max(0, math.floor(x_m))


def select_runs(store: Rows, which: str) -> list[int]:
    """Run ids for ``--run N|last|all`` (``all``: every run, oldest first)."""
    ids = [int(r["run_id"]) for r in store.query("SELECT run_id FROM runs ORDER BY run_id")]
    if not ids:
        raise ValueError("the database holds no run")
    if which == "all":
        return ids
    if which == "last":
        chosen = ids[-1]
    else:
        try:
            chosen = int(which)
        except ValueError:
            raise ValueError(f"--run expects a run id, 'last' or 'all', got {which!r}") from None
        if chosen not in ids:
            raise ValueError(f"no run {chosen}: the database holds runs {_ranges(ids)}")
    return [chosen]


def _ranges(ids: list[int]) -> str:
    return ", ".join(str(i) for i in ids) if len(ids) <= 12 else f"{ids[0]}-{ids[-1]}"


def build_yield(store: Rows, runs: list[int], truth: Iterable[RipeBerry] | None = None) -> YieldMap:
    """The yield map of ``runs`` (see the module docstring)."""
    marks = ",".join("?" * len(runs))
    areas = {
        int(a["area_id"]): a
        for a in store.query(
            f"SELECT area_id, run_id, row_name, offset_mm, started_s, ended_s, detections, status "
            f"FROM image_areas WHERE run_id IN ({marks}) ORDER BY area_id",
            tuple(runs),
        )
    }
    attempts = store.query(
        f"SELECT area_id, target_key, berry_id, attempt, outcome, failure_cause, x_mm, z_mm, "
        f"detail FROM pick_attempts WHERE run_id IN ({marks}) ORDER BY attempt_id",
        tuple(runs),
    )
    ymap = YieldMap(runs)
    targets: dict[tuple[int, str], list[Any]] = defaultdict(list)
    for a in attempts:
        targets[(int(a["area_id"]), str(a["target_key"]))].append(a)
        if a["failure_cause"] == SWALLOWED:
            area = areas[int(a["area_id"])]
            ymap.swallowed.append((str(area["row_name"]), _row_x_m(area, a["x_mm"])))
    for area in areas.values():
        row = str(area["row_name"])
        end_m = (float(area["offset_mm"] or 0.0) + AREA_WIDTH_MM) / 1000.0
        ymap.row_lengths_m[row] = max(ymap.row_lengths_m.get(row, 0.0), end_m)
    ymap.punnets = _punnets(store, runs, list(areas.values()))
    if truth is None:
        _from_targets(ymap, areas, targets)
    else:
        _from_truth(ymap, areas, targets, list(truth))
    return ymap


def _row_x_m(area: Any, x_mm: float | None) -> float:
    offset = float(area["offset_mm"] or 0.0)
    return (offset + (AREA_WIDTH_MM / 2 if x_mm is None else float(x_mm))) / 1000.0


def _fate(attempts: list[Any]) -> tuple[str, str | None]:
    """Picked, or left with the reason, from one target's attempts (in order)."""
    if any(a["outcome"] == "picked" or a["failure_cause"] == SWALLOWED for a in attempts):
        return PICKED, None
    if all(a["outcome"] == "skipped" for a in attempts):
        return LEFT, UNREACHABLE
    failed = [a for a in attempts if a["outcome"] == "failed"]
    if len(failed) >= 2 or any(int(a["attempt"]) == 2 for a in failed):
        return LEFT, FAILED_TWICE
    if attempts[-1]["outcome"] == "interrupted":
        return LEFT, INTERRUPTED
    return LEFT, FAILED_ONCE


def _from_targets(
    ymap: YieldMap, areas: dict[int, Any], targets: dict[tuple[int, str], list[Any]]
) -> None:
    per_area: Counter[int] = Counter()
    for (area_id, _key), attempts in targets.items():
        area = areas[area_id]
        status, reason = _fate(attempts)
        first = attempts[0]
        ymap.berries.append(
            YieldBerry(
                str(area["row_name"]),
                _row_x_m(area, first["x_mm"]),
                status,
                reason,
                first["berry_id"],
                len(attempts),
                first["z_mm"],
            )
        )
        per_area[area_id] += 1
    for area_id, area in areas.items():
        unattempted = int(area["detections"] or 0) - per_area[area_id]
        for _ in range(max(0, unattempted)):
            ymap.berries.append(
                YieldBerry(str(area["row_name"]), _row_x_m(area, None), LEFT, NOT_ATTEMPTED)
            )


def _from_truth(
    ymap: YieldMap,
    areas: dict[int, Any],
    targets: dict[tuple[int, str], list[Any]],
    truth: list[RipeBerry],
) -> None:
    ymap.with_truth = True
    by_berry: dict[str, list[Any]] = defaultdict(list)
    ripe = {b.berry_id for b in truth}
    for attempts in targets.values():
        for a in attempts:
            if a["berry_id"] in ripe:
                by_berry[str(a["berry_id"])].append(a)
            else:
                ymap.unmatched_attempts += 1
    visited: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for area in areas.values():
        start = float(area["offset_mm"] or 0.0) / 1000.0
        visited[str(area["row_name"])].append((start, start + AREA_WIDTH_MM / 1000.0))
    # Ripe berries a cut took along with its own (``detail.swallowed``) went into the punnet.
    taken = {
        str(bid)
        for attempts in targets.values()
        for a in attempts
        for bid in json.loads(a["detail"] or "{}").get("swallowed", ())
    }
    for b in truth:
        attempts = by_berry.get(b.berry_id, [])
        if b.berry_id in taken:
            status, reason = PICKED, None
        elif attempts:
            status, reason = _fate(attempts)
        elif any(lo <= b.x_m <= hi for lo, hi in visited.get(b.row, [])):
            status, reason = LEFT, NOT_ATTEMPTED
        else:
            status, reason = LEFT, NOT_VISITED
        ymap.berries.append(
            YieldBerry(b.row, b.x_m, status, reason, b.berry_id, len(attempts), b.z_mm)
        )
        ymap.row_lengths_m[b.row] = max(ymap.row_lengths_m.get(b.row, 0.0), b.x_m)


def _punnets(store: Rows, runs: list[int], areas: list[Any]) -> list[tuple[str, float]]:
    """Each filled punnet (released, or full), placed where the base stood when it was filled:
    the image area being harvested then (or the last one before)."""
    marks = ",".join("?" * len(runs))
    rows = store.query(
        f"SELECT run_id, released_s, attached_s, status FROM punnets WHERE run_id IN ({marks}) "
        f"AND berries > 0 AND status IN ('full', 'released') ORDER BY punnet_id",
        tuple(runs),
    )
    out = []
    for p in rows:
        t = float(p["released_s"] if p["released_s"] is not None else p["attached_s"])
        mine = [a for a in areas if a["run_id"] == p["run_id"] and float(a["started_s"]) <= t]
        if mine:
            area = mine[-1]
            out.append((str(area["row_name"]), _row_x_m(area, None)))
    return out
