"""``harvestbot map check|info|route|tour|draw|import``: topological maps (docs/maps.md).

FILE defaults to the config's ``navigation.map_file``; a ``.tmap2`` FILE is imported on the fly.
Restrictions are evaluated for ``--robot-type`` (default: the config's ``platform.robot_type``).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    output_path,
    png_path,
    print_json,
    say_written,
    write_png,
)
from harvestbot.config import RobotConfig
from harvestbot.core.errors import ConfigurationError
from harvestbot.core.filekind import file_kind
from harvestbot.navigation import (
    EdgeAction,
    NodeKind,
    TopoMap,
    admissible_graph,
    harvest_tour,
    image_spacing_m,
    load_map,
    reachability_warnings,
    robot_types_named,
    route,
    save_map,
    validate_map,
)
from harvestbot.navigation.draw import draw_map, fit_scale
from harvestbot.navigation.restrictions import normalise_robot_type
from harvestbot.navigation.tmap2 import NO_ROWS, NO_STATION, ImportReport, load_tmap2
from harvestbot.navigation.validate import harvest_problems, round_trip_nodes

ROOT = Path(__file__).resolve().parents[2]
#: ``map check``'s status for a map that cannot support a harvest tour (as for an invalid one).
EXIT_NOT_HARVESTABLE = 2


def register(sub: Any) -> None:
    """Add the ``map`` command group."""
    p = sub.add_parser("map", help="check, inspect, route, tour, draw and import maps")
    group = p.add_subparsers(dest="map_command", required=True, metavar="ACTION")

    def common(name: str, help_: str, file_required: bool = False) -> argparse.ArgumentParser:
        q = group.add_parser(name, help=help_)
        if file_required:
            q.add_argument("file", metavar="FILE")
        else:
            q.add_argument("file", metavar="FILE", nargs="?", help="default: navigation.map_file")
        add_config_option(q)
        q.add_argument("--robot-type", help="default: platform.robot_type of the config")
        q.add_argument(
            "--station",
            metavar="NODE",
            help="for a .tmap2 FILE: its charging-station node (default: the tagged one)",
        )
        add_json_option(q)
        return q

    common(
        "check",
        "validate a map (exit 2 with one line naming the problem); warn of the parts each "
        "robot type cannot reach",
    ).set_defaults(handler=_check)
    common("info", "node, edge, row and action counts").set_defaults(handler=_info)
    r = common("route", "the shortest route between two nodes")
    r.add_argument("start", metavar="A")
    r.add_argument("goal", metavar="B")
    r.set_defaults(handler=_route)
    t = common("tour", "the harvest tour: the ordered image areas")
    t.add_argument("--start", help="start node (default: the station)")
    t.set_defaults(handler=_tour)
    d = common("draw", "draw the map with edge directions and actions")
    d.add_argument("--png", required=True, metavar="OUT")
    d.add_argument(
        "--scale",
        type=float,
        default=None,
        help="pixels per metre (default: 40, less for a farm that would not fit 2400 px)",
    )
    d.set_defaults(handler=_draw)
    i = common("import", "convert an LCAS tmap2 file to our format", file_required=True)
    i.add_argument("--out", required=True, metavar="MAP.yaml")
    i.add_argument(
        "--action",
        action="append",
        default=[],
        metavar="LCAS=OURS",
        help="map an LCAS action to forward|sideways|reverse|free|dock (repeatable)",
    )
    i.add_argument(
        "--image-spacing-m",
        type=float,
        default=None,
        help="split in-row links longer than this by image areas (default: the camera's view "
        "width; 0 keeps the file's nodes only)",
    )
    i.set_defaults(handler=_import)


def _map_path(args: argparse.Namespace, config: RobotConfig) -> Path:
    name = args.file or config.navigation.map_file
    p = Path(name)
    if not p.is_absolute() and not p.exists() and (ROOT / p).exists():
        p = ROOT / p
    return p


def _robot_type(args: argparse.Namespace, config: RobotConfig) -> str:
    return str(args.robot_type or config.platform.robot_type)


def _load(args: argparse.Namespace) -> tuple[TopoMap, RobotConfig, str]:
    """The map named by FILE, validated (reachability is not checked here: see ``_check``)."""
    tmap, config, robot, _ = _load_with_notes(args)
    return tmap, config, robot


def _load_with_notes(
    args: argparse.Namespace, *, check_spacing: bool = False
) -> tuple[TopoMap, RobotConfig, str, list[str]]:
    """``_load`` and, for a .tmap2 FILE, what its import noted. A farm's tmap2 map may lack a
    station or rows (``map check`` says so); every command that can work without them does.
    ``check_spacing`` also checks the image areas' spacing against the camera's view."""
    config = config_from_args(args)
    spacing = image_spacing_m(config) if check_spacing else None
    path = _map_path(args, config)
    robot = _robot_type(args, config)
    notes: list[str] = []
    if path.suffix == ".tmap2" or file_kind(path) == "an LCAS tmap2 map":
        report = load_tmap2(
            path, station=args.station, spacing_m=image_spacing_m(config), station_optional=True
        )
        tmap = validate_map(report.tmap, max_image_spacing_m=spacing, require_station=False)
        notes = report.notes
    else:
        if args.station is not None:
            raise ConfigurationError(
                "--station is for .tmap2 files; a harvestbot map names its station itself",
                source=str(path),
            )
        tmap = validate_map(load_map(path, validate=False), max_image_spacing_m=spacing)
    return tmap, config, robot, notes


def _robot_types(args: argparse.Namespace, tmap: TopoMap, robot: str) -> list[str]:
    """--robot-type, else every type the map's restrictions name and the configured one."""
    if args.robot_type:
        return [robot]
    return sorted({*robot_types_named(tmap), normalise_robot_type(robot)})


