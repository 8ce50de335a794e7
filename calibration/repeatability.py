"""ISO 9283 position repeatability (RP) from repeated approaches to one point (paper 11.1).

For N attained positions p_j of one commanded pose: barycentre p = mean(p_j), distances
l_j = |p_j - p|, RP = mean(l) + 3 S_l with S_l = sqrt(sum (l_j - mean(l))^2 / (N - 1)).
Per axis the same with one coordinate (the paper's dial-indicator test); overall with all three
when the log has x, y and z per trial.

Logs are CSV with a header, one of
    trial,axis,reading_mm        one axis reading per row (several axes may share a file)
    trial,x,y,z                  one attained position per row
and optionally a ``homing`` column (yes/no, true/false, 1/0) to keep trials with and without
homing between them apart.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from harvestbot.core.errors import ConfigurationError

AXES = ("x", "y", "z")
_TRUE = {"yes", "true", "1", "with"}
_FALSE = {"no", "false", "0", "without"}


@dataclass(frozen=True)
class RpFigure:
    """RP with its parts: mean distance to the barycentre, its standard deviation, trial count."""

    rp_mm: float
    mean_distance_mm: float
    sd_mm: float
    trials: int


@dataclass
class Repeatability:
    """RP per axis (and overall when every trial has x, y, z) for one group of trials."""

    homing: bool | None
    per_axis: dict[str, RpFigure] = field(default_factory=dict)
    overall: RpFigure | None = None

    def as_dict(self) -> dict[str, object]:
        """JSON-ready figures."""

        def fig(f: RpFigure) -> dict[str, float | int]:
            return {
                "rp_mm": f.rp_mm,
                "mean_distance_mm": f.mean_distance_mm,
                "sd_mm": f.sd_mm,
                "trials": f.trials,
            }

        return {
            "homing": self.homing,
            "per_axis": {a: fig(f) for a, f in self.per_axis.items()},
            "overall": fig(self.overall) if self.overall else None,
        }


def position_repeatability(points: npt.ArrayLike) -> RpFigure:
    """ISO 9283 RP of N attained positions (N x d array, d = 1..3, mm); needs N >= 2."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1:
        p = p[:, None]
    n = p.shape[0]
    if n < 2:
        raise ValueError("ISO 9283 repeatability needs at least two trials")
    distances = np.linalg.norm(p - p.mean(axis=0), axis=1)
    mean = float(distances.mean())
    sd = float(distances.std(ddof=1))
    return RpFigure(mean + 3 * sd, mean, sd, n)


def _homing(value: str | None, source: str, row: int) -> bool | None:
    if value is None or value.strip() == "":
        return None
    v = value.strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise ConfigurationError(
        f"homing must be yes/no, got {value!r}", source=source, key=f"row {row}"
    )


def _number(value: str | None, source: str, row: int, column: str) -> float:
    try:
        x = float(value if value is not None else "")
    except ValueError:
        raise ConfigurationError(
            f"{column} must be a number, got {value!r}", source=source, key=f"row {row}"
        ) from None
    if not math.isfinite(x):
        raise ConfigurationError(f"{column} must be finite", source=source, key=f"row {row}")
    return x


def analyse_log(path: str | Path) -> list[Repeatability]:
    """RP per group (homing yes / no / unspecified) of a repeatability log."""
    source = str(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            header = set(rows[0].keys()) if rows else set()
    except OSError as e:
        raise ConfigurationError(f"cannot read the log: {e}", source=source) from None
    if not rows:
        raise ConfigurationError("the log has no trials", source=source)
    long_form = {"trial", "axis", "reading_mm"} <= header
    wide_form = {"trial", "x", "y", "z"} <= header
    if not (long_form or wide_form):
        raise ConfigurationError(
            "expected the header trial,axis,reading_mm or trial,x,y,z (optional homing)",
            source=source,
            key="header",
        )
    readings: dict[bool | None, dict[str, list[float]]] = {}
    positions: dict[bool | None, list[tuple[float, float, float]]] = {}
    for n, row in enumerate(rows, start=2):  # row 1 is the header
        group = _homing(row.get("homing"), source, n)
        if long_form:
            axis = (row.get("axis") or "").strip().lower()
            if axis not in AXES:
                raise ConfigurationError(
                    f"axis must be x, y or z, got {axis!r}", source=source, key=f"row {n}"
                )
            value = _number(row.get("reading_mm"), source, n, "reading_mm")
            readings.setdefault(group, {}).setdefault(axis, []).append(value)
        else:
            xyz = tuple(_number(row.get(a), source, n, a) for a in AXES)
            positions.setdefault(group, []).append((xyz[0], xyz[1], xyz[2]))
            for a, v in zip(AXES, xyz, strict=True):
                readings.setdefault(group, {}).setdefault(a, []).append(v)
    out = []
    for group in sorted(readings, key=lambda g: (g is None, g is False)):
        result = Repeatability(group)
        for axis in AXES:
            values = readings[group].get(axis)
            if not values:
                continue
            if len(values) < 2:
                raise ConfigurationError(
                    f"axis {axis} needs at least two trials", source=source, key=f"homing={group}"
                )
            result.per_axis[axis] = position_repeatability(values)
        if group in positions and len(positions[group]) >= 2:
            result.overall = position_repeatability(positions[group])
        out.append(result)
    return out
