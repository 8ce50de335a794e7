"""Reading the numeric CSV tables the calibration commands take (one header row, then numbers)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from harvestbot.core.errors import ConfigurationError


def read_numeric_csv(path: str | Path, header: tuple[str, ...]) -> list[tuple[int, list[float]]]:
    """(row number, values) of every non-empty data row; ConfigurationError naming the file and
    the row for a missing file, a wrong header, a wrong number of values, or a value that is not
    a finite number."""
    p = Path(path)
    source = str(p)
    if not p.is_file():
        raise ConfigurationError("file not found", source=source)
    try:
        with p.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ConfigurationError(f"cannot read: {e}", source=source) from None
    if not rows or tuple(c.strip().lower() for c in rows[0]) != header:
        raise ConfigurationError(
            f"expected the header {','.join(header)}", source=source, key="row 1"
        )
    out: list[tuple[int, list[float]]] = []
    for i, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ConfigurationError(
                f"expected {len(header)} values, got {len(row)}", source=source, key=f"row {i}"
            )
        try:
            values = [float(c) for c in row]
        except ValueError:
            raise ConfigurationError(
                f"not a number in {row!r}", source=source, key=f"row {i}"
            ) from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigurationError("values must be finite", source=source, key=f"row {i}")
        out.append((i, values))
    return out