def _reach_warnings(tmap: TopoMap, types: list[str]) -> list[str]:
    return [f"{tmap.source}: {w}" for t in types for w in reachability_warnings(tmap, t)]


def _warn(lines: list[str]) -> None:
    for line in lines:
        print(f"harvestbot: warning: {line}", file=sys.stderr)


def summary(tmap: TopoMap, robot_type: str) -> dict[str, Any]:
    """Counts describing a map (for ``info`` and ``check``)."""
    edges = list(tmap.edges())
    usable = admissible_graph(tmap, robot_type)
    return {
        "name": tmap.name,
        "nodes": len(tmap),
        "edges": len(edges),
        "one_way_edges": sum(1 for e in edges if tmap.is_one_way(e)),
        "rows": len(tmap.rows),
        "image_areas": sum(1 for n in tmap.nodes() if n.kind is NodeKind.IMAGE_AREA),
        "kinds": {k.value: c for k, c in Counter(n.kind for n in tmap.nodes()).items()},
        "actions": {a.value: c for a, c in Counter(e.action for e in edges).items()},
        "restricted_edges": sum(1 for e in edges if not e.restriction.unrestricted),
        "station": next((n.name for n in tmap.nodes() if n.kind is NodeKind.STATION), None),
        "robot_type": robot_type,
        "usable_nodes": usable.number_of_nodes(),
        "usable_edges": usable.number_of_edges(),
    }


def _check(args: argparse.Namespace) -> int:
    tmap, _, robot, notes = _load_with_notes(args, check_spacing=True)
    s = summary(tmap, robot)
    unready = harvest_problems(tmap)
    types = _robot_types(args, tmap, robot)
    warnings = [] if unready else _reach_warnings(tmap, types)
    if args.json:
        print_json(
            {
                "file": tmap.source,
                "valid": not unready,
                **s,
                "robot_types": types,
                "warnings": warnings,
                "notes": notes,
                "problems": unready,
            }
        )
        return EXIT_NOT_HARVESTABLE if unready else 0
    print(
        f"{tmap.source}: {'valid map' if not unready else 'map'} {s['name']}: {s['nodes']} nodes, "
        f"{s['edges']} edges, {s['rows']} rows, {s['image_areas']} image areas"
        + (f", station {s['station']}" if s["station"] else "")
    )
    if not unready:
        for t in types:
            print(
                f"  robot type {t}: {len(round_trip_nodes(tmap, t))} of {s['nodes']} nodes "
                f"within reach of {tmap.station.name} and back"
            )
    for note in notes:
        if note not in (NO_STATION, NO_ROWS):  # said below as what stops a harvest
            print(f"note: {note}", file=sys.stderr)
    _warn(warnings)
    for problem in unready:
        print(f"harvestbot: error: {tmap.source}: cannot harvest: {problem}", file=sys.stderr)
    return EXIT_NOT_HARVESTABLE if unready else 0


def _info(args: argparse.Namespace) -> None:
    tmap, _, robot = _load(args)
    s = summary(tmap, robot)
    if args.json:
        print_json({"file": tmap.source, **s})
        return
    print(f"map {s['name']} ({tmap.source})")
    print(f"  nodes {s['nodes']}: " + ", ".join(f"{k} {v}" for k, v in s["kinds"].items()))
    print(
        f"  edges {s['edges']} ({s['one_way_edges']} one-way, {s['restricted_edges']} restricted)"
    )
    print("  actions: " + ", ".join(f"{k} {v}" for k, v in s["actions"].items()))
    print(f"  rows {s['rows']}, image areas {s['image_areas']}")
    print(f"  station {s['station'] or 'none (name one with --station NODE)'}")
    print(f"  usable by {robot}: {s['usable_nodes']} nodes, {s['usable_edges']} edges")


