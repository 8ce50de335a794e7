"""``harvestbot records summary|yield DB``: what a harvest database holds.

``summary`` lists the runs and summarises one (``--run N``, default the newest: ``last``) or all
of them pooled (``--run all``). ``yield`` is the grower's map of the same runs: per row and metre,
berries picked and ripe berries left (with the reason), as a table, PNG, CSV and GeoJSON
(docs/records.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    output_path,
    print_json,
)
from harvestbot.core.errors import ConfigurationError
from harvestbot.records import HarvestStore, format_summary, summarise
from harvestbot.records.yield_map import RipeBerry, YieldMap, build_yield, select_runs

#: The simulated farm whose world ``records yield`` can rebuild from a run's source and seed.
PAPER_SOURCE = "paper_tunnel"


def register(sub: Any) -> None:
    """Add the ``records`` command group."""
    p = sub.add_parser("records", help="read harvest record databases")
    group = p.add_subparsers(dest="records_command", required=True, metavar="ACTION")
    s = group.add_parser("summary", help="the runs; targets, success rates, seconds per berry")
    s.add_argument("db", metavar="DB")
    _add_run_option(s)
    add_json_option(s)
    s.set_defaults(handler=_summary)
    y = group.add_parser("yield", help="per row and metre: picked, left (why), punnets")
    y.add_argument("db", metavar="DB")
    _add_run_option(y)
    y.add_argument("--png", metavar="OUT", help="the yield strips as a picture")
    y.add_argument("--csv", metavar="OUT", help="one line per row and metre")
    y.add_argument("--geojson", metavar="OUT", help="row metres and berries in the map frame")
    y.add_argument(
        "--sim",
        metavar="FARM",
        default=None,
        help="the scene, row or farm file a simulated run harvested (its truth lists every ripe "
        "berry; the paper tunnel is rebuilt from the run's seed without it)",
    )
    y.add_argument("--map", metavar="FILE", help="the map file (GeoJSON of a real robot's run)")
    y.add_argument(
        "--datum",
        metavar="LAT,LON",
        help="latitude and longitude of the map origin: GeoJSON in WGS84 instead of map metres",
    )
    y.add_argument("--no-truth", action="store_true", help="only what the robot perceived")
    add_config_option(y)
    add_json_option(y)
    y.set_defaults(handler=_yield)


def _add_run_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--run", default="last", metavar="N|last|all", help="which run (default: the newest)"
    )


def _open(db: str) -> HarvestStore:
    if not Path(db).exists():
        raise ConfigurationError("file not found", source=db)
    return HarvestStore(db)


def _runs(store: HarvestStore, which: str, db: str) -> list[int]:
    try:
        return select_runs(store, which)
    except ValueError as e:
        raise ConfigurationError(str(e), source=db, key="--run") from None


def _run_list(store: HarvestStore) -> list[dict[str, Any]]:
    rows = store.query(
        "SELECT r.run_id, r.started_utc, r.source, r.arms, r.seed, r.status, r.stop_reason, "
        "r.resumed_from, (SELECT COUNT(*) FROM pick_attempts a WHERE a.run_id = r.run_id) AS "
        "attempts FROM runs r ORDER BY r.run_id"
    )
    return [dict(r) for r in rows]


def _summary(args: argparse.Namespace) -> None:
    store = _open(args.db)
    try:
        runs = _runs(store, args.run, args.db)
        listed = _run_list(store)
        result = summarise(store, None if args.run == "all" else runs[0])
    finally:
        store.close()
    if args.json:
        print_json({"db": args.db, "run": args.run, "all_runs": listed, **result})
        return
    print(f"{args.db}: {len(listed)} run(s)")
    for r in listed:
        mark = "*" if args.run == "all" or r["run_id"] in runs else " "
        resumed = f", resumed run {r['resumed_from']}" if r["resumed_from"] else ""
        reason = f" ({r['stop_reason']})" if r["stop_reason"] else ""
        print(
            f" {mark} run {r['run_id']}: {r['started_utc']} {r['source']} seed {r['seed']}, "
            f"{r['arms']} arm(s), {r['status']}{reason}, {r['attempts']} attempts{resumed}"
        )
    which = "all runs pooled" if args.run == "all" else f"run {runs[0]}"
    print(f"summary of {which}:")
    print(format_summary(result))


def _yield(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    store = _open(args.db)
    try:
        runs = _runs(store, args.run, args.db)
        sources = store.query(
            f"SELECT DISTINCT source, seed FROM runs WHERE run_id IN ({','.join('?' * len(runs))})",
            tuple(runs),
        )
        farm = None if args.no_truth else _farm(args, config, [tuple(r) for r in sources])
        truth = None if farm is None else ripe_truth(farm, config)
        ymap = build_yield(store, runs, truth)
    finally:
        store.close()
    title = f"{Path(args.db).name}: yield of run{'s' if len(runs) > 1 else ''} " + ", ".join(
        map(str, runs)
    )
    written = _write_outputs(args, ymap, title, farm, config)
    totals = ymap.totals()
    if args.json:
        print_json({"db": args.db, **totals, "metres": ymap.bins(), "written": written})
        return
    print(_table(ymap, title))
    for what, path in written.items():
        print(f"wrote the {what} to {path}")


def _farm(args: argparse.Namespace, config: Any, sources: list[tuple[Any, ...]]) -> Any:
    """The simulated farm the runs harvested, when it can be had (None: the real robot)."""
    from harvestbot.sim.farm import load_farm, paper_farm

    if args.sim:
        return load_farm(args.sim, config)
    if len(sources) == 1 and sources[0][0] == PAPER_SOURCE and sources[0][1] is not None:
        return paper_farm(config, int(sources[0][1]))
    return None


def ripe_truth(farm: Any, config: Any) -> list[RipeBerry]:
    """Every ripe berry of a simulated farm as the world names and places it (row frame)."""
    from harvestbot.sim.world import World

    world = World([list(r) for r in farm.rows], config=config, seed=farm.seed)
    out = []
    for bid in world.berry_ids():
        t = world.ground_truth_berry(bid)
        if t.ripe:
            c = t.scene_center_mm
            out.append(RipeBerry(bid, farm.row_ids[t.row], c.x / 1000.0, c.z))
    return out


def _write_outputs(
    args: argparse.Namespace, ymap: YieldMap, title: str, farm: Any, config: Any
) -> dict[str, str]:
    from harvestbot.records import yield_export

    written: dict[str, str] = {}
    if args.png:
        from harvestbot.records.yield_picture import save_png

        path = output_path(args.png, "yield picture")
        save_png(ymap, title, str(path))
        written["picture"] = str(path)
    if args.csv:
        path = output_path(args.csv, "yield CSV")
        path.write_text(yield_export.to_csv(ymap))
        written["CSV"] = str(path)
    if args.geojson:
        tmap = _map(args, farm, config)
        datum = _datum(args.datum) if args.datum else None
        try:
            doc = yield_export.to_geojson(ymap, yield_export.row_lines(tmap), datum)
        except ValueError as e:
            raise ConfigurationError(str(e), key="--map") from None
        path = output_path(args.geojson, "yield GeoJSON")
        path.write_text(json.dumps(doc, indent=1))
        written["GeoJSON"] = str(path)
    return written


def _map(args: argparse.Namespace, farm: Any, config: Any) -> Any:
    if args.map:
        from harvestbot.navigation.mapfile import load_map

        return load_map(args.map, robot_type=config.platform.robot_type)
    if farm is not None:
        return farm.map
    raise ConfigurationError(
        "GeoJSON needs the map the run used: pass --map FILE (or --sim FARM)", key="--geojson"
    )


def _datum(text: str) -> Any:
    from harvestbot.records.yield_export import Datum

    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigurationError(
            f"expected LAT,LON in degrees (e.g. 51.5,-0.9), got {text!r}", key="--datum"
        ) from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ConfigurationError(f"latitude/longitude out of range: {text!r}", key="--datum")
    return Datum(lat, lon)


def _table(ymap: YieldMap, title: str) -> str:
    t = ymap.totals()
    lines = [title]
    lines.append(
        "row     metre  picked  left  unreachable  failed  not attempted  swallowed  punnets"
    )
    for c in ymap.bins():
        failed = c["failed twice"] + c["failed once"] + c["interrupted"]
        lines.append(
            f"{c['row']:<8}{c['metre']:>3}-{c['metre'] + 1:<3}{c['picked']:>6}{c['left']:>6}"
            f"{c['unreachable']:>13}{failed:>8}{c['not attempted'] + c['not visited']:>15}"
            f"{c['unripe swallowed']:>11}{c['punnets']:>9}"
        )
    reasons = ", ".join(f"{k} {v}" for k, v in t["left_by_reason"].items()) or "none"
    lines.append(
        f"total: picked {t['picked']}, left {t['left']} ({reasons}); unripe swallowed "
        f"{t['unripe_swallowed']}; punnets filled {t['punnets_filled']}"
        + ("" if t["with_truth"] else " (targets the camera saw; no ground truth)")
    )
    return "\n".join(lines)
