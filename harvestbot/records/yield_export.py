"""A yield map as CSV (one line per row and metre) and as GeoJSON (the same metres as line
segments along the rows, and one point per berry), in the map frame or, given a geographic
datum for the map's origin, in WGS84 longitude/latitude (RFC 7946 order: [lon, lat])."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any

from harvestbot.records.yield_map import YieldMap

#: Mean Earth radius (m) for the local tangent-plane conversion around the datum.
EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True, slots=True)
class RowLine:
    """Where a row's frame lies in the map frame: x = 0 at ``(x0_m, y0_m)``, along ``yaw_rad``."""

    x0_m: float
    y0_m: float
    yaw_rad: float

    def point(self, along_m: float) -> tuple[float, float]:
        """The map-frame point ``along_m`` along the row."""
        return (
            self.x0_m + along_m * math.cos(self.yaw_rad),
            self.y0_m + along_m * math.sin(self.yaw_rad),
        )


@dataclass(frozen=True, slots=True)
class Datum:
    """The map origin's latitude and longitude (degrees); map x is east, y north."""

    lat_deg: float
    lon_deg: float

    def lon_lat(self, x_m: float, y_m: float) -> tuple[float, float]:
        """WGS84 [lon, lat] of a map point (equirectangular: fine over a farm's extent)."""
        lat = self.lat_deg + math.degrees(y_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            x_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return round(lon, 9), round(lat, 9)


def to_csv(ymap: YieldMap) -> str:
    """One line per row and metre of row."""
    bins = ymap.bins()
    out = io.StringIO()
    if not bins:
        return ""
    writer = csv.DictWriter(out, fieldnames=list(bins[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(bins)
    return out.getvalue()


def to_geojson(
    ymap: YieldMap, rows: dict[str, RowLine], datum: Datum | None = None
) -> dict[str, Any]:
    """A FeatureCollection: each row metre as a LineString, each berry as a Point."""
    missing = sorted({b.row for b in ymap.berries} - set(rows))
    if missing:
        raise ValueError(f"the map has no row {', '.join(missing)}: pass the map the run used")

    def coords(row: str, along_m: float) -> list[float]:
        x, y = rows[row].point(along_m)
        if datum is None:
            return [round(x, 3), round(y, 3)]
        return list(datum.lon_lat(x, y))

    features: list[dict[str, Any]] = []
    for cell in ymap.bins():
        line = [coords(cell["row"], cell["from_m"]), coords(cell["row"], cell["to_m"])]
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": line},
                "properties": {"kind": "row metre", **cell},
            }
        )
    for b in ymap.berries:
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": coords(b.row, b.x_m)},
                "properties": {
                    "kind": "berry",
                    "row": b.row,
                    "along_m": round(b.x_m, 3),
                    "status": b.status,
                    "reason": b.reason,
                    "berry_id": b.berry_id,
                    "attempts": b.attempts,
                },
            }
        )
    collection: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if datum is None:
        # RFC 7946 coordinates are WGS84; these are not: say what they are.
        collection["harvestbot:crs"] = "map frame (metres, x/y of the topological map)"
    else:
        collection["harvestbot:datum"] = {"lat_deg": datum.lat_deg, "lon_deg": datum.lon_deg}
    return collection


def row_lines(tmap: Any) -> dict[str, RowLine]:
    """Each row of a ``TopoMap``: its frame's origin (where the table starts) and direction."""
    out = {}
    for row_id, row in tmap.rows.items():
        a, b = tmap.node(row.start), tmap.node(row.end)
        yaw = math.atan2(b.y_m - a.y_m, b.x_m - a.x_m)
        x0 = a.x_m + row.table_start_m * math.cos(yaw)
        y0 = a.y_m + row.table_start_m * math.sin(yaw)
        out[row_id] = RowLine(x0, y0, yaw)
    return out