def _route(args: argparse.Namespace) -> None:
    tmap, _, robot = _load(args)
    r = route(tmap, args.start, args.goal, robot)
    legs = [{"edge": leg.edge_id, "to": leg.target, "action": leg.action.value} for leg in r.legs]
    if args.json:
        print_json({"nodes": list(r.nodes), "length_m": r.length_m, "legs": legs})
    else:
        print(" -> ".join(r.nodes))
        print(f"length {r.length_m:.2f} m, {len(r.legs)} edges")


def _tour(args: argparse.Namespace) -> int | None:
    tmap, _, robot = _load(args)
    tour = harvest_tour(tmap, robot, start=args.start, partial=True)
    left_out: dict[str, list[str]] = {}
    for row, why in tour.skipped:
        left_out.setdefault(why, []).append(row)
    skipped = [
        f"{'row' if len(rows) == 1 else 'rows'} {', '.join(rows)} left out of the tour: {why}"
        for why, rows in left_out.items()
    ]
    stops = [
        {
            "node": s.node,
            "row": s.row,
            "offset_mm": round(s.offset_mm, 1),
            "direction": s.direction,
            "leg_index": s.leg_index,
        }
        for s in tour.stops
    ]
    if args.json:
        print_json(
            {
                "rows": list(tour.rows),
                "length_m": tour.length_m,
                "legs": len(tour.legs),
                "image_areas": stops,
                "actions": {
                    a.value: sum(1 for x in tour.legs if x.action is a) for a in EdgeAction
                },
                "skipped_rows": [{"row": row, "reason": why} for row, why in tour.skipped],
            }
        )
        return
    who = f"robot type {normalise_robot_type(robot)}"
    if not tour.stops:
        _warn(skipped)
        print(
            f"harvestbot: error: {tmap.source}: no row can be harvested by {who} from "
            f"{tour.start}: every row was left out (above)",
            file=sys.stderr,
        )
        return EXIT_NOT_HARVESTABLE
    for i, s in enumerate(tour.stops, start=1):
        print(f"{i:4d}  {s.node:<24} row {s.row:<10} offset {s.offset_mm:9.1f} mm")
    print(
        f"{len(tour.stops)} image areas in rows {', '.join(tour.rows)}; "
        f"{len(tour.legs)} edges, {tour.length_m:.1f} m, back to {tour.finish} ({who})"
    )
    _warn(skipped)
    return None


def _draw(args: argparse.Namespace) -> None:
    if args.scale is not None and not 1 <= args.scale <= 500:
        raise ConfigurationError("must be between 1 and 500 pixels per metre", key="--scale")
    out = png_path(args.png, "map drawing")
    tmap, _, _ = _load(args)
    scale = args.scale if args.scale is not None else fit_scale(tmap)
    try:
        img = draw_map(tmap, scale)
    except ValueError as e:
        raise ConfigurationError(str(e), key="--scale") from None
    write_png(out, img, "map drawing")
    if args.json:
        print_json({"png": str(out), "width": img.shape[1], "height": img.shape[0]})


def _parse_actions(pairs: list[str]) -> dict[str, EdgeAction]:
    out: dict[str, EdgeAction] = {}
    for pair in pairs:
        lcas, sep, ours = pair.partition("=")
        try:
            if not sep or not lcas:
                raise ValueError
            out[lcas] = EdgeAction(ours)
        except ValueError:
            raise ConfigurationError(
                f"expected LCAS=forward|sideways|reverse|free|dock, got {pair!r}", key="--action"
            ) from None
    return out


def _import(args: argparse.Namespace) -> None:
    config = config_from_args(args)
    robot = _robot_type(args, config)
    spacing = image_spacing_m(config) if args.image_spacing_m is None else args.image_spacing_m
    if spacing < 0:
        raise ConfigurationError("must be >= 0", key="--image-spacing-m")
    report: ImportReport = load_tmap2(
        args.file,
        actions=_parse_actions(args.action),
        station=args.station,
        spacing_m=spacing or None,
    )
    out = output_path(args.out, "map")
    validate_map(report.tmap)
    save_map(
        report.tmap,
        out,
        header=f"Imported from {args.file} (LCAS tmap2) by harvestbot map import; see docs/maps.md",
    )
    s = summary(report.tmap, robot)
    result = {
        "out": str(out),
        **s,
        "lcas_actions": report.lcas_actions,
        "inserted_image_areas": report.inserted_image_areas,
        "notes": report.notes,
    }
    if args.json:
        print_json(result)
    say_written(
        out,
        f"map ({s['nodes']} nodes, {report.inserted_image_areas} image areas added, "
        f"{s['edges']} edges, {s['rows']} rows)",
    )
    for note in report.notes:
        print(f"note: {note}", file=sys.stderr)
    _warn([f"{args.out}: {w}" for w in reachability_warnings(report.tmap, robot)])
